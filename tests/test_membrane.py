"""Membrane groundwork (issue 5): curvature (3.8), tension laws, Laplace law at rest.

Measured behaviour asserted here (see the issue note): the weak curvature of a C0
isoparametric P_k curve converges at rate k-1 in L2 (Dziuk's bound: the kinks at the
vertices carry O(h^k) tangent jumps), and a pre-tensioned circle at rest gives the
Laplace pressure jump with a spurious current that decays as h^3.
"""

import numpy as np
import pytest
from petsc4py import PETSc

from pcaps.fem import assemble as fa
from pcaps.fem.space import FieldSpec, Layout
from pcaps.mesh import labels
from pcaps.mesh.curve import EllipseCurve
from pcaps.physics.membrane import CurvatureSolver, membrane_load, tension
from pcaps.verify import fitted_rate
from pcaps.verify.fem import disk_mesh

SIZES = (0.1, 0.05, 0.025)


def _curvature_errors(curve, k, comm):
    hs, errs = [], []
    for h in SIZES:
        mesh = disk_mesh(h, order=k, comm=comm, curve=curve)
        lay = Layout(mesh, [FieldSpec("h", k, 2, support="interface")])
        cs = CurvatureSolver(lay)
        kappa = cs.scalar_curvature(cs.solve())
        xq, _, _ = cs.integrator.geometry()
        t = curve.parameter(xq)
        a1, a2 = curve.a1, curve.a2
        exact = a1 * a2 / (a1**2 * np.sin(t) ** 2 + a2**2 * np.cos(t) ** 2) ** 1.5
        errs.append(np.sqrt(cs.integrator.integrate((kappa - exact) ** 2)))
        hs.append(h)
    return hs, errs


@pytest.mark.parametrize("curve", [EllipseCurve((0.5, 0.5), 0.25, 0.25),
                                   EllipseCurve((0.5, 0.5), 0.3, 0.18, 0.4)])
def test_curvature_converges(curve):
    hs, errs = _curvature_errors(curve, 3, PETSc.COMM_SELF)
    assert fitted_rate(hs, errs) >= 1.8      # theory for a C0 P3 curve: k - 1 = 2
    assert errs[-1] < 5e-3 * (1 / curve.a2)


def test_tension_laws():
    j = np.array([0.9, 1.0, 1.2])
    np.testing.assert_allclose(tension("hooke", j, 2.0), 2.0 * (j - 1))
    np.testing.assert_allclose(tension("neo-hookean", j, 2.0), 2.0 * (j**1.5 - j**-1.5))
    assert tension("neo-hookean", 1.0, 5.0) == 0.0
    with pytest.raises(ValueError, match="membrane.law"):
        tension("mooney", j, 1.0)


def test_laplace_law_at_rest():
    """Uniform tension on a circle: [p] = tau / R, velocity (spurious current) ~ h^3."""
    radius, tau = 0.25, 1.0
    jumps, speeds = [], []
    for h in SIZES:
        mesh = disk_mesh(h, order=3, comm=PETSc.COMM_SELF)
        lay = Layout(mesh, [FieldSpec("u", 3, 2), FieldSpec("p", 2, 1, discontinuous=True)])
        u, p = lay.fields["u"], lay.fields["p"]
        ci = fa.CellIntegrator(lay, 8)
        blocks = [(u.cell_global, u.cell_global), (u.cell_global, p.cell_global),
                  (p.cell_global, u.cell_global), (p.cell_global, p.cell_global)]
        mat = fa.CooMatrix(lay, blocks).assemble(
            [ci.matrix(fa.SYMGRAD, "u", "u", 1.0), ci.matrix(fa.GRAD, "u", "p"),
             ci.matrix(fa.DIV, "p", "u"), ci.matrix(fa.MASS, "p", "p", 0.0)])
        cu = fa.CurveIntegrator(lay, 10)
        ne = int(cu.owned.sum())
        load = membrane_load(cu, "u", np.full((ne, cu.nq), tau))
        rhs = fa.assemble_vector(lay, [(cu.local_dofmap("u"), load)])
        fixed = np.concatenate([lay.boundary_dofs("u", labels.WALLS),
                                fa.nearest_dof(ci, "p", (0.0, 0.0))])
        fa.apply_dirichlet(lay, mat, rhs, fixed, np.zeros(lay.local_size))
        x = lay.create_vec()
        fa.solve(fa.direct_solver(mat, "test_laplace_", mesh.comm), rhs, x)
        loc = lay.global_to_local(x)
        pv = ci.evaluate("p", loc)[..., 0]
        inner = mesh.cell_region == labels.INNER
        jumps.append(pv[inner].mean() - pv[~inner].mean())
        speeds.append(np.abs(ci.evaluate("u", loc)).max())
    rel = np.abs(np.array(jumps) - tau / radius) / (tau / radius)
    assert rel[-1] < 1e-6
    assert speeds[-1] < 1e-6 * tau        # natural velocity scale tau / mu = 1
    assert fitted_rate(SIZES, speeds) >= 2.8
