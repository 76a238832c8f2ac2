"""``pcaps fit``: the fit of a :class:`~pcaps.fit.problem.FitProblem`, start to report.

:func:`run_fit` writes the definition, runs the start point (one forward run per row,
in parallel), measures the forward runs' numerical noise and chooses the
finite-difference step from it, runs the estimator (:mod:`pcaps.fit.estimate`) on the
forward runs (:mod:`pcaps.fit.forward`) and writes the report (:mod:`pcaps.fit.report`).

The noise of a steady value is how much it still moved over the steady window of its run
(``summary.json``: ``capsule.steady_criterion``): a run stops when D, theta and omega_tt
vary by less than ``time.steady_tolerance`` over the window, so its steady values carry
an error of that order, which changes from one parameter point to the next as the
stopping step does.  A forward difference with step ``h`` has a noise error ``~ 2 eps /
h`` and a truncation error ``~ h`` (relative), so ``h = 2 sqrt(eps)`` (between
:data:`FD_STEP_MIN` and :data:`FD_STEP_MAX`) balances them; ``--fd-step`` sets it.
Not collective.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from pcaps.fit.estimate import Estimate, FitFailed, least_squares
from pcaps.fit.forward import ForwardRuns, Outcome
from pcaps.fit.problem import FitProblem

FD_STEP_MIN = 0.01
FD_STEP_MAX = 0.1


def relative_noise(problem: FitProblem, outcomes: list[Outcome]) -> float:
    """Return the largest settling of a steady value over its run's window, relative to it.

    An orientation's settling is taken relative to 1 rad; a series row has none (its
    values are interpolated in time, not read at a stopping step).
    """
    eps = 0.0
    for row, out in zip(problem.observations.rows, outcomes, strict=True):
        if out.predicted is None or row.times is not None:
            continue
        for name, settle in out.settling.items():
            value = abs(out.predicted[name][0])
            ref = 1.0 if name == "theta_rad" else max(value, 1e-300)
            eps = max(eps, settle / ref)
    return eps


def residual_noise(problem: FitProblem, outcomes: list[Outcome]) -> np.ndarray:
    """Return each scaled residual's noise: its run's settling over its sigma (or scale)."""
    out = []
    for row, o in zip(problem.observations.rows, outcomes, strict=True):
        for name, values in row.observed.items():
            for k in range(len(values)):
                settle = o.settling.get(name, 0.0) if o.predicted is not None else 0.0
                out.append(settle / problem.sigma(row, name, k))
    return np.array(out)


def choose_fd_step(eps: float) -> float:
    """Return the forward-difference step in log-parameters for a relative noise ``eps``."""
    return float(min(max(2.0 * math.sqrt(eps), FD_STEP_MIN), FD_STEP_MAX))


def make_model(problem: FitProblem, forward: ForwardRuns):
    """Return the estimator's model: a batch of points -> residual vectors (None: a run failed)."""
    def model(points):
        requests = [q for z in points for q in problem.requests(np.asarray(z))]
        outcomes = forward.evaluate(requests)
        k = len(problem.observations.rows)
        return [problem.residuals([o.predicted for o in outcomes[i * k:(i + 1) * k]])
                for i in range(len(points))]
    return model


def run_fit(problem: FitProblem, jobs: int = 1, *, case_timeout: float | None = None,
            fd_step: float | None = None, max_iterations: int = 8,
            identifiable_factor: float = 10.0, profile_points: int = 0, warm: bool = True,
            log: Callable[[str], None] = print, env: dict | None = None) -> dict:
    """Fit ``problem``; write ``fit.json``, ``fit.md`` and plots; return ``fit.json``'s dict.

    Parameters
    ----------
    problem : FitProblem
        The checked fit.
    jobs : int
        Forward runs at a time (one per core).
    case_timeout : float, optional
        Seconds one forward run may take.
    fd_step : float, optional
        The finite-difference step in log-parameters (default: from the measured noise).
    max_iterations : int
        The most Jacobians.
    identifiable_factor : float
        See :func:`pcaps.fit.estimate.least_squares`.
    profile_points : int
        Forward runs on each side of the optimum along each parameter for the misfit
        profiles (at 1, 2, ... standard errors); 0: the profiles show the quadratic
        model and the finite-difference runs only.
    warm : bool
        Start a steady forward run from the nearest finished run of its row
        (:class:`~pcaps.fit.forward.ForwardRuns`); False: every run from rest.
    log : callable
        Called with each line of progress.
    env : dict, optional
        More environment variables of the forward runs.

    Raises
    ------
    FitFailed
        When a forward run at the start, or both runs of a derivative, failed.
    """
    from pcaps.fit.report import write_report

    t0 = time.perf_counter()
    problem.write_definition()
    forward = ForwardRuns(problem.scene_path, problem.sets, problem.outdir, jobs,
                          case_timeout, log, env=env, warm=warm)
    model = make_model(problem, forward)
    z0 = problem.start()
    log(f"fit {problem.outdir}: {len(problem.parameters)} parameters, "
        f"{problem.observations.count()} observed values in "
        f"{len(problem.observations.rows)} rows, {jobs} run(s) at a time")
    if forward.steady_sets:
        log(f"steady rows run with --set {' '.join(forward.steady_sets)} (the scene leaves "
            f"them unsaid; pcaps.fit.forward's notes say why)")
    start = forward.evaluate(problem.requests(z0))
    failed = [f"row {row.index + 1} ({row.label}): {o.error} (log: "
              f"{problem.outdir / o.folder}.log)"
              for row, o in zip(problem.observations.rows, start, strict=True)
              if o.predicted is None]
    if failed:
        raise FitFailed("the forward runs at the start failed: " + "; ".join(failed))
    eps = relative_noise(problem, start)
    step = fd_step if fd_step is not None else choose_fd_step(eps)
    log(f"forward-run noise (settling over the steady window): {eps:.2g} relative; "
        f"finite-difference step {step:.3g} in log-parameters")
    est = least_squares(model, z0, problem.bounds(), known_sigma=problem.known_sigma,
                        fd_step=step, max_iterations=max_iterations,
                        identifiable_factor=identifiable_factor,
                        residual_noise=residual_noise(problem, start), log=log)
    profiles = _profiles(problem, est, model, profile_points)
    wall = time.perf_counter() - t0
    out = write_report(problem, est, forward, profiles, noise=eps, wall_s=wall)
    log(f"{est.message}; {forward.count} forward runs ({forward.started} run now, "
        f"{forward.wall_total():.0f} s of run time), {wall:.0f} s")
    return out


def _profiles(problem: FitProblem, est: Estimate, model, points: int) -> list[dict]:
    """Return the misfit along each parameter through the optimum.

    Two curves of the local (Gauss-Newton) model: the *profile*, chi^2 with the other
    parameters re-fitted (``chi2 + s^2 d^2 / C_ii``: it reaches ``chi2 + q^2 s^2`` at the
    95 % bounds), and the *slice*, the others held (which the finite-difference run and
    the ``--profile`` runs sample).
    """
    n = len(est.z)
    out = []
    for i in range(n):
        se = est.stderr_log[i] if est.identifiable[i] and est.stderr_log[i] > 0 else 0.1
        offsets = [k * se for k in range(-points, points + 1) if k != 0]
        zs = [est.z + d * np.eye(n)[i] for d in offsets]
        box = problem.bounds()[i]
        zs = [z for z in zs if box[0] <= z[i] <= box[1]]
        values = model(zs) if zs else []
        runs = [(float(z[i] - est.z[i]), float(r @ r)) for z, r in zip(zs, values, strict=True)
                if r is not None]
        step = est.fd_step if est.z[i] + est.fd_step <= box[1] else -est.fd_step
        fd = est.residual + est.jacobian[:, i] * step
        fd_run = est.jacobian_z is not None and bool(np.array_equal(est.jacobian_z, est.z))
        cii = est.covariance[i, i]
        out.append({"parameter": problem.parameters[i].key, "runs": runs,
                    "fd_offset": step, "optimum_chi2": est.chi2,
                    # the profile: chi2 with the other parameters re-fitted (linearized)
                    "profile_curvature": float(est.s2 / cii) if cii > 0 else None,
                    # the slice: chi2 with the other parameters held
                    "curvature": float(est.jacobian[:, i] @ est.jacobian[:, i]),
                    "slope": float(2 * est.jacobian[:, i] @ est.residual),
                    "fd_chi2": float(fd @ fd), "fd_is_run": fd_run})
    return out
