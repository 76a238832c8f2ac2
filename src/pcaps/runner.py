"""The one runner: ``pcaps run SCENE`` and ``pcaps.run(scene, outdir)``.

:func:`run` builds the :class:`~pcaps.problem.CapsuleProblem` of a scene -- the set of
``scene.physics``, in any order, decides what it solves -- runs it and writes the output
contract of docs/design.md section 5 into ``outdir``:

* ``scene.resolved.toml`` and ``summary.json`` (``pcaps_version``, ``scene``, ``ranks``,
  ``wall_time_s``, ``steps`` and one group per physics) for every run;
* quasi-static scenes (``acoustics``; ``acoustics, streaming``): the fields
  (``fields.h5``/``.xdmf``: ``xi``, ``v1``, ``p1``, RMS pressure and energy density; with
  streaming ``v2``, ``p2`` and for a rigid particle ``v2_free``, ``p2_free``), the groups
  ``acoustics``, ``streaming``, ``mesh``, ``solver``, ``timings`` and the plots
  (``p1_rms*.png``, figures 6a/7a; ``streaming_speed*.png``, figure 6b;
  ``traction_jump.png``, figure 17);
* time-dependent scenes (``membrane, mesh_motion``): ``timeseries.csv`` (one row per step,
  SI units in the column names; ``dt_s`` the step that ended at the row), the groups
  ``observables`` (the final values) and ``shear`` (the run: steps accepted and
  rejected, remeshes, step range, area drift), ``plots/shape.png`` (D and theta against
  ``k t``) and ``checkpoint/state.npz`` every tenth of the run and at its end, from which
  ``resume=True`` (``pcaps run ... --resume``) continues -- also to a later
  ``time.end_s``.

The time-dependent runs use :class:`pcaps.timestepper.Stepper`, the same object that
``pcaps verify`` drives, with the run's services as its monitors (:mod:`pcaps.monitors`:
rows, fields, steady and state criteria, interrupts, checkpoints, progress; a script adds
its own with ``monitors=[...]``).  With ``mesh_motion.remesh = false`` a step that would degrade
a cell, and a step whose solves keep failing, stop the run with a checkpoint and
:class:`pcaps.RunStopped` (``pcaps run`` exits with status 3).

Scripts use the same call as the command line::

    import pcaps
    scene = pcaps.Scene.load("scenes/shear.toml").with_overrides(["time.end_s=0.01"])
    summary = pcaps.run(scene, "runs/s", comm=None)      # COMM_WORLD; any communicator

Collective on ``comm``; rank 0 writes the files.  (The module is ``pcaps.runner``; the
function is also ``pcaps.run``.)
"""

from __future__ import annotations

import signal
import time
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

import numpy as np
from mpi4py import MPI

import pcaps
from pcaps import RunInterrupted, RunStopped, io, plot
from pcaps.mesh import build
from pcaps.monitors import (
    Checkpointer,
    FieldWriter,
    Interrupt,
    InterruptPoll,
    Monitor,
    Monitors,
    Progress,
    RejectionLog,
    RowRecorder,
    RunState,
    StateCriterion,
    SteadyCriterion,
    step_row,
    write_fields_step,
)
from pcaps.monitors import scene_values as _scene_values
from pcaps.monitors import state_group as _state_group
from pcaps.physics.meshmotion import CannotRemesh, MeshQualityError
from pcaps.physics.streaming import nodal_flow
from pcaps.problem import ORIENTED, SUPPORTED, CapsuleProblem
from pcaps.provenance import write_resolved_scene
from pcaps.run_outputs import acoustics_outputs, p1_plots, streaming_outputs
from pcaps.solvers import ConvergenceError
from pcaps.timestepper import Stepper

#: scene keys a resumed run may change (they do not change the state it continues)
RESUMABLE = ("time.end_s", "mesh_motion.remesh", "output.fields", "output.plots",
             "output.every", "time.until_steady", "time.until_state", "time.steady_tolerance",
             "time.steady_window_s", "scene.name", "scene.description")


def check_scene(scene) -> None:
    """Raise SceneError when the runner cannot run ``scene`` as asked (not collective)."""
    from pcaps.scene import SceneError

    physics = frozenset(scene.physics)
    if physics not in SUPPORTED:
        known = ", ".join("[" + ", ".join(sorted(k)) + "]" for k in SUPPORTED)
        raise SceneError([f"scene.physics = {list(scene.physics)} is not a problem pcaps "
                          f"solves: it runs {known} (in any order)"])
    errors = []
    if "acoustics" not in physics and scene["drive.amplitude_m"] != 0.0:
        errors.append(f"drive.amplitude_m must be 0: the physics {list(scene.physics)} has "
                      f"no acoustic field")
    if "streaming" in physics and scene["capsule.kind"] == "none":
        errors.append("scene.physics has 'streaming': the fixed-capsule streaming needs a "
                      "capsule (capsule.kind = \"elastic\" or \"rigid\")")
    if errors:
        raise SceneError(errors)


def scene_warnings(scene) -> list[str]:
    """Return what is allowed in ``scene`` but likely not what the user wants (not collective).

    Today: a wall mesh that does not resolve the acoustic boundary (Stokes) layer
    ``delta_out`` of the cavity walls, where the first-order field's shear and the
    streaming's slip velocity are made -- a wall cell thicker than ``delta_out``, or a
    graded wall layer thinner than it.
    """
    if "acoustics" not in scene.physics:
        return []
    delta = scene.derived["delta_outer_m"]
    thick, cells = scene["mesh.wall_layer_thickness_m"], scene["mesh.wall_layer_cells"]
    out = []
    if thick / cells > 1.001 * delta:
        out.append(f"mesh.wall_layer_thickness_m / mesh.wall_layer_cells = {thick:.3g} m / "
                   f"{cells} = {thick / cells:.3g} m is thicker than the Stokes layer "
                   f"delta_out = {delta:.3g} m: the acoustic boundary layer at the walls is "
                   f"not resolved; use mesh.wall_layer_cells >= {int(np.ceil(thick / delta))}")
    if thick < 0.999 * delta:
        out.append(f"mesh.wall_layer_thickness_m = {thick:.3g} m is thinner than the Stokes "
                   f"layer delta_out = {delta:.3g} m: the layer's decay is left to the bulk "
                   f"cells; use at least {delta:.3g} m (the default is 2 delta_out)")
    return out


def run(scene, outdir, comm=None, *, resume: bool = False, command_line=(),
        monitors: Sequence[Monitor] = ()) -> dict:
    """Run ``scene`` and write its outputs into ``outdir`` (collective on ``comm``).

    Parameters
    ----------
    scene : pcaps.scene.Scene
        The resolved scene.
    outdir : path
        Output folder (created; see :func:`pcaps.io.prepare_outdir` for reuse).
    comm : mpi4py or PETSc communicator, optional
        Default ``COMM_WORLD``; a sub-communicator runs the scene on its ranks only.
    resume : bool
        Continue a time-dependent run from ``outdir/checkpoint``.
    command_line : sequence of str
        Recorded in ``scene.resolved.toml``.
    monitors : sequence of pcaps.monitors.Monitor
        More monitors of a time-dependent run: each called as ``monitor(problem, info,
        run)`` after every accepted step, after the runner's row recorder, field writer
        and stop criteria and before its interrupt poll, checkpointer and progress line
        (:mod:`pcaps.monitors`), so that a stop one asks for (``run.stop(name)``) is
        checkpointed at that step.  A quasi-static run takes no step and calls none.

    Returns
    -------
    dict
        The summary (also written to ``summary.json``).
    """
    check_scene(scene)
    pcomm = build.petsc_comm(comm)
    mcomm = pcomm.tompi4py()
    outdir = Path(outdir)
    t_start = time.perf_counter()
    if "membrane" in scene.physics:
        summary = _time_dependent(scene, outdir, pcomm, resume, monitors)
    else:
        if resume:
            from pcaps.scene import SceneError

            raise SceneError([f"--resume continues time-dependent runs; scene.physics = "
                              f"{list(scene.physics)} is a single quasi-static solve: run "
                              f"it again instead"])
        summary = _quasi_static(scene, outdir, pcomm)
    summary = {"pcaps_version": pcaps.__version__, "scene": scene.name, "ranks": mcomm.size,
               "wall_time_s": time.perf_counter() - t_start, **summary}
    io.write_summary(outdir, mcomm, summary)
    write_resolved_scene(outdir, mcomm, scene, command_line)
    mcomm.Barrier()
    return summary


# -- quasi-static scenes ---------------------------------------------------------------
def _quasi_static(scene, outdir: Path, pcomm) -> dict:
    """Acoustics (and the fixed-capsule streaming) of a scene, solved once."""
    mcomm = pcomm.tompi4py()
    phases: dict[str, float] = {}
    t0 = time.perf_counter()
    mesh, stats = build.scene_mesh(scene, pcomm, path=outdir / "mesh.msh")
    phases["mesh_s"] = time.perf_counter() - t0
    with CapsuleProblem(scene, pcomm, mesh=mesh) as pb:
        ac = pb.acoustics
        t0 = time.perf_counter()
        if "streaming" not in pb.physics:
            pb.solve_acoustics()
            res = None
        else:
            res = pb.solve_streaming(release_acoustics=True)
        phases["acoustics_s"] = ac.timings["assembly_s"] + ac.timings["factorization_s"] \
            + ac.timings["solve_s"]
        phases["streaming_s"] = time.perf_counter() - t0 - phases["acoustics_s"]
        t0 = time.perf_counter()
        summary = {"steps": 0, **acoustics_outputs(scene, outdir, pb, res is None)}
        if res is not None:
            summary.update(streaming_outputs(scene, outdir, pb, res))
        summary["mesh"] = {"cells": stats.ncells, "min_edge_m": stats.min_edge,
                           "max_edge_m": stats.max_edge, "worst_quality": stats.worst_quality}
        summary["solver"] = {"acoustics_ksp": "preonly+lu(mumps)",
                             **{f"acoustics_{k}": v for k, v in ac.timings.items()},
                             "frequency_Hz": ac.omega / (2 * np.pi),
                             "length_scale_m": pb.length}
        if res is not None:
            summary["solver"].update({f"streaming_{k}": v for k, v in pb.stokes.timings.items()})
            summary["solver"]["streaming_preset"] = scene["solver.stokes"]
            phases["output_s"] = time.perf_counter() - t0
            summary["timings"] = {k: mcomm.allreduce(v, op=MPI.MAX) for k, v in phases.items()}
        if res is not None:
            res.fixed.destroy()
            if res.rotation is not None:
                res.rotation.destroy()
    return summary


# -- time-dependent scenes -------------------------------------------------------------
def _resumable(scene, saved_scene: dict) -> list[str]:
    """Return the keys in which ``scene`` differs from a checkpoint's, except :data:`RESUMABLE`."""
    now = _scene_values(scene)
    return [f"{k}: checkpoint {saved_scene.get(k)!r}, scene {v!r}" for k, v in now.items()
            if k not in RESUMABLE and saved_scene.get(k) != v]


def _keep_derived_defaults(scene, saved_scene: dict):
    """Return ``scene`` with the checkpoint's values of the defaults derived in both.

    A derived default follows the values it is derived from: ``time.dt_max_s = end / 20``
    changes with a longer ``time.end_s`` although the user changed nothing but the end.
    A key the scene does not set, whose checkpoint value is its own derivation from the
    checkpoint's scene (so derived there too), keeps the checkpoint's value: the run it
    continues was set up with it.  A value set explicitly (now, or in the run that wrote
    the checkpoint) is compared as given; a changed input of a derivation is reported
    under its own key.
    """
    from pcaps.scene import KEYS

    keep = []
    for k in scene:
        default = KEYS[k].default
        saved = saved_scene.get(k)
        if (k in scene.explicit or k in RESUMABLE or not callable(default)
                or not isinstance(saved, float) or saved == scene[k]):
            continue
        try:
            derived_there = default(saved_scene) == saved
        except (KeyError, TypeError, ValueError, AttributeError):
            derived_there = False          # derived from more than the scene's values
        if derived_there:
            keep.append(f"{k}={saved!r}")
    return scene.with_overrides(keep) if keep else scene


def _time_dependent(scene, outdir: Path, pcomm, resume: bool, extra: Sequence = ()) -> dict:
    """Integrate the membrane of a scene and write the time series (collective).

    The stepper's monitors (:mod:`pcaps.monitors`) record the rows, write the fields,
    decide the stops and checkpoint; ``extra`` monitors run after the stop criteria.
    """
    scene, pb, stepper, run = _start(scene, outdir, pcomm, resume)
    interrupt = Interrupt()
    checkpointer = Checkpointer(outdir, scene, stepper, first=pb.time + 0.1 * run.t_end,
                                every=0.1 * run.t_end)
    chain: list[Monitor] = [RowRecorder(), RejectionLog()]
    if scene["output.fields"]:
        chain.append(FieldWriter(outdir, scene["output.every"]))
    chain.append(SteadyCriterion.from_scene(scene, pb.scales))
    if scene["time.until_state"]:
        chain.append(StateCriterion.from_scene(scene, pb.scales))
    chain += [*extra, InterruptPoll(interrupt), checkpointer, Progress()]
    stepper.callback = Monitors(stepper, run, chain)
    try:
        with interrupt:
            records = stepper.solve(run.t_end)
    except (MeshQualityError, ConvergenceError) as err:
        _stopped(outdir, pb, stepper, run, checkpointer, err)
    run.log("\n")
    checkpointer.write(pb, run)
    io.write_timeseries(outdir, run.comm, run.rows)
    if interrupt.signum is not None:
        _interrupted(outdir, pb, stepper, run, interrupt.signum)
    return _finish(scene, outdir, pb, stepper, run, records, resume)


def _start(scene, outdir: Path, pcomm, resume: bool) -> tuple:
    """Return ``(scene, problem, stepper, run state)`` of a new or resumed run (collective).

    A new run solves a coupled scene's field at t = 0 (:func:`_coupled_start`), records
    the row at t = 0 and writes the fields there; a resumed one continues the checkpoint's
    problem, stepper and rows (the scene with the checkpoint's derived defaults).
    """
    start: dict = {}
    if resume:
        scene, saved, meta = _read_checkpoint(scene, outdir)
        pb = CapsuleProblem.restore(scene, saved, pcomm)
        rows = _rows_from(saved["rows"], meta["row_columns"], meta["row_int_columns"])
        start = meta.get("start", {})
    else:
        pb = CapsuleProblem(scene, pcomm)
        rows = []
    ts_ = pb.scales.time_s
    stepper = Stepper(pb, scene["time.dt_s"] / ts_, scheme=scene["time.scheme"],
                      adaptive=scene["time.adaptive"], tolerance=scene["time.tolerance"],
                      dt_max=scene["time.dt_max_s"] / ts_,
                      nonlinear=scene["solver.nonlinear"], time_unit_s=ts_)
    if resume:
        stepper.restore(saved)
    else:
        if pb.coupled:
            start = _coupled_start(scene, outdir, pb)
        rows.append(step_row(pb, {}, 0.0))
    run = RunState(rows, scene["time.end_s"] / ts_, ts_, pcomm.tompi4py(), start,
                   steady_at=start.get("t_steady_s", float("nan")))
    if scene["output.fields"] and not resume:
        write_fields_step(outdir, pb)
    return scene, pb, stepper, run


def _read_checkpoint(scene, outdir: Path) -> tuple:
    """Return ``(scene, arrays, meta)`` of the checkpoint a resumed run continues.

    The scene keeps the checkpoint's derived defaults (:func:`_keep_derived_defaults`);
    a missing or unreadable checkpoint, or a scene that differs from the checkpoint's in
    more than :data:`RESUMABLE`, raises SceneError (collective: every rank reads).
    """
    from pcaps.scene import SceneError

    try:
        saved, meta = io.read_checkpoint(outdir)
    except (FileNotFoundError, ValueError) as err:
        raise SceneError([f"--resume: {err}"]) from None
    scene = _keep_derived_defaults(scene, meta["scene"])
    diff = _resumable(scene, meta["scene"])
    if diff:
        raise SceneError([f"--resume: the scene differs from the checkpoint "
                          f"{outdir / io.CHECKPOINT} (only {', '.join(RESUMABLE)} may "
                          f"change): " + "; ".join(diff)])
    return scene, saved, meta


def _stopped(outdir: Path, pb: CapsuleProblem, stepper: Stepper, run: RunState,
             checkpointer: Checkpointer, err: Exception) -> NoReturn:
    """Keep what a failed run computed (checkpoint, rows) and raise RunStopped (collective).

    For a step that would degrade a cell, and for solves that keep failing: the message
    says how to continue.
    """
    run.log("\n")
    checkpointer.write(pb, run)
    io.write_timeseries(outdir, run.comm, run.rows)
    if isinstance(err, CannotRemesh):
        what = "a larger domain (the capsule cannot be meshed where it is)"
    elif isinstance(err, MeshQualityError):
        what = "--resume and --set mesh_motion.remesh=true"
    else:
        what = "--resume after changing what the message suggests"
    stepper.destroy()
    pb.destroy()
    raise RunStopped(f"stopped at t = {pb.time * run.time_unit_s:.6g} s: {err}. The state of "
                     f"the last step is in {outdir / io.CHECKPOINT} and the rows so far in "
                     f"{outdir / 'timeseries.csv'}; continue with {what}") from err


def _interrupted(outdir: Path, pb: CapsuleProblem, stepper: Stepper, run: RunState,
                 signum: int) -> NoReturn:
    """Raise RunInterrupted after a signal (the checkpoint and rows are written; collective)."""
    stepper.destroy()
    pb.destroy()
    name = signal.Signals(signum).name
    raise RunInterrupted(
        f"{name} at t = {pb.time * run.time_unit_s:.6g} s (step {pb.steps}): the state of that "
        f"step is in {outdir / io.CHECKPOINT} and the rows so far in "
        f"{outdir / 'timeseries.csv'}; continue with pcaps run SCENE -o {outdir} "
        f"--resume", signum)


def _finish(scene, outdir: Path, pb: CapsuleProblem, stepper: Stepper, run: RunState,
            records: list[dict], resume: bool) -> dict:
    """End a run: the last fields, ``shape.png``, the summary groups (collective)."""
    rows = run.rows
    if scene["output.fields"] and pb.steps % scene["output.every"] != 0:
        write_fields_step(outdir, pb)
    if scene["output.plots"] and run.comm.rank == 0:
        _shape_plot(outdir, rows, pb.shear_rate)
    final = rows[-1]
    steps = np.array([r["dt"] for r in records]) * run.time_unit_s  # this run's steps
    keys = [c for c in OBSERVABLE_COLUMNS if c in final]
    summary = {"steps": pb.steps, "resumed": resume,
               "observables": {key: final[key] for key in keys}}
    run_group = {**_run_group(scene, pb, stepper, rows, steps),
                 **_state_group(_state(scene, rows, pb.scales))}
    if pb.coupled:
        steady_at = run.steady_at
        capsule: dict = {
            "steady": bool(np.isfinite(steady_at)),
            "t_steady_s": steady_at if np.isfinite(steady_at) else None,
            "steady_criterion": {"tolerance": scene["time.steady_tolerance"],
                                 "window_s": scene["time.steady_window_s"]},
            # the start's values (a resumed run's are the checkpoint's): not its steady time,
            # which this run has followed since
            **{k: v for k, v in run.start.items() if k != "t_steady_s"},
            **_coupled_end(scene, outdir, pb, final),
            **{k: v for k, v in run_group.items() if k not in SHEAR_ONLY}}
        capsule.pop("t_steady_s_start", None)
        summary["capsule"] = capsule
    else:
        summary["shear"] = run_group
    stepper.destroy()
    pb.destroy()
    return summary


def _shape_plot(outdir: Path, rows: list[dict], shear_rate: float) -> None:
    """``plots/shape.png``: D and theta against ``k t`` (or t without a shear; rank 0)."""
    t = np.array([r["t_s"] for r in rows])
    k = shear_rate
    plot.plot_time_series(outdir / "plots" / "shape.png", t * k if k else t,
                          [("D", [r["D"] for r in rows]),
                           # the orientation of a (nearly) circular shape means nothing
                           ("theta / pi", [r["theta_rad"] / np.pi if r["D"] >= ORIENTED
                                           else np.nan for r in rows])],
                          "k t" if k else "t (s)")


#: the ``observables`` group: the final values of these time-series columns
OBSERVABLE_COLUMNS = ("t_s", "D", "theta_rad", "omega_tt_rad_s", "area_m2", "perimeter_m",
                      "centroid_x_m", "centroid_y_m", "marker1_x_m", "marker1_y_m",
                      "marker2_x_m", "marker2_y_m", "moment_acoustic_N", "energy_elastic_J",
                      "energy_bending_J", "power_acoustic_W_m", "dissipation_W_m",
                      "p1_max_Pa", "max_abs_J_minus_1")
#: run-group keys that only describe an imposed shear
SHEAR_ONLY = ("capillary_number",)


def _state(scene, rows: list, scales) -> dict:
    """Return the dynamical state of the rows (:meth:`pcaps.monitors.StateCriterion.state`)."""
    return StateCriterion.from_scene(scene, scales).state(rows)


def _membrane_outline(pb: CapsuleProblem, samples: int = 8) -> np.ndarray:
    """Return the membrane as a closed polyline (m), from its P3 elements (collective)."""
    from pcaps.fem.element import LagrangeLine

    elements = pb.state.elements()                        # (ne, 4, 2), in order
    phi = LagrangeLine(3).tabulate(np.linspace(0.0, 1.0, samples, endpoint=False))
    pts = np.einsum("sa,ead->esd", phi, elements).reshape(-1, 2)
    return np.vstack([pts, pts[:1]]) * pb.length


def _coupled_start(scene, outdir: Path, pb: CapsuleProblem) -> dict:
    """Solve the acoustic field at t = 0: wall ``p1``, ``M^a``, figures 6a/7a (collective)."""
    ac = pb.acoustics
    pb.load.update()
    pb.flow_measures = {"moment_acoustic": pb.load.moment()}
    ly = scene.derived["Ly_m"]
    _, p1 = ac.point_values([[0.0, ly / 2]])
    if scene["output.plots"]:
        nodes, fields = ac.nodal_fields()
        p1_plots(scene, outdir, pb.comm.tompi4py(), ac.degree, nodes, fields["p1_rms"],
                  list(scene["capsule.center_m"]))
    out = {"p1_wall_mid_left_Pa": float(abs(p1[0])),
           "p1_max_start_Pa": ac.pressure_max(exclude_wall_strip=True),
           "frequency_Hz": ac.omega / (2 * np.pi),
           "frequency_mode": scene.requested("drive.frequency_Hz") or "resonance",
           "moment_acoustic_start_N": pb.flow_measures["moment_acoustic"]}
    if pb.frequency_search is not None:
        out["frequency_search"] = pb.frequency_search
    return out


def _coupled_end(scene, outdir: Path, pb: CapsuleProblem, final: dict) -> dict:
    """``Delta f^a`` on the final shape (figure 17), its balance, streamlines (collective).

    ``Delta f^a`` and the membrane's balance with it are those of the final shape with the
    field solved on it (:meth:`CapsuleProblem.load_balance`): ``balance_rel`` -> 0 and
    the membrane speed -> 0 at a steady state.
    """
    comm = pb.comm.tompi4py()
    if pb.last_flow is None:
        # the last step remeshed, and its flow went with the old mesh: the flow of the
        # final shape on the new one (for the streamlines and flow_speed_max_m_s)
        pb.solve_flow()
    tr = pb.load_balance()
    theta = final["theta_rad"]
    # the paper's convention: alpha from the long axis, tangent pointing clockwise
    alpha = np.mod(tr["angle_rad"] - theta, 2 * np.pi)
    order = np.argsort(alpha)
    curve = {"alpha_rad": alpha[order], "normal_Pa": tr["normal_Pa"][order],
             "tangential_clockwise_Pa": -tr["tangential_Pa"][order],
             "balance_normal_Pa": tr["balance_normal_Pa"][order],
             "balance_tangential_clockwise_Pa": -tr["balance_tangential_Pa"][order]}
    if scene["output.plots"]:
        st = pb.stokes
        nodes = st.integrator.node_coordinates("v") * pb.length
        v2, _ = nodal_flow(st, st.layout.global_to_local(pb.last_flow))
        centre = [final["centroid_x_m"], final["centroid_y_m"]]
        phi = scene["drive.phase_rad"]
        plot.plot_streamlines(outdir / "plots" / "streaming_speed.png", comm, nodes, v2,
                              centre, 3.0 * scene["capsule.radius_m"], _membrane_outline(pb),
                              f"Mean flow <v2> and shape at t = {final['t_s']:.3g} s, "
                              f"phi = {phi:.3g} rad")
        if comm.rank == 0:
            plot.plot_traction_jump(
                outdir / "plots" / "traction_jump.png",
                {"angle_rad": curve["alpha_rad"], "normal_Pa": curve["normal_Pa"],
                 "tangential_Pa": curve["tangential_clockwise_Pa"],
                 "tangential_label": "tangential (clockwise positive)",
                 "angle_label": "position angle from the long axis alpha / pi"},
                f"Acoustic stress jump on the shape at t = {final['t_s']:.3g} s, "
                f"phi = {phi:.3g} rad")
        comm.Barrier()
    if comm.rank == 0:
        io.write_timeseries(outdir, None, [
            {key: float(values[i]) for key, values in curve.items()}
            for i in range(len(curve["alpha_rad"]))], name="traction_jump.csv")
    comm.Barrier()
    timings = {k: (float(v) if isinstance(v, float) else v) for k, v in pb.timings.items()}
    return {"coupling": scene["time.coupling"],
            "traction_jump_normal_max_Pa": float(np.max(np.abs(curve["normal_Pa"]))),
            "traction_jump_tangential_max_Pa":
                float(np.max(np.abs(curve["tangential_clockwise_Pa"]))),
            "moment_acoustic_held_N": tr["moment_N"],
            "load_balance_rel": tr["balance_rel"],
            "membrane_speed_max_m_s": tr["membrane_speed_max_m_s"],
            "flow_speed_max_m_s": tr["flow_speed_max_m_s"],
            "residual_evaluations": pb.residual_evaluations,
            "timings": timings}


def _run_group(scene, pb: CapsuleProblem, stepper: Stepper, rows: list, steps) -> dict:
    """Return the ``shear`` group: the membrane problem's parameters and its time stepping."""
    k = pb.shear_rate
    sc = pb.scales
    return {"capillary_number": sc.viscosity_Pa_s * k * sc.length_m / sc.modulus_N_m,
            "box_over_a0": scene.derived["Lx_m"] / sc.length_m,
            "viscosity_ratio": pb.fluids.viscosity_ratio,
            "interface_cells": int(len(pb.state.edge_nodes)),
            "dt_s": scene["time.dt_s"], "adaptive": scene["time.adaptive"],
            "tolerance": scene["time.tolerance"], "ts_type": f"pcaps-{scene['time.scheme']}",
            "remeshes": pb.remeshes, "accepted_steps": len(steps),
            "cells": pb.mesh.global_num_cells(),
            "newton_iterations_mean": float(np.mean([r["newton_iterations"] for r in rows[1:]]))
            if len(rows) > 1 else 0.0,
            "interface_nodes": scene["mesh_motion.interface_nodes"],
            "rejected_steps": stepper.rejected, "newton_failures": stepper.solve_failures,
            "min_dt_s": float(steps.min()) if len(steps) else None,
            "max_dt_s": float(steps.max()) if len(steps) else None,
            "area_drift": rows[-1]["area_m2"] / rows[0]["area_m2"] - 1.0,
            "conserve_area": pb.conserve_area,
            # what time.conserve_area put back: the drift the steps would have had
            "area_correction_total": pb.area_correction_total,
            **_energy_balance_summary(rows),
            "mean_step_s": float(np.mean([r["step_s"] for r in rows[1:]])) if len(rows) > 1
            else 0.0}


def _rows_from(values: np.ndarray, columns: list[str], ints: list[str]) -> list[dict]:
    """Return the time-series rows of a checkpoint (floats exact; integer columns as int)."""
    return [{c: (int(v) if c in ints else float(v)) for c, v in zip(columns, row, strict=True)}
            for row in np.asarray(values, float)]


def _energy_balance_summary(rows: list[dict]) -> dict:
    """Largest and last ``energy_balance_rel`` of a coupled run (empty otherwise)."""
    values = np.array([r.get("energy_balance_rel", np.nan) for r in rows], float)
    values = values[np.isfinite(values)]
    if not len(values):
        return {}
    return {"energy_balance_max_rel": float(np.abs(values).max()),
            "energy_balance_end_rel": float(values[-1])}
