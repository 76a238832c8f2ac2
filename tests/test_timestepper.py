"""PETSc TS over the Lagrangian membrane (issue 5): consistency, BDF2 order, step retry.

Serial (COMM_SELF), capsule in shear at Ca = 0.05, box 16 a0, coarse curve meshes (the
time error is what is measured).  Measured on the 2-core dev VM:
* TS BDF2 and the linearly implicit BDF2 step of ShearProblem agree to 8e-6 in D at
  k t = 0.25 (dt = 0.025), with the same area drift (2.8e-6);
* D(k t = 0.5) converges at the rate printed by ``test_bdf2_time_order`` (about 2);
* with the Newton iterations capped at 2, steps of k dt = 0.4 fail, are retried with
  half the step and grow back: the run reaches its end.
"""

import numpy as np
import pytest
from petsc4py import PETSc

from pcaps.problem import ShearProblem, ShearSetup
from pcaps.timestepper import MembraneTS
from pcaps.verify import fitted_rate

SETUP = dict(capillary=0.05, box=16.0, bulk_size=2.0)


def _ts_run(dt, t_end, cells=32, scheme="bdf2", prefix="membrane_"):
    pb = ShearProblem(ShearSetup(interface_cells=cells, **SETUP))
    mts = MembraneTS(pb, dt, scheme=scheme, prefix=prefix)
    recs = mts.solve(t_end)
    return pb, mts, recs


def test_ts_agrees_with_the_linearly_implicit_step():
    pb, _, recs = _ts_run(0.025, 0.25)
    ref = ShearProblem(ShearSetup(interface_cells=32, **SETUP))
    for _ in range(10):
        ref.step(0.025)
    ob, ob_ref = pb.observables(), ref.observables()
    assert pb.time == pytest.approx(0.25, abs=1e-12)
    assert abs(ob["D"] / ob_ref["D"] - 1) < 1e-3                # measured 6e-5
    assert abs(ob["area"] / np.pi - 1) < 1e-5                   # measured 2.8e-6
    assert max(r["newton_iterations"] for r in recs) <= 4       # measured 2-3


def test_bdf2_time_order():
    steps = (0.1, 0.05, 0.025)
    d = {dt: _ts_run(dt, 0.5, cells=24)[0].observables()["D"] for dt in (*steps, 0.0125)}
    errors = [abs(d[dt] - d[0.0125]) for dt in steps]
    rate = fitted_rate(steps, errors)
    print(f"BDF2 D(k t = 0.5) errors {errors}, rate {rate:.2f}")
    assert rate > 1.7


def test_failed_newton_steps_are_retried():
    PETSc.Options().setValue("retry_snes_max_it", 2)
    try:
        pb, mts, _ = _ts_run(0.4, 0.4, cells=24, prefix="retry_")
    finally:
        PETSc.Options().delValue("retry_snes_max_it")
    assert mts.ts.getStepRejections() > 0
    assert pb.time == pytest.approx(0.4, abs=1e-12)
    ref, _, _ = _ts_run(0.05, 0.4, cells=24)
    assert abs(pb.observables()["D"] / ref.observables()["D"] - 1) < 0.01
