"""Exact restart: an interrupted and resumed run against the uninterrupted one.

Each case runs ``pcaps run`` three times as separate processes (``mpirun -n R`` for
``R > 1``): once to the end; once interrupted by SIGTERM as soon as its first periodic
checkpoint exists (at 10 % of the end time; the run writes its checkpoint and ends,
:class:`pcaps.runner.Interrupt`); and ``--resume`` of
that one to the end, possibly on another number of ranks.  The case reports the largest
difference of every ``timeseries.csv`` column between the uninterrupted and the resumed
run, relative to the column's largest magnitude, over the rows both have.  Excluded: the
wall time per step, the solver residual norms (round-off values), and theta while the
shape is round (``D`` < :data:`pcaps.problem.ORIENTED`: an orientation of a circle is
round-off too, even between two uninterrupted runs on 2 ranks).

Cases (``pcaps verify reliability``; the serial ones also in ``tests/test_restart.py``)

* ``restart_shear_<R>_to_<M>``: the shear scene on a small mesh, adaptive steps with two
  remeshes, interrupted a few steps in; 1 -> 1 rank must agree to 1e-12 (measured: bit for
  bit), 2 -> 2 to 1e-10 (2-rank runs are not bitwise repeatable: measured 1.6e-11),
  1 <-> 2 ranks to 1e-8 (measured 2.4e-13 and 1.6e-11).
* ``restart_coupled_1_to_1``: the coupled demo scene, fixed 1 ms steps, interrupted a few
  steps in: to 1e-11 (measured: bit for bit but for 0.7-1.8e-12 in the acoustic moment).
  The acoustic operator's factorization lags behind the moving mesh
  (:class:`pcaps.solvers.LaggedLU`: GMRES to ``rtol`` 1e-12 on the old factors); a run
  resumed between two periodic checkpoints starts from fresh factors where the
  uninterrupted one still iterates, so they differ at that tolerance.

What makes it exact: the checkpoint holds the stepper's history, step size and counters,
the membrane state, the membrane tangent of the step operator and its age, and the mesh
as it was made (the scene's mesh or the membrane positions of the last remesh), which the
resumed run rebuilds (gmsh is deterministic) and moves to the checkpoint's membrane with
the same mesh motion; every lagged factorization is refreshed at each checkpoint, in the
uninterrupted run as in the resumed one, so both take the same solver path.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pcaps.io import CHECKPOINT, read_timeseries

#: the small shear run of the cases (adaptive steps, two remeshes by 15 ms, area kept)
SHEAR = ("scenes/shear.toml", ["time.dt_s=5e-4", "time.adaptive=true", "time.tolerance=1e-3",
                               "mesh.interface_size_m=0.5e-6", "mesh.bulk_size_m=4e-6",
                               "mesh.interface_layer_cells=1",
                               "mesh.wall_layer_thickness_m=4e-6", "output.plots=false",
                               "output.fields=false", "time.end_s=1.5e-2",
                               "time.conserve_area=true"])
#: the coupled demo scene, fixed steps, 12 ms
COUPLED = ("scenes/demo.toml", ["time.adaptive=false", "time.until_steady=false",
                                "time.end_s=1.2e-2", "output.plots=false",
                                "output.fields=false"])
#: columns not compared (wall time, round-off residual norms)
UNCOMPARED = ("step_s", "residual_stokes", "residual_membrane", "residual_acoustics")


def _root() -> Path:
    here = Path(__file__).resolve().parents[3]
    return here if (here / "scenes").is_dir() else Path.cwd()


def _command(scene: str, sets: list[str], out: Path, ranks: int, resume: bool) -> list[str]:
    cmd = [sys.executable, "-m", "pcaps", "run", scene, "-o", str(out),
           *[a for s in sets for a in ("--set", s)], "--resume" if resume else "--force"]
    return (["mpirun", "-n", str(ranks), "--oversubscribe"] if ranks > 1 else []) + cmd


def _environment() -> dict:
    # given explicitly: a process that started MPI has OpenMPI singleton variables in
    # its C environment, which an inherited environment would pass on to mpirun
    env = dict(os.environ)
    env.pop("PCAPS_FAULT", None)
    if hasattr(os, "geteuid") and os.geteuid() == 0:     # OpenMPI refuses root otherwise
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    return env


def interrupted_run(scene: str, sets: list[str], out: Path, ranks: int,
                    timeout: float = 600.0) -> int:
    """Run, SIGTERM once the first periodic checkpoint exists; return the exit status.

    The signal waits on a condition, not on a count of progress lines (those are printed
    every 0.5 s of wall time, so a fast machine could end the run first): the
    checkpoint written at 10 % of the end time.  Raises ``RuntimeError`` naming the
    condition when the run ends before it or ``timeout`` seconds pass (the run is
    killed then).
    """
    log = out.with_suffix(".log")
    with open(log, "w") as fh:
        proc = subprocess.Popen(_command(scene, sets, out, ranks, False), stdout=fh,
                                stderr=subprocess.STDOUT, env=_environment(), cwd=_root())
    deadline = time.monotonic() + timeout
    try:
        while not (out / CHECKPOINT).is_file():
            if proc.poll() is not None:
                raise RuntimeError(f"the run ended (exit status {proc.returncode}) before "
                                   f"its first checkpoint: {log.read_text()[-1000:]}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"no checkpoint {out / CHECKPOINT} after {timeout} s")
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        return proc.wait(timeout=timeout)
    finally:                                # never left running
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def differences(a: dict, b: dict) -> dict[str, float]:
    """Largest relative difference per column over the common rows (see module notes)."""
    n = min(len(a["t_s"]), len(b["t_s"]))
    round_shape = (np.asarray(a["D"][:n]) < 1e-3) | (np.asarray(b["D"][:n]) < 1e-3)
    out = {}
    for key in a:
        if key in UNCOMPARED or key not in b:
            continue
        x, y = np.asarray(a[key][:n], float), np.asarray(b[key][:n], float)
        if key == "theta_rad":
            x, y = x[~round_shape], y[~round_shape]
        scale = float(np.nanmax(np.abs(x))) if len(x) else 0.0
        out[key] = float(np.nanmax(np.abs(x - y)) / scale) if scale > 0 else 0.0
    return out


def restart_case(name: str, case: tuple[str, list[str]], ranks: int, resume_ranks: int,
                 tolerance: float, reference: Path | None = None,
                 workdir: Path | None = None, timeout: float = 600.0) -> dict:
    """Compare the uninterrupted run with the interrupted + resumed one (not collective).

    ``reference``: a folder with the uninterrupted run already done (else it is run
    here on ``ranks`` ranks).  Each run is bounded by ``timeout`` seconds.
    """
    scene, sets = case
    tmp = Path(workdir or tempfile.mkdtemp(prefix="pcaps-restart-"))
    t0 = time.perf_counter()
    try:
        if reference is None:
            reference = tmp / "whole"
            subprocess.run(_command(scene, sets, reference, ranks, False), check=True,
                           capture_output=True, env=_environment(), cwd=_root(),
                           timeout=timeout)
        part = tmp / "part"
        status = interrupted_run(scene, sets, part, ranks, timeout)
        interrupted = read_timeseries(part / "timeseries.csv")["t_s"][-1]
        res = subprocess.run(_command(scene, sets, part, resume_ranks, True),
                             capture_output=True, text=True, env=_environment(), cwd=_root(),
                             timeout=timeout)
        if res.returncode != 0:
            raise RuntimeError(f"{name}: the resume failed: {res.stderr[-500:]}")
        whole = read_timeseries(reference / "timeseries.csv")
        resumed = read_timeseries(part / "timeseries.csv")
        diff = differences(whole, resumed)
        worst = max(diff, key=lambda k: diff[k])
        same_rows = len(whole["t_s"]) == len(resumed["t_s"])
        return {"name": name, "value": diff[worst], "reference": 0.0,
                "rel_error": diff[worst], "tolerance": tolerance, "worst_column": worst,
                "differences": diff, "interrupted_at_s": float(interrupted),
                "interrupt_status": status, "rows": len(resumed["t_s"]),
                "ranks": ranks, "resume_ranks": resume_ranks,
                "wall_s": time.perf_counter() - t0,
                "passed": bool(same_rows and diff[worst] <= tolerance
                               and interrupted < whole["t_s"][-1])}
    finally:
        if workdir is None:
            shutil.rmtree(tmp, ignore_errors=True)


def run(comm=None, quick: bool = False) -> list[dict]:
    """All cases (serial driver: each run is its own process, 2-rank ones via mpirun)."""
    cases = [restart_case("restart_shear_1_to_1", SHEAR, 1, 1, 1e-12)]
    if not quick:
        cases += [restart_case("restart_shear_2_to_2", SHEAR, 2, 2, 1e-10),
                  restart_case("restart_shear_1_to_2", SHEAR, 1, 2, 1e-8),
                  restart_case("restart_shear_2_to_1", SHEAR, 2, 1, 1e-8),
                  restart_case("restart_coupled_1_to_1", COUPLED, 1, 1, 1e-11)]
    for c in cases:
        c.pop("differences")
    return cases
