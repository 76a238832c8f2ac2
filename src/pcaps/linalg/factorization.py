"""Factorizations that a problem keeps while it refills its matrix in place.

A problem whose operator changes (a moving mesh, a new frequency) refills its matrix
and tells its :class:`Factorization`, which decides when to refactorize:

* :class:`LaggedLU`: a MUMPS LU of the whole matrix whose old factors precondition GMRES
  on the refilled matrix while that converges;
* :class:`~pcaps.linalg.condensed.CondensedLU`: block elimination of the DOFs that
  never change (the cells outside the moving part of a mesh), condensed once; only the
  changing block's Schur complement is refactorized (a :class:`LaggedLU` of it).

Both count in one :class:`SolveCounters` (the condensed one shares its counters with the
factorization of its Schur complement) and have the interface of :class:`Factorization`,
so either serves a problem; :func:`pcaps.linalg.condensed.layout_lu` picks one for a
layout.  A problem lists
what it holds in a ``factorizations()`` method, which :func:`invalidate` uses at a
checkpoint.
"""

from __future__ import annotations

import abc
from collections.abc import Iterable
from dataclasses import dataclass

from petsc4py import PETSc

from pcaps.linalg.core import destroy, direct_solver, refinement_test, solve
from pcaps.memory import trim_heap


@dataclass
class SolveCounters:
    """Counts of a factorization over its life (not collective: the same on every rank).

    Attributes
    ----------
    refactorizations : int
        Numerical factorizations.
    lagged_solves : int
        Solves that old factors preconditioned to convergence.
    skipped_lags : int
        Lagged solves skipped after a failed one (:meth:`LaggedLU.jump`).
    iterations : int
        GMRES iterations of the last solve (0 after a fresh factorization).
    """

    refactorizations: int = 0
    lagged_solves: int = 0
    skipped_lags: int = 0
    iterations: int = 0


class Factorization(abc.ABC):
    """The interface of a factorization a problem keeps (collective where it solves).

    The owner refills the matrix in place and calls :meth:`changed`; :meth:`solve` with
    ``reuse=True`` may then use outdated factors as a preconditioner; :meth:`factor`
    factors now; :meth:`invalidate` makes the next solve refactorize.

    Parameters
    ----------
    counters : SolveCounters, optional
        The counters to count in (default: new ones).
    """

    #: the (constrained) matrix, refilled in place by the owner
    mat: PETSc.Mat
    #: the iteration budget of a lagged solve
    max_it: int
    timings: dict[str, float]

    def __init__(self, counters: SolveCounters | None = None):
        self.counters = counters if counters is not None else SolveCounters()

    @property
    def refactorizations(self) -> int:
        """Numerical factorizations so far."""
        return self.counters.refactorizations

    @property
    def lagged_solves(self) -> int:
        """Solves preconditioned to convergence by old factors."""
        return self.counters.lagged_solves

    @property
    def skipped_lags(self) -> int:
        """Lagged solves skipped after a failed one (:meth:`LaggedLU.jump`)."""
        return self.counters.skipped_lags

    @property
    def iterations(self) -> int:
        """GMRES iterations of the last solve (0 after a fresh factorization)."""
        return self.counters.iterations

    @property
    @abc.abstractmethod
    def ksp(self) -> PETSc.KSP | None:
        """The KSP a solve with the whole matrix goes through (None before it exists)."""

    @abc.abstractmethod
    def ksps(self) -> list[PETSc.KSP]:
        """Return every KSP that holds factors (for their memory, :func:`mumps_memory`)."""

    @property
    @abc.abstractmethod
    def current(self) -> bool:
        """Whether the factors belong to the current matrix."""

    @abc.abstractmethod
    def jump(self) -> None:
        """Announce that the next change of the matrix is a large one."""

    @abc.abstractmethod
    def changed(self, everything: bool = False) -> None:
        """Record that the matrix values changed (``everything``: its fixed part too)."""

    @abc.abstractmethod
    def invalidate(self) -> None:
        """Make the next solve refactorize."""

    @abc.abstractmethod
    def factor(self) -> None:
        """Factor the current matrix unless its factors are current (collective)."""

    @abc.abstractmethod
    def solve(self, rhs: PETSc.Vec, x: PETSc.Vec, reuse: bool = False,
              detail: str = "") -> int:
        """Solve ``mat x = rhs``; return the GMRES iterations of a lagged solve (collective)."""

    @abc.abstractmethod
    def destroy(self) -> None:
        """Free the factors (collective; not the matrix)."""


def invalidate(factorizations: Iterable[Factorization | None]) -> int:
    """Call :meth:`Factorization.invalidate` on each (once; None skipped); return how many.

    Not collective.  At a checkpoint, with what the problems list in their
    ``factorizations()``.
    """
    unique = {id(f): f for f in factorizations if f is not None}
    for f in unique.values():
        f.invalidate()
    return len(unique)


#: jumps after which a lagged solve is tried again (:meth:`LaggedLU.jump`), doubled after
#: each failed retry up to the maximum
JUMP_RETRY, JUMP_RETRY_MAX = 4, 32


class LaggedLU(Factorization):
    """A MUMPS LU whose factorization may lag behind a matrix that changes in place.

    The owner refills the matrix (same pattern: a moving mesh, a new frequency) and
    calls :meth:`changed`.  :meth:`solve` with ``reuse=True`` then keeps the old
    factorization as the preconditioner of GMRES (``rtol``, at most ``max_it``
    iterations, the previous solution as the initial guess) and refactorizes only when
    that fails; without ``reuse`` a changed matrix is refactorized.  Collective on the
    matrix's communicator.

    A failed lagged solve costs ``max_it`` iterations on top of the factorization.  The
    owner may announce a larger change than usual (:meth:`jump`: a new time step moves
    the mesh by a whole step, the iterates within a step by much less); when the lagged
    solve after the last jump failed, the solve after the next jump refactorizes at once;
    it tries GMRES again after :data:`JUMP_RETRY` skipped jumps, twice as many after each
    failed retry (at most :data:`JUMP_RETRY_MAX`).  (Coupled demo,
    dt = 2 ms: the first acoustic solve of every step failed after 30 iterations, 0.8 s
    of a 4.5 s step, while the others of the step needed 2-4.)

    Parameters
    ----------
    mat : PETSc.Mat
        The (constrained) matrix; refilled in place by the owner.
    prefix : str
        Options prefix of the KSP (:func:`direct_solver`).
    comm : PETSc.Comm
        Communicator.
    refine : bool
        Iterative refinement of fresh factorizations (:func:`direct_solver`).
    rtol : float
        Relative tolerance of a lagged solve (preconditioned residual).
    max_it : int
        Iteration budget of a lagged solve.
    counters : SolveCounters, optional
        The counters to count in (shared with an owner:
        :class:`~pcaps.linalg.condensed.CondensedLU`).

    Attributes
    ----------
    timings : dict
        ``factorization_s`` and ``solve_s``.
    """

    def __init__(self, mat: PETSc.Mat, prefix: str, comm, refine: bool = False,
                 rtol: float = 1e-12, max_it: int = 30,
                 counters: SolveCounters | None = None):
        super().__init__(counters)
        self.mat = mat
        self._ksp: PETSc.KSP | None = direct_solver(mat, prefix, comm, refine=refine)
        self._base_type = self._ksp.getType()
        self.rtol, self.max_it = float(rtol), int(max_it)
        self._state = 0
        self._factored: int | None = None
        self.timings = {"factorization_s": 0.0, "solve_s": 0.0}
        self._jump = False
        self._jump_failed = False
        self._jumps_skipped = 0
        self._retry_after = JUMP_RETRY

    @property
    def ksp(self) -> PETSc.KSP | None:
        """The KSP of the LU (None once destroyed)."""
        return self._ksp

    def ksps(self) -> list[PETSc.KSP]:
        """Return the one KSP holding the factors."""
        return [self._ksp] if self._ksp is not None else []

    def jump(self) -> None:
        """Announce that the next change of the matrix is a large one (not collective)."""
        self._jump = True

    def changed(self, everything: bool = True) -> None:
        """Record that the matrix values changed (not collective; ``everything``: unused)."""
        self._state += 1

    def invalidate(self) -> None:
        """Make the next solve refactorize, with the lag policy as new (not collective).

        At a checkpoint: a run continued from it starts with fresh factors, so the
        uninterrupted run does too and the two take the same path (exact restart).
        """
        self._factored = None
        self._jump = self._jump_failed = False
        self._jumps_skipped, self._retry_after = 0, JUMP_RETRY

    @property
    def current(self) -> bool:
        """Whether the factorization belongs to the current matrix."""
        return self._factored == self._state

    def solve(self, rhs: PETSc.Vec, x: PETSc.Vec, reuse: bool = False,
              detail: str = "") -> int:
        """Solve ``mat x = rhs``; return the GMRES iterations of a lagged solve (collective).

        With ``reuse`` and an outdated factorization, ``x`` is the initial guess.
        Raises :class:`ConvergenceError` when the final (direct) solve fails.
        """
        import time

        ksp = self._ksp
        assert ksp is not None
        counters = self.counters
        t0 = time.perf_counter()
        jump, self._jump = self._jump, False
        lag = reuse and not self.current and self._factored is not None
        if lag and jump and self._jump_failed:
            self._jumps_skipped += 1
            if self._jumps_skipped < self._retry_after:
                lag = False                      # it failed after the last jump
                counters.skipped_lags += 1
            else:
                self._jumps_skipped = 0
                self._retry_after = min(2 * self._retry_after, JUMP_RETRY_MAX)
        if lag:
            pc = ksp.getPC()
            ksp.setType("gmres")
            if self._base_type == "richardson":      # its norm and test are refinement's
                ksp.setNormType(PETSc.KSP.NormType.PRECONDITIONED)
                ksp.setConvergenceTest(None)
            pc.setReusePreconditioner(True)
            ksp.setInitialGuessNonzero(True)
            ksp.setTolerances(rtol=self.rtol, atol=1e-300, max_it=self.max_it)
            ksp.solve(rhs, x)
            ok = ksp.getConvergedReason() > 0
            counters.iterations = ksp.getIterationNumber()
            if jump:
                self._jump_failed = not ok
                if ok:
                    self._retry_after = JUMP_RETRY
            pc.setReusePreconditioner(False)
            ksp.setInitialGuessNonzero(False)
            self._restore_type()
            if ok:
                counters.lagged_solves += 1
                self.timings["solve_s"] += time.perf_counter() - t0
                return counters.iterations
        counters.iterations = 0
        self.factor()
        t0 = time.perf_counter()
        solve(ksp, rhs, x, detail=detail)
        self.timings["solve_s"] += time.perf_counter() - t0
        return 0

    def factor(self) -> None:
        """Factor the current matrix unless its factorization is current (collective)."""
        import time

        if self.current:
            return
        t0 = time.perf_counter()
        trim_heap()    # the free heap back to the system before the factors are allocated
        assert self._ksp is not None
        self._ksp.setOperators(self.mat)
        self._ksp.setUp()
        self._factored = self._state
        self.counters.refactorizations += 1
        self.timings["factorization_s"] += time.perf_counter() - t0

    def _restore_type(self) -> None:
        ksp = self._ksp
        assert ksp is not None
        ksp.setType(self._base_type)
        if self._base_type == "richardson":
            ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
            ksp.setTolerances(rtol=1e-14, atol=0.0, max_it=4)
            ksp.setConvergenceTest(refinement_test, kargs={"state": {}})

    def destroy(self) -> None:
        """Free the KSP and its factorization (collective; not the matrix)."""
        destroy(self._ksp)
        self._ksp = None
        trim_heap()        # the factors are the largest buffers of a run


#: MUMPS' own memory counters (``INFOG``): MB on the largest rank / summed over ranks
MUMPS_MEMORY = {16: "estimated_max_MB", 17: "estimated_sum_MB", 21: "effective_max_MB",
                22: "effective_sum_MB"}


def mumps_memory(lu: Factorization | None) -> dict[str, int]:
    """Return MUMPS' memory counters of the factors of ``lu``, summed over its factors.

    A :class:`~pcaps.linalg.condensed.CondensedLU` holds two (the fixed block's and the
    condensed system's).
    Empty when nothing is factored or the factorization is not MUMPS'.  Not collective
    (the ``INFOG`` values are global already).
    """
    if lu is None:
        return {}
    out: dict[str, int] = {}
    for ksp in lu.ksps():
        if ksp.getPC().getType() != "lu":
            continue
        if ksp.getPC().getFactorSolverType() != "mumps":
            continue
        factor = ksp.getPC().getFactorMatrix()
        for index, name in MUMPS_MEMORY.items():
            out[name] = out.get(name, 0) + int(factor.getMumpsInfog(index))
    return out
