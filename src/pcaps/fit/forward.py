"""The forward runs of ``pcaps fit``: ordinary ``pcaps run`` processes, N at a time, cached.

A forward run is ``pcaps run SCENE`` with the fit's ``--set`` values, one row's
settings and a point of the free parameters, in its own folder ``OUT/runs/NNNN``, as a
separate serial process (one per core, :class:`pcaps.sweep_process.Job`, as the cases of
a sweep).  A steady row runs until steady (``time.until_steady = true``; a run that has
not settled by ``time.end_s`` is a failed run) and, unless the scene or ``--set`` says
otherwise, with ALE interface nodes (``mesh_motion.interface_nodes = "ale"``): with
material (Lagrangian) nodes the membrane's nodes travel round it with the
tank-treading, so the discrete state is never steady -- on the coarse mesh of
``scenes/demo.toml`` at 5 pi/64 omega_tt still drifts by 1.2 % between 0.15 and 0.6 s
after D and theta have settled, against 0.07 % with ALE nodes -- and the value read at
the steady stop would depend on when the stop came, which finite differences see as
noise.  The mesh of every run is that of its row at the scene's values: the mesh keys
derived from the physics (``mesh.interface_layer_m`` is the inner Stokes layer
``sqrt(2 mu_in / (rho omega))``, ``domain.wall_layer_m`` and
``mesh.wall_layer_thickness_m`` the outer one) are pinned to those values
(:func:`pinned_mesh`), since a mesh that moved with a free viscosity would make the
model jump: on the demo mesh two runs whose inner viscosities differ by 2e-5 (relative)
meshed differently and gave omega_tt 0.8 % apart, more than a 5 % viscosity step
changes it.  For the same reason a steady row's steady test is ten times tighter than the
scene default (``time.steady_tolerance = 1e-4``, unless the scene sets it): at 5 pi/64
and u0 = 0.7e-11 m on the demo mesh the default 1e-3 stopped a run at 0.161 s with
omega_tt 0.8 % short of its settled value -- the effect of a 5 % change of the inner
viscosity -- while 1e-4 costs 24 steps instead of 21.  A series row runs to its last
observation time, on the scene's nodes.  Fields
and plots are off (``--set output.fields=false output.plots=false``): a fit reads only
``summary.json`` and ``timeseries.csv``.

A steady run starts from the final state of the nearest finished run of its row
(``pcaps run --start-from``; nearest in the log-parameters, ties to the lower folder),
taken from the runs of the fit's earlier batches only, so that which run a run starts
from does not depend on which of a batch's runs finished first: on the demo mesh at
5 pi/64 a run at a 1.7 % larger shear modulus started from the nominal run's state took
11 steps and 16.7 s instead of 28 steps and 41.8 s, and its D, theta and omega_tt
agreed with the cold run's to 3.4e-6, 4e-7 and 8e-6 relative -- under 0.1 % of what the
step changed.  ``warm=False`` starts every run from rest.

Every run is recorded in ``OUT/runs.json`` under a key made of its settings and
parameter values (``repr`` of the floats, so that a point is found again bit for bit);
the same fit again reads the finished runs from there instead of repeating them (the
resume of an interrupted fit), and a run stopped with a checkpoint continues with
``--resume``.  Not collective.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcaps.fit.observations import Row
from pcaps.io.run_files import read_timeseries
from pcaps.sweep import _ENVIRONMENT
from pcaps.sweep_process import Job, outcome

RUNS_JSON = "runs.json"
#: the forward runs write no fields and no plots
QUIET_SETS = ("output.fields=false", "output.plots=false")
#: a steady row's interface nodes and steady test where the scene leaves them unsaid
#: (module notes)
STEADY_NODES = "mesh_motion.interface_nodes=ale"
STEADY_TOLERANCE = "time.steady_tolerance=1e-4"


@dataclass
class Request:
    """One forward run: a row of the observations at a point of the parameters."""

    row: Row
    values: dict[str, float]

    @property
    def overrides(self) -> list[str]:
        """The row's settings and the parameter values as ``--set`` texts."""
        return [*self.row.overrides, *(f"{k}={v!r}" for k, v in self.values.items())]

    @property
    def index(self) -> str:
        """Return what a :class:`~pcaps.sweep_process.Job`'s messages call the run."""
        return f"row {self.row.index}"

    def key(self) -> str:
        """Return the run's identity (its row and the exact parameter values)."""
        text = json.dumps([self.row.index, self.overrides])
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass
class Outcome:
    """What a forward run gave: the predicted values (per observable) or its failure."""

    predicted: dict[str, list[float]] | None
    settling: dict[str, float]
    folder: str
    wall_s: float
    error: str = ""


def _steady_values(folder: Path, row: Row) -> tuple[dict, dict, str]:
    summary = json.loads((folder / "summary.json").read_text())
    capsule = summary.get("capsule") or summary.get("shear") or {}
    if not capsule.get("steady"):
        return {}, {}, (f"not steady by time.end_s (state {capsule.get('state')!r} at "
                        f"t = {summary.get('observables', {}).get('t_s')} s): raise "
                        f"time.end_s (with --set)")
    obs = summary["observables"]
    series = read_timeseries(folder / "timeseries.csv")
    window = capsule.get("steady_criterion", {}).get("window_s", 0.0)
    settling = {}
    for name in row.observed:
        t, y = series["t_s"], series[name]
        past = np.interp(t[-1] - window, t, y) if len(t) > 1 else y[-1]
        settling[name] = float(abs(y[-1] - past))
    return {n: [float(obs[n])] for n in row.observed}, settling, ""


def _series_values(folder: Path, row: Row) -> tuple[dict, dict, str]:
    from scipy.interpolate import PchipInterpolator

    series = read_timeseries(folder / "timeseries.csv")
    t = series["t_s"]
    assert row.times is not None
    if t[-1] < row.times[-1] * (1 - 1e-9):
        return {}, {}, f"the run ended at t = {t[-1]:g} s before the last observation"
    out = {}
    for name in row.observed:
        y = series[name]
        ok = np.isfinite(y)
        if name == "theta_rad":                    # continuous through the wrap at pi
            y = np.unwrap(y[ok], period=math.pi)
        else:
            y = y[ok]
        out[name] = [float(v) for v in PchipInterpolator(t[ok], y)(row.times)]
    return out, {n: 0.0 for n in row.observed}, ""


class ForwardRuns:
    """The forward runs of a fit folder (module notes); not collective.

    Parameters
    ----------
    scene_path : Path
        The scene file.
    sets : list of str
        The fit's ``--set`` values (every run).
    outdir : Path
        The fit folder: ``runs/`` and ``runs.json`` in it.
    jobs : int
        Runs at a time.
    case_timeout : float, optional
        Seconds a run may take (then it is stopped and counts as failed).
    log : callable
        Called with a line of progress.
    env : dict, optional
        More environment variables of the runs (e.g. ``PCAPS_FAULT`` in the tests).
    warm : bool
        Start a steady run from the nearest finished run of its row (module notes).
    """

    def __init__(self, scene_path: Path, sets: list[str], outdir: Path, jobs: int = 1,
                 case_timeout: float | None = None, log=lambda text: None,
                 env: dict | None = None, warm: bool = True):
        self.scene_path, self.sets, self.outdir = Path(scene_path), list(sets), Path(outdir)
        self.jobs, self.case_timeout, self.log = jobs, case_timeout, log
        self.env = {**_ENVIRONMENT, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                    **(env or {})}
        path = self.outdir / RUNS_JSON
        self.records: dict[str, dict] = json.loads(path.read_text()) if path.is_file() else {}
        self.launched: set[str] = set()     # the folders of the runs started
        self.steady_sets = _steady_sets(self.scene_path, self.sets)
        self._pinned: dict[int, list[str]] = {}
        self.started = 0                    # runs started by this process
        self.reused = 0                     # runs read from runs.json
        self.warm = warm
        self.batch = 0                      # evaluate() calls so far

    @property
    def count(self) -> int:
        """The forward runs of the fit so far (finished or failed, this process or before)."""
        return sum(1 for r in self.records.values() if not r.get("running"))

    @property
    def warm_count(self) -> int:
        """The recorded runs that started from another run's final state."""
        return sum(1 for r in self.records.values() if r.get("start_from"))

    def _done(self, request: Request) -> bool:
        rec = self.records.get(request.key())
        return rec is not None and not rec.get("running")

    def command(self, request: Request, folder: Path) -> list[str]:
        """Return the ``pcaps run`` command of a request."""
        row = request.row
        timing = (["time.until_steady=true", *self.steady_sets] if row.times is None else
                  ["time.until_steady=false", "time.until_state=false",
                   f"time.end_s={row.times[-1] * (1 + 1e-9)!r}"])
        cmd = [sys.executable, "-m", "pcaps", "run", str(self.scene_path), "-o", str(folder)]
        if row.index not in self._pinned:
            self._pinned[row.index] = pinned_mesh(self.scene_path,
                                                  [*self.sets, *row.overrides])
        for text in [*self._pinned[row.index], *self.sets, *QUIET_SETS, *timing,
                     *request.overrides]:
            cmd += ["--set", text]
        resumable = (folder / "checkpoint").is_dir() and not (folder / "summary.json").exists()
        if resumable:
            return cmd + ["--resume"]
        start = self.start_for(request)
        return cmd + ["--force"] + ([] if start is None else ["--start-from", str(start)])

    def start_for(self, request: Request) -> Path | None:
        """Return the folder a steady run starts from, or None (from rest; module notes).

        The finished run of the same row from an earlier batch whose parameters are
        nearest in the log-parameters (ties: the lower folder); None for a series row,
        with ``warm=False``, when a free parameter is one a warm start must keep
        (:data:`pcaps.scene.WARM_START_FIXED`, e.g. the capsule's radius), or when there
        is none.
        """
        from pcaps.scene import WARM_START_FIXED

        if (not self.warm or request.row.times is not None
                or any(k.startswith(WARM_START_FIXED) for k in request.values)):
            return None
        best: tuple[float, str] | None = None
        for rec in self.records.values():
            values = rec.get("values")
            if (rec.get("row") != request.row.index or not rec.get("predicted")
                    or rec.get("batch", self.batch) >= self.batch or values is None
                    or sorted(values) != sorted(request.values)
                    or not (self.outdir / rec["folder"] / "checkpoint").is_dir()):
                continue
            dist = sum((math.log(request.values[k]) - math.log(values[k])) ** 2
                       for k in values)
            if best is None or (dist, rec["folder"]) < best:
                best = (dist, rec["folder"])
        return None if best is None else self.outdir / best[1]

    def evaluate(self, requests: list[Request]) -> list[Outcome]:
        """Run the requests not yet recorded, ``jobs`` at a time; return their outcomes."""
        self.batch += 1
        self.reused += sum(1 for q in requests if self._done(q))
        queue = list({q.key(): q for q in requests if not self._done(q)}.values())
        running: dict[str, tuple[Request, Job]] = {}
        previous = signal.signal(signal.SIGTERM, _interrupt)
        try:
            while queue or running:
                while queue and len(running) < self.jobs:
                    q = queue.pop(0)
                    running[q.key()] = (q, self._launch(q))
                time.sleep(0.2)
                for _, job in running.values():
                    job.watch(self.case_timeout, self.log)
                for key in [k for k, (_, j) in running.items() if j.proc.poll() is not None]:
                    q, job = running.pop(key)
                    job.log.close()
                    self._finish(q, job)
        except KeyboardInterrupt:
            raise FitInterrupted(signal.SIGINT) from None
        finally:
            signal.signal(signal.SIGTERM, previous)
            for _, job in running.values():
                job.terminate()
            for _, job in running.values():
                job.end()
        return [self._outcome(q) for q in requests]

    def _folder(self, request: Request) -> Path:
        known = self.records.get(request.key())
        if known:
            return self.outdir / known["folder"]
        taken = {r["folder"] for r in self.records.values()} | self.launched
        i = len(taken)
        # a folder on disk that no record names (a run of a killed fit) is not reused
        while f"runs/{i:04d}" in taken or (self.outdir / "runs" / f"{i:04d}").exists():
            i += 1
        return self.outdir / "runs" / f"{i:04d}"

    def _launch(self, request: Request) -> Job:
        folder = self._folder(request)
        self.launched.add(str(folder.relative_to(self.outdir)))
        folder.parent.mkdir(parents=True, exist_ok=True)
        # recorded before it starts: an interrupted fit's next call resumes this folder
        command = self.command(request, folder)
        start = command[command.index("--start-from") + 1] if "--start-from" in command else None
        self.records[request.key()] = {"folder": str(folder.relative_to(self.outdir)),
                                       "row": request.row.index,
                                       "overrides": request.overrides, "running": True}
        self._write_records()
        self.started += 1
        self.log(f"  forward run {folder.name}: {', '.join(request.overrides)}"
                 + ("" if start is None else f" (from {Path(start).name})"))
        job = Job.launch(request, command, folder.parent / f"{folder.name}.log", self.env)
        job.start_from = start                          # type: ignore[attr-defined]
        job.folder = folder                             # type: ignore[attr-defined]
        return job

    def _finish(self, request: Request, job: Job) -> None:
        folder: Path = job.folder                       # type: ignore[attr-defined]
        start: str | None = job.start_from              # type: ignore[attr-defined]
        wall = time.perf_counter() - job.start
        status, reason, error = outcome(job, folder / "summary.json",
                                        folder.parent / f"{folder.name}.log", self.case_timeout)
        predicted: dict | None = None
        settling: dict[str, float] = {}
        if status == "done":
            read = _steady_values if request.row.times is None else _series_values
            try:
                predicted, settling, error = read(folder, request.row)
            except (OSError, ValueError, KeyError) as err:
                error = f"unreadable results in {folder} ({err})"
            predicted = predicted or None
        if predicted is None:
            self.log(f"  forward run {folder.name} FAILED ({reason or 'result'}): {error}")
        self.records[request.key()] = {
            "folder": str(folder.relative_to(self.outdir)), "row": request.row.index,
            "overrides": request.overrides, "values": request.values, "batch": self.batch,
            "start_from": None if start is None else str(Path(start).relative_to(self.outdir)),
            "predicted": predicted, "settling": settling, "wall_s": wall, "error": error}
        self._write_records()

    def _write_records(self) -> None:
        tmp = self.outdir / (RUNS_JSON + ".tmp")
        tmp.write_text(json.dumps(self.records, indent=1))
        os.replace(tmp, self.outdir / RUNS_JSON)

    def _outcome(self, request: Request) -> Outcome:
        rec = self.records[request.key()]
        return Outcome(rec["predicted"], rec["settling"], rec["folder"], rec["wall_s"],
                       rec["error"])

    def wall_total(self) -> float:
        """Return the summed wall time of every recorded run (seconds)."""
        return float(sum(r["wall_s"] for r in self.records.values() if "wall_s" in r))


#: the scene keys that make the mesh (prefixes)
MESH_KEYS = ("mesh.", "domain.", "mesh_motion.")


def pinned_mesh(scene_path: Path, sets: list[str]) -> list[str]:
    """Return ``--set`` texts that fix the derived mesh keys at their values here.

    The keys under :data:`MESH_KEYS` that the scene and ``sets`` leave to a derivation
    (module notes), with the exact values it gives for the scene's own parameters.
    """
    from pcaps.scene import KEYS, SceneError, load_scene

    try:
        scene = load_scene(scene_path, sets)
    except (SceneError, OSError):            # reported by the problem's own checks
        return []
    return [f"{k}={scene[k]!r}" for k in KEYS if k.startswith(MESH_KEYS)
            and k not in scene.explicit and callable(KEYS[k].default)]


def _steady_sets(scene_path: Path, sets: list[str]) -> list[str]:
    """Return the ``--set`` texts a steady row adds to the scene's (module notes)."""
    from pcaps.scene import SceneError, load_scene

    try:
        scene = load_scene(scene_path, sets)
    except (SceneError, OSError):            # reported by the problem's own checks
        return []
    out = []
    if "membrane" in scene.physics and "mesh_motion.interface_nodes" not in scene.explicit:
        out.append(STEADY_NODES)
    if "time.steady_tolerance" not in scene.explicit:
        out.append(STEADY_TOLERANCE)
    return out


def _interrupt(signum, frame):
    raise FitInterrupted(signum)


class FitInterrupted(Exception):
    """SIGINT or SIGTERM ended a fit; its running forward runs stopped with checkpoints."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

