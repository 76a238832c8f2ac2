"""Exact restart: SIGTERM, checkpoint, --resume equals the uninterrupted run.

The shear scene on a small mesh with adaptive steps and two remeshes
(:data:`pcaps.verify.reliability.SHEAR`), interrupted by SIGTERM once its first periodic
checkpoint exists (at 10 % of the end time, a few steps in): resumed on the same rank
count it is the uninterrupted run to 1e-12 (bit for bit, measured), resumed from 1 rank
on 2 (and, slow, from 2 on 1) it agrees to 1e-8.  ``pcaps verify reliability`` adds
2 -> 2 ranks and the coupled scene.  The runs are processes of their own (and mpirun),
so this module runs from the serial suite only.
"""

import signal
import subprocess
import time

import pytest
from mpi4py import MPI

from pcaps.io import CHECKPOINT
from pcaps.verify import reliability

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="starts its own processes")

#: the longest one of the runs may take (measured 5-10 s)
TIMEOUT_S = 300


def interrupted_on_a_checkpoint(scene, sets, out, ranks, steps, timeout=TIMEOUT_S):
    """Start the run, SIGTERM it once its first checkpoint exists; return its exit status.

    In place of :func:`pcaps.verify.reliability.interrupted_run`, which signals after a
    count of progress lines (printed every 0.5 s of wall time, so a fast machine may end
    the run first); ``steps`` is not used.  Fails naming the condition if the run ends
    before it or ``timeout`` seconds pass.
    """
    log = out.with_suffix(".log")
    with open(log, "w") as fh:
        proc = subprocess.Popen(reliability._command(scene, sets, out, ranks, False),
                                stdout=fh, stderr=subprocess.STDOUT,
                                env=reliability._environment(), cwd=reliability._root())
    deadline = time.monotonic() + timeout
    while not (out / CHECKPOINT).is_file():
        if proc.poll() is not None:
            pytest.fail(f"the run ended (exit status {proc.returncode}) before its first "
                        f"checkpoint: {log.read_text()[-1000:]}")
        if time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            pytest.fail(f"no checkpoint {out / CHECKPOINT} after {timeout} s")
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout=timeout)
    finally:                        # not left running when the wait fails
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole") / "run"
    scene, sets = reliability.SHEAR
    subprocess.run(reliability._command(scene, sets, out, 1, False), check=True,
                   capture_output=True, env=reliability._environment(),
                   cwd=reliability._root(), timeout=TIMEOUT_S)
    return out


@pytest.mark.parametrize("ranks, resume_ranks, tolerance",
                         [(1, 1, 1e-12), (1, 2, 1e-8),
                          # slow: pcaps verify reliability runs it (restart_shear_2_to_1)
                          pytest.param(2, 1, 1e-8, marks=pytest.mark.slow)])
def test_resumed_run_equals_the_uninterrupted_one(ranks, resume_ranks, tolerance,
                                                   uninterrupted, tmp_path, monkeypatch):
    monkeypatch.setattr(reliability, "interrupted_run", interrupted_on_a_checkpoint)
    case = reliability.restart_case(f"restart_{ranks}_to_{resume_ranks}", reliability.SHEAR,
                                    4, ranks, resume_ranks, tolerance,
                                    reference=uninterrupted, workdir=tmp_path)
    print(case["name"], case["worst_column"], case["value"], case["interrupted_at_s"])
    assert case["interrupt_status"] in (143, 1)       # 143 = 128 + SIGTERM; mpirun says 1
    # stopped after the step of the first checkpoint (t >= 1.5 ms) or the next one
    assert 1.5e-3 <= case["interrupted_at_s"] < 1.5e-2
    assert case["passed"], case
    if (ranks, resume_ranks) == (1, 1):
        assert case["value"] == 0.0                   # bit for bit
