"""``pcaps sweep``: a grid of ordinary runs, N at a time, resumable.

``pcaps sweep SCENE --vary KEY=V1,V2,... [--vary ...] [--set KEY=V ...] -o DIR -j N
[--case-timeout SECONDS]``
runs every combination of the varied keys as an ordinary ``pcaps run`` of ``SCENE``
(its own folder ``DIR/cases/NNN-key=value...``, numbers to 4 digits, with
``scene.resolved.toml`` holding the exact values,
``summary.json``, time series and plots), ``N`` cases at a time as separate processes
(each case a serial run: one case per core), and writes after every finished case

* ``DIR/sweep.json`` -- the definition and one row per case: the varied values, the
  status (``done``, ``failed``, ``pending``), the dynamical state, steady ``D``, ``theta``,
  ``omega_tt``, the wall time, the reason (``error``, ``signal``, ``timeout``, ``no
  summary``: :mod:`pcaps.sweep_process`) and error of a failed case and every scalar of
  its ``summary.json`` (as ``group.key``);
* ``DIR/sweep.csv`` -- the same rows, the main columns only;
* ``DIR/logs/NNN.log`` -- the output of each case's run.

Running the same command again resumes: finished cases are skipped, a case that has a
checkpoint but no summary continues with ``pcaps run --resume``, failed and missing
cases run again.  A failed case is recorded with its error and does not stop the
others; ``--case-timeout`` stops a case that runs longer (SIGTERM: a run ends after its
current step with a checkpoint, which the next sweep continues).  A different
definition (scene file contents, ``--vary``, ``--set``) in an existing ``DIR`` is refused
with the differences named.

``pcaps sweep DIR --plot X Y`` draws ``DIR/plots/Y-vs-X.png``: a phase diagram (one marker
per state, as figures 12a, 15 and 16) when both are varied keys, else ``Y`` (a column of
``sweep.csv`` or a ``group.key`` of the summaries) against the varied ``X``, one curve per
value of the other varied keys.

Values are TOML values as for ``--set``, separated by commas outside brackets and
quotes; a number may be written as an arithmetic expression of numbers and ``pi``
(``drive.phase_rad=0,5*pi/64,10*pi/64``).  Every case's scene is validated before
anything is written.  Not collective: the sweep itself runs no MPI; run it without
``mpirun``.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import os
import re
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pcaps.scene import SceneError, arithmetic
from pcaps.sweep_process import Job, check_case_timeout, outcome

#: the environment of the cases, given explicitly: once this process has started MPI
#: (the scene checks import PETSc), OpenMPI's singleton variables are in the C
#: environment that a child would otherwise inherit, and they break an ``mpirun`` in it
_ENVIRONMENT = dict(os.environ)

#: the definition and the results of a sweep
SWEEP_JSON = "sweep.json"
SWEEP_CSV = "sweep.csv"
#: the main columns of sweep.csv after the varied keys
RESULT_COLUMNS = ("status", "state", "D", "theta_rad", "omega_tt_rad_s", "steady",
                  "wall_time_s", "folder", "reason", "error")
#: what sweep.csv's short names are in summary.json
SUMMARY_NAMES = {"D": "observables.D", "theta_rad": "observables.theta_rad",
                 "omega_tt_rad_s": "observables.omega_tt_rad_s"}


def split_values(text: str) -> list[str]:
    """Split ``V1,V2,...`` at the commas outside brackets and quotes."""
    items, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append(text[start:i].strip())
            start = i + 1
    items.append(text[start:].strip())
    return items


def parse_vary(texts: list[str]) -> list[tuple[str, list[str]]]:
    """Parse the ``--vary KEY=V1,V2`` options; SceneError naming the bad ones."""
    from pcaps.scene import KEYS

    out: list[tuple[str, list[str]]] = []
    errors = []
    for text in texts:
        key, sep, raw = text.partition("=")
        key = key.strip()
        values = split_values(raw) if sep else []
        if not sep or not key:
            errors.append(f"malformed --vary {text!r}: expected section.key=V1,V2,..., e.g. "
                          f"--vary drive.phase_rad=0,5*pi/64")
        elif key not in KEYS:
            errors.append(f"--vary {text!r}: unknown key '{key}'")
        elif any(k == key for k, _ in out):
            errors.append(f"--vary: the key '{key}' is varied twice")
        elif not values or any(v == "" for v in values):
            errors.append(f"--vary {text!r}: an empty value (values are separated by commas)")
        elif len(set(values)) != len(values):
            errors.append(f"--vary {text!r}: a value is given twice")
        else:
            numbers = [arithmetic(v) for v in values]
            out.append((key, [repr(n) if n is not None else v
                              for n, v in zip(numbers, values, strict=True)]))
    if not texts:
        errors.append("pcaps sweep needs at least one --vary KEY=V1,V2,...")
    if errors:
        raise SceneError(errors)
    return out


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.+\-=]+", "_", text)[:40]


def short_value(text: str) -> str:
    """Return a case folder's spelling of a value: a number to 4 digits, else a slug.

    ``0.7363107781851077`` -> ``0.7363``; the exact value is in the case's
    ``scene.resolved.toml`` and in ``sweep.json``.
    """
    try:
        return _slug(f"{float(text):.4g}")
    except ValueError:
        return _slug(text)


def _folders(index: int, values: dict[str, str], outdir: Path) -> str:
    """Return the case's folder: ``cases/NNN-key=short...`` (the index makes it unique).

    Where the folder of an earlier pcaps (the full value in the name) exists, that one:
    a sweep resumed across the change finds its cases.
    """
    def name(spell) -> str:
        return "-".join(f"{k.rsplit('.', 1)[-1]}={spell(v)}" for k, v in values.items())
    old = f"cases/{index:03d}-{name(_slug)}"
    return old if (Path(outdir) / old).is_dir() else f"cases/{index:03d}-{name(short_value)}"


@dataclass
class Case:
    """One run of a sweep: its index, varied values (as given to ``--set``) and folder."""

    index: int
    values: dict[str, str]
    folder: str
    resolved: dict[str, Any] = field(default_factory=dict)

    @property
    def overrides(self) -> list[str]:
        """The ``--set`` texts of the varied values."""
        return [f"{k}={v}" for k, v in self.values.items()]


@dataclass
class Sweep:
    """A validated sweep definition (not collective; nothing written until :meth:`run`)."""

    scene_path: Path
    vary: list[tuple[str, list[str]]]
    sets: list[str]
    outdir: Path
    cases: list[Case]
    scene_sha256: str

    @classmethod
    def define(cls, scene_path: str | os.PathLike[str], vary_texts: list[str],
               sets: list[str], outdir: str | os.PathLike[str]) -> Sweep:
        """Parse and validate a sweep: every case's scene; SceneError with every problem."""
        from pcaps.runner import check_scene
        from pcaps.scene import load_scene

        vary = parse_vary(vary_texts)
        base = load_scene(scene_path, sets)          # the base scene itself must be valid
        if "membrane" not in base.physics and any(k.startswith("time.") for k, _ in vary):
            raise SceneError([f"--vary of a time.* key: scene.physics = {list(base.physics)}"
                              f" is a single quasi-static solve"])
        clash = sorted({k for k, _ in vary} & {s.partition("=")[0].strip() for s in sets})
        if clash:
            raise SceneError([f"the keys {clash} are both varied (--vary) and set (--set)"])
        cases, errors = [], []
        for i, combo in enumerate(itertools.product(*[vals for _, vals in vary])):
            values = dict(zip([k for k, _ in vary], combo, strict=True))
            case = Case(i, values, _folders(i, values, Path(outdir)))
            try:
                scene = load_scene(scene_path, [*sets, *case.overrides])
                check_scene(scene)
            except SceneError as err:
                errors.append(f"case {i} ({', '.join(case.overrides)}): {err}")
                continue
            case.resolved = {k: scene[k] for k in values}
            cases.append(case)
        if errors:
            raise SceneError(errors)
        sha = hashlib.sha256(Path(scene_path).read_bytes()).hexdigest()
        return cls(Path(scene_path), vary, list(sets), Path(outdir), cases, sha)

    # -- the definition on disk --------------------------------------------------------
    def definition(self) -> dict:
        """Return what identifies the sweep (compared on resume)."""
        return {"scene_file": str(self.scene_path), "scene_sha256": self.scene_sha256,
                "vary": [[k, v] for k, v in self.vary], "set": self.sets}

    def check_outdir(self) -> bool:
        """Whether ``outdir`` holds this sweep (resume); SceneError if it holds another."""
        path = self.outdir / SWEEP_JSON
        if self.outdir.exists() and not self.outdir.is_dir():
            raise SceneError([f"-o {self.outdir}: exists and is not a directory"])
        if not path.is_file():
            if self.outdir.is_dir() and any(self.outdir.iterdir()):
                raise SceneError([f"-o {self.outdir}: the folder exists, is not empty and "
                                  f"holds no {SWEEP_JSON}: choose another folder"])
            return False
        try:
            saved = json.loads(path.read_text())["definition"]
        except (ValueError, KeyError, TypeError) as err:
            raise SceneError([f"{path}: not a pcaps sweep file ({err})"]) from None
        mine = self.definition()
        diff = [f"{k}: folder {saved.get(k)!r}, now {v!r}" for k, v in mine.items()
                if k != "scene_file" and saved.get(k) != v]
        if diff:
            raise SceneError([f"-o {self.outdir} holds another sweep (resume needs the same "
                              f"scene file contents, --vary and --set; or choose another "
                              f"folder): " + "; ".join(diff)])
        return True

    # -- running -----------------------------------------------------------------------
    def _row(self, case: Case, status: str, wall: float | None, error: str = "",
             reason: str = "") -> dict:
        row: dict[str, Any] = {"case": case.index, **case.resolved, "status": status,
                               "state": None, "D": None, "theta_rad": None,
                               "omega_tt_rad_s": None, "steady": None, "wall_time_s": wall,
                               "folder": case.folder, "reason": reason, "error": error}
        summary_path = self.outdir / case.folder / "summary.json"
        if status == "done" and summary_path.is_file():
            summary = json.loads(summary_path.read_text())
            flat = {f"{g}.{k}": v for g, group in summary.items() if isinstance(group, dict)
                    for k, v in group.items() if isinstance(v, (int, float, str, bool))
                    or v is None}
            group = summary.get("capsule") or summary.get("shear") or {}
            row.update({short: flat.get(full) for short, full in SUMMARY_NAMES.items()})
            row.update(state=group.get("state"), steady=group.get("steady"),
                       wall_time_s=summary.get("wall_time_s", wall), summary=flat)
        return row

    def _write_tables(self, rows: list[dict]) -> None:
        tmp = self.outdir / (SWEEP_JSON + ".tmp")
        tmp.write_text(json.dumps({"definition": self.definition(), "cases": rows},
                                  indent=1, default=float))
        os.replace(tmp, self.outdir / SWEEP_JSON)
        columns = ["case", *[k for k, _ in self.vary], *RESULT_COLUMNS]
        tmp = self.outdir / (SWEEP_CSV + ".tmp")
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, columns, extrasaction="ignore")
            writer.writeheader()
            for row in rows:
                writer.writerow({c: ("" if row.get(c) is None else row.get(c)) for c in columns})
        os.replace(tmp, self.outdir / SWEEP_CSV)

    def _command(self, case: Case) -> list[str]:
        folder = self.outdir / case.folder
        cmd = [sys.executable, "-m", "pcaps", "run", str(self.scene_path), "-o", str(folder)]
        for text in [*self.sets, *case.overrides]:
            cmd += ["--set", text]
        if (folder / "checkpoint").is_dir() and not (folder / "summary.json").is_file():
            cmd.append("--resume")
        else:
            cmd.append("--force")
        return cmd

    def run(self, jobs: int = 1, log=None, case_timeout: float | None = None) -> list[dict]:
        """Run the cases not yet done, ``jobs`` at a time; return the rows (not collective).

        Each case is ``python -m pcaps run`` in its own process with one thread per BLAS
        and OpenMP; its output goes to ``logs/NNN.log``.  The tables are rewritten after
        every finished case, so an interrupted sweep keeps what it finished.  A case
        still running after ``case_timeout`` seconds is stopped (SIGTERM: a run writes
        its checkpoint after the current step; SIGKILL
        :data:`~pcaps.sweep_process.KILL_GRACE_S` later) and
        recorded as failed with the reason ``timeout``; the other reasons of a failed
        case are those of :func:`pcaps.sweep_process.outcome`.
        """
        check_case_timeout(case_timeout)
        log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        rows, todo = self._start_rows()
        log(f"sweep {self.outdir}: {len(self.cases)} cases, {len(self.cases) - len(todo)} "
            f"done before, {len(todo)} to run, {jobs} at a time"
            + (f", at most {case_timeout:g} s each" if case_timeout else ""))
        running: dict[int, Job] = {}
        t0, finished, failed = time.perf_counter(), 0, 0
        queue = list(todo)

        def terminate(signum, frame):
            raise SweepInterrupted(signum)

        previous = signal.signal(signal.SIGTERM, terminate)
        try:
            while queue or running:
                while queue and len(running) < jobs:
                    case = queue.pop(0)
                    running[case.index] = self._launch(case)
                time.sleep(0.2)
                for job in running.values():
                    job.watch(case_timeout, log)
                for index in [i for i, job in running.items() if job.proc.poll() is not None]:
                    job = running.pop(index)
                    job.log.close()
                    wall = time.perf_counter() - job.start
                    finished += 1
                    status, reason, error = outcome(
                        job, self.outdir / job.case.folder / "summary.json",
                        self.outdir / "logs" / f"{index:03d}.log", case_timeout)
                    rows[index] = self._row(job.case, status, wall, error, reason)
                    if status == "done":
                        r = rows[index]
                        what = (f"{r['state'] or '-'}, D {_fmt(r['D'])}, "
                                f"theta {_fmt(r['theta_rad'])}")
                    else:
                        failed += 1
                        what = f"FAILED ({reason}): {error}"
                    self._write_tables([rows[i] for i in sorted(rows)])
                    elapsed = time.perf_counter() - t0
                    eta = elapsed / finished * (len(todo) - finished)
                    log(f"[{finished}/{len(todo)}] case {index} "
                        f"({', '.join(job.case.overrides)}) in {wall:.0f} s: {what}; "
                        f"{len(running)} running, {failed} failed, ETA {eta:.0f} s")
        except KeyboardInterrupt:
            raise SweepInterrupted(signal.SIGINT) from None
        finally:
            signal.signal(signal.SIGTERM, previous)
            # interrupted: the running cases get SIGTERM, write their checkpoints and end
            # (a later sweep continues them with --resume); one that does not end is killed
            for job in running.values():
                job.terminate()
            for job in running.values():
                job.end()
        return [rows[i] for i in sorted(rows)]

    def _start_rows(self) -> tuple[dict[int, dict], list[Case]]:
        """Check the folder, write the tables; return the rows and the cases to run."""
        resumed = self.check_outdir()
        (self.outdir / "logs").mkdir(parents=True, exist_ok=True)
        old: dict[int, dict] = {}
        if resumed:
            for row in json.loads((self.outdir / SWEEP_JSON).read_text())["cases"]:
                old[int(row["case"])] = row
        rows = {}
        todo = []
        for case in self.cases:
            prev = old.get(case.index)
            if prev and prev["status"] == "done" and \
                    (self.outdir / case.folder / "summary.json").is_file():
                rows[case.index] = prev
            else:
                rows[case.index] = self._row(case, "pending", None)
                todo.append(case)
        self._write_tables([rows[i] for i in sorted(rows)])
        return rows, todo

    def _launch(self, case: Case) -> Job:
        """Start a case's process, its output into ``logs/NNN.log``."""
        env = {**_ENVIRONMENT, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        return Job.launch(case, self._command(case),
                          self.outdir / "logs" / f"{case.index:03d}.log", env)


class SweepInterrupted(Exception):
    """SIGINT or SIGTERM ended a sweep; its running cases were stopped with checkpoints."""

    def __init__(self, signum: int):
        super().__init__(f"{signal.Signals(signum).name}")
        self.signum = int(signum)


def _fmt(value) -> str:
    return "-" if value is None else f"{value:.4g}"


# -- plots -------------------------------------------------------------------------------
#: marker and colour per state (figure 12a: green circles, blue rhombi, red squares)
STATE_MARKERS = {"stable": ("o", "tab:green"), "swinging": ("D", "tab:blue"),
                 "tumbling": ("s", "tab:red"), "tank-treading": ("^", "tab:orange"),
                 "rotating": ("v", "tab:purple"), "undecided": ("x", "tab:gray"),
                 "failed": ("X", "black")}


def read_rows(outdir: Path) -> tuple[dict, list[dict]]:
    """Return the definition and rows of a sweep folder (SceneError if it holds none)."""
    path = Path(outdir) / SWEEP_JSON
    if not path.is_file():
        raise SceneError([f"{outdir}: no {SWEEP_JSON} (not a sweep folder)"])
    data = json.loads(path.read_text())
    return data["definition"], data["cases"]


def _column(rows: list[dict], name: str, varied: list[str]) -> list:
    def get(row):
        if name in varied or name in row and name != "summary":
            return row.get(name)
        return (row.get("summary") or {}).get(name)
    return [get(r) for r in rows]


#: the units of sweep.csv's own columns and summary keys, by the ending of their names
_UNIT_ENDINGS = (("_rad_s", "rad/s"), ("_rad", "rad"), ("_Pa", "Pa"), ("_m", "m"),
                 ("_s", "s"), ("_Hz", "Hz"), ("_N_m", "N/m"), ("_J", "J"))


def axis(name: str) -> tuple[float, str]:
    """Return the factor and label of an axis: angles as fractions of pi, else the unit."""
    from pcaps.scene import KEYS

    unit = KEYS[name].unit if name in KEYS else next(
        (u for end, u in _UNIT_ENDINGS if name.endswith(end)), "")
    if unit == "rad":
        return 1.0 / math.pi, f"{name} / $\\pi$"
    return 1.0, f"{name} ({unit})" if unit else name


def _scaled(values: list, factor: float) -> list:
    return [v * factor if isinstance(v, (int, float)) and not isinstance(v, bool) else v
            for v in values]


def plot(outdir: Path, x: str, y: str) -> Path:
    """Draw ``y`` against ``x`` for a sweep folder; return the PNG's path (not collective)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    definition, rows = read_rows(outdir)
    varied = [k for k, _ in definition["vary"]]
    known = set(varied) | set(RESULT_COLUMNS) | {k for r in rows
                                                 for k in (r.get("summary") or {})}
    for name in (x, y):
        if name not in known:
            raise SceneError([f"--plot: '{name}' is neither a varied key ({', '.join(varied)})"
                              f" nor a column of the sweep; e.g. D, theta_rad, "
                              f"omega_tt_rad_s or a summary key such as capsule.state_period_s"])
    if x not in varied:
        raise SceneError([f"--plot X Y: X = '{x}' must be a varied key ({', '.join(varied)})"])
    (fx, xlabel), (fy, ylabel) = axis(x), axis(y)
    xs = _scaled(_column(rows, x, varied), fx)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    if y in varied:                                         # a phase diagram
        ys = _scaled(_column(rows, y, varied), fy)
        for state, (marker, colour) in STATE_MARKERS.items():
            pick = [i for i, r in enumerate(rows)
                    if (r["state"] if r["status"] == "done" else r["status"]) == state]
            if pick:
                ax.scatter([xs[i] for i in pick], [ys[i] for i in pick], marker=marker,
                           color=colour, s=60, label=state)
        ax.set_title(f"Dynamical states ({len(rows)} runs)")
        ax.legend(fontsize=8)
    else:
        others = [k for k in varied if k != x]
        values = _scaled(_column(rows, y, varied), fy)
        groups: dict[tuple, list[int]] = {}
        for i, r in enumerate(rows):
            groups.setdefault(tuple(r.get(k) for k in others), []).append(i)
        shown: set[str] = set()
        for key, idx in groups.items():
            pts = sorted((xs[i], values[i], rows[i].get("state") or "") for i in idx
                         if isinstance(values[i], (int, float)) and values[i] is not None)
            if not pts:
                continue
            label = ", ".join(f"{k} = {v}" for k, v in zip(others, key, strict=True))
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "-", color="0.6",
                    label=label or None)
            # each point with the marker of its state: the value of a swinging, tumbling
            # or undecided run is the last one of an unsteady motion, not a steady value
            for px, py, state in pts:
                marker, colour = STATE_MARKERS.get(state, ("s", "k"))
                ax.scatter([px], [py], marker=marker, color=colour, s=40, zorder=3,
                           label=state if state not in shown else None)
                shown.add(state)
        ax.set_title(f"{y} against {x} ({len(rows)} runs)")
        ax.legend(fontsize=8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    path = Path(outdir) / "plots" / f"{_slug(y)}-vs-{_slug(x)}.png"
    path.parent.mkdir(exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
