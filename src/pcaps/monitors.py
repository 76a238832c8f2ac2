"""Monitors of a time-dependent run: what happens after each accepted step.

As a PETSc ``TS`` carries a list of monitors (``TSMonitorSet``), a run of
:func:`pcaps.runner.run` carries a list of small objects, each called as
``monitor(problem, info, run)`` after every accepted step of its
:class:`~pcaps.timestepper.Stepper`, in the order of the list: ``problem`` the
:class:`~pcaps.problem.CapsuleProblem` at the end of the step, ``info`` the stepper's
record of the step (``dt``, ``step_s``, ``rejections``, ``newton_iterations``, ...; scaled
units) and ``run`` the :class:`RunState` they all share (the time-series rows, the time
the run became steady, the stop request).  :class:`Monitors` composes them into the one
callable :attr:`Stepper.callback <pcaps.timestepper.Stepper>` takes; a stop that a
monitor asks for (:meth:`RunState.stop`) ends the integration after the step.

The runner's chain, in this order (:func:`pcaps.runner.run`; the stop decisions before
the checkpoint, so that a run that stops has its last step checkpointed):

1. :class:`RowRecorder` -- the step's ``timeseries.csv`` row (:func:`step_row`) and, in
   a coupled run, its power balance ``energy_balance_rel``;
2. :class:`RejectionLog` -- the step's rejected tries, on stderr;
3. :class:`FieldWriter` -- the flow every ``output.every`` steps (``output.fields``);
4. :class:`SteadyCriterion` -- the time the run became steady; a stop with
   ``time.until_steady``;
5. :class:`StateCriterion` -- with ``time.until_state``: a stop once the dynamical state
   is decided;
6. the caller's own monitors (``pcaps.runner.run(..., monitors=[...])``);
7. :class:`InterruptPoll` -- SIGINT / SIGTERM on any rank (:class:`Interrupt`): a stop;
8. :class:`Checkpointer` -- ``checkpoint/state.npz`` every tenth of the run and at a stop;
9. :class:`pcaps.progress.Progress` -- the progress bar (on a terminal only).

A monitor is collective when what it does is (the row, the fields, the interrupt poll,
the checkpoint): every rank calls the chain after the same steps.
"""

from __future__ import annotations

import hashlib
import json
import signal
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from mpi4py import MPI

import pcaps
from pcaps import io
from pcaps.io.curve import write_curve
from pcaps.progress import LOG
from pcaps.stages import stage


@dataclass
class RunState:
    """What the monitors of one run share (not collective).

    Attributes
    ----------
    rows : list of dict
        The ``timeseries.csv`` rows so far, SI units (a resumed run's start with the
        checkpoint's).
    t_end : float
        The end time of the run (scaled units).
    time_unit_s : float
        The time scale: seconds per scaled time unit.
    comm : mpi4py communicator
        The run's ranks (rank 0 writes the log).
    start : dict
        The start's summary keys (a coupled run's field at t = 0), kept in checkpoints.
    steady_at : float
        The time (s) since which the run is steady; NaN while it is not.
    stopped_by : str or None
        The first monitor that asked the run to stop after this step.
    progress : pcaps.progress.Progress or None
        The progress bar, ended before a message is logged.
    """

    rows: list[dict]
    t_end: float
    time_unit_s: float
    comm: Any = None
    start: dict = field(default_factory=dict)
    steady_at: float = float("nan")
    stopped_by: str | None = None
    progress: Any = None

    @property
    def stopped(self) -> bool:
        """Whether a monitor asked the run to stop after the current step."""
        return self.stopped_by is not None

    def stop(self, by: str) -> None:
        """End the run after the current step (``by`` names who asked; the first is kept)."""
        if self.stopped_by is None:
            self.stopped_by = by

    def log(self, text: str) -> None:
        """Log ``text`` (INFO, logger ``pcaps``) on rank 0, below the progress bar.

        An empty text only ends the bar's line.  Not collective.
        """
        if self.comm is None or self.comm.rank == 0:
            if self.progress is not None:
                self.progress.end()
            if text.strip():
                LOG.info(text.strip())


class Monitor(Protocol):
    """A monitor: called after each accepted step (see the module docstring)."""

    def __call__(self, problem: Any, info: dict, run: RunState) -> None:
        """Act on the step that ended at ``problem.time`` (``info``: the stepper's record)."""


class Monitors:
    """The monitors of a run composed into the stepper's one callback.

    Parameters
    ----------
    stepper : pcaps.timestepper.Stepper
        Stopped (:meth:`~pcaps.timestepper.Stepper.stop`) when a monitor asks for it.
    run : RunState
        Shared by the monitors.
    monitors : sequence of Monitor
        Called in this order after each accepted step.
    """

    def __init__(self, stepper: Any, run: RunState, monitors: Sequence[Monitor]) -> None:
        self.stepper = stepper
        self.run = run
        self.monitors = list(monitors)

    def __call__(self, problem: Any, info: dict) -> None:
        """Call the monitors in order; stop the stepper if one asked (collective)."""
        for monitor in self.monitors:
            monitor(problem, info, self.run)
        if self.run.stopped:
            self.stepper.stop()


# -- the monitors ----------------------------------------------------------------------
class RowRecorder:
    """Append the step's row to ``run.rows`` (:func:`step_row`; collective)."""

    def __call__(self, problem: Any, info: dict, run: RunState) -> None:
        """Append the step's row (collective)."""
        run.rows.append(step_row(problem, info, info["step_s"], run.rows))


class RejectionLog:
    """Write the rejected tries of the step to stderr (rank 0)."""

    def __call__(self, problem: Any, info: dict, run: RunState) -> None:
        """Log the step's rejected tries (rank 0)."""
        for note in info["rejections"]:
            t = (problem.time - info["dt"]) * run.time_unit_s
            run.log(f"\n  step rejected at t = {t:.6g} s: {note}\n")


class FieldWriter:
    """Append the fields to the series every ``every`` steps (collective)."""

    def __init__(self, outdir: Path, every: int) -> None:
        self.outdir = Path(outdir)
        self.every = int(every)

    def __call__(self, problem: Any, info: dict, run: RunState) -> None:
        """Write the fields of every ``every``-th step (collective)."""
        if problem.steps % self.every == 0:
            write_fields_step(self.outdir, problem)


class SteadyCriterion:
    """Track since when the rows are steady (:func:`is_steady`); stop there if asked.

    Sets ``run.steady_at`` to the time of the first steady row of the current steady
    stretch (NaN when the last row is not steady); with ``stop`` the run ends there.
    """

    def __init__(self, window_s: float, tolerance: float, omega_floor: float,
                 stop: bool) -> None:
        self.window_s, self.tolerance = window_s, tolerance
        self.omega_floor, self.stop = omega_floor, stop

    @classmethod
    def from_scene(cls, scene: Any, scales: Any) -> SteadyCriterion:
        """Return the ``time.until_steady`` criterion of ``scene`` (``scales``: its Scales)."""
        return cls(scene["time.steady_window_s"], scene["time.steady_tolerance"],
                   1e-5 / scales.time_s, bool(scene["time.until_steady"]))

    def __call__(self, problem: Any, info: dict, run: RunState) -> None:
        """Update ``run.steady_at``; stop a steady run if asked."""
        if is_steady(run.rows, self.window_s, self.tolerance, self.omega_floor):
            if not np.isfinite(run.steady_at):
                run.steady_at = run.rows[-1]["t_s"]
            if self.stop:
                run.stop("steady")
        else:
            run.steady_at = float("nan")


class StateCriterion:
    """Stop once the dynamical state of the rows is decided (``time.until_state``)."""

    def __init__(self, window_s: float, tolerance: float, omega_floor: float,
                 circular: bool) -> None:
        self.window_s, self.tolerance = window_s, tolerance
        self.omega_floor, self.circular = omega_floor, circular

    @classmethod
    def from_scene(cls, scene: Any, scales: Any) -> StateCriterion:
        """Return the ``time.until_state`` criterion of ``scene`` (``scales``: its Scales)."""
        return cls(scene["time.steady_window_s"], scene["time.steady_tolerance"],
                   1e-5 / scales.time_s, scene["capsule.aspect_ratio"] >= 1.0)

    def state(self, rows: list[dict]) -> dict:
        """Return the dynamical state of ``rows`` (:func:`rows_state`)."""
        return rows_state(rows, window=self.window_s, tolerance=self.tolerance,
                          omega_floor=self.omega_floor, circular=self.circular)

    def __call__(self, problem: Any, info: dict, run: RunState) -> None:
        """Stop once the state of ``run.rows`` is decided."""
        if self.state(run.rows)["state"] != "undecided":
            run.stop("state")


class InterruptPoll:
    """Stop when any rank got SIGINT or SIGTERM (:meth:`Interrupt.received`; collective)."""

    def __init__(self, interrupt: Interrupt) -> None:
        self.interrupt = interrupt

    def __call__(self, problem: Any, info: dict, run: RunState) -> None:
        """Stop when any rank got a signal (collective)."""
        if self.interrupt.received(run.comm):
            run.stop("interrupt")


class Checkpointer:
    """Write ``checkpoint/state.npz`` at the marks ``first, first + every, ...`` and at a stop.

    A step that ends at or past the next mark (to ``1e-12`` of ``run.t_end``), or after
    which the run stops, is checkpointed and the mark moves on by ``every``.
    :meth:`write` is also what the runner calls at the end and on a failure (collective).

    Parameters
    ----------
    outdir : path
        The run's folder.
    scene : pcaps.scene.Scene
        The run's scene (its values and their hash go into the checkpoint).
    stepper : pcaps.timestepper.Stepper
        Its :meth:`~pcaps.timestepper.Stepper.checkpoint` goes into the checkpoint.
    first, every : float
        The first mark and the spacing (scaled time).
    """

    def __init__(self, outdir: Path, scene: Any, stepper: Any, first: float,
                 every: float) -> None:
        self.outdir, self.scene, self.stepper = Path(outdir), scene, stepper
        self.next, self.every = first, every

    def __call__(self, problem: Any, info: dict, run: RunState) -> None:
        """Checkpoint at a mark or a stop (collective)."""
        if problem.time >= self.next - 1e-12 * run.t_end or run.stopped:
            self.write(problem, run)
            self.next += self.every

    def write(self, problem: Any, run: RunState) -> None:
        """Write the checkpoint of ``problem`` and the rows now (collective)."""
        rows = run.rows
        # the union of the columns (a run resumed from an older pcaps's checkpoint has new
        # columns only in its later rows; the earlier ones hold NaN there)
        columns = list(dict.fromkeys(c for r in rows for c in r))
        with stage("output"):
            arrays = {**problem.checkpoint(), **self.stepper.checkpoint(),
                      "rows": np.array([[r.get(c, np.nan) for c in columns] for r in rows],
                                       float)}
            io.write_checkpoint(self.outdir, run.comm, arrays, {
                "scene": scene_values(self.scene), "row_columns": columns,
                "row_int_columns": [c for c in columns if isinstance(rows[-1].get(c), int)],
                "start": {**run.start, "t_steady_s": run.steady_at},
                "scene_sha256": scene_hash(self.scene), "pcaps_version": pcaps.__version__})
        problem.refresh_solvers()       # as a run continued from here starts: exact restart


class Interrupt:
    """SIGINT and SIGTERM during a run: end it after the current step, with a checkpoint.

    Within ``with interrupt:`` the first SIGINT or SIGTERM is recorded (``signum``) and the
    default handlers come back, so that a second signal ends the process at once.
    :meth:`received` (collective) tells every rank whether any rank got one, so all ranks
    stop after the same step.  Outside the main thread no handler is installed.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict = {}

    def _handle(self, signum, frame) -> None:
        self.signum = signum
        self._restore()

    def _restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def __enter__(self) -> Interrupt:
        if threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._handle) for sig in self.SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        self._restore()

    def received(self, comm) -> bool:
        """Whether any rank of ``comm`` got a signal; then all agree on it (collective)."""
        got = comm.allreduce(self.signum or 0, op=MPI.MAX)
        if got and self.signum is None:
            self.signum = got
            self._restore()
        return bool(got)


# -- what the monitors compute ---------------------------------------------------------
def is_steady(rows: list[dict], window_s: float, tolerance: float,
              omega_floor: float) -> bool:
    """Apply the ``time.until_steady`` test (:func:`pcaps.observables.steady`) to the rows.

    Not collective.  Fewer than three rows are never steady; the test sees the rows of
    the last ``1.5 window_s``.
    """
    return steady_ratio(rows, window_s, tolerance, omega_floor) <= 1.0


def steady_ratio(rows: list[dict], window_s: float, tolerance: float,
                 omega_floor: float) -> float:
    """Return :func:`pcaps.observables.steady_ratio` of the rows (steady when <= 1)."""
    from pcaps import observables

    if len(rows) < 3:
        return float("inf")
    t_last = rows[-1]["t_s"]
    recent = [r for r in rows if r["t_s"] >= t_last - 1.5 * window_s]
    return observables.steady_ratio([r["t_s"] for r in recent], [r["D"] for r in recent],
                                    [r["theta_rad"] for r in recent],
                                    [r["omega_tt_rad_s"] for r in recent], window_s,
                                    tolerance, omega_floor)


def rows_state(rows: list[dict], *, window: float, tolerance: float, omega_floor: float,
               circular: bool) -> dict:
    """Return the dynamical state of the rows (:func:`pcaps.observables.dynamical_state`).

    Not collective.
    """
    from pcaps import observables

    def column(*names):
        return np.array([[r[n] for n in names] for r in rows], float)

    return observables.dynamical_state(
        column("t_s")[:, 0], column("D")[:, 0], column("theta_rad")[:, 0],
        column("centroid_x_m", "centroid_y_m"), column("marker1_x_m", "marker1_y_m"),
        circular=circular, window=window, tolerance=tolerance,
        omega=column("omega_tt_rad_s")[:, 0], omega_floor=omega_floor)


def state_group(state: dict) -> dict:
    """Return the summary keys of a dynamical state, in SI units (not collective)."""
    return {"state": state["state"], "state_decided_at_s": state["decided_at"],
            "state_period_s": state["period"],
            "theta_amplitude_rad": state["theta_amplitude_rad"],
            "marker_circulation_rad_s": state["marker_circulation_rate"]}


def energy_balance(rows: list[dict]) -> float:
    """``(P_a - Phi - dE/dt) / P_a`` at the last of three rows (eq. of the power balance).

    Not collective.
    """
    from pcaps import observables

    col = {c: np.array([r[c] for r in rows]) for c in
           ("t_s", "energy_elastic_J", "energy_bending_J")}
    return observables.energy_balance(col["t_s"], col["energy_elastic_J"]
                                      + col["energy_bending_J"],
                                      rows[-1]["power_acoustic_W_m"],
                                      rows[-1]["dissipation_W_m"])


def step_row(pb: Any, info: dict, step_s: float, previous: Sequence[dict] = ()) -> dict:
    """One ``timeseries.csv`` row in SI units (per unit length in 2-D) (collective).

    ``t_s``, every component's columns (:meth:`pcaps.components.Component.row`, in attach
    order) and the step's own: Newton and linear iterations, remeshing, mesh quality,
    step, local error, wall time.  ``previous``: the rows before (for the columns that
    look back, such as the power balance).
    """
    ob = pb.observables()
    row: dict = {"t_s": ob["t"] * pb.scales.time_s}
    for component in pb.components:
        component.row(pb, ob, info, row, previous)
    row.update({
        "newton_iterations": info.get("newton_iterations", 0),
        "linear_iterations": info.get("linear_iterations", 0),
        "remeshed": int(info.get("remeshed", 0)),
        "min_scaled_jacobian": info.get("min_scaled_jacobian", 1.0),
        "dt_s": info.get("dt", 0.0) * pb.scales.time_s,
        "local_error": info.get("local_error", 0.0),
        "step_s": step_s})
    return row


def write_fields_step(outdir: Path, pb: Any) -> None:
    """Append every component's fields at the current time to the series (collective).

    The series' space is the first component's that defines one
    (:meth:`pcaps.components.Component.field_space`: the membrane's flow); a
    component's curve (:meth:`pcaps.components.Component.curve`: the membrane) is
    written as its own grid at the same time.
    """
    with stage("output"):
        degree, nodes = next(space for c in pb.components
                             if (space := c.field_space(pb)) is not None)
        fields: dict = {}
        for component in pb.components:
            fields.update(component.fields(pb))
        t = pb.time * pb.scales.time_s
        io.write_fields(outdir, pb.comm.tompi4py(), degree, nodes, fields,
                        cell_region=pb.mesh.cell_region, time=t)
        for component in pb.components:
            if (curve := component.curve(pb)) is not None:
                name, points, segments, values, units = curve
                write_curve(outdir, pb.comm.tompi4py(), points, segments, values, units,
                            basename=name, time=t)


def scene_values(scene: Any) -> dict:
    """Return the resolved values of ``scene`` by key (recorded in checkpoints)."""
    return {k: scene[k] for k in scene}


def scene_hash(scene: Any) -> str:
    """SHA-256 of the scene's resolved values (recorded in checkpoints)."""
    text = json.dumps(scene_values(scene), sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()
