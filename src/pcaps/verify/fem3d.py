"""Verification of the tetrahedral finite-element core (``pcaps verify fem3d``).

Manufactured solutions on the unit cube (Kuhn meshes of n^3 cubes, six tetrahedra each)
and on a ball (gmsh, isoparametric P2/P3 boundary), fitted over >= 3 meshes:

* exactness: polynomials of the element's degree are reproduced to round-off (Poisson
  P1-P3, Stokes P2/P1 with a quadratic divergence-free velocity);
* Poisson and the vector symmetric-gradient operator ``-div(2 eps(u))``, P1-P3: L2
  rate k+1, H1 rate k;
* Stokes, Taylor-Hood P2/P1 and P3/P2 (velocity L2 k+1, pressure L2 k), through
  :class:`pcaps.physics.stokes3d.Stokes3D` with MUMPS and with the field-split
  preconditioner (algebraic multigrid on the velocity, pressure mass on the Schur
  complement), whose iteration counts must stay flat over the refinements;
* the isoparametric geometry: Poisson on the unit ball with P2 and P3 cells keeps its
  rates k+1 (straight boundary cells would cap them at 2) and the ball's volume
  converges at rate 4 (h^(k+2) for even k, h^(k+1) for odd k).

The right-hand sides are derived symbolically (sympy) and evaluated with numpy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import sympy as sp

from pcaps import solvers
from pcaps.fem import assemble as fa
from pcaps.fem.assemble3d import LAPLACE, SYMGRAD, TetIntegrator
from pcaps.fem.space import FieldSpec
from pcaps.fem.space3d import TetLayout
from pcaps.mesh.generate3d import SPHERE_TAG, ball_mesh
from pcaps.mesh.tetra import BOX_SIDES, TetMesh
from pcaps.physics.stokes3d import Stokes3D
from pcaps.verify import comparison_case, convergence_case

X = sp.symbols("x y z", real=True)

#: cubes per direction of the three box meshes, by element degree
SIZES = {1: (3, 6, 12), 2: (2, 4, 8), 3: (2, 4, 6)}
QUICK_SIZES = {1: (2, 4, 8), 2: (2, 3, 4), 3: (1, 2, 3)}
#: Stokes meshes (full / quick)
STOKES_SIZES = {2: (2, 4, 8), 3: (2, 3, 4)}
STOKES_QUICK = {2: (2, 3, 4), 3: (2, 3, 4)}
#: element sizes of the ball meshes (full / quick)
BALL_SIZES = (0.5, 0.35, 0.25, 0.18)
BALL_QUICK = (0.6, 0.45, 0.35)


def _fn(expr):
    f = sp.lambdify(X, expr, "numpy")

    def g(x):
        x = np.asarray(x, float)
        return np.broadcast_to(np.asarray(f(x[..., 0], x[..., 1], x[..., 2]), float),
                               x.shape[:-1]).copy()

    return g


@dataclass
class Exact:
    """Callables of a manufactured field ``u`` (ncomp components) and its data."""

    solution: Callable
    gradient: Callable
    source: Callable
    pressure: Callable | None = None


def _exact(u_exprs, source_exprs, p_expr=None) -> Exact:
    us = [_fn(e) for e in u_exprs]
    gs = [[_fn(sp.diff(e, xi)) for xi in X] for e in u_exprs]
    fs = [_fn(e) for e in source_exprs]
    return Exact(
        solution=lambda x: np.stack([u(x) for u in us], axis=-1),
        gradient=lambda x: np.stack([np.stack([g(x) for g in row], -1) for row in gs], -2),
        source=lambda x: np.stack([f(x) for f in fs], axis=-1),
        pressure=None if p_expr is None else _fn(p_expr))


def poisson_solution(degree: int | None = None) -> Exact:
    """``-lap u = f``: a smooth ``u``, or a polynomial of total degree ``degree``."""
    x, y, z = X
    if degree is None:
        u = sp.sin(1.3 * x + 0.4) * sp.cos(y) * sp.exp(z / 2)
    else:
        u = (x + 2 * y - z) ** degree + (0.3 * x + y - z / 2) ** degree
    return _exact([u], [-sum(sp.diff(u, xi, 2) for xi in X)])


def elasticity_solution() -> Exact:
    """``-div(2 eps(u)) = f`` for a smooth vector field."""
    x, y, z = X
    u = [sp.sin(x + y) * z, sp.cos(y - z) * x, sp.exp(x * y / 2) + z**2]
    f = [-sum(sp.diff(sp.diff(u[a], X[b]) + sp.diff(u[b], X[a]), X[b]) for b in range(3))
         for a in range(3)]
    return _exact(u, f)


def stokes_solution(polynomial: bool = False) -> Exact:
    """``-lap u + grad p = f``, ``u = curl A`` (divergence-free), unit viscosity."""
    x, y, z = X
    if polynomial:                     # quadratic velocity, linear pressure (P2/P1 exact)
        A = (y**2 * z, x * z**2 - x**3 / 3, x**2 * y + y * z**2)
        p = x - 2 * y + 0.5 * z
    else:
        A = (sp.cos(y) * sp.sin(z) * x, sp.Integer(0),
             sp.sin(sp.pi * x) * sp.sin(sp.pi * y) * sp.exp(z) / sp.pi**2)
        p = sp.cos(x) * y * z + x**2
    u = [sp.diff(A[2], y) - sp.diff(A[1], z), sp.diff(A[0], z) - sp.diff(A[2], x),
         sp.diff(A[1], x) - sp.diff(A[0], y)]
    f = [-sum(sp.diff(u[a], xi, 2) for xi in X) + sp.diff(p, X[a]) for a in range(3)]
    return _exact(u, f, p)


def _errors(ci: TetIntegrator, name: str, local, sol: Exact):
    """L2 and H1-seminorm errors and the H1 norm of the discrete field (collective)."""
    xq, _, _ = ci.geometry()
    val, grad = ci.evaluate(name, local, gradient=True)
    e0 = ci.integrate(np.sum((val - sol.solution(xq)) ** 2, axis=-1))
    e1 = ci.integrate(np.sum((grad - sol.gradient(xq)) ** 2, axis=(-1, -2)))
    size = ci.integrate(np.sum(val**2, axis=-1) + np.sum(grad**2, axis=(-1, -2)))
    return np.sqrt(e0), np.sqrt(e1), np.sqrt(size)


def solve_elliptic(mesh: TetMesh, k: int, sol: Exact, vector: bool = False,
                   walls=None, prefix: str = "verify3d_"):
    """Solve ``-lap u = f`` (or ``-div 2 eps(u) = f``) with exact Dirichlet data (collective).

    ``walls``: the ``Face Sets`` tags of the Dirichlet faces (default: the six sides
    of a box).  Returns the L2 error, the H1-seminorm error and the H1 norm of the
    solution.
    """
    walls = tuple(BOX_SIDES.values()) if walls is None else walls
    nc = 3 if vector else 1
    lay = TetLayout(mesh, [FieldSpec("u", k, nc)])
    fld = lay.fields["u"]
    ci = TetIntegrator(lay, 2 * k + 2)
    mat = fa.CooMatrix(lay, [(fld.cell_global, fld.cell_global)]).assemble(
        [ci.matrix(SYMGRAD if vector else LAPLACE, "u", "u")])
    xq, _, _ = ci.geometry()
    rhs = fa.assemble_vector(lay, [(fld.cell_local, ci.source("u", sol.source(xq)))])
    bc = ci.interpolate("u", sol.solution)
    fa.apply_dirichlet(lay, mat, rhs, lay.boundary_dofs("u", walls), bc)
    x = lay.create_vec()
    ksp = solvers.direct_solver(mat, prefix, mesh.comm, refine=True)
    solvers.solve(ksp, rhs, x)
    out = _errors(ci, "u", lay.global_to_local(x), sol)
    for obj in (ksp, mat, rhs, x):
        obj.destroy()
    lay.destroy()
    return out


def _h(mesh: TetMesh, volume: float = 1.0) -> float:
    """Effective cell size (6 |domain| / cells)^(1/3)."""
    return float((6.0 * volume / mesh.global_num_cells()) ** (1.0 / 3.0))


def exactness_cases(comm=None) -> list[dict]:
    """Polynomials of degree k reproduced to round-off (Poisson P1-P3, Stokes P2/P1)."""
    cases = []
    for k in (1, 2, 3):
        mesh = TetMesh.box(2, comm=comm, order=1)
        e0, e1, size = solve_elliptic(mesh, k, poisson_solution(k))
        cases.append(comparison_case(f"exactness3d_poisson_P{k}", (e0 + e1) / size, 0.0,
                                     1e-10, absolute=True, scale=1.0))
        mesh.destroy()
    mesh = TetMesh.box(2, comm=comm, order=1)
    res = solve_stokes(mesh, 2, stokes_solution(polynomial=True), "lu")
    cases.append(comparison_case("exactness3d_stokes_P2P1",
                                 res["velocity_L2"] / res["velocity_norm"]
                                 + res["pressure_L2"] / res["pressure_norm"], 0.0, 1e-10,
                                 absolute=True, scale=1.0))
    mesh.destroy()
    return cases


def elliptic_cases(kind: str, comm=None, sizes=None) -> list[dict]:
    """Poisson (``"poisson"``) or the symmetric-gradient operator (``"elasticity"``)."""
    sizes = SIZES if sizes is None else sizes
    sol = poisson_solution() if kind == "poisson" else elasticity_solution()
    cases = []
    for k in (1, 2, 3):
        hs, l2, h1, scale = [], [], [], []
        for n in sizes[k]:
            mesh = TetMesh.box(n, comm=comm, order=1)
            e0, e1, size = solve_elliptic(mesh, k, sol, vector=kind == "elasticity")
            hs.append(_h(mesh))
            l2.append(e0)
            h1.append(e1)
            scale.append(size)
            mesh.destroy()
        cases.append(convergence_case(f"{kind}3d_P{k}_L2", hs, l2, k + 1, norm="L2",
                                      degree=k, scale=scale))
        cases.append(convergence_case(f"{kind}3d_P{k}_H1", hs, h1, k, norm="H1", degree=k,
                                      scale=scale))
    return cases


def solve_stokes(mesh: TetMesh, k: int, sol: Exact, solver: str) -> dict:
    """Solve the manufactured Stokes problem with :class:`Stokes3D`; errors (collective).

    The pressure error is measured modulo constants (the LU path pins one node, the
    field-split path returns the zero-mean pressure).
    """
    pressure = sol.pressure
    if pressure is None:
        raise ValueError("solve_stokes: the manufactured solution has no pressure")
    st = Stokes3D(mesh, 1.0, degree=k, solver=solver, prefix=f"verify3d_stokes_{solver}_")
    xq0 = np.zeros(3)
    res = st.solve(body_force=sol.source, boundary_velocity=sol.solution,
                   pressure_point=xq0, pressure_value=float(pressure(xq0[None])[0]))
    ci = TetIntegrator(st.layout, 2 * k + 2)
    eu0, eu1, usize = _errors(ci, "v", res.local, sol)
    xq, _, _ = ci.geometry()
    ph = ci.evaluate("p", res.local)[..., 0]
    perr = ph - pressure(xq)
    perr = perr - ci.integrate(perr) / ci.integrate(np.ones_like(perr))
    out = {"velocity_L2": eu0, "velocity_H1": eu1, "velocity_norm": usize,
           "pressure_L2": float(np.sqrt(ci.integrate(perr**2))),
           "pressure_norm": float(np.sqrt(ci.integrate(ph**2))),
           "iterations": res.iterations, "solve_s": res.solve_s,
           "unknowns": st.layout.global_size}
    st.destroy()
    st.layout.destroy()
    return out


def stokes_cases(comm=None, sizes=None) -> list[dict]:
    """Taylor-Hood P2/P1 (LU and field split) and P3/P2 (LU) rates; flat iterations."""
    sizes = STOKES_SIZES if sizes is None else sizes
    sol = stokes_solution()
    cases = []
    for k, solver in ((2, "lu"), (2, "fieldsplit"), (3, "lu")):
        hs, eu, ep, its, unknowns, su, sp_ = [], [], [], [], [], [], []
        for n in sizes[k]:
            mesh = TetMesh.box(n, comm=comm, order=1)
            res = solve_stokes(mesh, k, sol, solver)
            hs.append(_h(mesh))
            eu.append(res["velocity_L2"])
            ep.append(res["pressure_L2"])
            its.append(res["iterations"])
            unknowns.append(res["unknowns"])
            su.append(res["velocity_norm"])
            sp_.append(res["pressure_norm"])
            mesh.destroy()
        name = f"stokes3d_P{k}P{k - 1}_{solver}"
        cases.append(convergence_case(f"{name}_velocity_L2", hs, eu, k + 1, norm="L2",
                                      unknowns=unknowns, scale=su))
        cases.append(convergence_case(f"{name}_pressure_L2", hs, ep, k, norm="L2",
                                      unknowns=unknowns, scale=sp_))
        if solver == "fieldsplit":
            cases.append(comparison_case(f"{name}_iterations_growth", its[-1] / its[0], 1.0,
                                         0.5, iterations=its, unknowns=unknowns))
    return cases


def ball_cases(comm=None, sizes=BALL_SIZES) -> list[dict]:
    """Poisson on the unit ball with P2/P3 isoparametric cells; the ball's volume."""
    sol = poisson_solution()
    cases = []
    for k in (2, 3):
        hs, l2, h1, vol, scale = [], [], [], [], []
        for size in sizes:
            mesh = ball_mesh(size, comm=comm, order=k)
            e0, e1, norm = solve_elliptic(mesh, k, sol, walls=(SPHERE_TAG,))
            scale.append(norm)
            ci = TetIntegrator(mesh.geometry_layout, 2 * k + 2)
            vol.append(abs(ci.integrate(np.ones((mesh.num_cells, ci.nq))) - 4 * np.pi / 3))
            hs.append(_h(mesh, 4 * np.pi / 3))
            l2.append(e0)
            h1.append(e1)
            mesh.destroy()
        cases.append(convergence_case(f"ball3d_poisson_P{k}_L2", hs, l2, k + 1, norm="L2",
                                      degree=k, scale=scale))
        cases.append(convergence_case(f"ball3d_poisson_P{k}_H1", hs, h1, k, norm="H1",
                                      degree=k, scale=scale))
        # the interpolated sphere encloses a volume with error h^(k+2) for even k and
        # h^(k+1) for odd k: rate 4 for both P2 and P3
        cases.append(convergence_case(f"ball3d_volume_P{k}", hs, vol, 4, degree=k,
                                      scale=[4 * np.pi / 3] * len(hs)))
    return cases


def run(comm=None, quick: bool = False) -> list[dict]:
    """All 3-D FE-core verification cases (collective)."""
    sizes = QUICK_SIZES if quick else SIZES
    cases = exactness_cases(comm)
    cases += elliptic_cases("poisson", comm, sizes)
    cases += elliptic_cases("elasticity", comm, sizes)
    cases += stokes_cases(comm, STOKES_QUICK if quick else STOKES_SIZES)
    cases += ball_cases(comm, BALL_QUICK if quick else BALL_SIZES)
    return cases
