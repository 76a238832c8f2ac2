"""The progress bar: drawn on a terminal only, saying what ends the run; messages logged."""

import io
import logging
import math

import pytest

from pcaps.monitors import RunState, SteadyCriterion
from pcaps.progress import LOG, Progress, configure, on_terminal


class _Stream(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


class _Problem:
    time = 0.05


def _rows(n: int, spread: float) -> list[dict]:
    return [{"t_s": 0.01 * i, "D": 0.17 + spread * (i % 2), "theta_rad": 2.3,
             "omega_tt_rad_s": -1.2, "step_s": 1.0} for i in range(n)]


@pytest.fixture
def info_level():
    configure(0)
    yield
    configure(0)


def test_a_bar_only_on_a_terminal_outside_ci(monkeypatch, info_level):
    monkeypatch.delenv("CI", raising=False)
    assert on_terminal(_Stream(True))
    assert not on_terminal(_Stream(False))              # a file, a pipe
    assert not on_terminal(io.StringIO())
    monkeypatch.setenv("CI", "true")
    assert not on_terminal(_Stream(True))
    monkeypatch.setenv("CI", "0")
    assert on_terminal(_Stream(True))
    configure(-1)                                       # --quiet
    assert not on_terminal(_Stream(True))


def test_the_bar_says_what_ends_the_run_and_what_the_eta_counts_to(monkeypatch, info_level):
    monkeypatch.delenv("CI", raising=False)            # CI itself sets it
    steady = SteadyCriterion(window_s=0.03, tolerance=1e-3, omega_floor=0.0, stop=True)
    run = RunState(_rows(6, 0.0017), t_end=0.3, time_unit_s=1.0)
    stream = _Stream(True)
    bar = Progress(steady, stream=stream)
    assert bar.enabled
    line = bar.line(_Problem(), {"dt": 0.01, "newton_iterations": 3}, run)
    # D spreads 0.0017 against 1e-3 x 0.17: ten times the tolerance
    assert "steady test 10x its tolerance (ends at 1)" in line
    assert "ETA <= 25 s (to t = 0.3 s)" in line                 # 25 steps of 1 s left
    fixed = Progress(SteadyCriterion(0.03, 1e-3, 0.0, stop=False), stream=stream)
    line = fixed.line(_Problem(), {"dt": 0.01, "newton_iterations": 3}, run)
    assert "ETA 25 s (to t = 0.3 s)" in line and "steady" not in line
    short = RunState(_rows(2, 0.0), t_end=0.3, time_unit_s=1.0)
    assert "not yet (window)" in bar.line(_Problem(), {"dt": 0.01, "newton_iterations": 1},
                                          short)


def test_no_bar_into_a_file_and_messages_below_the_bar(caplog, monkeypatch, info_level):
    monkeypatch.delenv("CI", raising=False)            # CI itself sets it
    steady = SteadyCriterion(0.03, 1e-3, 0.0, stop=True)
    to_file = _Stream(False)
    run = RunState(_rows(6, 0.0), t_end=0.3, time_unit_s=1.0)
    quiet = Progress(steady, stream=to_file)
    quiet(_Problem(), {"dt": 0.01, "newton_iterations": 3}, run)
    assert to_file.getvalue() == ""
    tty = _Stream(True)
    bar = Progress(steady, stream=tty)
    run.progress = bar
    bar(_Problem(), {"dt": 0.01, "newton_iterations": 3}, run)
    assert tty.getvalue().startswith("\r  t = 0.05 s")
    LOG.propagate = True
    try:
        with caplog.at_level(logging.INFO, logger="pcaps"):
            run.log("\n  step rejected at t = 0.04 s: local error 2 x tolerance\n")
    finally:
        LOG.propagate = False
    assert tty.getvalue().endswith("\n")                        # the bar's line ended
    assert caplog.messages == ["step rejected at t = 0.04 s: local error 2 x tolerance"]


def test_steady_ratio_is_the_steady_test():
    from pcaps.observables import steady, steady_ratio

    t = [0.0, 0.01, 0.02, 0.03, 0.04]
    d = [0.17, 0.17001, 0.17, 0.17002, 0.17001]
    args = ([2.3] * 5, [-1.2] * 5, 0.03, 1e-3, 0.0)
    ratio = steady_ratio(t, d, *args)
    assert ratio == pytest.approx(0.00002 / (1e-3 * 0.170012), rel=1e-3)
    assert steady(t, d, *args) and ratio < 1
    assert math.isinf(steady_ratio(t[:2], d[:2], *args))
