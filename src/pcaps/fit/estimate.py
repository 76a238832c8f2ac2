"""Weighted nonlinear least squares in log-parameters, Jacobians by batches of runs.

The estimator of ``pcaps fit``, written against a *model*: a function that takes a list
of points ``z`` (log-parameters) and returns, for each, the vector of scaled residuals
``r = (predicted - observed) / sigma`` (periodic observables wrapped), or None where a
forward run failed.  A batch is evaluated at once (its runs in parallel), so the
Jacobian -- forward differences along each ``z_i`` -- costs one batch of ``n`` points.

The step is a trust-region Gauss-Newton (Levenberg-Marquardt) step from the singular
value decomposition of the scaled Jacobian ``J = U S V^T``.  After an accepted step the
Jacobian is carried along by Broyden's rank-one update (no runs); a fresh one is
computed when that model predicts a gain below :data:`REFRESH_CHI2` (near the optimum,
where its errors are as large as the step), or when a step it predicted is rejected.
The iteration stops when, with a fresh Jacobian, the Gauss-Newton step would change the
misfit by less than :data:`CONVERGED_CHI2` (in units of the noise variance):
then the point is the optimum to a small fraction of its standard error, and no trial
run is spent to confirm it.  When that gain is below :data:`REFRESH_CHI2` but not below
:data:`CONVERGED_CHI2`, the step (shorter than a standard error) is taken once and the
iteration ends there, the covariance from the fresh Jacobian of the point before (it
changes over such a step far less than its finite-difference noise).  At the optimum

* the covariance of ``z`` is ``s^2 V S^-2 V^T`` (``s^2 = 1`` when the data carry their
  standard deviations, else the residual variance ``chi^2 / (m - n)``);
* a direction ``v_j`` of the parameter space is **not determined** by the data when the
  half-width of its 95 % interval, ``q s / s_j``, exceeds ``ln(identifiable_factor)``
  (by default a factor of 10 either way) or ``s_j`` is below the numerical rank; every
  parameter with a share ``v_ij^2 > 0.1`` in such a direction is reported as not
  identifiable from these data, with no estimate.

Not collective (the model runs its own processes).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

#: the Gauss-Newton step is not taken when it lowers chi^2 / s^2 by less than this: the
#: point is then within sqrt(0.1) = 0.32 standard errors (in the metric of the
#: covariance) of the optimum, which moves a 95 % interval's coverage by less than one
#: point, and one more trial and Jacobian would cost n + 1 batches of runs
CONVERGED_CHI2 = 0.1
#: a Broyden-updated model that predicts less than this gain (in s^2) is replaced by a
#: fresh Jacobian before any further step: near the optimum its errors are of the size
#: of the step itself
REFRESH_CHI2 = 1.0
#: singular values below this fraction of the largest are the numerical null space
RANK_RTOL = 1e-8
#: a parameter with this share of an undetermined direction is not identifiable
SHARE = 0.1

Model = Callable[[Sequence[np.ndarray]], list]


class FitFailed(RuntimeError):
    """The fit cannot go on (a forward run at the current point failed)."""


@dataclass
class Estimate:
    """The outcome of :func:`least_squares` (module notes)."""

    z: np.ndarray
    residual: np.ndarray
    jacobian: np.ndarray
    chi2: float
    s2: float
    dof: int
    quantile: float
    covariance: np.ndarray
    singular_values: np.ndarray
    directions: np.ndarray                  # rows: the right singular vectors
    undetermined: list[int]                 # indices of the undetermined directions
    identifiable: np.ndarray                # per parameter
    at_bound: np.ndarray
    iterations: int
    converged: bool
    message: str
    history: list[dict] = field(default_factory=list)
    fd_step: float = 0.0
    jacobian_z: np.ndarray | None = None    # where the Jacobian's differences were taken

    @property
    def stderr_log(self) -> np.ndarray:
        """Standard errors of ``z = ln(value)``."""
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))

    def correlation(self) -> np.ndarray:
        """Return the correlation matrix of the parameters."""
        d = self.stderr_log
        with np.errstate(invalid="ignore", divide="ignore"):
            out = self.covariance / np.outer(d, d)
        return np.where(np.isfinite(out), out, np.nan)


def t_quantile(dof: int) -> float:
    """Return the two-sided 95 % quantile of Student's t with ``dof`` degrees (normal if 0)."""
    if dof <= 0:
        return 1.959963984540054
    from scipy.stats import t

    return float(t.ppf(0.975, dof))


def _jacobian(model: Model, z: np.ndarray, r: np.ndarray, h: float,
              bounds: np.ndarray) -> np.ndarray:
    """Forward differences along each ``z_i`` (backward where the bound is near)."""
    n = len(z)
    steps = np.array([h if z[i] + h <= bounds[i, 1] else -h for i in range(n)])
    points = [z + steps[i] * np.eye(n)[i] for i in range(n)]
    values = model(points)
    retry = [i for i, v in enumerate(values) if v is None]
    if retry:                                   # a failed run: the other side
        steps[retry] *= -1
        again = model([z + steps[i] * np.eye(n)[i] for i in retry])
        for i, v in zip(retry, again, strict=True):
            if v is None:
                raise FitFailed(f"the forward runs at z + {abs(h):g} e_{i} and z - "
                                f"{abs(h):g} e_{i} failed: no derivative along parameter "
                                f"{i}")
            values[i] = v
    return np.column_stack([(values[i] - r) / steps[i] for i in range(n)])


def _step(U, S, Vt, r, radius: float, keep: np.ndarray) -> np.ndarray:
    """Return the Levenberg-Marquardt step of length at most ``radius`` (directions ``keep``)."""
    g = (U.T @ r)[keep]
    s = S[keep]
    V = Vt[keep].T

    def step(lam: float) -> np.ndarray:
        return -V @ (s * g / (s * s + lam))

    full = step(0.0)
    if np.linalg.norm(full) <= radius:
        return full
    lo, hi = 0.0, float(s.max() ** 2) * 1e6 + 1.0
    while np.linalg.norm(step(hi)) > radius:
        hi *= 10.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.linalg.norm(step(mid)) > radius else (lo, mid)
    return step(hi)


def _judge(J: np.ndarray, chi2: float, dof: int, known_sigma: bool,
           identifiable_factor: float):
    """Return s^2, quantile, the SVD, the undetermined directions and the covariance."""
    U, S, Vt = np.linalg.svd(J, full_matrices=False)
    n = J.shape[1]
    S = np.concatenate([S, np.zeros(n - len(S))])
    Vt = Vt if Vt.shape[0] == n else np.linalg.svd(J)[2]
    s2 = 1.0 if known_sigma else chi2 / max(dof, 1)
    q = 1.959963984540054 if known_sigma else t_quantile(dof)
    smax = S.max() if S.size else 0.0
    undetermined = [j for j in range(n) if S[j] <= RANK_RTOL * smax or
                    q * math.sqrt(s2) / S[j] > math.log(identifiable_factor)]
    keep = [j for j in range(n) if j not in undetermined]
    cov = np.zeros((n, n))
    for j in keep:
        cov += s2 / S[j] ** 2 * np.outer(Vt[j], Vt[j])
    share = (Vt[undetermined] ** 2).max(axis=0) if undetermined else np.zeros(n)
    return s2, q, U, S, Vt, undetermined, cov, share <= SHARE


class _Iteration:
    """The state of :func:`least_squares`: the point, its residual and the Jacobian.

    ``fresh`` says whether ``J`` is finite differences at ``z`` or a Broyden update of
    them along the accepted steps since (costs no run; the estimates and covariance are
    always taken from a fresh one).
    """

    def __init__(self, model: Model, z: np.ndarray, r: np.ndarray, box: np.ndarray,
                 fd_step: float, radius: float, known_sigma: bool, factor: float, log):
        self.model, self.z, self.r, self.box = model, z, r, box
        self.fd_step, self.radius, self.known_sigma, self.factor = fd_step, radius, \
            known_sigma, factor
        self.log = log
        self.jacobians = 0
        self.J = self.fresh_jacobian()
        self.history = [{"z": z.tolist(), "chi2": float(r @ r), "accepted": True}]

    def fresh_jacobian(self) -> np.ndarray:
        """Finite differences at ``z`` (one batch of ``n`` points)."""
        self.jacobians += 1
        self.fresh = True
        self.jacobian_z = self.z.copy()
        return _jacobian(self.model, self.z, self.r, self.fd_step, self.box)

    def judge(self):
        """Return s^2, the SVD, the directions stepped along, and the predicted gain."""
        n = len(self.z)
        chi2 = float(self.r @ self.r)
        s2, q, U, S, Vt, undetermined, cov, ok = _judge(self.J, chi2, len(self.r) - n,
                                                       self.known_sigma, self.factor)
        # with the data's own sigma the judgement holds from the start: an undetermined
        # direction is not moved along (not fitted); else only the numerical null space
        keep = np.array([(j not in undetermined) if self.known_sigma
                         else S[j] > RANK_RTOL * S.max() for j in range(n)])
        predicted = float(np.sum(((U.T @ self.r)[keep]) ** 2)) if keep.any() else 0.0
        return s2, U, S, Vt, keep, predicted

    def try_steps(self, U, S, Vt, keep, tries: int = 6) -> bool:
        """Trial steps (up to ``tries``, the trust radius adapting); whether one was accepted."""
        chi2 = float(self.r @ self.r)
        for _ in range(tries):
            dz = _step(U, S, Vt, self.r, self.radius, keep)
            trial = np.clip(self.z + dz, self.box[:, 0], self.box[:, 1])
            (rt,) = self.model([trial])
            model_r = self.r + self.J @ (trial - self.z)
            gain = chi2 - float(model_r @ model_r)
            actual = chi2 - float(rt @ rt) if rt is not None else -math.inf
            self.history.append({"z": trial.tolist(), "chi2": None if rt is None else
                                 float(rt @ rt), "accepted": actual > 0})
            rho = actual / gain if gain > 0 else -1.0
            self.log(f"step |dz| {np.linalg.norm(trial - self.z):.3g} (radius "
                     f"{self.radius:.3g}, {'fresh' if self.fresh else 'Broyden'} Jacobian):"
                     f" chi2 {chi2:.4g} -> {'failed run' if rt is None else f'{rt @ rt:.4g}'}"
                     f" (gain ratio {rho:.2f})")
            if rho < 0.25:
                self.radius = max(self.radius / 4.0, 1e-3)
            elif rho > 0.75 and np.linalg.norm(dz) > 0.9 * self.radius:
                self.radius *= 2.0
            if actual > 0:
                step = trial - self.z
                # Broyden's update: the model reproduces the residual change of the step
                self.J = self.J + np.outer(rt - self.r - self.J @ step, step) / (step @ step)
                self.z, self.r, self.fresh = trial, rt, False
                return True
            if not self.fresh:          # a poor model: finite differences again first
                self.J = self.fresh_jacobian()
                return True
        return False


def _noise_floor(r: np.ndarray, noise: np.ndarray | None) -> float:
    """Return the noise of chi^2 = |r|^2 from the noise of each residual (first order)."""
    return 0.0 if noise is None else float(2.0 * np.linalg.norm(r * noise))


def least_squares(model: Model, z0: Sequence[float] | np.ndarray,
                  bounds: Sequence[tuple[float, float]], *, known_sigma: bool,
                  fd_step: float = 0.02, radius: float = 2.0, max_iterations: int = 8,
                  identifiable_factor: float = 10.0,
                  residual_noise: np.ndarray | None = None,
                  log: Callable[[str], None] = lambda text: None) -> Estimate:
    """Minimise ``|r(z)|^2`` from ``z0`` within ``bounds`` (module notes).

    Between fresh finite-difference Jacobians the model is carried along the accepted
    steps by Broyden's rank-one update (no runs); a fresh Jacobian is computed when the
    updated model says the point is converged (and the fresh one must agree) or when it
    predicts a step that is then rejected.

    Parameters
    ----------
    model : callable
        ``model(points) -> [residual vector or None, ...]``, one batch at a time.
    z0 : sequence of float
        The start (log-parameters); inside ``bounds``.
    bounds : sequence of (float, float)
        The bounds of each ``z_i`` (infinite where there is none).
    known_sigma : bool
        Whether the residuals are scaled by the data's standard deviations (``s^2 = 1``)
        or by a common unknown factor estimated from them.
    fd_step : float
        The finite-difference step in ``z`` (a relative change of the parameter).
    radius : float
        The first trust radius in ``z`` (2: a factor e^2).
    max_iterations : int
        The most fresh Jacobians.
    identifiable_factor : float
        A direction whose 95 % interval is wider than this factor either way is not
        determined by the data.
    residual_noise : array, optional
        The forward runs' own noise of each scaled residual: a gain below the misfit's
        noise ``2 |r * residual_noise|`` cannot be resolved by the runs and counts as
        converged (the threshold is the larger of it and :data:`CONVERGED_CHI2` s^2).
    log : callable
        Called with a line of progress.
    """
    z = np.asarray(z0, dtype=float)
    box = np.asarray(bounds, dtype=float)
    (r,) = model([z])
    if r is None:
        raise FitFailed("the forward runs at the start failed")
    m, n = len(r), len(z)
    log(f"start: chi2 {r @ r:.4g} ({m} observations, {n} parameters)")
    state = _Iteration(model, z, r, box, fd_step, radius, known_sigma, identifiable_factor,
                       log)
    converged, message, steps = False, "", 0
    while True:
        s2, U, S, Vt, keep, predicted = state.judge()
        if not keep.any():
            message = "the data determine no direction of the parameters"
        elif not state.fresh and predicted < REFRESH_CHI2 * s2:
            state.J = state.fresh_jacobian()
            continue
        elif predicted < (floor := max(CONVERGED_CHI2 * s2, _noise_floor(state.r,
                                                                         residual_noise))):
            converged = True
            message = (f"converged: the Gauss-Newton step would lower chi2 by "
                       f"{predicted:.2g} < {floor:.2g} (the larger of {CONVERGED_CHI2} s^2 "
                       f"and the forward runs' noise of chi2)")
        elif predicted < REFRESH_CHI2 * s2:
            # the last step, smaller than a standard error: taken once, not refreshed
            fresh, fresh_z = state.J.copy(), state.jacobian_z
            converged = True
            if state.try_steps(U, S, Vt, keep, tries=1):
                message = (f"converged: the last Gauss-Newton step (gain {predicted:.2g} < "
                           f"{REFRESH_CHI2} s^2) taken with the fresh Jacobian of the "
                           f"point before")
            else:
                message = (f"converged: the last Gauss-Newton step (gain {predicted:.2g} < "
                           f"{REFRESH_CHI2} s^2) does not lower the misfit: within the "
                           f"forward runs' noise")
            state.J, state.fresh, state.jacobian_z = fresh, True, fresh_z
        elif state.jacobians > max_iterations:
            message = f"stopped after {max_iterations} Jacobians (not converged)"
        elif state.try_steps(U, S, Vt, keep):
            steps += 1
            continue
        else:
            message = "no step lowers the misfit (the trust radius shrank to nothing)"
        break
    if not state.fresh:
        state.J = state.fresh_jacobian()
    z, r, J = state.z, state.r, state.J
    chi2 = float(r @ r)
    s2, q, U, S, Vt, undetermined, cov, ok = _judge(J, chi2, m - n, known_sigma,
                                                   identifiable_factor)
    at_bound = np.isclose(z, box[:, 0], atol=1e-9) | np.isclose(z, box[:, 1], atol=1e-9)
    return Estimate(z, r, J, chi2, s2, m - n, q, cov, S, Vt, undetermined, ok, at_bound,
                    state.jacobians, converged, message, state.history, fd_step,
                    state.jacobian_z)
