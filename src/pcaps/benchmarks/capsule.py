"""Cost of a coupled capsule step against the floor of the fast-runs issue (collective).

The *floor* of a scene is what one step cannot avoid:

* one forward/back substitution with the acoustic factorization (MUMPS LU),
* one with the factored Stokes/streaming operator of a time step,
* one residual assembly: the acoustic matrix refilled on the current geometry, the
  acoustic stress (2.11) and its forcing (3.5), and the membrane load (2.13)-(2.18).

Each part is timed (median of ``repeats``) on a :class:`~pcaps.problem.CapsuleProblem`
of the scene, the production object.  A coupled run of ``steps`` full steps is then
made with :func:`pcaps.runner.run` (what ``pcaps run`` runs), and the mean wall time of
its accepted steps of size ``time.dt_s`` (the ``dt/16 ... dt/2`` start excluded) is
reported in floors, with the residual evaluations per step.  Timings are never asserted.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from mpi4py import MPI

from pcaps import solvers
from pcaps.benchmarks.common import machine_info
from pcaps.problem import CapsuleProblem
from pcaps.scene import Scene

#: the scene of ``pcaps bench capsule`` (the paper's, its default mesh)
DEFAULT_SCENE = "scenes/capsule.toml"
#: ``--quick``: the demo scene (coarse mesh) instead; the sentinel the other benchmarks
#: use for their tiny sizes
QUICK_SIZES = ("demo",)
QUICK_SCENE = "scenes/demo.toml"


def _median_time(func, repeats: int, comm) -> float:
    times = []
    for _ in range(repeats):
        comm.Barrier()
        t0 = time.perf_counter()
        func()
        times.append(comm.allreduce(time.perf_counter() - t0, op=MPI.MAX))
    return float(statistics.median(times))


def floor_parts(scene: Scene, comm, repeats: int = 5) -> dict:
    """Time the three parts of the floor on the scene's problem at t = 0 (collective)."""
    from petsc4py import PETSc

    pcomm = PETSc.Comm(comm)
    t0 = time.perf_counter()
    with CapsuleProblem(scene, pcomm) as pb:
        setup_s = time.perf_counter() - t0
        ac, load = pb.acoustics, pb.load
        ac.solve()
        x = pb.positions()
        pb.freeze(x, x, 1.0, x)          # the step operator on the rest geometry
        rhs = ac.rhs()
        sol = rhs.duplicate()
        assert ac.lu is not None
        # one solve with the current factors (a condensed LU: two substitutions of the
        # fixed block's factors and one of the condensed block's)
        acoustic = _median_time(lambda: ac.lu.solve(rhs, sol), repeats, comm)
        forcing = pb.stokes.forcing()
        flow_rhs = pb.stokes.constrain(forcing, pb.stokes.boundary_values(None))
        stokes = _median_time(lambda: pb.stokes.solve_rhs(flow_rhs, system="step").destroy(),
                              repeats, comm)

        def assembly() -> None:
            ac.update_geometry()
            load.update(solve_acoustics=False)
            pb.membrane.load(pb.state)

        residual = _median_time(assembly, repeats, comm)
        for vec in (rhs, sol, forcing, flow_rhs):
            vec.destroy()
        info = {"cells": pb.mesh.global_num_cells(), "acoustic_dofs": ac.dofs,
                "stokes_dofs": pb.stokes.layout.global_size,
                "membrane_nodes": pb.state.nn, "setup_s": setup_s,
                # MUMPS' own counters of the two factorizations a step needs
                "mumps_memory": {"acoustics": solvers.mumps_memory(ac.lu),
                                 "stokes_step": solvers.mumps_memory(
                                     pb.stokes.system_lu("step"))}}
    return {"acoustic_substitution_s": acoustic, "stokes_substitution_s": stokes,
            "residual_assembly_s": residual,
            "floor_s": acoustic + stokes + residual, **info}


def step_cost(scene: Scene, comm, steps: int = 3) -> dict:
    """Run ``steps`` full steps with :func:`pcaps.runner.run`; their mean cost (collective)."""
    from pcaps.verify.capsule import coupled_run

    dt = float(scene["time.dt_s"])
    run_scene = scene.with_overrides([f"time.end_s={(steps + 1) * dt!r}",
                                      "time.adaptive=false", "time.until_steady=false",
                                      "output.fields=false", "output.plots=false"])
    summary, series, wall = coupled_run(run_scene, comm)
    full = np.isclose(series["dt_s"], dt, rtol=1e-9)
    cap = summary["capsule"]
    return {"dt_s": dt, "full_steps": int(full.sum()),
            "step_s": float(np.mean(series["step_s"][full])) if full.any() else float("nan"),
            "newton_iterations_per_step": float(np.mean(series["newton_iterations"][full]))
            if full.any() else float("nan"),
            "run_wall_s": wall, "residual_evaluations": cap["residual_evaluations"],
            "accepted_steps": cap["accepted_steps"], "timings": cap["timings"],
            "nonlinear": run_scene["solver.nonlinear"], "D": summary["observables"]["D"]}


def run_cost(scene: Scene, comm) -> dict:
    """Run ``scene`` as ``pcaps run`` does, without field output and plots (collective).

    Its own time settings (``time.until_steady``, adaptive steps): the wall time of the
    run from rest to steady state (or ``time.end_s``) and its final observables.
    """
    from pcaps.verify.capsule import coupled_run

    summary, _, wall = coupled_run(
        scene.with_overrides(["output.fields=false", "output.plots=false"]), comm)
    ob, cap = summary["observables"], summary["capsule"]
    return {"wall_s": wall, "ranks": comm.size, "t_s": ob["t_s"], "D": ob["D"],
            "theta_rad": ob["theta_rad"], "omega_tt_rad_s": ob["omega_tt_rad_s"],
            "steady": cap["steady"], "t_steady_s": cap["t_steady_s"],
            "accepted_steps": cap["accepted_steps"], "rejected_steps": cap["rejected_steps"],
            "timings": cap["timings"]}


#: the swinging capsule of the long runs: alpha0 = 0.8 at phi = 25 pi/64, u0 = 1e-11 m, on
#: the coarse mesh of scenes/demo.toml (period about 1.93 s; docs/results/long_runs.json)
LONG_SWINGING = ("capsule.aspect_ratio=0.8", "drive.phase_rad=1.227184630308513",
                 "time.steady_window_s=0.8", "time.until_steady=false",
                 "output.fields=false", "output.plots=false", "mesh.bulk_size_m=2e-5",
                 "mesh.wall_layer_cells=2", "mesh.growth=1.6", "mesh.interface_layer_cells=1",
                 "mesh.interface_size_m=6e-7")


def long_swinging_cost(comm, end_s: float, sets=()) -> dict:
    """Run the swinging capsule of :data:`LONG_SWINGING` to ``end_s`` (collective).

    ``scenes/capsule.toml`` with those values and ``sets`` (the step settings under
    study, e.g. ``time.dt_max_s``); returns the wall time, the steps, the run's state,
    period and theta amplitude, its floor (:func:`floor_parts` on the same scene) and the
    per-part timings of the run.
    """
    from pcaps.verify.capsule import coupled_run

    scene = Scene.load(DEFAULT_SCENE).with_overrides([*LONG_SWINGING, f"time.end_s={end_s!r}",
                                                      *sets])
    floor = floor_parts(scene, comm, repeats=3)
    summary, _, wall = coupled_run(scene, comm)
    cap = summary["capsule"]
    return {"end_s": end_s, "sets": list(sets), "wall_s": wall,
            "floors": wall / floor["floor_s"], "floor_s": floor["floor_s"],
            "accepted_steps": cap["accepted_steps"], "rejected_steps": cap["rejected_steps"],
            "remeshes": cap["remeshes"], "state": cap["state"],
            "state_period_s": cap["state_period_s"],
            "theta_amplitude_rad": cap["theta_amplitude_rad"],
            "area_drift": cap["area_drift"], "D": summary["observables"]["D"],
            "theta_rad": summary["observables"]["theta_rad"], "timings": cap["timings"]}


def sweep_cost(scene_path: str, phases: int, workdir, sets=()) -> dict:
    """Time ``phases`` phase differences in [0, pi/2] one after the other and 2 at a time.

    Not collective (each case is a process of its own, :mod:`pcaps.sweep`); ``workdir``
    receives the two sweep folders.  ``single_runs_s`` is the wall time of the sweep with
    one case at a time (the sum of the single runs), ``wall_s`` that of ``-j 2``;
    ``speedup`` their ratio (issue 13's target: >= 1.8 for 16 phases on 2 cores).  Every
    case builds its own factorizations: the processes share none.
    """
    from pathlib import Path

    from pcaps.sweep import Sweep

    values = ",".join(repr(float(v)) for v in np.linspace(0, np.pi / 2, phases))
    sets = [*sets, "output.fields=false", "output.plots=false"]
    out: dict = {"phases": phases, "scene": scene_path}
    for jobs, key in ((1, "single_runs_s"), (2, "wall_s")):
        sw = Sweep.define(Path(scene_path), [f"drive.phase_rad={values}"], sets,
                          Path(workdir) / f"j{jobs}")
        t0 = time.perf_counter()
        rows = sw.run(jobs, log=lambda text: None)
        out[key] = time.perf_counter() - t0
        out[f"failed_j{jobs}"] = sum(r["status"] != "done" for r in rows)
        if jobs == 1:
            out["case_wall_s"] = [r["wall_time_s"] for r in rows]
    out["speedup"] = out["single_runs_s"] / out["wall_s"]
    return out


def run(comm=None, scene: Scene | str = DEFAULT_SCENE, steps: int = 3, repeats: int = 5,
        whole_run: bool = False, sizes=None, sweep_phases: int = 0,
        long_end_s: float = 0.0) -> dict:
    """Floor and step cost of ``scene``, and with ``whole_run`` a whole run (collective).

    ``scene`` is a :class:`~pcaps.scene.Scene` or a scene file (default the paper's
    scene); ``sizes`` is not used (the other benchmarks' ``--quick`` option:
    :data:`QUICK_SIZES` selects the demo scene instead).

    ``cases`` lists them in the benchmark contract of the fast-runs issue:
    ``{"name": "floor", "floor_s"}``, ``{"name": "step", "step_s", "ratio_to_floor"}``,
    ``{"name": "run", "wall_s", "floors", "ranks"}``, with ``sweep_phases`` (serial
    only) ``{"name": "sweep", "wall_s", "single_runs_s", "speedup"}``
    (:func:`sweep_cost`) and with ``long_end_s`` > 0 ``{"name": "long-swinging",
    "wall_s", "floors", "accepted_steps", "state", "state_period_s", ...}``
    (:func:`long_swinging_cost`).  The step, run and long cases carry the per-part
    ``timings`` of their runs.
    """
    comm = comm if comm is not None else MPI.COMM_WORLD
    comm = comm.tompi4py() if hasattr(comm, "tompi4py") else comm
    if sizes == QUICK_SIZES:
        scene = QUICK_SCENE
    scene_path = scene if isinstance(scene, str) else None
    if isinstance(scene, str):
        scene = Scene.load(scene)
    floor = floor_parts(scene, comm, repeats)
    step = step_cost(scene, comm, steps)
    out = {"machine": machine_info(), "ranks": comm.size, "scene": scene.name,
           "floor": floor, "step": step,
           "step_over_floor": step["step_s"] / floor["floor_s"],
           "note": "floor = one acoustic + one Stokes substitution + one residual assembly "
                   "(median of repeats); step = mean wall time of the accepted full steps "
                   "of a pcaps.run at fixed time.dt_s; run = pcaps.run of the scene as it is "
                   "(adaptive steps to steady state); issue 13's targets: step <= 3 floors, "
                   "run <= 300 floors"}
    mesh = {"cells": floor["cells"], "acoustic_dofs": floor["acoustic_dofs"],
            "stokes_dofs": floor["stokes_dofs"]}
    out["cases"] = [
        {"name": "floor", "floor_s": floor["floor_s"], "ranks": comm.size, **mesh},
        {"name": "step", "step_s": step["step_s"], "ratio_to_floor": out["step_over_floor"],
         "dt_s": step["dt_s"], "ranks": comm.size, "timings": step["timings"], **mesh}]
    if whole_run:
        out["run"] = run_cost(scene, comm)
        out["cases"].append({"name": "run", "wall_s": out["run"]["wall_s"],
                             "floors": out["run"]["wall_s"] / floor["floor_s"],
                             "ranks": comm.size, "timings": out["run"]["timings"], **mesh})
    if long_end_s > 0:
        out["long_swinging"] = long_swinging_cost(comm, long_end_s)
        out["cases"].append({"name": "long-swinging", "ranks": comm.size,
                             **{k: v for k, v in out["long_swinging"].items()
                                if k not in ("sets",)}})
    if sweep_phases and comm.size == 1:
        import tempfile

        if scene_path is None:
            raise ValueError("sweep_phases needs the scene as a file name")
        path = scene_path
        with tempfile.TemporaryDirectory(prefix="pcaps-bench-sweep-") as tmp:
            out["sweep"] = sweep_cost(path, sweep_phases, tmp)
        out["cases"].append({"name": "sweep", "wall_s": out["sweep"]["wall_s"],
                             "single_runs_s": out["sweep"]["single_runs_s"],
                             "speedup": out["sweep"]["speedup"],
                             "phases": sweep_phases, "jobs": 2, **mesh})
    machine = f"{out['machine']['cpu']}, {out['machine']['cores']} cores"
    for case in out["cases"]:
        case["machine"] = machine
    return out


def table(result: dict) -> str:
    """Return a Markdown table of :func:`run`'s result."""
    f, s = result["floor"], result["step"]
    lines = [f"scene {result['scene']}: {f['cells']} cells, {f['acoustic_dofs']} acoustic / "
             f"{f['stokes_dofs']} Stokes unknowns, {f['membrane_nodes']} membrane nodes, "
             f"{result['ranks']} rank(s)", "",
             "| part | s |", "|---|---|",
             f"| acoustic substitution | {f['acoustic_substitution_s']:.4f} |",
             f"| Stokes substitution | {f['stokes_substitution_s']:.4f} |",
             f"| residual assembly | {f['residual_assembly_s']:.4f} |",
             f"| **floor** | {f['floor_s']:.4f} |",
             f"| coupled step (dt = {s['dt_s']:g} s, {s['nonlinear']}, "
             f"{s['newton_iterations_per_step']:.1f} iterations) | {s['step_s']:.3f} |",
             f"| **step / floor** | {result['step_over_floor']:.1f} |"]
    for case in result.get("cases", []):
        if case["name"].startswith("run"):
            r = result.get("run" if case["name"] == "run" else f"run_{case['ranks']}_ranks",
                           case)
            lines.append(f"| run to t = {r.get('t_s', float('nan')):.3g} s on {case['ranks']} "
                         f"rank(s), {r.get('accepted_steps', '?')} steps | "
                         f"{case['wall_s']:.1f} |")
            if "floors" in case:
                lines.append(f"| **run / floor** | {case['floors']:.0f} |")
            if "speedup" in case:
                lines.append(f"| **speedup of {case['ranks']} ranks** | {case['speedup']:.2f} |")
        if case["name"] == "long-swinging":
            lines.append(f"| swinging capsule to t = {case['end_s']:g} s "
                         f"({case['accepted_steps']} + {case['rejected_steps']} steps, "
                         f"{case['state']}, period {case['state_period_s'] or float('nan'):.4g}"
                         f" s), {case['floors']:.0f} floors | {case['wall_s']:.1f} |")
        if case["name"] == "sweep":
            lines.append(f"| sweep of {case['phases']} phases, one at a time | "
                         f"{case['single_runs_s']:.1f} |")
            lines.append(f"| the same, 2 at a time (`pcaps sweep -j 2`) | {case['wall_s']:.1f} |")
            lines.append(f"| **sweep speedup** | {case['speedup']:.2f} |")
    return "\n".join(lines)
