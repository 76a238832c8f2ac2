"""The time stepper (BDF2 on a PETSc TS, Newton): consistency, order, retry, adaptivity.

Serial (COMM_SELF), the capsule in shear at Ca = 0.05, box 16 a0, coarse curve meshes
(the time error is what is measured); times in 1/k.  Measured on the 2-core dev VM:

* Newton converged to rtol 1e-10 and its first iteration alone (``-snes_type ksponly``:
  the linearly implicit BDF2 step, the Jacobian of the preconditioned residual being
  ``shift I`` at the initial guess) agree to 1e-5 in D at k t = 0.25 (k dt = 0.025);
* D(k t = 0.5) converges at the rate printed by ``test_bdf2_time_order`` (about 2);
* with the Newton iterations capped at 2 at k dt = 0.4, steps fail, are retried with a
  quarter of the step and grow back: the run reaches its end;
* adaptive steps (TSAdaptBasic's controller on the TSBDF error estimate) follow the
  tolerance and take fewer steps than fixed steps of a similar error.
"""

import re

import numpy as np
import pytest
from mpi4py import MPI
from petsc4py import PETSc

from pcaps.physics.meshmotion import CannotRemesh, MeshQualityError
from pcaps.problem import CapsuleProblem
from pcaps.timestepper import Stepper
from pcaps.verify import fitted_rate
from pcaps.verify.shear import shear_scene

#: serial computations (COMM_SELF): under mpirun each rank would repeat them alone
pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial (COMM_SELF) tests")

CA = 0.05                       #: the stepper's time is t_slow = Ca / k
ADAPT_END = 0.5


def _ts_run(dt, t_end, cells=32, box=16.0, bulk_size=2.0, prefix="capsule_", **kw):
    """Integrate to ``t_end`` with steps ``dt`` (both in 1/k)."""
    pb = CapsuleProblem(shear_scene(CA, box, bulk_size=bulk_size, interface_cells=cells),
                        PETSc.COMM_SELF, prefix=prefix)
    if "dt_max" in kw:
        kw["dt_max"] = kw["dt_max"] / CA
    st = Stepper(pb, dt / CA, **kw)
    recs = st.solve(t_end / CA)
    return pb, st, recs


def _summary(dt, **kw):
    """D at ADAPT_END and the step record of a run of the adaptive-step study (box 8)."""
    pb, st, recs = _ts_run(dt, ADAPT_END, box=8.0, bulk_size=1.0, dt_max=0.5, **kw)
    out = {"D": pb.observables()["D"], "time": pb.time * CA,
           "dts": [r["dt"] * CA for r in recs], "rejected": st.rejected,
           "newton_failures": st.solve_failures}
    st.destroy()
    pb.destroy()
    return out


@pytest.fixture(scope="module")
def adaptive_study():
    runs = {"reference": _summary(0.0125)}
    for tol in (1e-3, 1e-4):
        runs[tol] = _summary(0.0125, adaptive=True, tolerance=tol)
    return runs


def test_newton_and_its_first_iteration_agree():
    """The linearly implicit BDF2 step (one Newton iteration) against converged Newton."""
    pb, st, recs = _ts_run(0.025, 0.25)
    PETSc.Options().setValue("lin_snes_type", "ksponly")
    try:
        ref, st_ref, recs_ref = _ts_run(0.025, 0.25, prefix="lin_")
    finally:
        PETSc.Options().delValue("lin_snes_type")
    ob, ob_ref = pb.observables(), ref.observables()
    assert pb.time * CA == pytest.approx(0.25, abs=1e-12)
    assert abs(ob["D"] / ob_ref["D"] - 1) < 1e-3                # measured 1e-5
    assert abs(ob["area"] / np.pi - 1) < 1e-5
    assert max(r["newton_iterations"] for r in recs) <= 4       # measured 2-3
    assert max(r["newton_iterations"] for r in recs_ref) == 1
    for obj in (st, st_ref, pb, ref):
        obj.destroy()


@pytest.mark.parametrize("nonlinear", ["picard", "newton-krylov"])
def test_nonlinear_solvers_agree(nonlinear):
    """Every ``solver.nonlinear`` converges to the same steps; Anderson costs no more.

    Shear, dt = 0.1 / k: Picard needs 2-3 iterations a step here, so there is nothing to
    gain; the coupled scene's gain is measured by ``pcaps verify capsule``
    (``capsule_nonlinear_default``).
    """
    runs = {}
    for name in ("anderson", nonlinear):
        pb, st, recs = _ts_run(0.1, 0.3, cells=24, prefix=f"nl_{name}_".replace("-", "_"),
                               nonlinear=name)
        runs[name] = (pb.observables()["D"], pb.residual_evaluations, len(recs))
        st.destroy()
        pb.destroy()
    (d_a, evals_a, steps_a), (d_o, evals_o, steps_o) = runs["anderson"], runs[nonlinear]
    assert steps_a == steps_o
    assert d_a == pytest.approx(d_o, rel=1e-6)
    assert evals_a <= evals_o


def test_unknown_nonlinear_solver_is_refused():
    pb = CapsuleProblem(shear_scene(CA, 8.0, interface_cells=16), PETSc.COMM_SELF,
                        prefix="nl_bad_")
    with pytest.raises(ValueError, match="nonlinear must be one of anderson"):
        Stepper(pb, 0.1, nonlinear="newton")
    pb.destroy()


def test_bdf2_time_order():
    steps = (0.1, 0.05, 0.025)
    d = {}
    for dt in (*steps, 0.0125):
        pb, st, _ = _ts_run(dt, 0.5, cells=24)
        d[dt] = pb.observables()["D"]
        st.destroy()
        pb.destroy()
    errors = [abs(d[dt] - d[0.0125]) for dt in steps]
    rate = fitted_rate(steps, errors)
    print(f"BDF2 D(k t = 0.5) errors {errors}, rate {rate:.2f}")
    assert rate > 1.7


@pytest.mark.parametrize("scheme, min_rate", [("bdf3", 2.7), ("bdf4", 3.5)])
def test_higher_order_bdf(scheme, min_rate):
    """Variable-step BDF3 and BDF4 (``time.scheme``) converge at their order.

    D(k t = 0.5) against a BDF4 run at k dt = 1/160 (its own error about 3e-10).
    Measured (2-core VM): BDF3 errors 9.8e-5, 8.7e-6, 7.6e-7 at k dt = 0.1, 0.05, 0.025
    (rate 3.5), BDF4 1.4e-4, 6.1e-6, 8.4e-8 (rate 5.3, pre-asymptotic from above); BDF2
    7.1e-5 at 0.025.
    """
    steps = (0.1, 0.05, 0.025)
    d = {}
    for dt in steps:
        pb, st, _ = _ts_run(dt, 0.5, cells=24, scheme=scheme)
        d[dt] = pb.observables()["D"]
        st.destroy()
        pb.destroy()
    pb, st, _ = _ts_run(0.00625, 0.5, cells=24, scheme="bdf4")
    ref = pb.observables()["D"]
    st.destroy()
    pb.destroy()
    errors = [abs(d[dt] - ref) for dt in steps]
    rate = fitted_rate(steps, errors)
    print(f"{scheme} D(k t = 0.5) errors {errors}, rate {rate:.2f}")
    assert rate > min_rate
    assert errors[-1] < 2e-6                 # BDF2 at this step: 7.1e-5


@pytest.fixture(scope="module")
def retry_reference():
    pb, st, _ = _ts_run(0.05, 0.4, cells=24)
    out = pb.observables()["D"]
    st.destroy()
    pb.destroy()
    return out


@pytest.mark.parametrize("adaptive", [False, True], ids=["fixed", "adaptive"])
def test_failed_newton_steps_are_retried(adaptive, retry_reference):
    PETSc.Options().setValue("retry_snes_max_it", 2)
    try:
        pb, st, recs = _ts_run(0.4, 0.4, cells=24, prefix="retry_", adaptive=adaptive,
                               tolerance=1e-3, time_unit_s=CA)
    finally:
        PETSc.Options().delValue("retry_snes_max_it")
    assert st.solve_failures > 0
    assert any(r["rejections"] for r in recs)               # logged with the reason
    assert all("did not converge" in n for r in recs for n in r["rejections"]
               if "local error" not in n)
    # in the time unit given (here 1/k), the retry a quarter of the failed step
    notes = [n for r in recs for n in r["rejections"] if "did not converge" in n]
    for n in notes:
        failed, retry = re.search(r"at dt = (\S+) s; retried with (\S+) s", n).groups()
        assert float(retry) == pytest.approx(float(failed) / 4, rel=1e-2)
    assert pb.time * CA == pytest.approx(0.4, abs=1e-12)
    assert abs(pb.observables()["D"] / retry_reference - 1) < 0.02
    st.destroy()
    pb.destroy()


def test_adaptive_error_follows_the_tolerance(adaptive_study):
    ref = adaptive_study["reference"]["D"]
    err = {tol: abs(adaptive_study[tol]["D"] - ref) for tol in (1e-3, 1e-4)}
    print(f"adaptive D(k t = {ADAPT_END}) errors {err}")
    for tol, run in ((1e-3, adaptive_study[1e-3]), (1e-4, adaptive_study[1e-4])):
        assert run["time"] == pytest.approx(ADAPT_END, abs=1e-12)
        assert tol / 10 < err[tol] < 5 * tol
    assert err[1e-4] < 0.75 * err[1e-3]


def test_adaptive_steps_grow_and_save_steps(adaptive_study):
    run = adaptive_study[1e-4]
    dts = np.array(run["dts"])
    # the step grows from the start (k dt = 0.0125), by at most 2 per step
    assert dts.max() > 3 * dts[0]
    assert np.all(dts[1:] <= 2 * dts[:-1] * (1 + 1e-9))
    assert np.sum(dts) == pytest.approx(ADAPT_END, abs=1e-12)
    # fewer steps than fixed steps of a similar error
    fixed = _summary(0.05)
    ref = adaptive_study["reference"]["D"]
    assert len(dts) < len(fixed["dts"])
    assert abs(run["D"] - ref) < 1.5 * abs(fixed["D"] - ref)


def test_stepper_defaults_do_not_leak_into_the_options():
    pb = CapsuleProblem(shear_scene(CA, 8.0, interface_cells=16), PETSc.COMM_SELF,
                        prefix="leak_")
    st = Stepper(pb, 0.1, adaptive=True)
    opts = PETSc.Options()
    assert not opts.hasName("leak_snes_linesearch_type")
    with pytest.raises(ValueError, match="tolerance"):
        Stepper(pb, 0.1, adaptive=True, tolerance=0.0)
    st.destroy()
    pb.destroy()


def _fail_second_accept(pb, error: Exception) -> list[float]:
    """Make ``pb.accept`` raise ``error`` on its second call; return the steps it saw."""
    original, calls = pb.accept, []

    def accept(positions, dt, history):
        calls.append(dt)
        if len(calls) == 2:
            raise error
        return original(positions, dt, history)

    pb.accept = accept
    return calls


@pytest.mark.parametrize("remesh", [True, False])
def test_a_mesh_that_cannot_follow_the_step_retries_it_smaller(remesh):
    """A move that even a fresh mesh cannot follow retries the step with a quarter of it.

    Without remeshing the mesh itself is worn out and the run stops at once.
    """
    pb = CapsuleProblem(shear_scene(CA, 8.0, bulk_size=1.0, interface_cells=32,
                                    remesh=remesh), PETSc.COMM_SELF)
    calls = _fail_second_accept(pb, MeshQualityError("mesh motion would degrade a cell "
                                                     "(injected)"))
    st = Stepper(pb, 0.1 / CA)
    try:
        if not remesh:
            with pytest.raises(MeshQualityError, match="injected"):
                st.solve(0.2 / CA)
            assert len(calls) == 2
            return
        recs = st.solve(0.2 / CA)
        assert calls[2] == pytest.approx(0.25 * calls[1])
        assert st.rejected == 1
        assert any("injected" in note and "retried" in note for note in recs[1]["rejections"])
        assert pb.time == pytest.approx(0.2 / CA)
    finally:
        st.destroy()
        pb.destroy()


def test_a_mesh_that_cannot_be_made_stops_the_run():
    """A remesh the mesh spec refuses (the capsule at a wall) is CannotRemesh: no retry."""
    pb = CapsuleProblem(shear_scene(CA, 8.0, bulk_size=1.0, interface_cells=32),
                        PETSc.COMM_SELF)
    try:
        def refuse(*args, **kwargs):
            raise ValueError("the capsule must stay at least one interface cell inside "
                             "the walls (injected)")

        pb._mesh_around = refuse
        with pytest.raises(CannotRemesh, match="cannot remesh .* inside the walls"):
            pb.remesh()
        calls = _fail_second_accept(pb, CannotRemesh("cannot remesh (injected)"))
        st = Stepper(pb, 0.1 / CA)
        with pytest.raises(CannotRemesh):
            st.solve(0.2 / CA)
        assert len(calls) == 2
        st.destroy()
    finally:
        pb.destroy()


def test_bdf3_resumes_exactly():
    """A BDF3 run checkpointed midway and continued is the uninterrupted run (bit for bit).

    Its history holds four points (the step's formula and its error estimate); the
    checkpoint saves and the restart takes back all of them.
    """
    scene = shear_scene(CA, 8.0, bulk_size=1.0, interface_cells=16)
    options = dict(scheme="bdf3", adaptive=True, tolerance=1e-4, dt_max=10.0)

    def stepper(pb):
        return Stepper(pb, 0.0125 / CA, **options)

    with CapsuleProblem(scene, PETSc.COMM_SELF, prefix="bdf3_a_") as whole:
        st = stepper(whole)
        st.solve(0.15 / CA)             # the same landing on k t = 0.15 as the split run
        whole.refresh_solvers()         # as the checkpoint does
        st.solve(0.3 / CA)
        expected = whole.positions()
        st.destroy()
    with CapsuleProblem(scene, PETSc.COMM_SELF, prefix="bdf3_b_") as first:
        st = stepper(first)
        st.solve(0.15 / CA)
        assert len(st.history) == 4
        first.refresh_solvers()
        saved = {**first.checkpoint(), **st.checkpoint()}
        st.destroy()
    with CapsuleProblem.restore(scene, saved, PETSc.COMM_SELF, prefix="bdf3_c_") as second:
        st = stepper(second)
        st.restore(saved)
        st.solve(0.3 / CA)
        np.testing.assert_array_equal(second.positions(), expected)
        st.destroy()


def test_the_membrane_tangent_is_renewed_by_convergence_not_by_age(monkeypatch):
    """A tangent serves while the steps converge; the answer is that of fresh tangents.

    The tangent only preconditions a step (the roots of the residual do not depend on
    it): renewing it at every step (``TANGENT_REUSE = 1``) and by the default policy give
    the same D to the nonlinear tolerance, the default with fewer tangents (measured: 4
    against 14 for 14 steps, D the same to 1.3e-9).
    """
    from pcaps import membrane_step

    runs = {}
    for name, reuse in (("fresh", 1), ("default", membrane_step.TANGENT_REUSE)):
        monkeypatch.setattr(membrane_step, "TANGENT_REUSE", reuse)
        pb, st, recs = _ts_run(0.05, 0.5, cells=24)
        runs[name] = (pb.observables()["D"], pb.step.tangents, len(recs))
        st.destroy()
        pb.destroy()
    print(f"tangents: fresh {runs['fresh'][1]}, default {runs['default'][1]} for "
          f"{runs['default'][2]} steps; D {runs['fresh'][0]:.10f} {runs['default'][0]:.10f}")
    assert runs["fresh"][1] >= runs["fresh"][2]
    assert runs["default"][1] < runs["fresh"][1] / 2
    assert abs(runs["default"][0] - runs["fresh"][0]) < 1e-8
