"""The one time stepper: variable-step BDF (order 1-4) on a PETSc TS, Newton steps, retries.

:class:`Stepper` integrates the membrane of a :class:`pcaps.problem.CapsuleProblem`,
whose state is the membrane node positions ``X`` (2 per node, in the membrane's fixed
node numbering, so remeshing leaves the history valid), ``X' = V(X)``.

The step
--------
Variable-step BDF2 with step ratio ``w = dt_n / dt_{n-1}``: ``X = X* + beta dt V(X)``,
``X* = ((1+w)^2 x^n - w^2 x^{n-1}) / (1+2w)``, ``beta = (1+w) / (1+2w)`` (BDF1, implicit
Euler, on the first step and with ``scheme = "euler"``).  ``scheme = "bdf3"`` /
``"bdf4"``: the variable-step BDF of order k, ``a0 X + sum_j a_j x^{n+1-j} = V(X)`` with
``a`` the weights of the derivative at the new time of the interpolant through the new
and the k last points (``shift = a0``, ``X* = -sum_j a_j x^{n+1-j} / a0``), the frozen
geometry the extrapolation through the k last points (error ``O(dt^k)``); the start
takes orders 1, 2, ... as the history grows, and an adaptive step grows by at most
:data:`GROWTH` (zero stability of variable steps).  Each step solves the BDF
residual ``shift (X - X*) - V(X) = 0``, ``shift = 1 / (beta dt)``, in the problem's
preconditioned form :meth:`CapsuleProblem.residual` ``G``: the Stokes operator is frozen
on the geometry extrapolated to the end of the step, ``x_p = x^n + w (x^n - x^{n-1})``
(second-order close to ``X``, so BDF2 keeps its order), ``M = A + K0 B / shift`` with the
membrane tangent at the initial guess is factored once (:meth:`CapsuleProblem.freeze`),
and the membrane load is evaluated on ``X`` itself.  ``G``'s Jacobian is ``shift I`` at
the initial guess (the extrapolation of the history), so the SNES solves the
*fixed-point form* ``F(X) = G(X) / shift = X - Phi(X)`` (units of the positions; its
norm is the ``residual_membrane`` column), whose Jacobian there is the identity, to
rtol 1e-10 (1e-8 coupled):

* ``"picard"``: Newton with that identity Jacobian (``newtonls``, full steps, at most
  12 iterations): chord iterations ``X <- Phi(X)``, one residual evaluation each; the
  first is the linearly implicit BDF2 step.  Converges at the rate of what the frozen
  operator misses: the change of the membrane tangent within the step and, in the
  coupled scene, the shape dependence of the acoustic load, which the frozen operator
  does not hold at all (issue 12's note: 3-7 iterations at 1 ms, divergence at 2 ms).
* ``"anderson"`` (default): the same iterations with Anderson mixing of the last 5
  (``SNESANDERSON``, at most 20 iterations): the secant information of the earlier
  iterates stands in for the missing Jacobian, at no extra residual evaluation.
* ``"newton-krylov"``: Jacobian-free Newton-Krylov (``-snes_mf_operator``, GMRES with
  Eisenstat-Walker tolerances, the identity as preconditioner): quadratic, but every
  Krylov iteration is a residual evaluation.

Measured on the coarse coupled demo (phi = 15 pi/64, 6 ms at dt = 2 ms, 2-core VM with a
test suite on the other core): picard 84 residual evaluations and 112 s (2 steps
rejected: DIVERGED_MAX_IT at 2 ms), newton-krylov 103 evaluations and 97 s (none
rejected), anderson 45 evaluations and 54 s (none rejected); Broyden (``SNESQN``) was
slower than Picard.  Every choice can be overridden from the command line
(``-capsule_snes_type``, ``-capsule_snes_anderson_m``, ...).

Why pcaps' own BDF2 (a TS of type ``python``) rather than TSBDF: the history must be
pcaps'.  An ALE remap moves the nodes along the curve and transports the positions of
the earlier steps with the material (:meth:`CapsuleProblem.accept`), and a checkpoint
saves the history and the step size so that a resumed run continues exactly; TSBDF keeps
its history in a private structure and restarts with a BDF1 half-step after every
set-up.  The TS still provides the time loop, ``-capsule_ts_monitor``,
``-capsule_ts_max_steps`` and the options prefix (``capsule_ts_``, ``capsule_snes_``,
``capsule_ksp_``).

Step sizes
----------
Fixed steps (default): the run starts with ``dt/16, dt/16, dt/8, dt/4, dt/2`` (a cheap
first-order start, together ``dt``, so the later steps lie on the ``dt`` grid) and goes
on with ``dt``; the last step lands on the end time (two equal halves of the rest when
one step would overshoot and a remainder would be small, TSAdapt's match-step rule).  Adaptive steps
(``adaptive=True``): the local error estimate of TSBDF (the difference between the BDF2
solution and the BDF3 formula through one more history point), in the RMS norm with
``atol = tolerance`` on the node positions (``rtol = 0``: the positions are measured in
``a0`` from the box corner), and the controller of TSAdaptBasic: accept when the
weighted error is <= 1, next step ``dt min(2, max(0.1, 0.9 err^(-1/3)))`` (0.45 after a
rejection), within ``[dt_min, dt_max]``; a step at ``dt_min`` is accepted whatever its
error.  A failed Newton or linear solve (:class:`pcaps.solvers.ConvergenceError`) retries
the step with a quarter of it; after ``max_failures`` failures in one step the stepper
raises :class:`ConvergenceError` naming the time and what to try.  A step whose move
even a fresh mesh cannot follow (:class:`~pcaps.stepping.StepRejected`, e.g.
:class:`~pcaps.physics.meshmotion.MeshQualityError`, from
:meth:`CapsuleProblem.accept`, which leaves the state of the start of the step) is
retried the same way when remeshing is on; without remeshing it ends the run.

Why the elementary controller (measured, docs/results/step_controller.json): on the
coupled tank-treading capsule (coarse mesh, tolerance 1e-4) Soederlind's PI.4.2 and H211b
filters took 113 and 121 step attempts where this one took 114 for the same 3 s.  The
estimate there is a genuine third-order term (a step tried at dt/2 from the same history
has 3.5x less) that oscillates by 10x with a period of 0.45-0.7 s (omega_tt of the same
run oscillates with its 0.7 s remesh cycle, docs/results/long_runs.json): the steps follow
the discrete node trajectories, which no filter smooths.  The accepted step's estimate
is the ``local_error`` column of ``timeseries.csv``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from petsc4py import PETSc

from pcaps import faults, solvers
from pcaps.solvers import ConvergenceError, OptionsManager
from pcaps.stepping import SteppedProblem, StepRejected

#: nonlinear solvers of a step (``solver.nonlinear``; module docstring)
NONLINEAR = ("anderson", "picard", "newton-krylov")
#: iteration limits (a Picard or Anderson iteration costs one residual evaluation)
MAX_ITERATIONS = {"anderson": 20, "picard": 12, "newton-krylov": 12}
#: depth of the Anderson mixing (earlier iterates kept)
ANDERSON_DEPTH = 5
#: factor of a step retried after a failed solve
FAILED_SOLVE_SCALE = 0.25
#: controller constants (TSAdaptBasic's defaults; BDF clips the growth at 2)
SAFETY, REJECT_SAFETY, CLIP_LOW, CLIP_HIGH = 0.9, 0.5, 0.1, 2.0

#: the schemes by ``time.scheme``: their order
SCHEMES = {"euler": 1, "bdf2": 2, "bdf3": 3, "bdf4": 4}
#: the largest growth of the adaptive step after a step of each order: variable-step
#: BDF2 is zero stable on any grid, BDF3 while the ratios stay below 2.553 (Li & Liao,
#: "Stability of variable-step BDF2 and BDF3 methods", 2022), so 1.5 keeps a margin;
#: for BDF4 no bound that general is known, and 1.2 is the conservative ratio of the
#: zero-stability analyses of variable-step BDF (Calvo, Grande & Grigorieff 1990)
GROWTH = {1: CLIP_HIGH, 2: CLIP_HIGH, 3: 1.5, 4: 1.2}


def _lagrange_derivative(times: np.ndarray, t: float) -> np.ndarray:
    """Weights of the derivative at ``t`` of the Lagrange interpolant through ``times``."""
    n = len(times)
    out = np.zeros(n)
    for k in range(n):
        for j in range(n):
            if j == k:
                continue
            term = 1.0 / (times[k] - times[j])
            for i in range(n):
                if i not in (j, k):
                    term *= (t - times[i]) / (times[k] - times[i])
            out[k] += term
    return out


def _lagrange_values(times: np.ndarray, t: float) -> np.ndarray:
    """Weights of the Lagrange interpolant through ``times`` at ``t``."""
    out = np.ones(len(times))
    for k in range(len(times)):
        for j in range(len(times)):
            if j != k:
                out[k] *= (t - times[j]) / (times[k] - times[j])
    return out


class Stepper:
    """Integrate a time-dependent :class:`~pcaps.problem.CapsuleProblem` (collective).

    Parameters
    ----------
    problem : pcaps.stepping.SteppedProblem
        The problem (:class:`pcaps.problem.CapsuleProblem`): its callbacks and
        attributes of the protocol are the only things the stepper uses.
    dt : float
        Step (scaled time); the first step of an adaptive run.
    scheme : {"bdf2", "bdf3", "bdf4", "euler"}
        Variable-step BDF of order 2, 3, 4, or implicit Euler (:data:`SCHEMES`).
    adaptive : bool
        Error-controlled steps (module docstring).
    tolerance : float
        Local error tolerance of adaptive steps, on the node positions (mesh units).
    dt_min, dt_max : float or None
        Step limits of adaptive steps (default ``1e-5 dt`` and ``max(dt, 10 dt)``).
    callback : callable, optional
        ``callback(problem, info)`` after each accepted step.
    max_failures : int
        Failed solves allowed within one step before the run stops.
    nonlinear : {"anderson", "picard", "newton-krylov"}
        The nonlinear solve of a step (module docstring).
    time_unit_s : float, optional
        Seconds per unit of the stepper's time, for the messages of failed steps.
    """

    def __init__(self, problem: SteppedProblem, dt: float, *, scheme: str = "bdf2",
                 adaptive: bool = False, tolerance: float = 1e-4, dt_min: float | None = None,
                 dt_max: float | None = None, callback: Callable | None = None,
                 max_failures: int = 8, nonlinear: str = "anderson",
                 time_unit_s: float | None = None):
        if scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {', '.join(SCHEMES)}, got {scheme!r}")
        if nonlinear not in NONLINEAR:
            raise ValueError(f"nonlinear must be one of {', '.join(NONLINEAR)}, "
                             f"got {nonlinear!r}")
        if not tolerance > 0:
            raise ValueError(f"tolerance must be > 0, got {tolerance!r}")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        self.problem = pb = problem
        self.dt = float(dt)
        self.order = SCHEMES[scheme]
        self.adaptive = bool(adaptive)
        self.tolerance = float(tolerance)
        self.dt_min = 1e-5 * self.dt if dt_min is None else float(dt_min)
        self.dt_max = max(self.dt, 10 * self.dt if dt_max is None else float(dt_max))
        self.callback = callback
        self.max_failures = int(max_failures)
        self.nonlinear = nonlinear
        self.time_unit_s = time_unit_s
        self.prefix = pb.prefix
        #: (time, positions (nn, 2)) of the accepted steps, newest first (at most order + 1:
        #: the points of the step's formula and of its error estimate)
        self.history: list[tuple[float, np.ndarray]] = []
        self.next_dt: float | None = None
        self.records: list[dict] = []
        self.rejected = 0
        self.solve_failures = 0
        self.stopped = False
        self._info: dict | None = None
        comm = PETSc.COMM_SELF          # the membrane state is replicated on every rank
        self.n = pb.state_size
        ts = PETSc.TS().create(comm=comm)
        ts.setOptionsPrefix(self.prefix)
        ts.setType(PETSc.TS.Type.PYTHON)
        ts.setPythonContext(_Step(self))
        ts.setPostStep(self._poststep)
        ts.setExactFinalTime(PETSc.TS.ExactFinalTime.MATCHSTEP)
        snes = ts.getSNES()
        snes.setType("anderson" if nonlinear == "anderson" else "newtonls")
        snes.setTolerances(rtol=pb.newton_rtol, atol=1e-12,
                           max_it=MAX_ITERATIONS[nonlinear])
        self._f = PETSc.Vec().createSeq(self.n, comm=comm)
        snes.setFunction(self._residual, self._f)
        jac = PETSc.Mat().createPython([self.n, self.n], context=_Identity(), comm=comm)
        jac.setUp()
        self._jac = jac
        snes.setJacobian(self._jacobian, jac, jac)
        ksp = snes.getKSP()
        ksp.getPC().setType("none")
        ksp.setType("preonly")
        defaults: dict = {"snes_linesearch_type": "basic"}   # full steps
        if nonlinear == "anderson":
            defaults["snes_anderson_m"] = ANDERSON_DEPTH
        elif nonlinear == "newton-krylov":
            defaults.update({"snes_mf_operator": True, "ksp_type": "gmres",
                             "snes_ksp_ew": True})
        with OptionsManager(self.prefix, defaults).inserted():
            ts.setFromOptions()
            snes.setFromOptions()
        self.ts, self.snes = ts, snes

    def destroy(self) -> None:
        """Free the TS, its SNES and vectors (not collective: on COMM_SELF)."""
        solvers.destroy(self.ts, self._f, self._jac)
        self.ts = self.snes = None

    # -- vectors <-> node arrays ----------------------------------------------------------
    @staticmethod
    def _nodes(vec: PETSc.Vec) -> np.ndarray:
        return vec.getArray(readonly=True).reshape(-1, 2).copy()

    @staticmethod
    def _fill(vec: PETSc.Vec, nodes: np.ndarray) -> None:
        vec.getArray()[:] = np.asarray(nodes).ravel()

    # -- one step --------------------------------------------------------------------------
    def _coefficients(self, dt: float) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
        """``X*``, ``beta``, the initial guess and the frozen geometry of a step ``dt``."""
        (t_n, x_n), *older = self.history
        guess = self._guess(t_n + dt)
        order = min(self.order, len(self.history))       # the start builds the history up
        if order == 1:
            return x_n, 1.0, guess, x_n
        if order == 2:
            # the closed form of the variable-step BDF2 (the general formula below gives
            # the same to round-off; this keeps the BDF2 runs' numbers bit for bit)
            t_m, x_m = older[0]
            w = dt / (t_n - t_m)
            x_star = ((1 + w) ** 2 * x_n - w**2 * x_m) / (1 + 2 * w)
            beta = (1 + w) / (1 + 2 * w)
            return x_star, beta, guess, x_n + w * (x_n - x_m)
        # BDF-k: the derivative at t_n + dt of the interpolant through the new point and
        # the k last ones is the velocity, a0 X + sum_j a_j X_j = V(X): shift = a0,
        # X* = -sum_j a_j X_j / a0; the step's geometry is the extrapolation through the
        # k last points (error O(dt^k), so that the frozen operators keep the order)
        pts = self.history[:order]
        times = np.array([t_n + dt] + [p[0] for p in pts])
        a = _lagrange_derivative(times, t_n + dt)
        x_star = -np.einsum("k,knd->nd", a[1:], np.array([p[1] for p in pts])) / a[0]
        return x_star, 1.0 / (a[0] * dt), guess, self._extrapolate(pts, t_n + dt)

    def _guess(self, t: float) -> np.ndarray:
        """Extrapolation of the history (order of the scheme) to ``t``."""
        return self._extrapolate(self.history[:self.order + 1], t)

    @staticmethod
    def _extrapolate(pts: list, t: float) -> np.ndarray:
        """Return the Lagrange interpolant through the points ``(t_j, X_j)`` at ``t``."""
        times = np.array([p[0] for p in pts])
        weights = _lagrange_values(times, t)
        return np.einsum("k,knd->nd", weights, np.array([p[1] for p in pts]))

    def _attempt(self, dt: float) -> np.ndarray:
        """Solve one step of size ``dt``; raise ConvergenceError when it fails."""
        x_star, beta, guess, geometry = self._coefficients(dt)
        self._shift = 1.0 / (beta * dt)
        self.problem.freeze(geometry, guess, self._shift, x_star)
        x = PETSc.Vec().createSeq(self.n, comm=PETSc.COMM_SELF)
        self._fill(x, guess)
        try:
            faults.step_attempt(self.snes.getOptionsPrefix() or "")
            self.snes.solve(None, x)
            reason = self.snes.getConvergedReason()
            if reason < 0:
                raise ConvergenceError("nonlinear", self.snes.getOptionsPrefix() or "",
                                       reason)
            return self._nodes(x)
        finally:
            x.destroy()

    def _error(self, t_new: float, x_new: np.ndarray) -> tuple[float, int]:
        """Weighted local error estimate of TSBDF and its order (module docstring)."""
        k = min(self.order, len(self.history) - 1)
        if k < 1:
            return 0.0, 0
        times = np.array([t_new] + [h[0] for h in self.history[:k + 1]])
        states = [x_new] + [h[1] for h in self.history[:k + 1]]
        a = np.append(_lagrange_derivative(times[:k + 1], t_new), 0.0)
        b = _lagrange_derivative(times, t_new)
        alpha = (a - b) / a[0]
        lte = np.einsum("k,knd->nd", alpha, np.array(states))
        return float(np.sqrt(np.mean((lte / self.tolerance) ** 2))), k + 1

    def step(self, ts: PETSc.TS) -> None:
        """One accepted step (called by the TS; retries inside)."""
        t = ts.getTime()
        t_end = ts.getMaxTime()
        self._info = None
        if t_end - t <= 1e-12 * max(self.dt, abs(t_end)):     # at the end already
            ts.setTime(t_end)
            return
        dt = ts.getTimeStep()
        remaining = t_end - t
        # land on the end time without a sliver of a step (TSAdapt's match-step rule:
        # the last step is the remainder, or the two last ones are halves of it)
        if 1.01 * dt >= remaining:
            dt = remaining
        elif 2.0 * dt > remaining:
            dt = 0.5 * remaining
        t0 = time.perf_counter()
        dt, x_new, previous, info = self._accepted_step(t, dt)
        self.history = [(t + dt, x_new)] + [(h[0], p) for h, p in
                                           zip(self.history, previous, strict=True)]
        self.history = self.history[:self.order + 1]
        info["step_s"] = time.perf_counter() - t0
        self._info = info
        self._fill(ts.getSolution(), x_new)
        if not self.adaptive:
            # the start dt/16, dt/16, dt/8, dt/4, dt/2 (together dt, so that the steps then
            # lie on the dt grid), or after a retried step: double back to dt
            first = len(self.history) == 2 and not info["failures"] and dt == self.dt / 16
            self.next_dt = dt if first else min(2 * dt, self.dt)
        # a python TS advances its own time (and the step it took)
        ts.setTimeStep(dt)
        ts.setTime(t + dt)

    def _accepted_step(self, t: float, dt: float
                       ) -> tuple[float, np.ndarray, list[np.ndarray], dict]:
        """Attempt steps from ``t``, smaller after each failure, until one is accepted.

        Returns the step taken, the new positions, the transported history and the step
        information (without its wall time).
        """
        failures, notes = 0, []
        while True:
            try:
                x_new = self._attempt(dt)
            except ConvergenceError as err:
                failures += 1
                self.solve_failures += 1
                self.rejected += 1
                if failures > self.max_failures:
                    raise ConvergenceError(
                        err.kind, err.prefix, err.reason,
                        f"the step at t = {self._time_text(t, 6)} failed {failures} times, "
                        f"the last with dt = {self._time_text(dt)}; try a smaller "
                        f"time.dt_s or a finer mesh") from err
                notes.append(self._retry_note(err, dt))
                dt *= FAILED_SOLVE_SCALE
                continue
            wlte = 0.0
            if self.adaptive:
                wlte, order = self._error(t + dt, x_new)
                if order == 0 or wlte <= 1.0 or dt <= self.dt_min * (1 + 1e-9):
                    self._choose(dt, wlte, order, SAFETY)
                else:
                    self.rejected += 1
                    new_dt = self._choose(dt, wlte, order, SAFETY * REJECT_SAFETY)
                    notes.append(f"local error {wlte:.3g} x tolerance at dt = "
                                 f"{self._time_text(dt)}; retried with "
                                 f"{self._time_text(new_dt)}")
                    dt = new_dt
                    continue
            snes = self.snes
            info = {"newton_iterations": snes.getIterationNumber(),
                    "linear_iterations": snes.getLinearSolveIterations(),
                    "residual_norm": snes.getFunctionNorm(),
                    "residuals": dict(self.problem.residuals),
                    "dt": dt, "rejections": notes, "failures": failures,
                    "local_error": wlte}
            previous = [h[1] for h in self.history]
            try:
                x_new, previous, accepted = self.problem.accept(x_new, dt, previous)
            except StepRejected as err:
                # e.g. even a fresh mesh cannot follow this step's move (the problem is
                # left at the start of the step): a smaller step moves less.  Without
                # remeshing the mesh itself is worn out and a smaller step would not
                # help, nor where no mesh can be made (err.retry false): stop.
                failures += 1
                self.rejected += 1
                if not err.retry or failures > self.max_failures \
                        or not self.problem.allow_remesh:
                    raise
                notes.append(self._retry_note(err, dt))
                dt *= FAILED_SOLVE_SCALE
                continue
            info["failures"] = failures
            info.update(accepted)
            return dt, x_new, previous, info

    def _retry_note(self, err: Exception, dt: float) -> str:
        """Return the note of a step retried smaller after ``err``."""
        return (f"{err} at dt = {self._time_text(dt)}; retried with "
                f"{self._time_text(FAILED_SOLVE_SCALE * dt)}")

    def _choose(self, dt: float, wlte: float, order: int, safety: float) -> float:
        """TSAdaptBasic: the next step from the error estimate (sets :attr:`next_dt`)."""
        if order == 0:
            factor = 1.0
        elif wlte == 0:
            factor = CLIP_HIGH
        else:
            # the growth allowed after a step of the scheme's order (the history before
            # the step: the start's first steps are of lower order)
            growth = GROWTH[max(1, min(self.order, len(self.history)))]
            factor = min(growth, max(CLIP_LOW, safety * wlte ** (-1.0 / order)))
        self.next_dt = float(min(self.dt_max, max(self.dt_min, dt * factor)))
        return self.next_dt

    def _poststep(self, ts: PETSc.TS) -> None:
        """Record the accepted step, set the next step (and the exact end time)."""
        if self._info is None:
            return
        ts.setTimeStep(self.next_dt)
        self.records.append(self._info)
        if self.callback is not None:
            self.callback(self.problem, self._info)
        if self.stopped:
            ts.setConvergedReason(PETSc.TS.ConvergedReason.CONVERGED_USER)

    def stop(self) -> None:
        """End the integration after the current step (e.g. from the callback: a steady state)."""
        self.stopped = True

    def _time_text(self, t: float, digits: int = 3) -> str:
        """Format a time of the stepper for messages: seconds when the unit is known."""
        if self.time_unit_s is None:
            return f"{t:.{digits}g} (scaled)"
        return f"{t * self.time_unit_s:.{digits}g} s"

    # -- SNES callbacks --------------------------------------------------------------------
    def _residual(self, snes, x: PETSc.Vec, f: PETSc.Vec) -> None:
        # the fixed-point form F = G / shift = X - Phi(X) (module docstring)
        self._fill(f, self.problem.residual(self._nodes(x)) / self._shift)

    def _jacobian(self, snes, x: PETSc.Vec, jmat: PETSc.Mat, pmat: PETSc.Mat) -> None:
        jmat.assemble()          # with -snes_mf_operator: sets the base of the MFFD operator

    # -- driver ----------------------------------------------------------------------------
    def solve(self, t_end: float) -> list[dict]:
        """Integrate from the problem's time to ``t_end``; return per-step information.

        Collective (every rank takes the same steps: the membrane is replicated).
        """
        pb = self.problem
        self.stopped = False
        if not self.history:
            self.history = [(pb.time, pb.positions())]
        if self.next_dt is None:
            self.next_dt = self.dt if self.adaptive else self.dt / 16
        x = PETSc.Vec().createSeq(self.n, comm=PETSc.COMM_SELF)
        self._fill(x, self.history[0][1])
        ts = self.ts
        ts.setTime(pb.time)
        ts.setMaxTime(t_end)
        ts.setStepNumber(0)
        ts.setTimeStep(self.next_dt)
        ts.setMaxSteps(10**9)
        if t_end > pb.time:
            ts.solve(x)
        x.destroy()
        return self.records

    # -- checkpoints --------------------------------------------------------------------------
    def checkpoint(self) -> dict:
        """Return the stepper's state: history, next step, counters (not collective)."""
        return {"stepper_times": np.array([h[0] for h in self.history]),
                "stepper_positions": np.array([h[1] for h in self.history]),
                "stepper_next_dt": self.next_dt if self.next_dt is not None else -1.0,
                "stepper_rejected": self.rejected, "stepper_failures": self.solve_failures}

    def restore(self, saved: dict) -> None:
        """Continue from :meth:`checkpoint` (the history in the problem's numbering)."""
        times = np.asarray(saved["stepper_times"], float)
        positions = np.asarray(saved["stepper_positions"], float)
        self.history = [(float(t), p) for t, p in zip(times, positions, strict=True)]
        nxt = float(saved["stepper_next_dt"])
        self.next_dt = nxt if nxt > 0 else None
        self.rejected = int(saved["stepper_rejected"])
        self.solve_failures = int(saved["stepper_failures"])


class _Step:
    """The python context of the TS: its step is the stepper's."""

    def __init__(self, owner: Stepper):
        self.owner = owner

    def step(self, ts) -> None:
        self.owner.step(ts)


class _Identity:
    """The Jacobian of the fixed-point form at the initial guess: the identity."""

    def mult(self, mat, d, out) -> None:
        d.copy(out)
