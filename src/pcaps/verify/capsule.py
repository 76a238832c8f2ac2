"""The coupled capsule in the sound field: energy balance, couplings, the paper's states.

Every case runs :func:`pcaps.runner.run` on a scene derived from ``scenes/capsule.toml``
(``scene.physics = [acoustics, streaming, membrane, mesh_motion]``, section 4.2 of the
paper), what ``pcaps run`` runs, and reads its ``timeseries.csv`` and ``summary.json``.
The meshes are coarse (:data:`COARSE`, the mesh of ``scenes/demo.toml``: 2 100 cells,
44 membrane elements) so that the study runs in minutes; the default mesh of the scene
is four times larger.

Cases
-----
* ``capsule_moment_reciprocity``: the acoustic moment ``M^a = F^a . u_R`` (one
  solve for a unit rigid rotation of the membrane, by reciprocity) against the moment
  of the reaction of the held membrane on the final shape (another solve): equal to the
  solver tolerance.
* ``capsule_energy_balance_<mode>``: ``r = (P_a - Phi - dE/dt) / P_a`` per step, with
  ``P_a`` the power of the acoustic stress, ``Phi`` the viscous dissipation and ``E`` the
  elastic + bending energy (``dE/dt`` by the three-point derivative of the variable-step
  BDF2 on the accepted steps): the membrane does work only through the fluid, so
  ``r = 0`` up to the discretization; ``max |r|`` over the second half of each run of
  the coupling table below is at most ``1e-3``.  (Measured: about 1e-4 at every step
  size, a floor of the spatial discretization, not of the time step.)
* ``capsule_coupling_<mode>_dt<k>`` rows: ``D`` at a fixed time and the wall time of the
  fully implicit coupling (the acoustics re-solved on every Newton iterate's geometry),
  the extrapolated one (solved once per step on the extrapolated geometry) and the
  partitioned one (the start-of-step field) for several fixed steps, the error against
  the implicit run on the finest step.  Each mode
  converges (``capsule_coupling_<mode>_rate``); the table is what ``time.coupling``'s
  default was chosen on.
* ``capsule_nonlinear_<solver>`` rows and ``capsule_nonlinear_default``: the three
  ``solver.nonlinear`` choices at dt = 2 ms (where Picard iterations start to fail):
  residual evaluations, rejections, wall time; Anderson must cost no more than Picard.
* slow: ``capsule_state_phi<k>``: runs to steady state (``time.until_steady``) at
  ``phi = k pi / 64`` for ``k`` in 0, 15, 32, compared with the paper's statements of
  section 4.2 (elongation along the nodal line ``y = -x`` without rotation at
  ``phi = 0``; tank-treading at ``15 pi / 64``; clockwise rotation at ``pi / 2``, paper
  0.45 rev/s), each with its dynamical state (``summary.json``'s ``capsule.state``:
  ``stable``, ``tank-treading``, ``rotating``).  At ``phi = 0`` also the steady balance
  of the membrane: its elastic + bending load plus ``Delta f^a`` of the held membrane on
  the final shape, pointwise (``summary.json``'s ``load_balance_rel``), and its speed.
* slow: ``capsule_state_ellipse_phi<k>_alpha<a>``: elliptical capsules (figure 12) run
  until their dynamical state is decided: stable at phi = 0 and 15 pi/64 (alpha0 = 0.8),
  tumbling at pi/2 (period within 15 % of a circle's rotation), swinging at 15 pi/64
  for alpha0 = 0.9 (:func:`elliptical_state_cases`).
* ``capsule_large_steps_*``: 5 ms steps keep the tank-treading rate
  (:func:`large_step_cases`).
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from pcaps.io import read_timeseries
from pcaps.scene import Scene
from pcaps.verify import comparison_case, fitted_rate

#: the coarse coupled mesh of ``scenes/demo.toml`` (2 100 cells, 44 membrane elements)
COARSE = ["mesh.bulk_size_m=2e-5", "mesh.wall_layer_cells=2", "mesh.growth=1.6",
          "mesh.interface_layer_cells=1", "mesh.interface_size_m=6e-7",
          "output.plots=false", "output.fields=false", "time.until_steady=false",
          "time.adaptive=false"]

#: the time.coupling choices, compared by :func:`coupling_cases`
COUPLINGS = ("implicit", "extrapolated", "partitioned")

#: figure 8's phase difference
PHI_FIG8 = 15 * np.pi / 64


def capsule_scene(*overrides: str) -> Scene:
    """``scenes/capsule.toml`` on the :data:`COARSE` mesh with ``overrides``."""
    root = Path(__file__).resolve().parents[3]
    path = root / "scenes" / "capsule.toml"
    if not path.exists():
        path = Path("scenes/capsule.toml")
    return Scene.load(path).with_overrides(COARSE + list(overrides))


def coupled_run(scene: Scene, comm=None) -> tuple[dict, dict[str, np.ndarray], float]:
    """Run ``scene`` with :func:`pcaps.runner.run` in a temporary folder (collective).

    Returns the summary, the time-series columns and the wall time (s).
    """
    from pcaps.runner import run

    comm = comm if comm is not None else MPI.COMM_WORLD
    comm = comm.tompi4py() if hasattr(comm, "tompi4py") else comm
    tmp = tempfile.mkdtemp(prefix="pcaps-verify-capsule-") if comm.rank == 0 else None
    tmp = comm.bcast(tmp, root=0)
    try:
        t0 = time.perf_counter()
        summary = run(scene, Path(tmp) / "run", comm)
        wall = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
        series = read_timeseries(Path(tmp) / "run" / "timeseries.csv") \
            if comm.rank == 0 else None
        series = comm.bcast(series, root=0)
        summary = json.loads(json.dumps(summary, default=float))
    finally:
        comm.Barrier()
        if comm.rank == 0:
            shutil.rmtree(tmp, ignore_errors=True)
    return summary, series, wall


def energy_residual(series: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``(t, (P_a - Phi - dE/dt) / P_a)`` at the steps with two predecessors (not collective).

    ``dE/dt`` at ``t_n`` is the derivative of the quadratic through the last three
    accepted steps, the derivative of the variable-step BDF2.
    """
    from pcaps.observables import energy_balance

    t = series["t_s"]
    e = series["energy_elastic_J"] + series["energy_bending_J"]
    r = [energy_balance(t[n - 2:n + 1], e[n - 2:n + 1], series["power_acoustic_W_m"][n],
                        series["dissipation_W_m"][n]) for n in range(2, len(t))]
    return t[2:], np.array(r)


def coupling_cases(comm=None, dts=(2e-3, 1e-3, 5e-4, 2.5e-4), at_s: float = 1e-2
                   ) -> list[dict]:
    """Run the three couplings at fixed steps ``dts`` up to ``at_s`` (collective).

    The moment by reciprocity, the energy balance of every run, and ``D(at_s)`` with
    the wall time of each run, the error against the implicit run on the finest step.
    """
    rows: dict[str, list] = {}
    first = None
    for mode in COUPLINGS:
        rows[mode] = []
        for dt in dts:
            scene = capsule_scene(f"time.dt_s={dt!r}", f"time.end_s={at_s!r}",
                                  f"time.coupling={mode}",
                                  f"drive.phase_rad={PHI_FIG8!r}")
            summary, series, wall = coupled_run(scene, comm)
            first = first or summary
            t, r = energy_residual(series)
            rows[mode].append({"dt_s": dt, "D": summary["observables"]["D"],
                               "theta_rad": summary["observables"]["theta_rad"],
                               "wall_s": wall,
                               "steps": summary["capsule"]["accepted_steps"],
                               "residual_evaluations": summary["capsule"].get(
                                   "residual_evaluations"),
                               "energy_residual_max": float(np.max(np.abs(r[t >= at_s / 2])))})
    assert first is not None
    ob, cap = first["observables"], first["capsule"]
    cases = [comparison_case(
        "capsule_moment_reciprocity", ob["moment_acoustic_N"], cap["moment_acoustic_held_N"],
        1e-7, note="M^a by one unit-rotation solve vs the held membrane's reaction moment, "
                   "final shape")]
    for mode, table in rows.items():
        worst = [row["energy_residual_max"] for row in table]
        cases.append({"name": f"capsule_energy_balance_{mode}", "dt_s": list(dts),
                      "max_abs_residual": worst, "tolerance": 1e-3,
                      "passed": bool(max(worst) <= 1e-3),
                      "note": "max |P_a - Phi - dE/dt| / P_a over t >= end/2 per step size"})
    ref = rows["implicit"][-1]["D"]
    for mode, table in rows.items():
        errors = []
        for k, row in enumerate(table):
            err = abs(row["D"] - ref)
            errors.append(err)
            cases.append({"name": f"capsule_coupling_{mode}_dt{k}", **row,
                          "D_error_vs_implicit_finest": err, "passed": True,
                          "note": f"D at t = {at_s} s, phi = 15 pi/64"})
        h, e = (dts[:-1], errors[:-1]) if mode == "implicit" else (dts, errors)
        rate = fitted_rate(h, e) if len(h) >= 2 and min(e) > 0 else float("nan")
        expected = 1.0 if mode == "partitioned" else 2.0
        cases.append({"name": f"capsule_coupling_{mode}_rate", "dt_s": list(h),
                      "errors": e, "rate": rate, "expected": expected,
                      "passed": bool(len(h) < 2 or rate >= expected - 0.5),
                      "note": "D(t) against the implicit finest-step run (implicit: the "
                              "rate fitted on the coarser steps, "
                              "docs/results/capsule_bdf2_order.json); the extrapolated "
                              "coupling is second order, the partitioned one lags the "
                              "acoustic stress by one step"})
    return cases


def nonlinear_cases(comm=None, dt: float = 2e-3, at_s: float = 6e-3) -> list[dict]:
    """Run the three ``solver.nonlinear`` choices at fixed steps ``dt`` to ``at_s`` (collective).

    Rows: ``D`` and ``theta`` at ``at_s``, residual evaluations, rejected steps and the
    wall time of each.  Passes when every run reaches ``at_s``, the runs that took the
    same steps agree to 1e-6 in ``D``, and Anderson needs no more residual evaluations
    than Picard (the table ``solver.nonlinear``'s default was chosen on).
    """
    rows = {}
    for name in ("anderson", "picard", "newton-krylov"):
        scene = capsule_scene(f"time.dt_s={dt!r}", f"time.end_s={at_s!r}",
                              f"solver.nonlinear={name}", f"drive.phase_rad={PHI_FIG8!r}")
        summary, _, wall = coupled_run(scene, comm)
        ob, cap = summary["observables"], summary["capsule"]
        rows[name] = {"D": ob["D"], "theta_rad": ob["theta_rad"], "t_s": ob["t_s"],
                      "wall_s": wall, "steps": cap["accepted_steps"],
                      "rejected_steps": cap["rejected_steps"],
                      "residual_evaluations": cap["residual_evaluations"],
                      "newton_iterations_mean": cap["newton_iterations_mean"]}
    cases = [{"name": f"capsule_nonlinear_{name.replace('-', '_')}", "dt_s": dt, **row,
              "passed": bool(abs(row["t_s"] - at_s) < 1e-12 * at_s + 1e-15),
              "note": f"phi = 15 pi/64, fixed steps dt up to t = {at_s} s"}
             for name, row in rows.items()]
    a, p = rows["anderson"], rows["picard"]
    same = [r for r in rows.values() if r["steps"] == a["steps"] and not r["rejected_steps"]]
    spread = max(abs(r["D"] / a["D"] - 1) for r in same)
    cases.append({"name": "capsule_nonlinear_default", "default": "anderson",
                  "evaluations": {k: r["residual_evaluations"] for k, r in rows.items()},
                  "D_spread_same_steps": spread,
                  "passed": bool(a["residual_evaluations"] <= p["residual_evaluations"]
                                 and not a["rejected_steps"] and spread < 1e-6),
                  "note": "Anderson needs no more residual evaluations than Picard, no "
                          "rejected step, and the runs with the same steps agree (with "
                          "the default extrapolated coupling only the membrane is "
                          "nonlinear in a step: both need 22 evaluations; in the old "
                          "implicit step Picard needed 84 against 45 and was rejected)"})
    return cases


def large_step_cases(comm=None, dt_s: float = 5e-3, end_s: float = 3e-2) -> list[dict]:
    """5 ms steps: implicit and extrapolated agree, omega_tt relaxes as at small steps.

    The forcing and the Stokes operator of a step share one mesh.  When they did not
    (operator frozen on the extrapolated geometry, forcing on the iterate), |omega_tt|
    grew from 1.95 rad/s at 10 ms to 2.25 at 30 ms and on without bound; with 1 ms steps
    it falls to 1.60 (``docs/results/capsule_step_consistency.json``).  Collective.
    """
    omega = {}
    for mode in ("implicit", "extrapolated"):
        scene = capsule_scene(f"time.coupling={mode}", f"time.dt_s={dt_s!r}",
                              f"time.end_s={end_s!r}", f"drive.phase_rad={PHI_FIG8!r}")
        _, series, _ = coupled_run(scene, comm)
        rates = dict(zip(np.round(series["t_s"] * 1e3, 6), series["omega_tt_rad_s"],
                         strict=True))
        omega[mode] = {t: rates[t] for t in (10.0, 30.0)}
    cases = [{"name": f"capsule_large_steps_{mode}", "omega_tt_10ms_rad_s": r[10.0],
              "omega_tt_30ms_rad_s": r[30.0],
              "statement": "|omega_tt| relaxes from 10 to 30 ms and ends in [1.45, 1.75] "
                           "rad/s (1 ms steps: 1.60)",
              "passed": bool(-1.75 < r[30.0] < -1.45 and abs(r[30.0]) < abs(r[10.0]))}
             for mode, r in omega.items()]
    rel = abs(omega["implicit"][30.0] / omega["extrapolated"][30.0] - 1)
    cases.append({"name": "capsule_large_steps_couplings_agree", "value": rel,
                  "reference": 0.0, "rel_error": rel, "tolerance": 1e-2,
                  "passed": bool(rel < 1e-2)})
    return cases


def state_cases(comm=None, phases=(0, 15, 32), end_s: float = 0.3,
                tolerance: float = 1e-4, dt_max_s: float | None = None) -> list[dict]:
    """Run to steady state at ``phi = k pi / 64``; the paper's statements (collective).

    Adaptive steps (local error ``tolerance`` on the node positions, in units of a0) up
    to ``dt_max_s`` (default: the scene's, ``end_s / 20`` = 15 ms), as
    ``scenes/capsule.toml``.  (Coarse mesh, phi = 15 pi/64: steady D, theta, omega_tt
    within 0.05 %, 1e-5 rad, 0.2 % of fixed 2.5 ms steps; at the last stop the
    inconsistent step of ``docs/results/capsule_step_consistency.json`` limited these
    runs to 1 ms steps.)
    """
    cases = []
    for k in phases:
        phi = k * np.pi / 64
        scene = capsule_scene(f"drive.phase_rad={phi!r}", f"time.end_s={end_s!r}",
                              "time.until_steady=true", "time.adaptive=true",
                              f"time.tolerance={tolerance!r}",
                              *([f"time.dt_max_s={dt_max_s!r}"] if dt_max_s else []))
        summary, _, wall = coupled_run(scene, comm)
        ob, cap = summary["observables"], summary["capsule"]
        row = {"phi_over_pi_64": k, "D": ob["D"], "theta_rad": ob["theta_rad"],
               "omega_tt_rad_s": ob["omega_tt_rad_s"], "steady": cap["steady"],
               "t_steady_s": cap["t_steady_s"], "wall_s": wall,
               "steps": cap["accepted_steps"], "rejected_steps": cap["rejected_steps"],
               "area_drift": cap["area_drift"], "state": cap["state"],
               "state_period_s": cap["state_period_s"]}
        if k == 0:
            # the steady balance: the membrane at rest, its load + Delta f^a = 0 pointwise
            # (CapsuleProblem.load_balance); what is left is the viscous traction of a
            # slow spurious tank-treading (the mesh is not mirror-symmetric about y = -x),
            # which vanishes with the mesh: load_balance_rel 1.45e-2, 2.2e-3 on the coarse
            # and default meshes (docs/results/capsule_phi0_balance.json)
            speed = cap["membrane_speed_max_m_s"] / cap["flow_speed_max_m_s"]
            row.update(load_balance_rel=cap["load_balance_rel"], membrane_speed_rel=speed)
            ok = (abs(ob["theta_rad"] - 3 * np.pi / 4) < 0.05
                  and abs(ob["omega_tt_rad_s"]) < 0.05
                  and cap["load_balance_rel"] < 3e-2 and speed < 3e-3
                  and cap["state"] == "stable")
            statement = ("elongation along y = -x (theta -> 3 pi/4), no rotation; at rest: "
                         "membrane load + Delta f^a < 3e-2 max |Delta f^a| pointwise, "
                         "membrane speed < 3e-3 of the streaming's (coarse mesh)")
        elif k == 32:
            # a rotating circle has no steady orientation, and its rate creeps (coarse
            # mesh: -2.92 -> -3.03 rad/s over 0.14-0.3 s): the rate within 10 %, no
            # steady state asked
            rev_s = -ob["omega_tt_rad_s"] / (2 * np.pi)
            ok = ob["D"] < 0.01 and abs(rev_s / 0.45 - 1) < 0.1 and cap["state"] == "rotating"
            row["rev_s"] = rev_s
            statement = ("no visible deformation, clockwise rotation (paper 0.45 rev/s = "
                         f"{0.45 * 2 * np.pi:.2f} rad/s)")
        else:
            ok = (ob["omega_tt_rad_s"] < 0 and np.pi / 2 < ob["theta_rad"] < 3 * np.pi / 4
                  and cap["state"] == "tank-treading")
            statement = "steady tank-treading, clockwise, theta between pi/2 and 3 pi/4"
        cases.append({"name": f"capsule_state_phi{k}", **row, "statement": statement,
                      "passed": bool(ok and (cap["steady"] or k == 32))})
    return cases


#: the elliptical capsule of figure 12 (alpha0 = 0.8, theta0 = pi/2, u0 = 1e-11 m) and
#: the state each run must end in (phi / (pi/64), alpha0): measured on the coarse mesh,
#: docs/results/capsule_states_elliptical.json
ELLIPTICAL_STATES = {(0, 0.8): "stable", (15, 0.8): "stable", (32, 0.8): "tumbling",
                     (15, 0.9): "swinging"}


def elliptical_state_cases(comm=None, cases=None, end_s: float = 8.0) -> list[dict]:
    """Run elliptical capsules until their state is decided (``time.until_state``).

    Collective.  The paper (figure 12a, u0 = 1e-11 m) has stable orientation at small
    phi and tumbling at phi = pi/2; at 15 pi/64 it has swinging for alpha0 = 0.8 where
    this model, on the coarse and the default mesh alike, settles (stable) and swings
    only from alpha0 = 0.9 on: the border of figure 15a lies between 0.8 and 0.9 here.
    A tumble takes about as long as the rotation of a circle at pi/2 (0.45 rev/s); a
    stable orientation is a zero of the acoustic moment on the final shape (the held
    membrane's, :meth:`pcaps.problem.CapsuleProblem.load_balance`).
    """
    cases = ELLIPTICAL_STATES if cases is None else cases
    out = []
    for (k, alpha), expected in cases.items():
        scene = capsule_scene(f"drive.phase_rad={k * np.pi / 64!r}",
                              f"capsule.aspect_ratio={alpha!r}", "time.until_state=true",
                              f"time.end_s={end_s!r}", "time.adaptive=true",
                              "time.dt_max_s=0.02", "time.steady_window_s=0.8")
        summary, _, wall = coupled_run(scene, comm)
        cap = summary["capsule"]
        ok = cap["state"] == expected
        if expected == "tumbling":
            ok = ok and abs(cap["state_period_s"] / (1 / 0.45) - 1) < 0.15
        # a stable orientation is an equilibrium of the acoustic moment on the final,
        # deformed shape (figure 18's M^a = 0); measured 2e-5 and 1.3e-4 of the start moment
        moment_ratio = abs(cap["moment_acoustic_held_N"] / cap["moment_acoustic_start_N"])
        if expected == "stable":
            ok = ok and moment_ratio < 1e-3
        out.append({"name": f"capsule_state_ellipse_phi{k}_alpha{alpha}", "state": cap["state"],
                    "expected": expected, "state_period_s": cap["state_period_s"],
                    "state_decided_at_s": cap["state_decided_at_s"],
                    "theta_amplitude_rad": cap["theta_amplitude_rad"],
                    "marker_circulation_rad_s": cap["marker_circulation_rad_s"],
                    "D": summary["observables"]["D"],
                    "theta_rad": summary["observables"]["theta_rad"], "wall_s": wall,
                    "steps": cap["accepted_steps"], "moment_held_over_start": moment_ratio,
                    "passed": bool(ok)})
    return out


def run(comm=None, quick: bool = False) -> list[dict]:
    """All cases (collective on ``comm``, default ``COMM_WORLD``)."""
    if quick:
        return coupling_cases(comm, dts=(1e-3, 5e-4), at_s=4e-3) + nonlinear_cases(comm)
    return (coupling_cases(comm) + nonlinear_cases(comm) + large_step_cases(comm)
            + state_cases(comm) + elliptical_state_cases(comm))
