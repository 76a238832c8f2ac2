"""Verification of the second-order time-averaged flow (issue 4), ``pcaps verify streaming``.

Cases (docs/design.md section 5 shapes):

* ``streaming_mms_velocity_L2`` / ``streaming_mms_pressure_L2`` /
  ``streaming_mms_traction_jump_L2``: a manufactured solution through the GLM-forcing
  code path.  Smooth complex ``xi`` and ``p1`` (closed form, evaluated at the quadrature
  points) give ``S^a`` by :func:`pcaps.physics.streaming.acoustic_stress`; the phases
  have different ``mu, mu_b, rho0 c0^2``, so ``S^a`` jumps across the (fixed) membrane.
  The exact flow is the Stokes solution of :func:`pcaps.verify.manufactured.stokes`
  (viscosity jump, pressure jump 2), and the body force is
  ``-div(2 mu eps(v)) + grad p - div S^a``, with ``div S^a`` derived by sympy from an
  independent real-arithmetic transcription of (2.11).  Rates >= 3.8 (P3 velocity) and
  >= 2.8 (P2 pressure); the traction jump ``Delta f = (<P2_out> - <P2_in>) . n`` read
  from the reaction against its exact value; the acoustic moment likewise.
* ``streaming_1d_velocity``: the exact damped 1-D standing wave of ``docs/references.md``
  (closed form, water, ``0.75 c/(2L)``) drives no Lagrangian mean flow: ``max|<v2>|``
  relative to the Rayleigh scale ``v_a^2 / c0``; ``streaming_1d_pressure``: the
  Lagrangian mean pressure is uniform (its range relative to the energy density
  ``E_ac = rho0 v_a^2 / 4``; the Eulerian one would vary by ~``2 E_ac``).
* ``streaming_laplace_jump`` / ``streaming_spurious_velocity``: a uniform normal force
  density ``f0 n`` on a free (unconstrained) interface with a viscosity jump 10 gives
  the exact pressure jump ``p_in - p_out = -f0`` and a velocity below 1e-8 of
  ``f0 R / mu_out``.
* ``streaming_schur_iterations`` / ``streaming_schur_krylov_iterations``: the
  manufactured problem with PCFIELDSPLIT Schur (``-M_p/mu`` Schur preconditioner), the
  velocity block by LU (``solver="schur"``) or by an inner CG + BoomerAMG solve to
  rtol 1e-6 (``solver="schur-krylov"``), on three meshes: outer iteration counts within
  +-20 % of their mean, the solution equal to the LU one; inner iterations and times
  are reported.
"""

from __future__ import annotations

import time

import numpy as np
import sympy as sp
from mpi4py import MPI
from petsc4py import PETSc

from pcaps.fem import assemble as fa
from pcaps.materials import Fluid
from pcaps.mesh.generate import MeshSpec
from pcaps.physics.membrane import outward_normal
from pcaps.physics.stokes import StokesProblem
from pcaps.physics.streaming import traction_jump
from pcaps.physics.stress import acoustic_stress
from pcaps.solvers import STOKES_PRESETS
from pcaps.verify import comparison_case, convergence_case
from pcaps.verify import manufactured as mms
from pcaps.verify.fem import CENTER, RADIUS, _mesh_h, disk_mesh

X, Y = mms.X, mms.Y
OMEGA = 1.3                       #: angular frequency of the manufactured case
#: scaled phases: mu, mu_b and rho0 c0^2 = density (sound speed 1) of each
OUTER = Fluid(density=5.0, sound_speed=1.0, viscosity=1.0, bulk_viscosity=3.0)
INNER = Fluid(density=4.0, sound_speed=1.0, viscosity=10.0, bulk_viscosity=2.0)
P_JUMP = 2.0
SIZES = (0.1, 0.05, 0.025)
QUICK_SIZES = (0.2, 0.1, 0.05)


def _comm(comm):
    return PETSc.COMM_WORLD if comm is None else comm


# ----------------------------------------------------------------- manufactured fields
def _xi_p1():
    """Manufactured complex ``xi`` (real, imaginary parts) and ``p1`` (sympy)."""
    xr = [sp.sin(2 * X + Y), sp.cos(X - Y) * Y]
    xim = [X * Y**2, sp.cos(3 * Y) + X]
    pr = sp.sin(sp.pi * X) * sp.cos(Y)
    pim = X**2 - Y
    return xr, xim, pr, pim


def symbolic_acoustic_stress(gr, gi, pr, pim, omega, mu, mu_b, kb):
    """(2.11) second line in explicit real arithmetic (an independent transcription).

    ``gr, gi``: real and imaginary parts of ``grad xi`` as nested lists ``g[a][b]``;
    ``<A B>_ij = 1/2 sum_k (Ar_ik Br_kj + Ai_ik Bi_kj)``.
    """
    lam = mu_b - sp.Rational(2, 3) * mu
    rng = range(2)
    # grad v1 = i omega grad xi = omega (-gi + i gr)
    m = [[sp.Rational(1, 2) * omega * sum(-gi[i][k] * gr[k][j] + gr[i][k] * gi[k][j]
                                          for k in rng) for j in rng] for i in rng]
    tr = m[0][0] + m[1][1]
    b = omega * lam / kb
    d = [[1 if i == j else 0 for j in rng] for i in rng]
    p1r = [[-(pr - b * pim) * d[i][j] - omega * mu * (gi[i][j] + gi[j][i]) for j in rng]
           for i in rng]
    p1i = [[-(pim + b * pr) * d[i][j] + omega * mu * (gr[i][j] + gr[j][i]) for j in rng]
           for i in rng]
    cr = [[-pr / kb * d[i][j] - gr[j][i] for j in rng] for i in rng]
    ci = [[-pim / kb * d[i][j] - gi[j][i] for j in rng] for i in rng]
    return [[-mu * (m[i][j] + m[j][i]) - lam * tr * d[i][j]
             + sp.Rational(1, 2) * sum(p1r[i][k] * cr[k][j] + p1i[i][k] * ci[k][j]
                                       for k in rng)
             for j in rng] for i in rng]


class ManufacturedForcing:
    """Closed-form ``grad xi``, ``p1``, ``S^a`` and ``div S^a`` per phase (numpy callables)."""

    def __init__(self, omega: float = OMEGA, phases=(INNER, OUTER)):
        xr, xim, pr, pim = _xi_p1()
        gr = [[sp.diff(xr[a], v) for v in (X, Y)] for a in range(2)]
        gi = [[sp.diff(xim[a], v) for v in (X, Y)] for a in range(2)]
        self.omega = omega
        self._gr = [[mms._vectorize(gr[a][b]) for b in range(2)] for a in range(2)]
        self._gi = [[mms._vectorize(gi[a][b]) for b in range(2)] for a in range(2)]
        self._pr, self._pi = mms._vectorize(pr), mms._vectorize(pim)
        self.stress, self.div = {}, {}
        for ph in phases:
            s = symbolic_acoustic_stress(gr, gi, pr, pim, omega, ph.viscosity,
                                         ph.bulk_viscosity, ph.bulk_modulus)
            self.stress[ph] = [[mms._vectorize(s[a][b]) for b in range(2)] for a in range(2)]
            self.div[ph] = mms._vector([sp.diff(s[a][0], X) + sp.diff(s[a][1], Y)
                                        for a in range(2)])

    def grad_xi(self, x: np.ndarray) -> np.ndarray:
        """Complex ``grad xi`` (..., 2, 2)."""
        return np.stack([np.stack([self._gr[a][b](x) + 1j * self._gi[a][b](x)
                                   for b in range(2)], -1) for a in range(2)], -2)

    def p1(self, x: np.ndarray) -> np.ndarray:
        """Complex ``p1`` (...)."""
        return self._pr(x) + 1j * self._pi(x)

    def exact_stress(self, x: np.ndarray, phase: Fluid) -> np.ndarray:
        """``S^a`` of one phase from the symbolic transcription (..., 2, 2)."""
        s = self.stress[phase]
        return np.stack([np.stack([s[a][b](x) for b in range(2)], -1) for a in range(2)], -2)


def _cell_phase_values(inner_cells: np.ndarray, f_in, f_out):
    return np.where(inner_cells[:, None, None], f_in, f_out)


def mms_errors(mesh, forcing: ManufacturedForcing, solver: str = "lu",
               repeats: int = 1) -> dict:
    """Solve the manufactured problem on ``mesh`` and return errors and the solution.

    With ``repeats > 1`` the same system is solved again (``repeat_solve_s``: the times
    with the solver set up; ``solve_s`` is the first solve, set-up included).
    """
    sol = mms.stokes(CENTER, RADIUS, p_jump=P_JUMP)
    t0 = time.perf_counter()
    pb = StokesProblem(mesh, 1.0, OUTER.viscosity, INNER.viscosity, interface="fixed",
                       solver=solver, prefix=f"verify_streaming_{solver.replace('-', '_')}_")
    ci = pb.integrator
    xq, _, _ = ci.geometry()
    inner = pb.inner_cells
    cell = inner[:, None]
    mu_c = np.where(cell, INNER.viscosity, OUTER.viscosity)
    mub_c = np.where(cell, INNER.bulk_viscosity, OUTER.bulk_viscosity)
    kb_c = np.where(cell, INNER.bulk_modulus, OUTER.bulk_modulus)
    stress = acoustic_stress(forcing.grad_xi(xq), forcing.p1(xq), forcing.omega, mu_c, mub_c,
                             kb_c)
    s_ex = np.where(cell[..., None, None], forcing.exact_stress(xq, INNER),
                    forcing.exact_stress(xq, OUTER))
    stress_check = float(np.max(np.abs(stress - s_ex))) if stress.size else 0.0
    stress_check = mesh.comm.tompi4py().allreduce(stress_check, op=MPI.MAX)

    def body(x):
        return sol.source(x) - _cell_phase_values(inner, forcing.div[INNER](x),
                                                  forcing.div[OUTER](x))

    t_build = time.perf_counter() - t0

    def solve():
        return pb.solve(stress_Pa=stress, body_force=body,
                        boundary_velocity=lambda x: sol.solution(x, OUTER.viscosity),
                        pressure_value=sol.pressure)

    res = solve()
    repeat = []
    for _ in range(repeats - 1):
        again = solve()
        repeat.append(again.solve_s)
        again.reaction.destroy()
    loc = res.local
    val = ci.evaluate("v", loc)
    ev = np.sqrt(ci.integrate(np.sum((val - sol.solution(xq, mu_c)) ** 2, axis=-1)))
    vn = np.sqrt(ci.integrate(np.sum(val**2, axis=-1)))
    ph = ci.evaluate("p", loc)
    pex = sol.pressure(xq, cell)
    ep = np.sqrt(ci.integrate(np.sum((ph - pex) ** 2, axis=-1)))
    pn = np.sqrt(ci.integrate(np.sum(ph**2, axis=-1)))
    # traction jump from the reaction against (<P2_out> - <P2_in>) . n
    tj = traction_jump(pb, res)
    cu = fa.CurveIntegrator(pb.layout, ci.degree)
    xc, _, tangent = cu.geometry()
    n = outward_normal(tangent)
    eye = np.eye(2)

    def total(phase, inside):
        g = sol.gradient(xc, phase.viscosity)
        p = sol.pressure(xc, np.full(xc.shape[:-1], float(inside)))[..., 0]
        return (-p[..., None, None] * eye + phase.viscosity * (g + np.swapaxes(g, -1, -2))
                + forcing.exact_stress(xc, phase))

    jump = np.einsum("eqij,eqj->eqi", total(OUTER, False) - total(INNER, True), n)
    ef = np.sqrt(cu.integrate(np.sum((tj["vector_Pa"] - jump) ** 2, axis=-1)))
    fn = np.sqrt(cu.integrate(np.sum(jump**2, axis=-1)))
    d = xc - pb.center
    moment_exact = cu.integrate(d[..., 0] * jump[..., 1] - d[..., 1] * jump[..., 0])
    out = {"h": _mesh_h(mesh), "velocity_L2": ev, "velocity_norm": vn, "pressure_L2": ep,
           "pressure_norm": pn, "traction_L2": ef, "traction_norm": fn,
           "moment": res.moment_N, "moment_exact": moment_exact,
           "iterations": res.iterations, "inner_iterations": res.inner_iterations,
           "inner_solves": res.inner_solves, "stress_transcription_diff": stress_check,
           "dofs": pb.layout.global_size, "solve_s": res.solve_s,
           "repeat_solve_s": repeat, "assembly_s": t_build,
           "v_local": pb.layout.fields["v"].cell_values(loc)}
    pb.destroy()
    return out


def mms_cases(comm=None, sizes=SIZES) -> list[dict]:
    """Rates of the manufactured GLM-forced problem, LU and Schur solves (collective)."""
    comm = _comm(comm)
    forcing = ManufacturedForcing()
    meshes = [disk_mesh(h, order=3, comm=comm) for h in sizes]
    rows = [mms_errors(mesh, forcing) for mesh in meshes]
    hs = [r["h"] for r in rows]
    cases = [
        convergence_case("streaming_mms_velocity_L2", hs, [r["velocity_L2"] for r in rows],
                         4.0, scale=[r["velocity_norm"] for r in rows],
                         dofs=[r["dofs"] for r in rows]),
        convergence_case("streaming_mms_pressure_L2", hs, [r["pressure_L2"] for r in rows],
                         3.0, scale=[r["pressure_norm"] for r in rows]),
        convergence_case("streaming_mms_traction_jump_L2", hs,
                         [r["traction_L2"] for r in rows], 3.0,
                         scale=[r["traction_norm"] for r in rows]),
        comparison_case("streaming_mms_moment", rows[-1]["moment"], rows[-1]["moment_exact"],
                        1e-4, scale=abs(rows[-1]["moment_exact"]),
                        moments=[r["moment"] for r in rows]),
        comparison_case("streaming_mms_stress_transcription",
                        max(r["stress_transcription_diff"] for r in rows), 0.0, 1e-12,
                        absolute=True, scale=1.0),
    ]
    cases += solver_cases(comm, meshes, rows, forcing)
    return cases


def solver_cases(comm, meshes, lu_rows, forcing: ManufacturedForcing | None = None
                 ) -> list[dict]:
    """Outer/inner iterations and times of the Schur presets on the LU meshes (collective).

    For ``solver`` in ``"schur"`` (velocity block by LU) and ``"schur-krylov"`` (velocity
    block by CG + AMG to a relative tolerance): the outer FGMRES counts must lie within
    +-20 % of their mean over the refinements, and the velocity must equal the LU one
    (max nodal difference below 1e-7 of the velocity L2 norm).  Times are the first solve
    on each mesh, set-up (factorizations, AMG hierarchy) included.
    """
    forcing = ManufacturedForcing() if forcing is None else forcing
    mcomm = comm.tompi4py()
    hs = [r["h"] for r in lu_rows]
    cases = []
    for solver in ("schur", "schur-krylov"):
        its, inner, diffs, times = [], [], [], []
        for mesh, lu in zip(meshes, lu_rows, strict=True):
            sc = mms_errors(mesh, forcing, solver=solver)
            its.append(sc["iterations"])
            inner.append(sc["inner_iterations"])
            times.append(mcomm.allreduce(sc["solve_s"], op=MPI.MAX))
            diff = np.max(np.abs(sc["v_local"] - lu["v_local"])) if lu["v_local"].size \
                else 0.0
            diffs.append(mcomm.allreduce(float(diff), op=MPI.MAX)
                         / max(lu["velocity_norm"], 1e-300))
        mean = float(np.mean(its))
        spread = float(max(abs(i - mean) for i in its) / mean)
        name = "streaming_schur_iterations" if solver == "schur" else \
            "streaming_schur_krylov_iterations"
        case = comparison_case(name, spread, 0.0, 0.2, absolute=True, solver=solver,
                               iterations=its, inner_iterations=inner,
                               inner_per_outer=list(np.divide(inner, np.maximum(its, 1))),
                               solve_s=times, h=hs, dofs=[r["dofs"] for r in lu_rows],
                               lu_solve_s=[mcomm.allreduce(r["solve_s"], op=MPI.MAX)
                                           for r in lu_rows],
                               lu_difference=diffs, scale=1.0,
                               passed_lu=bool(max(diffs) < 1e-7))
        case["passed"] = bool(case["passed"] and max(diffs) < 1e-7)
        cases.append(case)
    return cases


def solver_table(comm=None, sizes=SIZES, solvers=STOKES_PRESETS, repeats: int = 2) -> list[dict]:
    """Measure iterations and times of each solver preset on the MMS problem (collective).

    Rows per mesh and preset: DOFs, outer (FGMRES) and summed inner (velocity CG)
    iterations, the time of the first solve (set-up included), of the repeated solves,
    and the relative velocity error (the same for all presets).  Times are the maximum
    over ranks.
    """
    comm = _comm(comm)
    mcomm = comm.tompi4py()
    forcing = ManufacturedForcing()
    rows = []
    for h in sizes:
        mesh = disk_mesh(h, order=3, comm=comm)
        for solver in solvers:
            r = mms_errors(mesh, forcing, solver=solver, repeats=repeats)
            rows.append({"h": r["h"], "mesh_size": h, "solver": solver, "dofs": r["dofs"],
                         "ranks": mcomm.size, "iterations": r["iterations"],
                         "inner_iterations": r["inner_iterations"],
                         "inner_per_outer": r["inner_iterations"] / max(r["iterations"], 1),
                         "assembly_s": mcomm.allreduce(r["assembly_s"], op=MPI.MAX),
                         "first_solve_s": mcomm.allreduce(r["solve_s"], op=MPI.MAX),
                         "repeat_solve_s": [mcomm.allreduce(t, op=MPI.MAX)
                                            for t in r["repeat_solve_s"]],
                         "velocity_rel_L2": r["velocity_L2"] / r["velocity_norm"],
                         "pressure_rel_L2": r["pressure_L2"] / r["pressure_norm"]})
    return rows


# -------------------------------------------------------------------------- 1-D wave
def one_d_cases(comm=None, cells=(8, 16)) -> list[dict]:
    """Check that the exact damped 1-D standing wave drives no Lagrangian mean flow."""
    from pcaps.verify.acoustics import MICRON, WATER, exact_1d, spec_mesh

    comm = _comm(comm)
    L = 100e-6
    omega = 0.75 * np.pi * WATER.sound_speed / L
    k = WATER.damped_wavenumber(omega)
    u0 = 1e-11
    amp = abs(u0 / np.cos(k * L / 2))
    v_a = omega * amp
    rayleigh = v_a**2 / WATER.sound_speed
    e_ac = 0.25 * WATER.density * v_a**2
    phase = WATER
    vmax, prange = [], []
    for n in cells:
        h = L / n
        spec = MeshSpec(Lx=L, Ly=L / 4, interface=None, wall_layer=0.0, interface_size=h,
                        interface_layer=h, interface_layer_cells=1, wall_layer_thickness=h,
                        wall_layer_cells=1, wall_grading="isotropic", growth=1.5,
                        bulk_size=h)
        mesh = spec_mesh(spec, comm)
        pb = StokesProblem(mesh, MICRON, phase.viscosity, stress_scale_Pa=e_ac,
                           prefix="verify_streaming_1d_")
        xq, _, _ = pb.integrator.geometry()
        x = xq[..., 0] * MICRON
        xi, p1 = exact_1d(x, omega, L, u0)
        g = np.zeros(x.shape + (2, 2), complex)
        g[..., 0, 0] = -k * u0 * np.sin(k * (x - L / 2)) / np.cos(k * L / 2)
        stress = acoustic_stress(g, p1, omega, phase.viscosity, phase.bulk_viscosity,
                                 phase.bulk_modulus)
        res = pb.solve(stress_Pa=stress)
        vmax.append(res.v_max_m_s / rayleigh)
        pv = pb.layout.fields["p"].cell_values(res.local)[pb.active] * pb.stress_scale
        mcomm = comm.tompi4py()
        hi = mcomm.allreduce(float(pv.max()) if pv.size else -np.inf, op=MPI.MAX)
        lo = mcomm.allreduce(float(pv.min()) if pv.size else np.inf, op=MPI.MIN)
        prange.append((hi - lo) / e_ac)
        pb.destroy()
    return [comparison_case("streaming_1d_velocity", vmax[-1], 0.0, 1e-6, absolute=True,
                            scale=1.0, per_mesh=vmax, cells_per_L=list(cells),
                            rayleigh_scale_m_s=rayleigh),
            comparison_case("streaming_1d_pressure", prange[-1], 0.0, 1e-3, absolute=True,
                            scale=1.0, per_mesh=prange, energy_density_J_m3=e_ac)]


# ---------------------------------------------------------------- Laplace jump, free C
def laplace_cases(comm=None, h: float = 0.1, f0: float = 3.0) -> list[dict]:
    """Uniform normal force density on a free interface: exact jump, no velocity."""
    comm = _comm(comm)
    mesh = disk_mesh(h, order=3, comm=comm)
    pb = StokesProblem(mesh, 1.0, OUTER.viscosity, INNER.viscosity, interface="free",
                       prefix="verify_streaming_laplace_")
    res = pb.solve(interface_traction=lambda x, n: f0 * n)
    ci = pb.integrator
    ph = ci.evaluate("p", res.local)[..., 0]
    exact = np.where(pb.inner_cells[:, None], -f0, 0.0)
    area = ci.integrate(np.ones_like(ph))
    err = np.sqrt(ci.integrate((ph - exact) ** 2) / area) / f0
    spurious = res.v_max_m_s / (f0 * RADIUS / OUTER.viscosity)
    pb.destroy()
    return [comparison_case("streaming_laplace_jump", err, 0.0, 1e-10, absolute=True,
                            scale=1.0, f0=f0),
            comparison_case("streaming_spurious_velocity", spurious, 0.0, 1e-8,
                            absolute=True, scale=1.0)]


def run(comm=None, quick: bool = False) -> list[dict]:
    """All streaming verification cases (collective)."""
    sizes = QUICK_SIZES if quick else SIZES
    cases = []
    cases += laplace_cases(comm)
    cases += one_d_cases(comm, cells=(8, 16) if quick else (8, 16, 32))
    cases += mms_cases(comm, sizes)
    return cases

