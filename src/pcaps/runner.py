"""The one runner: ``pcaps run SCENE`` and ``pcaps.run(scene, outdir)``.

:func:`run` builds the :class:`~pcaps.problem.CapsuleProblem` of a scene -- the
components (:mod:`pcaps.components`) of ``scene.physics``, in any order, and any a script
adds decide what it solves -- runs it and writes the output contract of docs/design.md
section 5 into ``outdir``; the runner names no physics: what a run writes, each
component contributes (a quasi-static solve and its outputs, a time-dependent run's
columns, fields, start values and summary groups):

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
from pcaps import RunInterrupted, RunStopped, io
from pcaps.components import Component, for_scene
from pcaps.components.base import RunContext
from pcaps.mesh import build
from pcaps.monitors import (
    Checkpointer,
    FieldWriter,
    Interrupt,
    InterruptPoll,
    Monitor,
    Monitors,
    RejectionLog,
    RowRecorder,
    RunState,
    StateCriterion,
    SteadyCriterion,
    step_row,
    write_fields_step,
)
from pcaps.monitors import scene_values as _scene_values
from pcaps.physics.meshmotion import CannotRemesh, MeshQualityError
from pcaps.problem import CapsuleProblem
from pcaps.progress import Progress
from pcaps.provenance import write_resolved_scene
from pcaps.results import Run
from pcaps.scene import WARM_START_FIXED
from pcaps.solvers import ConvergenceError
from pcaps.timestepper import Stepper

#: scene keys a resumed run may change (they do not change the state it continues)
RESUMABLE = ("time.end_s", "mesh_motion.remesh", "output.fields", "output.plots",
             "output.every", "time.until_steady", "time.until_state", "time.steady_tolerance",
             "time.steady_window_s", "scene.name", "scene.description")


def check_scene(scene, components: Sequence[Component] = ()) -> list[Component]:
    """Return the components of ``scene`` (and ``components``), or raise SceneError.

    SceneError when the runner cannot run the scene as asked: a component whose needs
    are not met (:func:`pcaps.components.for_scene`), a drive without an acoustic field.
    Not collective.
    """
    from pcaps.scene import SceneError

    parts = for_scene(scene, components)
    if scene["drive.amplitude_m"] != 0.0 and not any("acoustic field" in c.provides
                                                     for c in parts):
        raise SceneError([f"drive.amplitude_m must be 0: the physics {list(scene.physics)} "
                          f"has no acoustic field"])
    return parts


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
        monitors: Sequence[Monitor] = (), components: Sequence[Component] = (),
        start_from=None) -> Run:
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
    start_from : path, optional
        Start a new time-dependent run (t = 0) from the final state of another run: its
        folder's checkpoint, of a scene with the same mesh, domain, capsule, membrane
        law and mesh motion (the moduli, viscosities, drive and time keys may differ;
        :func:`warm_start`).
    command_line : sequence of str
        Recorded in ``scene.resolved.toml``.
    monitors : sequence of pcaps.monitors.Monitor
        More monitors of a time-dependent run: each called as ``monitor(problem, info,
        run)`` after every accepted step, after the runner's row recorder, field writer
        and stop criteria and before its interrupt poll, checkpointer and progress line
        (:mod:`pcaps.monitors`), so that a stop one asks for (``run.stop(name)``) is
        checkpointed at that step.  A quasi-static run takes no step and calls none.
    components : sequence of pcaps.components.Component
        More components of the problem (:class:`~pcaps.problem.CapsuleProblem`): their
        columns, fields, checkpoint entries and summary groups join the run's.  A run
        resumed from their checkpoint needs the same ones.

    Returns
    -------
    pcaps.results.Run
        The summary (also written to ``summary.json``): a dict, whose groups are also
        attributes, with the folder's other outputs (``timeseries()``, ``fields()``,
        ``scene``, ``plots``; :mod:`pcaps.results`).
    """
    parts = check_scene(scene, components)
    pcomm = build.petsc_comm(comm)
    mcomm = pcomm.tompi4py()
    outdir = Path(outdir)
    t_start = time.perf_counter()
    if any(c.owns_state for c in parts):
        summary = _time_dependent(scene, outdir, pcomm, resume, monitors, components,
                                  start_from)
    else:
        if resume or start_from is not None:
            from pcaps.scene import SceneError

            raise SceneError([f"--resume and --start-from continue time-dependent runs; "
                              f"scene.physics = "
                              f"{list(scene.physics)} is a single quasi-static solve: run "
                              f"it again instead"])
        summary = _quasi_static(scene, outdir, pcomm, components)
    summary = {"pcaps_version": pcaps.__version__, "scene": scene.name, "ranks": mcomm.size,
               "wall_time_s": time.perf_counter() - t_start, **summary}
    io.write_summary(outdir, mcomm, summary)
    write_resolved_scene(outdir, mcomm, scene, command_line)
    mcomm.Barrier()
    return Run(outdir, summary)


# -- quasi-static scenes ---------------------------------------------------------------
def _quasi_static(scene, outdir: Path, pcomm, components: Sequence[Component]) -> dict:
    """Solve a scene once: each component's share, outputs and groups (collective)."""
    mcomm = pcomm.tompi4py()
    ctx = RunContext(scene, outdir, mcomm)
    t0 = time.perf_counter()
    mesh, stats = build.scene_mesh(scene, pcomm, path=outdir / "mesh.msh")
    ctx.phases["mesh_s"] = time.perf_counter() - t0
    summary: dict = {"steps": 0}
    with CapsuleProblem(scene, pcomm, mesh=mesh, components=components) as pb:
        t0 = time.perf_counter()
        for component in pb.components:
            for group, values in component.solve_once(pb, ctx).items():
                summary.setdefault(group, {}).update(values)
        ctx.phases["solve_and_output_s"] = time.perf_counter() - t0
    summary["mesh"] = {"cells": stats.ncells, "min_edge_m": stats.min_edge,
                       "max_edge_m": stats.max_edge, "worst_quality": stats.worst_quality}
    summary["timings"] = {k: mcomm.allreduce(v, op=MPI.MAX) for k, v in ctx.phases.items()}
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


def _time_dependent(scene, outdir: Path, pcomm, resume: bool, extra: Sequence = (),
                    components: Sequence[Component] = (), start_from=None) -> dict:
    """Integrate the membrane of a scene and write the time series (collective).

    The stepper's monitors (:mod:`pcaps.monitors`) record the rows, write the fields,
    decide the stops and checkpoint; ``extra`` monitors run after the stop criteria.
    """
    scene, pb, stepper, run = _start(scene, outdir, pcomm, resume, components, start_from)
    interrupt = Interrupt()
    checkpointer = Checkpointer(outdir, scene, stepper, first=pb.time + 0.1 * run.t_end,
                                every=0.1 * run.t_end)
    chain: list[Monitor] = [RowRecorder(), RejectionLog()]
    if scene["output.fields"]:
        chain.append(FieldWriter(outdir, scene["output.every"]))
    steady = SteadyCriterion.from_scene(scene, pb.scales)
    chain.append(steady)
    if scene["time.until_state"]:
        chain.append(StateCriterion.from_scene(scene, pb.scales))
    run.progress = Progress(steady, bool(scene["time.until_state"]))
    chain += [*extra, InterruptPoll(interrupt), checkpointer, run.progress]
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


def _start(scene, outdir: Path, pcomm, resume: bool, components: Sequence[Component],
           start_from=None) -> tuple:
    """Return ``(scene, problem, stepper, run state)`` of a new or resumed run (collective).

    A new run asks the components for their start values
    (:meth:`pcaps.components.Component.start`: a coupled scene's field at t = 0),
    records the row at t = 0 and writes the fields there; a resumed one continues the
    checkpoint's problem, stepper and rows (the scene with the checkpoint's derived
    defaults); a warm start (``start_from``) is a new run from another run's final state.
    """
    start: dict = {}
    if resume:
        scene, saved, meta = _read_checkpoint(scene, outdir)
        pb = CapsuleProblem.restore(scene, saved, pcomm, components=components)
        rows = _rows_from(saved["rows"], meta["row_columns"], meta["row_int_columns"])
        start = meta.get("start", {})
    elif start_from is not None:
        pb = warm_start(scene, Path(start_from), pcomm, components)
        rows = []
    else:
        pb = CapsuleProblem(scene, pcomm, components=components)
        rows = []
    ts_ = pb.scales.time_s
    stepper = Stepper(pb, scene["time.dt_s"] / ts_, scheme=scene["time.scheme"],
                      adaptive=scene["time.adaptive"], tolerance=scene["time.tolerance"],
                      dt_max=scene["time.dt_max_s"] / ts_,
                      nonlinear=scene["solver.nonlinear"], time_unit_s=ts_)
    if resume:
        stepper.restore(saved)
    else:
        ctx = RunContext(scene, outdir, pcomm.tompi4py())
        for component in pb.components:
            start.update(component.start(pb, ctx))
        rows.append(step_row(pb, {}, 0.0))
    run = RunState(rows, scene["time.end_s"] / ts_, ts_, pcomm.tompi4py(), start,
                   steady_at=start.get("t_steady_s", float("nan")))
    if scene["output.fields"] and not resume:
        write_fields_step(outdir, pb)
    if start_from is not None and not resume:
        run.start["warm_start_from"] = str(start_from)
    return scene, pb, stepper, run


def check_start_from(scene, folder: Path) -> dict:
    """Return the checkpoint a warm start of ``scene`` takes from ``folder``.

    SceneError when there is none or the scenes differ in :data:`WARM_START_FIXED`
    (not collective: every rank reads the file).
    """
    from pcaps.scene import SceneError

    try:
        saved, meta = io.read_checkpoint(folder)
    except (FileNotFoundError, ValueError) as err:
        raise SceneError([f"--start-from: {err}"]) from None
    now = _scene_values(scene)
    differ = [f"{k}: {meta['scene'].get(k)!r} there, {v!r} here" for k, v in now.items()
              if k.startswith(WARM_START_FIXED) and meta["scene"].get(k) != v]
    if differ:
        raise SceneError([f"--start-from {folder}: the scene must keep the mesh, the domain, "
                          f"the capsule and the mesh motion of that run: " + "; ".join(differ)])
    return saved


def warm_start(scene, folder: Path, pcomm, components: Sequence[Component] = ()
               ) -> CapsuleProblem:
    """Return a problem at t = 0 in the final state of the run in ``folder`` (collective).

    The membrane's nodes, their material labels and fields and the mesh come from
    ``folder/checkpoint``; the scene is the new one (other moduli, viscosities, drive or
    time keys), the time, step count and the step operator's membrane tangent start
    afresh (the tangent depends on the moduli), and so does the stepper's history: the
    first step is a start-up step.  SceneError when the two scenes differ in
    :data:`WARM_START_FIXED` or the folder has no checkpoint.
    """
    saved = check_start_from(scene, folder)
    pb = CapsuleProblem.restore(scene, saved, pcomm, components=components)
    pb.time, pb.steps = 0.0, 0
    pb.step.tangent, pb.step.tangent_age = None, 0
    return pb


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
    """End a run: the last fields, every component's summary groups (collective)."""
    if scene["output.fields"] and pb.steps % scene["output.every"] != 0:
        write_fields_step(outdir, pb)
    summary = {"steps": pb.steps, "resumed": resume}
    ctx = RunContext(scene, outdir, run.comm, stepper=stepper, run=run, records=records)
    for component in pb.components:
        component.finish(pb, ctx, summary)
    stepper.destroy()
    pb.destroy()
    return summary


def _rows_from(values: np.ndarray, columns: list[str], ints: list[str]) -> list[dict]:
    """Return the time-series rows of a checkpoint (floats exact; integer columns as int)."""
    return [{c: (int(v) if c in ints else float(v)) for c, v in zip(columns, row, strict=True)}
            for row in np.asarray(values, float)]
