"""Streaming driven by a real acoustic solve: symmetry, sin(phi) law, viscous-torque theory.

The first-order problem (3.1)-(3.3) of the paper's cavity (Table 1, L = 100 um, drive
at ``c_out / (2 L)``) is solved with a capsule at the centre; its acoustic stress (2.11)
drives the fixed-capsule streaming (3.4)-(3.5) of :mod:`pcaps.run_streaming`.

Cases
-----
* ``streaming_scene_moment_phi0``: ``|M^a(phi = 0)| / |M^a(phi = pi/4)|`` of the
  circular elastic capsule.  At ``phi = 0`` the square cavity, the in-phase drive and the
  circle are symmetric under the reflection ``x <-> y`` (about the diagonal through the
  centre), which reverses a moment: ``M^a(0) = 0``; the mesh is not symmetric, so the
  ratio measures the discretization error.
* ``streaming_scene_torque_sin_phi``: ``T(pi/4) / T(pi/2)`` of the held rigid cylinder
  against ``sin(pi/4)`` (the torque is bilinear in the two waves, ``Im(U_x conj U_y)``).
* ``streaming_scene_rotation_resistance``: ``T1`` (torque at ``Omega = 1 rad/s``)
  against the unbounded rotlet ``-4 pi mu a^2``.
* ``streaming_scene_torque_theory`` / ``streaming_scene_omega_theory`` (rows for several
  ``a / delta``): the FE torque and torque-free rotation rate against the thin-layer
  theory below (reported; the ratio is not forced to 1).

Viscous torque on a cylinder, thin Stokes layer (derived here, Busse & Wang 1981 type)
-------------------------------------------------------------------------------------
The particle of radius ``a >> delta`` sits in a locally uniform first-order velocity
``Re[U e^{i omega t}]``, ``U = (U_x, U_y)`` complex.  Outside its Stokes layer the
tangential velocity is the potential one, ``V(theta) = 2 (-U_x sin theta + U_y cos
theta)``.  In the flat-layer approximation, ``u1 = V f(eta)``, ``f = 1 - e^{-(1+i) eta}``,
``eta = y / delta``, the normal velocity ``w1 = -V' delta F``, ``F = int_0^eta f``.  Two
mean quantities follow, averaged over ``theta`` (``<a b> = Re(a conj b) / 2``,
``c = V conj(dV/ds)``, mean of ``c`` over the circle ``(4 i / a) Im(U_x conj U_y)``):

1. the Eulerian slip at the layer edge (Rayleigh/Schlichting for complex amplitudes),
   ``u_s = -(3 / (4 omega)) [Re c - Im c]`` (the integrals ``3/4`` and ``-3/4`` of the
   layer equation, by sympy; ``Re c`` alone gives Rayleigh's ``-3/(4 omega) U U'`` and
   a progressive wave gives Longuet-Higgins' Eulerian ``3/4 U^2 k / omega``), with the
   circle mean ``u_E0 = 3 Im(U_x conj U_y) / (omega a)``;
2. the acoustic angular-momentum flux through the layer: ``mu d_y u_bar - rho0 <u1 w1>`` is
   constant across it (theta mean), and the displacement velocity
   ``w1(inf) + V' y = V' delta / (1 + i)`` gives ``-rho0 <u1 w1> = rho0 delta Im(U_x conj
   U_y) / a`` at the edge (the layer integral ``int Im(conj F f') = -1/2``).

The outer mean flow is the rotlet ``C / r`` with ``C = a (Omega a + u_E0)`` (body
rotating at ``Omega``), whose torque is ``-4 pi mu C``.  The torque per unit length is

``T = 2 pi rho0 delta a Im(U_x conj U_y) (1 - 3 delta / a) - 4 pi mu a^2 Omega``

(``mu = rho0 omega delta^2 / 2``), so the held particle carries ``T0 = T(Omega = 0)`` and
the free one turns at

``Omega* = Im(U_x conj U_y) / (omega a delta) (1 - 3 delta / a)``.

For ``U_y = U_x e^{i phi}``, ``Im(U_x conj U_y) = -|U_x|^2 sin phi``: clockwise
(negative) for ``0 < phi < pi``.  The leading term is the viscous correction of the
scattered field's angular momentum (independent of the slip); the ``-3 delta / a`` part
comes from the slip only, and the curvature corrections of the layer, of the same
order, are left out: the theory is exact to leading order in ``delta / a``, and the
correction term only indicates the trend (it changes sign near ``a = 3 delta``, the
inversion the references report for ``a ~ delta``).  ``U`` is measured from the FE
acoustic field by :func:`pcaps.physics.streaming.background_velocity`.

Every case solves the :class:`~pcaps.problem.CapsuleProblem` of its scene
(``scene.physics = [acoustics, streaming]``), what ``pcaps run`` solves.
"""

from __future__ import annotations

import time

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from pcaps.materials import Fluid
from pcaps.physics.streaming import background_velocity, fixed_capsule_stokes, solve_streaming
from pcaps.problem import CapsuleProblem
from pcaps.solvers import STOKES_PRESETS
from pcaps.verify import acoustics as va
from pcaps.verify import comparison_case

MICRON = 1e-6
L = 100e-6
CENTRE = (L / 2, L / 2)


def _comm(comm):
    return PETSc.COMM_WORLD if comm is None else comm


def torque_theory(U, omega: float, fluid: Fluid, radius_m: float) -> dict:
    """Thin-layer torque and rotation rate of a cylinder (module docstring).

    Parameters
    ----------
    U : array_like, complex (2,)
        First-order velocity amplitude at the particle (m/s).
    omega : float
        Angular frequency (rad/s).
    fluid : Fluid
        The outer fluid.
    radius_m : float
        Particle radius ``a`` (m).

    Returns
    -------
    dict
        ``delta_m``, ``im_uxuy_m2_s2``, ``torque_N`` / ``omega_rad_s`` (leading order) and
        ``torque_corrected_N`` / ``omega_corrected_rad_s`` (with ``1 - 3 delta / a``),
        ``rotlet_N_s = -4 pi mu a^2``.
    """
    U = np.asarray(U, complex)
    a = float(radius_m)
    delta = fluid.stokes_layer(omega)
    im = float(np.imag(U[0] * np.conj(U[1])))
    t_lead = 2 * np.pi * fluid.density * delta * a * im
    w_lead = im / (omega * a * delta)
    corr = 1.0 - 3.0 * delta / a
    return {"delta_m": delta, "a_over_delta": a / delta, "im_uxuy_m2_s2": im,
            "torque_N": t_lead, "torque_corrected_N": t_lead * corr,
            "omega_rad_s": w_lead, "omega_corrected_rad_s": w_lead * corr,
            "rotlet_N_s": -4 * np.pi * fluid.viscosity * a**2}


def _scene(capsule: str, radius_m: float, bulk_size_m: float, wall_cells: int,
           extra=(), solver: str = "lu"):
    return va.scene(["scene.physics=acoustics,streaming", f"solver.stokes={solver}",
                     f"capsule.radius_m={radius_m}", f"mesh.bulk_size_m={bulk_size_m}",
                     f"mesh.wall_layer_cells={wall_cells}", *extra], capsule=capsule)


def _problem(sc, comm) -> CapsuleProblem:
    return CapsuleProblem(sc, comm, prefix="verify_streaming_scene_", mesh=va.scene_mesh(sc, comm))


def rigid_rows(comm=None, radius_m: float = 3.1e-6, phases=(np.pi / 4, np.pi / 2),
               bulk_size_m: float = 8e-6, wall_cells: int = 2,
               solver: str = "lu", mesh_overrides=()) -> list[dict]:
    """Held torque ``T0``, ``T1`` and ``Omega*`` of a rigid cylinder per phase (collective).

    One mesh and one acoustic factorization for all phases; the ``Omega = 1`` streaming
    solve is shared.
    """
    comm = _comm(comm)
    t0 = time.perf_counter()
    sc = _scene("rigid", radius_m, bulk_size_m, wall_cells, mesh_overrides, solver)
    cp = _problem(sc, comm)
    pb, mesh = cp.acoustics, cp.mesh
    rows, rotation = [], None
    for phi in phases:
        cp.set_phase(float(phi))
        res = cp.solve_streaming(rotation)
        rotation = res.rotation
        U = background_velocity(pb, CENTRE, 3.0 * radius_m)
        th = torque_theory(U, pb.omega, pb.outer, radius_m)
        rows.append({"phase_rad": float(phi), "radius_m": radius_m,
                     "a_over_delta": th["a_over_delta"], "torque_N": res.moment_N,
                     "torque_per_rate_N_s": res.torque_per_rate_N_s,
                     "omega_rad_s": res.omega_rad_s, "v2_max_m_s": res.fixed.v_max_m_s,
                     "iterations": res.fixed.iterations,
                     "U_m_s": [[float(u.real), float(u.imag)] for u in U], "theory": th,
                     "torque_ratio": res.moment_N / th["torque_N"],
                     "torque_ratio_corrected": res.moment_N / th["torque_corrected_N"],
                     "omega_ratio": res.omega_rad_s / th["omega_rad_s"],
                     "omega_ratio_corrected": res.omega_rad_s / th["omega_corrected_rad_s"],
                     "rotlet_ratio": res.torque_per_rate_N_s / th["rotlet_N_s"],
                     "cells": mesh.global_num_cells()})
    elapsed = time.perf_counter() - t0
    for r in rows:
        r["time_s"] = elapsed
    cp.destroy()
    return rows


def elastic_moments(comm=None, phases=(0.0, np.pi / 4), aspect_ratio: float = 1.0,
                    orientation_rad: float = np.pi / 2, amplitude_m: float = 1e-11,
                    bulk_size_m: float = 8e-6, wall_cells: int = 2,
                    mesh_overrides=()) -> list[dict]:
    """``M^a`` (N, per unit length) of the fixed elastic capsule for each phase (collective).

    ``mesh_overrides``: further ``section.key=value`` scene overrides (e.g. the interface
    resolution ``mesh.interface_layer_cells``).
    """
    comm = _comm(comm)
    t0 = time.perf_counter()
    sc = _scene("elastic", 3.1e-6, bulk_size_m, wall_cells,
                (f"capsule.aspect_ratio={aspect_ratio}",
                 f"capsule.orientation_rad={orientation_rad}",
                 f"drive.amplitude_m={amplitude_m}", *mesh_overrides))
    cp = _problem(sc, comm)
    mesh = cp.mesh
    rows = []
    for phi in phases:
        cp.set_phase(float(phi))
        res = cp.solve_streaming()
        rows.append({"phase_rad": float(phi), "moment_N": res.moment_N,
                     "force_N_m": [float(f) for f in res.fixed.force_N_m],
                     "v2_max_m_s": res.fixed.v_max_m_s, "cells": mesh.global_num_cells(),
                     "orientation_rad": orientation_rad, "aspect_ratio": aspect_ratio})
    elapsed = time.perf_counter() - t0
    for r in rows:
        r["time_s"] = elapsed
    cp.destroy()
    return rows


def scene_solver_rows(comm=None, scene_path: str = "scenes/streaming.toml", overrides=(),
                      solvers=STOKES_PRESETS, repeats: int = 2) -> list[dict]:
    """Solve the streaming of a scene with each solver preset (collective).

    One mesh and one acoustic solve; per preset a fresh fixed-capsule
    :class:`~pcaps.physics.stokes.StokesProblem` (the production one) solved
    ``repeats`` times with the same forcing (the first solve includes the set-up:
    factorizations, AMG hierarchy; the later ones reuse it).  Reports outer and inner
    iterations, times, ``M^a`` and ``max |<v2>|`` (their difference to the first preset
    measures the solver error).
    """
    from pcaps.scene import load_scene

    comm = _comm(comm)
    mcomm = comm.tompi4py()
    sc = load_scene(scene_path, ["scene.physics=acoustics", *overrides])
    t0 = time.perf_counter()
    mesh = va.scene_mesh(sc, comm)
    t_mesh = time.perf_counter() - t0
    t0 = time.perf_counter()
    cp = CapsuleProblem(sc, comm, prefix="verify_solvers_", mesh=mesh)
    pb = cp.acoustics
    cp.solve_acoustics()
    t_ac = time.perf_counter() - t0
    centre = list(sc["capsule.center_m"] or [sc.derived["Lx_m"] / 2, sc.derived["Ly_m"] / 2])
    rows = []
    for solver in solvers:
        t0 = time.perf_counter()
        st = fixed_capsule_stokes(pb, centre, solver=solver,
                                  prefix=f"verify_solvers_{solver.replace('-', '_')}_")
        t_setup = time.perf_counter() - t0
        sols = [solve_streaming(pb, st) for _ in range(repeats)]
        first = sols[0].fixed
        rows.append({"solver": solver, "dofs": st.layout.global_size,
                     "cells": mesh.global_num_cells(),
                     "iterations": first.iterations, "inner_iterations": first.inner_iterations,
                     "inner_per_outer": first.inner_iterations / max(first.iterations, 1),
                     "assembly_s": mcomm.allreduce(t_setup, op=MPI.MAX),
                     "first_solve_s": mcomm.allreduce(first.solve_s, op=MPI.MAX),
                     "repeat_solve_s": [mcomm.allreduce(r.fixed.solve_s, op=MPI.MAX)
                                        for r in sols[1:]],
                     "moment_N": first.moment_N, "v2_max_m_s": first.v_max_m_s,
                     "mesh_s": t_mesh, "acoustics_s": t_ac, "ranks": mcomm.size})
        st.destroy()
    ref = rows[0]
    for r in rows:
        r["moment_rel_diff"] = abs(r["moment_N"] - ref["moment_N"]) / abs(ref["moment_N"])
        r["v2_max_rel_diff"] = abs(r["v2_max_m_s"] - ref["v2_max_m_s"]) / ref["v2_max_m_s"]
    cp.destroy()
    return rows


def _linear_equilibria(thetas: np.ndarray, m: np.ndarray) -> list[dict]:
    """Zeros of the periodic (period pi) polygon through the samples ``(thetas, m)``."""
    eq = []
    n = len(thetas)
    for j in range(n):
        t1, t2 = thetas[j], thetas[(j + 1) % n] + (np.pi if j + 1 == n else 0.0)
        m1, m2 = m[j], m[(j + 1) % n]
        if m1 == 0.0 or m1 * m2 < 0:
            tz = t1 - m1 * (t2 - t1) / (m2 - m1)
            eq.append({"theta_rad": float(np.mod(tz, np.pi)), "stable": bool(m2 < m1)})
    return eq


def trigonometric_equilibria(thetas, m) -> list[dict]:
    """Zeros of the trigonometric interpolant of ``M^a(theta)`` (period pi).

    The samples must be equispaced on ``[0, pi)``.  ``M^a`` is smooth and pi-periodic in
    the orientation, so its interpolant ``sum_k c_k e^{2 i k theta}`` (``|k| <= n/2``,
    the Nyquist term split evenly) converges spectrally; its zeros are bracketed on a
    fine grid and refined by bisection.  Stable where ``dM^a/dtheta < 0``.
    """
    thetas = np.asarray(thetas, float)
    m = np.asarray(m, float)
    n = len(thetas)
    if not np.allclose(thetas, np.pi * np.arange(n) / n, atol=1e-12):
        return _linear_equilibria(thetas, m)
    c = np.fft.fft(m) / n
    k = np.fft.fftfreq(n, 1.0 / n)
    if n % 2 == 0:                        # split the Nyquist term into +-n/2 halves
        c = np.append(c, c[n // 2] / 2)
        c[n // 2] /= 2
        k = np.append(k, -k[n // 2])

    def f(t):
        t = np.asarray(t, float)
        return np.real(np.exp(2j * np.outer(t, k)) @ c)

    def df(t):
        t = np.asarray(t, float)
        return np.real(np.exp(2j * np.outer(t, k)) @ (2j * k * c))

    grid = np.linspace(0.0, np.pi, 64 * n + 1)
    vals = f(grid)
    eq = []
    for j in np.flatnonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) < 0):
        a, b, fa_ = grid[j], grid[j + 1], vals[j]
        for _ in range(60):
            mid = 0.5 * (a + b)
            fm = f([mid])[0]
            if np.sign(fm) == np.sign(fa_):
                a, fa_ = mid, fm
            else:
                b = mid
        tz = 0.5 * (a + b)
        eq.append({"theta_rad": float(np.mod(tz, np.pi)), "stable": bool(df([tz])[0] < 0)})
    return eq


def moment_curve(comm=None, thetas=None, phases=(0.0,), aspect_ratio: float = 0.8,
                 amplitude_m: float = 0.32e-11, bulk_size_m: float = 8e-6,
                 wall_cells: int = 2, mesh_overrides=()) -> dict:
    """``M^a(theta)`` of the fixed elliptical capsule and its equilibria (collective).

    An equilibrium is a zero of ``M^a(theta)``; it is stable where ``dM^a/dtheta < 0``
    (a turn away from it is turned back).  ``equilibria`` are the zeros of the
    trigonometric interpolant of equispaced samples (:func:`trigonometric_equilibria`),
    ``equilibria_linear`` those of the polygon through the samples (the only ones for
    samples that are not equispaced on ``[0, pi)``).
    """
    thetas = np.linspace(0, np.pi, 9)[:-1] if thetas is None else np.asarray(thetas)
    m = np.zeros((len(phases), len(thetas)))
    times, cells = [], None
    for j, th in enumerate(thetas):
        rows = elastic_moments(comm, phases, aspect_ratio, float(th), amplitude_m,
                               bulk_size_m=bulk_size_m, wall_cells=wall_cells,
                               mesh_overrides=mesh_overrides)
        m[:, j] = [r["moment_N"] for r in rows]
        times.append(rows[0]["time_s"])
        cells = rows[0].get("cells", cells)
    out = {"theta_rad": thetas.tolist(), "phases_rad": list(map(float, phases)),
           "moment_N": m.tolist(),
           "equilibria": [trigonometric_equilibria(thetas, m[i]) for i in range(len(phases))],
           "equilibria_linear": [_linear_equilibria(thetas, m[i])
                                 for i in range(len(phases))],
           "mesh": {"bulk_size_m": bulk_size_m, "wall_layer_cells": wall_cells,
                    "overrides": list(mesh_overrides), "cells": cells},
           "aspect_ratio": aspect_ratio, "amplitude_m": amplitude_m,
           "time_per_orientation_s": times, "time_s": float(np.sum(times))}
    return out


def run(comm=None, quick: bool = False) -> list[dict]:
    """All cases (collective); ``quick`` uses coarse meshes and fewer radii."""
    comm = _comm(comm)
    bulk = 8e-6 if quick else 4e-6
    wall = 2 if quick else 4
    cases = []
    mom = elastic_moments(comm, (0.0, np.pi / 4), bulk_size_m=bulk, wall_cells=wall)
    ratio = abs(mom[0]["moment_N"]) / abs(mom[1]["moment_N"])
    cases.append(comparison_case("streaming_scene_moment_phi0", ratio, 0.0, 0.02,
                                 absolute=True, moments_N=[r["moment_N"] for r in mom],
                                 time_s=mom[0]["time_s"]))
    radii = (3.1e-6,) if quick else (1e-6, 2e-6, 3.1e-6, 5e-6, 10e-6)
    for a in radii:
        phases = (np.pi / 4, np.pi / 2) if a == 3.1e-6 else (np.pi / 2,)
        rows = rigid_rows(comm, a, phases, bulk_size_m=bulk, wall_cells=wall)
        if a == 3.1e-6:
            r = rows[0]["torque_N"] / rows[1]["torque_N"]
            cases.append(comparison_case("streaming_scene_torque_sin_phi", r,
                                         np.sin(np.pi / 4), 0.03, rows=rows))
        last = rows[-1]
        cases.append(comparison_case("streaming_scene_rotation_resistance",
                                     last["torque_per_rate_N_s"],
                                     last["theory"]["rotlet_N_s"], 0.1, radius_m=a))
        # against the leading-order thin-layer theory, whose neglected terms are
        # O(delta/a) (the -3 delta/a slip term and layer-curvature terms of the same
        # order): tolerance 6 delta/a, at least 10 %
        tol = max(0.1, 6.0 / last["a_over_delta"])
        cases.append(comparison_case("streaming_scene_torque_theory", last["torque_N"],
                                     last["theory"]["torque_N"], tol, radius_m=a,
                                     a_over_delta=last["a_over_delta"],
                                     ratio=last["torque_ratio"],
                                     ratio_corrected=last["torque_ratio_corrected"]))
        cases.append(comparison_case("streaming_scene_omega_theory", last["omega_rad_s"],
                                     last["theory"]["omega_rad_s"], tol, radius_m=a,
                                     a_over_delta=last["a_over_delta"],
                                     ratio=last["omega_ratio"],
                                     ratio_corrected=last["omega_ratio_corrected"]))
    if not quick:
        cases.append(small_radius_case(comm, bulk, wall))
    return cases


#: the particle of the a ~ delta row and the interface layer its mesh resolves (the
#: default layer, delta_in = 0.47 um, does not fit into a2/2 = 0.25 um)
SMALL_RADIUS_M = 0.5e-6
SMALL_RADIUS_LAYER_M = 0.2e-6


def small_radius_case(comm=None, bulk_size_m: float = 4e-6, wall_cells: int = 4) -> dict:
    """Solve the rigid cylinder at ``a / delta ~ 2.6``: torque, rotation sense (collective).

    Reported, not held to the thin-layer theory (it needs ``a >> delta``); ``passed``
    only requires finite numbers.  ``sense_vs_leading`` is the sign of ``Omega*`` over
    that of the leading-order theory (``-1``: the rotation sense has inverted).
    """
    row = rigid_rows(comm, SMALL_RADIUS_M, (np.pi / 2,), bulk_size_m=bulk_size_m,
                     wall_cells=wall_cells,
                     mesh_overrides=(f"mesh.interface_layer_m={SMALL_RADIUS_LAYER_M}",))[0]
    th = row["theory"]
    return {"name": "streaming_scene_torque_small_radius", "radius_m": SMALL_RADIUS_M,
            "a_over_delta": row["a_over_delta"], "torque_N": row["torque_N"],
            "omega_rad_s": row["omega_rad_s"], "torque_theory_N": th["torque_N"],
            "torque_corrected_N": th["torque_corrected_N"],
            "omega_theory_rad_s": th["omega_rad_s"],
            "omega_corrected_rad_s": th["omega_corrected_rad_s"],
            "torque_ratio": row["torque_ratio"], "omega_ratio": row["omega_ratio"],
            "rotlet_ratio": row["rotlet_ratio"],
            "sense_vs_leading": float(np.sign(row["omega_rad_s"] * th["omega_rad_s"])),
            "reported_only": True, "time_s": row["time_s"],
            "passed": bool(np.isfinite(row["torque_N"]) and np.isfinite(row["omega_rad_s"]))}
