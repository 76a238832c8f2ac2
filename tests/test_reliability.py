"""Runs that survive: injected solver failures, a failing rank, SIGTERM/SIGINT, resume.

Every test drives the real command line (``python -m pcaps``) on a small shear run of a
few seconds; failures are injected with ``PCAPS_FAULT`` (:mod:`pcaps.faults`).  The
tests start their own processes (``mpirun -n 2`` for the parallel ones), so they run
from the serial suite only.
"""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from mpi4py import MPI

from pcaps.io import read_timeseries

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1,
                                reason="starts its own processes (and mpirun)")

SMALL = ["time.dt_s=5e-4", "mesh.interface_size_m=0.5e-6", "mesh.bulk_size_m=4e-6",
         "mesh.interface_layer_cells=1", "mesh.wall_layer_thickness_m=4e-6",
         "output.plots=false", "output.fields=false"]
MPIRUN = ["mpirun", "-n", "2", "--oversubscribe"]
#: the environment of the processes started here, given explicitly: with MPI initialized
#: in this process, OpenMPI has put singleton variables into the C environment that a
#: child inheriting it unchanged sees, and an ``mpirun`` started with them fails silently
ENV = {k: v for k, v in os.environ.items() if k != "PCAPS_FAULT"}
if hasattr(os, "geteuid") and os.geteuid() == 0:        # OpenMPI refuses root otherwise
    ENV.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    ENV.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
#: the longest a process started here may take (each takes seconds; generous for a slow,
#: shared machine)
TIMEOUT_S = 300


def wait_for(condition, what: str, proc, timeout: float = TIMEOUT_S) -> None:
    """Poll ``condition()`` until it holds.

    Fail naming ``what`` if ``proc`` ends first or ``timeout`` seconds pass (then ``proc``
    is killed).
    """
    deadline = time.monotonic() + timeout
    while not condition():
        if proc.poll() is not None:
            pytest.fail(f"the process ended (exit status {proc.returncode}) before {what}")
        if time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            pytest.fail(f"still no {what} after {timeout:g} s")
        time.sleep(0.05)


def command(out, end_s, *extra, resume=False):
    sets = [a for s in [*SMALL, f"time.end_s={end_s!r}"] for a in ("--set", s)]
    return [sys.executable, "-m", "pcaps", "run", "scenes/shear.toml", "-o", str(out), *sets,
            "--resume" if resume else "--force", *extra]


def run(cmd, fault=None, timeout=TIMEOUT_S):
    env = dict(ENV)
    if fault:
        env["PCAPS_FAULT"] = fault
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)


def test_an_injected_solver_failure_is_retried_smaller(tmp_path):
    res = run(command(tmp_path / "r", 2e-3), fault="attempt=3")
    assert res.returncode == 0, res.stderr
    assert "INJECTED_FAILURE" in res.stderr and "retried with" in res.stderr
    shear = json.loads((tmp_path / "r" / "summary.json").read_text())["shear"]
    assert shear["newton_failures"] == 1 and shear["rejected_steps"] >= 1


def test_repeated_failures_stop_with_a_checkpoint_and_advice(tmp_path):
    out = tmp_path / "s"
    res = run(command(out, 2e-3), fault="attempt=3-")
    assert res.returncode == 3, res.stderr
    err = res.stderr.splitlines()[-1]
    assert err.startswith("pcaps: stopped: stopped at t = ")
    assert "failed 9 times" in err and "try a smaller time.dt_s or a finer mesh" in err
    assert (out / "checkpoint" / "state.npz").is_file()
    assert len(read_timeseries(out / "timeseries.csv")["t_s"]) >= 2


def test_malformed_fault_spec_is_refused(tmp_path):
    res = run(command(tmp_path / "m", 2e-3), fault="attempt=three")
    assert res.returncode == 2 and "PCAPS_FAULT" in res.stderr
    assert not (tmp_path / "m").exists()


def test_an_exception_on_one_rank_aborts_every_rank(tmp_path):
    try:
        res = run([*MPIRUN, "-x", "PCAPS_FAULT", *command(tmp_path / "a", 2e-3)],
                  fault="attempt=3,kind=exception,rank=1", timeout=120)
    except subprocess.TimeoutExpired:        # the run itself takes seconds
        pytest.fail("mpirun still running after 120 s: rank 0 was left waiting")
    assert res.returncode != 0
    out = res.stdout + res.stderr
    assert "[rank 1] RuntimeError: injected failure" in out
    assert "pcaps: error on rank 1 of 2: aborting all ranks" in out


def test_an_interrupted_sweep_continues(tmp_path):
    """SIGTERM once both cases are stepping: they stop with checkpoints, the sweep resumes.

    The signal is sent when both cases have written their first periodic checkpoint (at
    10 % of the end time: 90 % of the steps are left), not after a time or a count of
    progress lines (printed every 0.5 s of wall time: a fast machine finished a case
    before it had printed enough of them).
    """
    out = tmp_path / "sw"
    sets = [a for s in [*SMALL, "time.end_s=8e-3"] for a in ("--set", s)]
    cmd = [sys.executable, "-m", "pcaps", "sweep", "scenes/shear.toml", "--vary",
           "flow.shear_rate_1_s=100,120", *sets, "-o", str(out), "-j", "2"]
    with open(tmp_path / "log", "w") as fh:
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=ENV)
    wait_for(lambda: len(list(out.glob("cases/*/checkpoint/state.npz"))) == 2,
             "first checkpoint of both cases", proc)
    proc.send_signal(signal.SIGTERM)
    try:
        status = proc.wait(timeout=TIMEOUT_S)
    finally:                        # not left running when the wait fails
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert status == 143, (tmp_path / "log").read_text()[-2000:]
    assert "pcaps: interrupted: SIGTERM" in (tmp_path / "log").read_text()
    rows = json.loads((out / "sweep.json").read_text())["cases"]
    assert [r["status"] for r in rows] == ["pending", "pending"]
    for r in rows:
        assert (out / r["folder"] / "checkpoint" / "state.npz").is_file()
        assert "pcaps: interrupted: SIGTERM at t = " in \
            (out / "logs" / f"{r['case']:03d}.log").read_text()
        stopped = read_timeseries(out / r["folder"] / "timeseries.csv")["t_s"][-1]
        assert 8e-4 <= stopped < 8e-3
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S, env=ENV)
    assert res.returncode == 0, res.stderr
    rows = json.loads((out / "sweep.json").read_text())["cases"]
    assert [r["status"] for r in rows] == ["done", "done"]
    for r in rows:
        summary = json.loads((out / r["folder"] / "summary.json").read_text())
        assert summary["resumed"] and summary["observables"]["t_s"] == pytest.approx(8e-3)


def test_a_crash_while_writing_a_checkpoint_leaves_the_previous_one(tmp_path):
    """Killed between writing the 3rd checkpoint and renaming it: the 2nd stays valid."""
    from pcaps.io import read_checkpoint

    out = tmp_path / "c"
    res = run(command(out, 8e-3), fault="checkpoint=3")
    assert res.returncode == 137, res.stderr[-500:]
    stray = list((out / "checkpoint").glob(".state.*.tmp.npz"))
    assert len(stray) == 1                                # the unfinished write
    arrays, _ = read_checkpoint(out)                     # the previous one, intact
    saved_rows = len(arrays["rows"])
    assert float(arrays["time"]) > 0 and saved_rows >= 2
    res = run(command(out, 8e-3, resume=True))
    assert res.returncode == 0, res.stderr[-500:]
    done = read_timeseries(out / "timeseries.csv")
    assert done["t_s"][-1] == pytest.approx(8e-3, rel=1e-12)
    assert len(done["t_s"]) > saved_rows
