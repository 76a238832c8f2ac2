"""Injected failures, to test what a run does when a solve or a rank fails.

The environment variable ``PCAPS_FAULT`` (read once per process) makes chosen time-step
attempts of :class:`pcaps.timestepper.Stepper` fail::

    PCAPS_FAULT="attempt=3"                  # the 3rd step attempt: a failed solve
    PCAPS_FAULT="attempt=3-"                 # every attempt from the 3rd on
    PCAPS_FAULT="attempt=2-4,kind=exception,rank=1"   # a crash of rank 1 only

``kind = convergence`` (default) raises :class:`pcaps.solvers.ConvergenceError` with the
reason ``-99`` as a diverged nonlinear solve would, so the stepper's retry and stop logic
runs as for a real failure; ``kind = exception`` raises a plain ``RuntimeError``, an
unexpected error (a bug, a lost node) that ``pcaps`` answers by aborting every rank.
``rank = R`` restricts the fault to one rank of ``COMM_WORLD``.  Attempts are counted per
process from 1.  ``PCAPS_FAULT="checkpoint=K"`` instead ends the process abruptly
(``os._exit(137)``, as a SIGKILL would) while it writes its K-th checkpoint: after the
temporary file is written, before it replaces the previous checkpoint.  Unset (the normal
case), nothing happens.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

ENV = "PCAPS_FAULT"
#: the PETSc-like converged reason of an injected failure
INJECTED_REASON = -99


class FaultSpecError(ValueError):
    """A malformed ``PCAPS_FAULT``."""


@dataclass(frozen=True)
class FaultSpec:
    """Which attempts fail, how, and on which rank."""

    first: int
    last: int | None          # None: every attempt from ``first`` on
    kind: str = "convergence"
    rank: int | None = None
    checkpoint: int | None = None   # the checkpoint write that kills the process

    def hits(self, attempt: int, rank: int) -> bool:
        """Whether the attempt number ``attempt`` (from 1) on ``rank`` fails."""
        if self.rank is not None and rank != self.rank:
            return False
        return attempt >= self.first and (self.last is None or attempt <= self.last)


def parse(text: str) -> FaultSpec | None:
    """Parse a ``PCAPS_FAULT`` value (None for an empty one); FaultSpecError if malformed."""
    text = text.strip()
    if not text:
        return None
    fields: dict[str, str] = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        if not sep or key.strip() not in ("attempt", "kind", "rank", "checkpoint"):
            raise FaultSpecError(f"{ENV}={text!r}: expected attempt=K[-[L]][,kind=convergence|"
                                 f"exception][,rank=R] or checkpoint=K; got {item!r}")
        fields[key.strip()] = value.strip()
    if "checkpoint" in fields:
        if set(fields) != {"checkpoint"} or not fields["checkpoint"].isdigit() \
                or int(fields["checkpoint"]) < 1:
            raise FaultSpecError(f"{ENV}={text!r}: checkpoint=K (K >= 1) stands alone")
        return FaultSpec(0, 0, "checkpoint", None, int(fields["checkpoint"]))
    if "attempt" not in fields:
        raise FaultSpecError(f"{ENV}={text!r}: needs attempt=K or checkpoint=K")
    first, dash, last = fields["attempt"].partition("-")
    kind = fields.get("kind", "convergence")
    try:
        spec = FaultSpec(int(first), (int(last) if last else None) if dash else int(first),
                         kind, int(fields["rank"]) if "rank" in fields else None)
    except ValueError:
        raise FaultSpecError(f"{ENV}={text!r}: attempt and rank must be integers") from None
    if spec.first < 1 or kind not in ("convergence", "exception"):
        raise FaultSpecError(f"{ENV}={text!r}: attempt counts from 1; kind is convergence or "
                             f"exception")
    if kind == "convergence" and spec.rank is not None:
        raise FaultSpecError(f"{ENV}={text!r}: a failed solve fails on every rank; rank=R "
                             f"goes with kind=exception")
    return spec


_SPEC: FaultSpec | None = None
_READ = False
_ATTEMPTS = 0
_CHECKPOINTS = 0


def spec() -> FaultSpec | None:
    """Return the process's ``PCAPS_FAULT`` (parsed once)."""
    global _SPEC, _READ
    if not _READ:
        _SPEC, _READ = parse(os.environ.get(ENV, "")), True
    return _SPEC


def step_attempt(prefix: str = "") -> None:
    """Count a step attempt; raise the injected failure if it is one (not collective)."""
    global _ATTEMPTS
    s = spec()
    if s is None:
        return
    if s.kind == "checkpoint":
        return
    _ATTEMPTS += 1
    from mpi4py import MPI

    if not s.hits(_ATTEMPTS, MPI.COMM_WORLD.rank):
        return
    if s.kind == "exception":
        raise RuntimeError(f"injected failure ({ENV}) at step attempt {_ATTEMPTS} on rank "
                           f"{MPI.COMM_WORLD.rank}")
    from pcaps.solvers import ConvergenceError

    raise ConvergenceError("nonlinear", prefix, INJECTED_REASON,
                           f"injected ({ENV}, attempt {_ATTEMPTS})")


def checkpoint_written() -> None:
    """Count a checkpoint write; end the process abruptly at the injected one."""
    global _CHECKPOINTS
    s = spec()
    if s is None or s.checkpoint is None:
        return
    _CHECKPOINTS += 1
    if _CHECKPOINTS == s.checkpoint:
        os._exit(137)
