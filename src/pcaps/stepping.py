"""The contract between a time-dependent problem and the time stepper.

:class:`pcaps.timestepper.Stepper` integrates any object with the methods and
attributes of :class:`SteppedProblem` (:class:`pcaps.problem.CapsuleProblem` is the one
of pcaps); it asks nothing else of it.  A problem that refuses a step raises
:class:`StepRejected`, the one error type besides
:class:`pcaps.solvers.ConvergenceError` that the stepper reacts to: it retries the step
smaller when the error allows it (:attr:`StepRejected.retry`) and the problem can adapt
(:attr:`SteppedProblem.allow_remesh`), and ends the run otherwise.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class StepRejected(RuntimeError):
    """A problem cannot accept a step (e.g. its mesh cannot follow the move).

    The problem is left at the start of the step.  :attr:`retry`: whether a smaller
    step may succeed (false, e.g., when no mesh can be made where the capsule is).
    """

    retry = True


class SteppedProblem(Protocol):
    """What :class:`pcaps.timestepper.Stepper` needs of a problem.

    The state is a set of node positions (``state_size`` numbers, ``(n, 2)`` arrays);
    the problem's time advances only in :meth:`accept`.
    """

    #: the root options prefix of the problem (the stepper's is derived from it)
    prefix: str
    #: the problem's time (scaled), advanced by :meth:`accept`
    time: float
    #: relative residuals per field of the last :meth:`residual` evaluation
    residuals: dict[str, float]
    #: whether a rejected move can be retried smaller (the mesh may be made anew)
    allow_remesh: bool

    @property
    def state_size(self) -> int:
        """Number of unknowns of the stepper."""
        ...

    @property
    def newton_rtol(self) -> float:
        """Relative tolerance of the step's nonlinear solve."""
        ...

    def positions(self) -> np.ndarray:
        """Return the current state as node positions (collective)."""
        ...

    def freeze(self, geometry: np.ndarray, guess: np.ndarray, shift: float,
               x_star: np.ndarray) -> None:
        """Build the operator of a step of shift ``1 / (beta dt)`` (collective)."""
        ...

    def residual(self, positions: np.ndarray) -> np.ndarray:
        """Return the step's residual at ``positions`` (collective)."""
        ...

    def accept(self, positions: np.ndarray, dt: float, history: list[np.ndarray]
               ) -> tuple[np.ndarray, list[np.ndarray], dict]:
        """Take the converged step; return positions, history and step information.

        Collective; raises :class:`StepRejected` with the problem at the start of the
        step when it cannot.
        """
        ...
