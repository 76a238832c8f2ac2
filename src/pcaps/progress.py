"""Messages and the progress bar of a run: the ``pcaps`` logger, and :class:`Progress`.

Messages (a rejected step, a warning) go to the standard :mod:`logging` logger
``pcaps``; the command line configures it (:func:`configure`: ``pcaps: `` lines on
stderr, on rank 0; ``--quiet`` shows warnings only, ``--verbose`` debug messages too).
A script that calls :func:`pcaps.run` configures it as it likes (``logging.basicConfig``).

The progress bar is drawn only on a terminal (:func:`on_terminal`): never into a file or
a pipe, nor under CI (``CI`` set in the environment), nor with ``--quiet``.  It shows
the time, D, theta, the step and what will end the run -- the steady test's spread
against its tolerance (``time.until_steady``), the state test (``time.until_state``) or
the end time -- and an ETA that says what it counts to: ``time.end_s`` (an upper bound
when the run may end sooner, marked ``<=``).  Not collective (rank 0 draws).
"""

from __future__ import annotations

import logging
import os
import sys
import time
from typing import Any, TextIO

import numpy as np

LOG = logging.getLogger("pcaps")


def configure(verbosity: int = 0, rank: int = 0) -> None:
    """Send the ``pcaps`` logger to stderr on rank 0 (``verbosity``: -1 quiet, 0, 1 verbose)."""
    level = {-1: logging.WARNING, 0: logging.INFO}.get(verbosity, logging.DEBUG)
    LOG.setLevel(level if rank == 0 else logging.ERROR)
    if not any(getattr(h, "_pcaps", False) for h in LOG.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("pcaps: %(message)s"))
        handler._pcaps = True                       # type: ignore[attr-defined]
        LOG.addHandler(handler)
        LOG.propagate = False


def on_terminal(stream: TextIO) -> bool:
    """Whether a progress bar belongs on ``stream``: a terminal, not CI, not ``--quiet``."""
    try:
        tty = stream.isatty()
    except (AttributeError, ValueError):
        tty = False
    ci = os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")
    return bool(tty) and not ci and LOG.getEffectiveLevel() <= logging.INFO


class Progress:
    """The progress bar of a run (module notes); a monitor, called after every step.

    Parameters
    ----------
    steady : pcaps.monitors.SteadyCriterion
        The steady test (its spread is shown when it ends the run).
    until_state : bool
        Whether the state test ends the run.
    stream : file, optional
        Where to draw (default stderr).
    enabled : bool, optional
        Draw or not (default :func:`on_terminal` of the stream).
    """

    def __init__(self, steady: Any, until_state: bool = False, stream: TextIO | None = None,
                 enabled: bool | None = None) -> None:
        self.steady, self.until_state = steady, until_state
        self.stream = stream or sys.stderr
        self.enabled = on_terminal(self.stream) if enabled is None else enabled
        self.shown = 0.0
        self.drawn = False
        self.wall0 = time.perf_counter()

    def line(self, problem: Any, info: dict, run: Any) -> str:
        """Return the bar's text after the current step."""
        from pcaps.monitors import steady_ratio

        now = time.perf_counter()
        t_end, unit = run.t_end, run.time_unit_s
        rows = run.rows
        recent = [r["step_s"] for r in rows[-5:] if r["step_s"] > 0] or [now - self.wall0]
        eta = max(t_end - problem.time, 0.0) / info["dt"] * float(np.mean(recent))
        ends = [f"{t_end * unit:.4g} s"]
        if self.steady.stop:
            ratio = steady_ratio(rows, self.steady.window_s, self.steady.tolerance,
                                 self.steady.omega_floor)
            ends.append("steady test " + ("not yet (window)" if not np.isfinite(ratio)
                                          else f"{ratio:.2g}x its tolerance (ends at 1)"))
        if self.until_state:
            ends.append("or once the state is decided")
        bound = "<= " if (self.steady.stop or self.until_state) else ""
        return (f"\r  t = {problem.time * unit:.4g} s  D = {rows[-1]['D']:.4f}  "
                f"theta = {rows[-1]['theta_rad']:.4f}  dt = {info['dt'] * unit:.3g} s  "
                f"Newton {info['newton_iterations']}  | ends at t = {', '.join(ends)} | "
                f"ETA {bound}{eta:.0f} s (to t = {t_end * unit:.4g} s) ")

    def __call__(self, problem: Any, info: dict, run: Any) -> None:
        """Draw the bar (rank 0; at most every half second, and at the end time)."""
        if not self.enabled or (run.comm is not None and run.comm.rank != 0):
            return
        now = time.perf_counter()
        if now - self.shown > 0.5 or problem.time >= run.t_end * (1 - 1e-12):
            self.stream.write(self.line(problem, info, run))
            self.stream.flush()
            self.shown, self.drawn = now, True

    def message(self, text: str) -> None:
        """Log ``text`` at INFO, on a line of its own below the bar."""
        self.end()
        LOG.info(text)

    def end(self) -> None:
        """End the bar's line (once drawn), so that what follows starts on a new line."""
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
            self.drawn = False
