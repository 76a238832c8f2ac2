"""Exact restart: SIGTERM, checkpoint, --resume equals the uninterrupted run.

The shear scene on a small mesh with adaptive steps and two remeshes
(:data:`pcaps.verify.reliability.SHEAR`), interrupted by SIGTERM once its first periodic
checkpoint exists (at 10 % of the end time, a few steps in): resumed on the same rank
count it is the uninterrupted run to 1e-12 (bit for bit, measured), resumed from 1 rank
on 2 (and, slow, from 2 on 1) it agrees to 1e-8.  ``pcaps verify reliability`` adds
2 -> 2 ranks and the coupled scene.  The runs are processes of their own (and mpirun),
so this module runs from the serial suite only.
"""

import subprocess

import pytest
from mpi4py import MPI

from pcaps.verify import reliability

pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="starts its own processes")

#: the longest one of the runs may take (measured 5-10 s)
TIMEOUT_S = 300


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
                                                   uninterrupted, tmp_path):
    case = reliability.restart_case(f"restart_{ranks}_to_{resume_ranks}", reliability.SHEAR,
                                    ranks, resume_ranks, tolerance,
                                    reference=uninterrupted, workdir=tmp_path,
                                    timeout=TIMEOUT_S)
    print(case["name"], case["worst_column"], case["value"], case["interrupted_at_s"])
    assert case["interrupt_status"] in (143, 1)       # 143 = 128 + SIGTERM; mpirun says 1
    # stopped after the step of the first checkpoint (t >= 1.5 ms) or the next one
    assert 1.5e-3 <= case["interrupted_at_s"] < 1.5e-2
    assert case["passed"], case
    if (ranks, resume_ranks) == (1, 1):
        assert case["value"] == 0.0                   # bit for bit
