"""PETSc TS over the Lagrangian membrane (issue 5): consistency, order, retry, adaptivity.

Serial (COMM_SELF), capsule in shear at Ca = 0.05, box 16 a0, coarse curve meshes (the
time error is what is measured).  Measured on the 2-core dev VM:
* TS BDF2 and the linearly implicit BDF2 step of ShearProblem agree to 8e-6 in D at
  k t = 0.25 (dt = 0.025), with the same area drift (2.8e-6);
* D(k t = 0.5) converges at the rate printed by ``test_bdf2_time_order`` (about 2);
* with the Newton iterations capped at 2, steps of k dt = 0.4 fail, are retried with
  a quarter of the step and grow back: the run reaches its end (fixed: 15 rejections, 32 steps;
  adaptive: 16 and 31; D within 1e-3 of k dt = 0.05).

Adaptive steps (TSAdapt basic on the TSBDF error estimate), box 8 a0, 32 cells, D at
k t = 0.5 (the start-up transient, where the time error of D peaks) against fixed steps
k dt = 0.0125 (itself within ~1.6e-5 of the limit, from k dt = 0.025 by Richardson),
measured on the 2-core VM (shared, wall times +-30%):

    run               D error   steps  rejected         wall
    fixed 0.1         -4.7e-4     10   1 (Newton)       7.2 s
    fixed 0.05        -2.2e-4     14   0                6.8 s
    fixed 0.025       -4.8e-5     24   0               10.8 s
    adaptive 1e-2     -6.4e-4      8   1 (Newton)       6.9 s
    adaptive 1e-3     -4.9e-4      9   1 (Newton)       7.5 s
    adaptive 1e-4     -2.6e-4     12   1 (error test)   7.2 s
    adaptive 1e-5     -5.9e-5     24   1 (error test)  12.1 s

(started at k dt = 0.0125).  The error is 0.5-6 times the tolerance for 1e-3..1e-5;
above 1e-3 Newton failures near k dt = 0.1 limit the step, not the tolerance.  On this
smooth transient the adaptive steps gain little over a well-chosen fixed step (12 steps
against 14 at a similar error): the step grows from 0.0125 to 0.06 after the start.
"""

import numpy as np
import pytest
from petsc4py import PETSc

from pcaps.problem import ShearProblem, ShearSetup
from pcaps.timestepper import MembraneTS
from pcaps.verify import fitted_rate

SETUP = dict(capillary=0.05, box=16.0, bulk_size=2.0)
ADAPT_SETUP = dict(capillary=0.05, box=8.0)          # the adaptive-step study (above)
ADAPT_END = 0.5


def _ts_run(dt, t_end, cells=32, scheme="bdf2", prefix="membrane_", setup=SETUP, **kw):
    pb = ShearProblem(ShearSetup(interface_cells=cells, **setup))
    mts = MembraneTS(pb, dt, scheme=scheme, prefix=prefix, **kw)
    recs = mts.solve(t_end)
    return pb, mts, recs


def _summary(dt, **kw):
    """D at ADAPT_END and the step record of a run of the adaptive-step study."""
    pb, mts, recs = _ts_run(dt, ADAPT_END, setup=ADAPT_SETUP, **kw)
    return {"D": pb.observables()["D"], "time": pb.time, "dts": [r["dt"] for r in recs],
            "rejected": mts.rejected, "newton_failures": mts.snes_failures}


@pytest.fixture(scope="module")
def adaptive_study():
    runs = {"reference": _summary(0.0125)}
    for tol in (1e-3, 1e-4):
        runs[tol] = _summary(0.0125, adaptive=True, tolerance=tol)
    return runs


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


@pytest.fixture(scope="module")
def retry_reference():
    return _ts_run(0.05, 0.4, cells=24)[0].observables()["D"]


@pytest.mark.parametrize("adaptive", [False, True], ids=["fixed", "adaptive"])
def test_failed_newton_steps_are_retried(adaptive, retry_reference):
    PETSc.Options().setValue("retry_snes_max_it", 2)
    try:
        pb, mts, _ = _ts_run(0.4, 0.4, cells=24, prefix="retry_", adaptive=adaptive,
                             tolerance=1e-3)
    finally:
        PETSc.Options().delValue("retry_snes_max_it")
    # every rejection is a Newton failure here (measured 15 fixed, 16 adaptive)
    assert mts.ts.getStepRejections() == mts.snes_failures > 0
    assert pb.time == pytest.approx(0.4, abs=1e-12)
    assert abs(pb.observables()["D"] / retry_reference - 1) < 0.01      # measured 1e-3


def test_adaptive_error_follows_the_tolerance(adaptive_study):
    ref = adaptive_study["reference"]["D"]
    err = {tol: abs(adaptive_study[tol]["D"] - ref) for tol in (1e-3, 1e-4)}
    print(f"adaptive D(k t = {ADAPT_END}) errors {err}")
    for tol, run in ((1e-3, adaptive_study[1e-3]), (1e-4, adaptive_study[1e-4])):
        assert run["time"] == pytest.approx(ADAPT_END, abs=1e-12)
        assert tol / 5 < err[tol] < 5 * tol                  # measured 0.49 and 2.6 tol
    assert err[1e-4] < 0.75 * err[1e-3]                       # measured 0.53
    # rejections are counted: one error-test failure at 1e-4, one Newton failure at 1e-3
    assert adaptive_study[1e-4]["rejected"] > adaptive_study[1e-4]["newton_failures"]
    assert adaptive_study[1e-3]["rejected"] >= adaptive_study[1e-3]["newton_failures"] > 0


def test_adaptive_steps_grow_and_save_steps(adaptive_study):
    run = adaptive_study[1e-4]
    dts = np.array(run["dts"])
    # the step grows from the start (k dt = 0.0125) to ~0.06, by at most 2 per step
    assert dts.max() > 3 * dts[0]                             # measured 5.0
    assert np.all(dts[1:] <= 2 * dts[:-1] * (1 + 1e-9))
    assert np.sum(dts) == pytest.approx(ADAPT_END, abs=1e-12)
    # fewer steps than fixed steps of a similar error (measured 12 against 14 steps,
    # errors 2.6e-4 and 2.2e-4)
    fixed = _summary(0.05)
    ref = adaptive_study["reference"]["D"]
    assert len(dts) < len(fixed["dts"])
    assert abs(run["D"] - ref) < 1.5 * abs(fixed["D"] - ref)


def test_adaptive_defaults_do_not_leak_into_the_options():
    pb = ShearProblem(ShearSetup(interface_cells=16, **ADAPT_SETUP))
    MembraneTS(pb, 0.1, adaptive=True, prefix="leak_")
    opts = PETSc.Options()
    assert not any(opts.hasName(f"leak_ts_adapt_{name}") for name in ("type", "dt_max"))
    with pytest.raises(ValueError, match="tolerance"):
        MembraneTS(pb, 0.1, adaptive=True, tolerance=0.0)
