"""Verification of the finite-element core (issue 2).

Manufactured solutions on a square with a circular interface and a coefficient that
jumps by ``JUMP`` across it, on curved (isoparametric) meshes, fitted over >= 3 meshes:

* Poisson and the vector symmetric-gradient operator, P1-P3: L2 rate k+1, H1 rate k;
* Stokes with a jumping viscosity: P3/P2 (velocity L2 4, pressure L2 3), P2/P1, and P3/P2
  with a pressure discontinuous across the interface carrying a jump balanced by an
  interface load (the mechanism the Laplace-law pressure jump will use);
* the curve operators (mass + arc-length stiffness) on the interface, P1-P3;
* geometry: area and perimeter enclosed by the P2/P3 interface;
* exactness: polynomials of the element's degree are reproduced to round-off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from pcaps import solvers
from pcaps.fem import assemble as fa
from pcaps.fem.space import FieldSpec, Layout
from pcaps.mesh import labels
from pcaps.mesh.build import MeshFiles
from pcaps.mesh.curve import EllipseCurve
from pcaps.mesh.generate import EllipseSpec, MeshSpec
from pcaps.mesh.plex import Mesh
from pcaps.physics.stokes import StokesProblem
from pcaps.verify import comparison_case, convergence_case
from pcaps.verify import manufactured as mms

CENTER = (0.5, 0.5)
RADIUS = 0.25
JUMP = 10.0  #: inner coefficient / outer coefficient
SIZES = (0.1, 0.05, 0.025)
QUICK_SIZES = (0.2, 0.1, 0.05)

_FILES = MeshFiles("pcaps-verify-")


def _comm(comm):
    return PETSc.COMM_WORLD if comm is None else comm


def disk_spec(h: float, curve: EllipseCurve | None = None) -> MeshSpec:
    """Return the unit square with an elliptic (default circular) interface, cell size ``h``."""
    curve = curve or EllipseCurve(CENTER, RADIUS, RADIUS)
    return MeshSpec(Lx=1.0, Ly=1.0,
                    interface=EllipseSpec(center=curve.center, a1=curve.a1, a2=curve.a2,
                                          theta=curve.theta),
                    wall_layer=0.0, interface_size=h, interface_layer=h,
                    interface_layer_cells=1, wall_layer_thickness=h, wall_layer_cells=1,
                    wall_grading="isotropic", growth=1.5, bulk_size=h)


def disk_mesh(h: float, order: int, comm=None, curve: EllipseCurve | None = None) -> Mesh:
    """Return the mesh of :func:`disk_spec` (collective; gmsh runs once per spec per process)."""
    curve = curve or EllipseCurve(CENTER, RADIUS, RADIUS)
    return _FILES.mesh(disk_spec(h, curve), _comm(comm), order=order, curve=curve)


def _mesh_h(mesh: Mesh) -> float:
    """Effective cell size sqrt(2 |domain| / cells) of the unit square."""
    return float(np.sqrt(2.0 / mesh.global_num_cells()))


def _norms(ci, fld_name, local, exact, exact_grad, coef_q):
    """L2 and H1-seminorm errors and the H1 norm of the discrete solution (collective).

    The last value is the scale against which runs on different rank counts are compared
    (docs/design.md section 6: 1e-10 relative).
    """
    xq, _, _ = ci.geometry()
    val, grad = ci.evaluate(fld_name, local, gradient=True)
    e0 = ci.integrate(np.sum((val - exact(xq, coef_q)) ** 2, axis=-1))
    e1 = ci.integrate(np.sum((grad - exact_grad(xq, coef_q)) ** 2, axis=(-1, -2)))
    size = ci.integrate(np.sum(val**2, axis=-1) + np.sum(grad**2, axis=(-1, -2)))
    return np.sqrt(e0), np.sqrt(e1), np.sqrt(size)


def _solve_elliptic(mesh, k, ncomp, form, sol: mms.Manufactured, coef_in, coef_out,
                    prefix):
    lay = Layout(mesh, [FieldSpec("u", k, ncomp)])
    fld = lay.fields["u"]
    ci = fa.CellIntegrator(lay, 2 * k + 4)
    coef = fa.region_coefficient(mesh, {labels.INNER: coef_in, labels.OUTER: coef_out,
                                        labels.WALL_STRIP: coef_out})
    mat = fa.CooMatrix(lay, [(fld.cell_global, fld.cell_global)]).assemble(
        [ci.matrix(form, "u", "u", coef)])
    xq, _, _ = ci.geometry()
    rhs = fa.assemble_vector(lay, [(fld.cell_local, ci.source("u", sol.source(xq)))])
    bc = ci.interpolate("u", lambda x: sol.solution(x, coef_out))
    fa.apply_dirichlet(lay, mat, rhs, lay.boundary_dofs("u", labels.WALLS), bc)
    x = lay.create_vec()
    solvers.solve(solvers.direct_solver(mat, prefix, mesh.comm), rhs, x)
    coef_q = np.repeat(coef[:, None], ci.nq, axis=1)
    return _norms(ci, "u", lay.global_to_local(x), sol.solution, sol.gradient, coef_q)


def elliptic_cases(kind: str, comm=None, sizes=SIZES) -> list[dict]:
    """Poisson (``kind="poisson"``) or symmetric gradient (``"elasticity"``), P1-P3."""
    sol = mms.poisson(CENTER, RADIUS) if kind == "poisson" else mms.elasticity(CENTER, RADIUS)
    form = fa.LAPLACE if kind == "poisson" else fa.SYMGRAD
    ncomp = 1 if kind == "poisson" else 2
    cases = []
    for k in (1, 2, 3):
        hs, l2, h1, scale = [], [], [], []
        for h in sizes:
            mesh = disk_mesh(h, order=k, comm=comm)
            e0, e1, size = _solve_elliptic(mesh, k, ncomp, form, sol, JUMP, 1.0,
                                           f"verify_{kind}_")
            hs.append(_mesh_h(mesh))
            l2.append(e0)
            h1.append(e1)
            scale.append(size)
        cases.append(convergence_case(f"{kind}_P{k}_L2", hs, l2, k + 1, norm="L2", degree=k,
                                      scale=scale))
        cases.append(convergence_case(f"{kind}_P{k}_H1", hs, h1, k, norm="H1", degree=k,
                                      scale=scale))
    return cases


@dataclass
class StokesResult:
    """Errors and solution of a manufactured Stokes solve (local data per rank)."""

    velocity_L2: float
    velocity_H1: float
    pressure_L2: float
    velocity_norm: float
    pressure_norm: float
    stokes: StokesProblem
    solution_local: np.ndarray
    integrator: fa.CellIntegrator
    ksp_iterations: int
    solve_time_s: float


def solve_stokes(mesh: Mesh, ku: int, kp: int, sol: mms.Manufactured, mu_in: float,
                 mu_out: float, discontinuous: bool = False, p_jump: float = 0.0,
                 prefix: str = "verify_stokes_") -> StokesResult:
    """Solve the manufactured Stokes problem with :class:`StokesProblem`, measure the errors.

    Collective.  Velocity ``ku``, pressure ``kp = ku - 1`` (continuous, or
    discontinuous across the interface); the exact velocity on the walls, the pressure
    fixed at the corner (0, 0) (the point constraint of (3.11)); a pressure jump
    ``p_jump`` (inside minus outside) enters as the interface load
    ``-p_jump int_C n . v dl``.  On the whole box (a wall strip is part of the
    domain); LU with iterative refinement (rank-independent).
    """
    if kp != ku - 1:
        raise ValueError("solve_stokes: the pressure degree is ku - 1")
    st = StokesProblem(mesh, 1.0, mu_out, mu_in, interface="free", degree=ku,
                       discontinuous_pressure=discontinuous, include_wall_strip=True,
                       solver="lu", prefix=prefix, refine=True)
    ci = st.integrator
    inside_cell = mesh.cell_region == labels.INNER
    pressure = sol.pressure
    res = st.solve(body_force=sol.source,
                   interface_traction=(lambda x, n: -p_jump * n) if p_jump else None,
                   boundary_velocity=lambda x: sol.solution(x, mu_out),
                   pressure_value=lambda x, inside: pressure(x, inside > 0.5))
    loc = res.local
    xq, _, _ = ci.geometry()
    mu = np.where(inside_cell, mu_in, mu_out)
    mu_q = np.repeat(mu[:, None], ci.nq, axis=1)
    eu0, eu1, usize = _norms(ci, "v", loc, sol.solution, sol.gradient, mu_q)
    ph = ci.evaluate("p", loc)
    # the pressure error modulo constants (Stokes fixes p up to one): the pinned point
    # (3.11) only selects the constant, and measuring without it keeps the norm
    # independent of which node is pinned and of the round-off in that nearly singular
    # mode (it differed between rank counts by 1e-10 of the pressure norm)
    perr = (ph - pressure(xq, inside_cell[:, None]))[..., 0]
    volume = ci.integrate(np.ones_like(perr))
    perr = perr - ci.integrate(perr) / volume
    ep = np.sqrt(ci.integrate(perr**2))
    psize = np.sqrt(ci.integrate(np.sum(ph**2, axis=-1)))
    iterations = st.flow_solver().getIterationNumber()
    return StokesResult(eu0, eu1, ep, usize, psize, st, loc, ci, iterations, res.solve_s)


def stokes_cases(comm=None, sizes=SIZES) -> list[dict]:
    """Stokes with a viscosity jump: P3/P2, P2/P1 and P3/P2 with a discontinuous pressure."""
    cases = []
    variants = [("stokes_P3P2", 3, 2, False, 0.0), ("stokes_P2P1", 2, 1, False, 0.0),
                ("stokes_P3P2disc_jump", 3, 2, True, 2.0)]
    for name, ku, kp, disc, jump in variants:
        sol = mms.stokes(CENTER, RADIUS, p_jump=jump)
        hs, eu, ep, su, sp_ = [], [], [], [], []
        for h in sizes:
            mesh = disk_mesh(h, order=max(ku, 2), comm=comm)
            res = solve_stokes(mesh, ku, kp, sol, JUMP, 1.0, discontinuous=disc, p_jump=jump)
            hs.append(_mesh_h(mesh))
            eu.append(res.velocity_L2)
            ep.append(res.pressure_L2)
            su.append(res.velocity_norm)
            sp_.append(res.pressure_norm)
        cases.append(convergence_case(f"{name}_velocity_L2", hs, eu, ku + 1, norm="L2",
                                      scale=su))
        cases.append(convergence_case(f"{name}_pressure_L2", hs, ep, kp + 1, norm="L2",
                                      scale=sp_))
    return cases


def curve_cases(comm=None, sizes=SIZES) -> list[dict]:
    """``-u_ss + u = f`` on the interface circle (curve mass + stiffness), P1-P3."""
    cases = []
    for k in (1, 2, 3):
        hs, l2, h1, scale = [], [], [], []
        for h in sizes:
            mesh = disk_mesh(h, order=k, comm=comm)
            lay = Layout(mesh, [FieldSpec("c", k, 1, support="interface")])
            cu = fa.CurveIntegrator(lay, 2 * k + 4)
            dmap = cu.dofmap("c")
            coo = fa.CooMatrix(lay, [(dmap, dmap), (dmap, dmap)])
            mat = coo.assemble([cu.matrix(fa.CURVE_STIFF, "c"), cu.matrix(fa.CURVE_MASS, "c")])
            xq, wl, _ = cu.geometry()
            theta = np.arctan2(xq[..., 1] - CENTER[1], xq[..., 0] - CENTER[0])
            f = (9.0 / RADIUS**2 + 1.0) * np.cos(3 * theta)
            rhs = fa.assemble_vector(lay, [(cu.local_dofmap("c"), cu.source("c", f))])
            x = lay.create_vec()
            solvers.solve(solvers.direct_solver(mat, "verify_curve_", mesh.comm), rhs, x)
            loc = lay.global_to_local(x)
            val, der = cu.evaluate("c", loc, derivative=True)
            # exact values as functions of the arc-length parameter on the exact circle
            e0 = cu.integrate((val[..., 0] - np.cos(3 * theta)) ** 2)
            e1 = cu.integrate((der[..., 0] + 3.0 / RADIUS * np.sin(3 * theta)) ** 2)
            hs.append(_mesh_h(mesh))
            l2.append(np.sqrt(e0))
            h1.append(np.sqrt(e1))
            scale.append(np.sqrt(cu.integrate(val[..., 0] ** 2 + der[..., 0] ** 2)))
        cases.append(convergence_case(f"curve_P{k}_L2", hs, l2, k + 1, norm="L2", degree=k,
                                      scale=scale))
        cases.append(convergence_case(f"curve_P{k}_H1", hs, h1, k, norm="H1", degree=k,
                                      scale=scale))
    return cases


def geometry_cases(comm=None, sizes=SIZES) -> list[dict]:
    """Area and perimeter enclosed by the P2 and P3 interface (circle and ellipse)."""
    cases = []
    curves = {"circle": EllipseCurve(CENTER, RADIUS, RADIUS),
              "ellipse": EllipseCurve(CENTER, 0.3, 0.18, 0.4)}
    for cname, curve in curves.items():
        for order in (2, 3):
            hs, ea, ep = [], [], []
            for h in sizes:
                mesh = disk_mesh(h, order=order, comm=comm, curve=curve)
                lay = mesh.geometry_layout
                ci = fa.CellIntegrator(lay, 2 * order + 2)
                inner = (mesh.cell_region == labels.INNER).astype(float)
                area = ci.integrate(np.repeat(inner[:, None], ci.nq, axis=1))
                cu = fa.CurveIntegrator(lay, 2 * order + 2)
                perim = cu.integrate(np.ones((int(cu.owned.sum()), cu.nq)))
                hs.append(_mesh_h(mesh))
                ea.append(abs(area - curve.area) / curve.area)
                ep.append(abs(perim - curve.perimeter) / curve.perimeter)
            expected = 4.0 if order == 3 else 3.0
            ones = [1.0] * len(hs)  # the errors are relative already
            cases.append(convergence_case(f"geometry_{cname}_P{order}_area", hs, ea, expected,
                                          scale=ones))
            cases.append(convergence_case(f"geometry_{cname}_P{order}_perimeter", hs, ep,
                                          expected, scale=ones))
    return cases


def exactness_cases(comm=None) -> list[dict]:
    """Polynomials of degree k solved exactly on straight cells (Poisson, Stokes)."""
    cases = []
    h = 0.2
    for k in (1, 2, 3):
        mesh = disk_mesh(h, order=1, comm=comm)

        def u(x, c, k=k):
            return ((x[..., 0] + 2 * x[..., 1]) ** k + x[..., 0] * x[..., 1] ** (k - 1)
                    )[..., None] / np.asarray(c)[..., None]

        def gu(x, c, k=k):
            gx = k * (x[..., 0] + 2 * x[..., 1]) ** (k - 1) + x[..., 1] ** (k - 1)
            gy = 2 * k * (x[..., 0] + 2 * x[..., 1]) ** (k - 1) + \
                (k - 1) * x[..., 0] * x[..., 1] ** max(k - 2, 0)
            return np.stack([gx, gy], axis=-1)[..., None, :] / np.asarray(c)[..., None, None]

        def f(x, k=k):
            lap = 5 * k * (k - 1) * (x[..., 0] + 2 * x[..., 1]) ** max(k - 2, 0) + \
                (k - 1) * (k - 2) * x[..., 0] * x[..., 1] ** max(k - 3, 0)
            return -lap

        sol = mms.Manufactured(solution=u, gradient=gu, source=f)
        e0, e1, size = _solve_elliptic(mesh, k, 1, fa.LAPLACE, sol, 1.0, 1.0,
                                       "verify_exact_")
        cases.append(comparison_case(f"exactness_poisson_P{k}", (e0 + e1) / size, 0.0, 1e-10,
                                     absolute=True, scale=1.0))
    # Stokes P3/P2: u = curl of a quartic stream function, p quadratic
    mesh = disk_mesh(h, order=1, comm=comm)

    def us(x, c):
        X, Y = x[..., 0], x[..., 1]
        return np.stack([4 * Y**3 + X**2, -2 * X * Y], axis=-1) / np.asarray(c)[..., None]

    def gus(x, c):
        X, Y = x[..., 0], x[..., 1]
        g = np.stack([np.stack([2 * X, 12 * Y**2], -1), np.stack([-2 * Y, -2 * X], -1)], -2)
        return g / np.asarray(c)[..., None, None]

    def fs(x):
        # -div(2 eps(u)) + grad p with p = x^2 - y^2 / 2 (mu = 1): -lap u - grad div u
        X, Y = x[..., 0], x[..., 1]
        return np.stack([-(2 + 24 * Y) + 2 * X, Y * 0 - Y], axis=-1)

    sol = mms.Manufactured(solution=us, gradient=gus, source=fs,
                           pressure=lambda x, inside: (x[..., 0] ** 2 - 0.5 * x[..., 1] ** 2
                                                       )[..., None])
    res = solve_stokes(mesh, 3, 2, sol, 1.0, 1.0)
    cases.append(comparison_case(
        "exactness_stokes_P3P2",
        (res.velocity_L2 + res.velocity_H1) / res.velocity_norm
        + res.pressure_L2 / res.pressure_norm, 0.0, 1e-10, absolute=True, scale=1.0))
    return cases


def run(comm=None, quick: bool = False) -> list[dict]:
    """All FE-core verification cases (collective)."""
    sizes = QUICK_SIZES if quick else SIZES
    cases = []
    cases += exactness_cases(comm)
    cases += elliptic_cases("poisson", comm, sizes)
    cases += elliptic_cases("elasticity", comm, sizes)
    cases += stokes_cases(comm, sizes)
    cases += curve_cases(comm, sizes)
    cases += geometry_cases(comm, sizes)
    return cases
