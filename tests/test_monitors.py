"""The time loop's services as monitors (pcaps.monitors), alone and in a run.

The steady and state criteria and the checkpoint schedule on synthetic rows (a capsule
that deforms until t = 1 s and then tank-treads: D = 0.1, theta = 0.7, omega_tt = -1
rad/s, the marker circulating); a short shear run with monitors of the test's own,
passed to ``pcaps.run`` without touching the runner: one that records every step, one
that stops the run after three steps (checkpointed there, as a built-in stop is).
"""

import numpy as np
import pytest
from mpi4py import MPI

import pcaps
from pcaps import io, monitors, runner
from pcaps.monitors import Checkpointer, Monitors, RunState, StateCriterion, SteadyCriterion

WINDOW, TOLERANCE, FLOOR = 0.5, 1e-3, 1e-5
#: synthetic rows every 50 ms: D grows to 0.1 until t = 1 s, then stays
TIMES = np.round(np.arange(0.0, 2.5001, 0.05), 12)


def synthetic_row(t: float) -> dict:
    d = 0.1 * min(t, 1.0)
    chi = -1.0 * t + 0.7                              # the marker goes round clockwise
    return {"t_s": t, "D": d, "theta_rad": 0.7, "omega_tt_rad_s": -1.0,
            "centroid_x_m": 0.0, "centroid_y_m": 0.0,
            "marker1_x_m": np.cos(chi), "marker1_y_m": np.sin(chi), "step_s": 0.01,
            "remeshed": 0}


def feed(monitor, run: RunState, times=TIMES) -> list[float]:
    """Append the rows one by one, calling ``monitor`` after each; the times it stopped."""
    stops = []
    for t in times:
        run.rows.append(synthetic_row(t))
        run.stopped_by = None
        monitor(None, {}, run)
        if run.stopped:
            stops.append(t)
    return stops


class FakeStepper:
    def __init__(self):
        self.stops = 0

    def stop(self):
        self.stops += 1

    def checkpoint(self):
        return {"history": np.array([1.0, 2.0])}


class FakeProblem:
    def __init__(self, t=0.0):
        self.time = t
        self.refreshed = 0

    def checkpoint(self):
        return {"membrane": np.arange(3.0)}

    def refresh_solvers(self):
        self.refreshed += 1


def test_steady_criterion_on_synthetic_rows():
    """Steady from 1.5 s (the window after D settled); a jump ends it; a stop only if asked."""
    run = RunState([], 2.5, 1.0)
    watch = SteadyCriterion(WINDOW, TOLERANCE, FLOOR, stop=False)
    assert feed(watch, run) == []
    assert run.steady_at == pytest.approx(1.5, abs=1e-12)
    # the same as the test of pcaps.observables on the rows so far
    assert monitors.is_steady(run.rows, WINDOW, TOLERANCE, FLOOR)
    run.rows.append({**synthetic_row(2.55), "D": 0.2})
    watch(None, {}, run)
    assert np.isnan(run.steady_at)
    run = RunState([], 2.5, 1.0)
    stops = feed(SteadyCriterion(WINDOW, TOLERANCE, FLOOR, stop=True), run)
    assert stops[0] == pytest.approx(1.5) and run.stopped_by == "steady"


def test_state_criterion_on_synthetic_rows():
    """Undecided while deforming; tank-treading once steady, and the run stops there."""
    run = RunState([], 2.5, 1.0)
    watch = StateCriterion(WINDOW, TOLERANCE, FLOOR, circular=True)
    assert watch.state(run.rows + [synthetic_row(0.0)])["state"] == "undecided"
    stops = feed(watch, run)
    assert stops[0] == pytest.approx(1.5) and run.stopped_by == "state"
    state = watch.state([synthetic_row(t) for t in TIMES if t <= 1.5 + 1e-12])
    assert state["state"] == "tank-treading"
    assert state["decided_at"] == pytest.approx(1.5)
    assert state["marker_circulation_rate"] == pytest.approx(-1.0, rel=1e-9)


def test_checkpoint_schedule():
    """Every tenth of the run (to 1e-12 of the run), and at a stop; the mark moves on."""
    written = []

    class Recording(Checkpointer):
        def write(self, problem, run):
            written.append(problem.time)

    run = RunState([], 1.0, 1.0)
    schedule = Recording("unused", None, None, first=0.1, every=0.1)
    for t in (0.05, 0.1 - 1e-13, 0.15, 0.25, 0.27, 0.35, 0.42):
        run.stopped_by = "test" if t == 0.27 else None
        schedule(FakeProblem(t), {}, run)
    # 0.25 passes the mark 0.2 (next 0.3); the stop at 0.27 moves it on to 0.4
    assert written == [0.1 - 1e-13, 0.25, 0.27, 0.42]


def test_checkpoint_contents(shared_outdir):
    """The problem's and the stepper's arrays, the rows, the start and the scene."""
    scene = pcaps.Scene.load("scenes/shear.toml")
    out = shared_outdir("ck")
    run = RunState([synthetic_row(0.0), synthetic_row(0.05)], 1.0, 1.0, MPI.COMM_WORLD,
                   start={"p1_start_Pa": 3.0}, steady_at=0.04)
    problem = FakeProblem(0.05)
    Checkpointer(out, scene, FakeStepper(), first=0.1, every=0.1).write(problem, run)
    assert problem.refreshed == 1               # the solvers as a resumed run starts them
    arrays, meta = io.read_checkpoint(out)
    np.testing.assert_array_equal(arrays["membrane"], np.arange(3.0))
    np.testing.assert_array_equal(arrays["history"], [1.0, 2.0])
    assert meta["row_columns"] == list(synthetic_row(0.0))
    assert meta["row_int_columns"] == ["remeshed"]
    np.testing.assert_array_equal(arrays["rows"][1], list(synthetic_row(0.05).values()))
    assert meta["start"] == {"p1_start_Pa": 3.0, "t_steady_s": 0.04}
    assert meta["scene_sha256"] == monitors.scene_hash(scene)
    assert meta["scene"]["time.end_s"] == scene["time.end_s"]


def test_chain_calls_in_order_and_stops_the_stepper_once():
    calls = []

    def first(problem, info, run):
        calls.append("first")
        run.stop("first")

    def second(problem, info, run):
        calls.append(("second", run.stopped_by))
        run.stop("second")                      # the first request is kept

    stepper = FakeStepper()
    run = RunState([], 1.0, 1.0)
    Monitors(stepper, run, [first, second])(None, {})
    assert calls == ["first", ("second", "first")]
    assert stepper.stops == 1 and run.stopped_by == "first"


SMALL_SHEAR = ["time.end_s=2e-3", "time.dt_s=5e-4", "mesh.interface_size_m=0.5e-6",
               "mesh.bulk_size_m=4e-6", "mesh.interface_layer_cells=1",
               "mesh.wall_layer_thickness_m=4e-6", "output.plots=false",
               "output.fields=false"]


def test_a_run_with_monitors_of_its_own(shared_outdir):
    """A diagnostic every step, and a stop after three steps, with the runner unchanged.

    The monitors see each accepted step after its row (so the diagnostic's times are the
    rows' times); the stop they ask for ends the run after that step, with the
    checkpoint of that step (the checkpointer runs after them) and the rows so far.
    """
    seen = []

    def diagnostic(problem, info, run):
        seen.append((problem.time * run.time_unit_s, run.rows[-1]["t_s"],
                     info["newton_iterations"], problem.observables()["D"]))

    def three_steps(problem, info, run):
        if problem.steps == 3:
            run.stop("three steps")

    scene = pcaps.Scene.load("scenes/shear.toml").with_overrides(SMALL_SHEAR)
    out = shared_outdir("own")
    summary = runner.run(scene, out, monitors=[diagnostic, three_steps])
    assert summary["steps"] == 3 and len(seen) == 3
    # the start-up steps dt/16, dt/16, dt/8 (5e-4 s / 16 ...): 1.25e-4 s
    assert seen[-1][0] == pytest.approx(1.25e-4, rel=1e-12)
    for t, row_t, newton, d in seen:
        assert t == pytest.approx(row_t, rel=1e-12) and newton >= 1 and d > 0
    assert summary["observables"]["D"] == pytest.approx(seen[-1][3], rel=1e-12)
    arrays, meta = io.read_checkpoint(out)
    rows = arrays["rows"]
    assert len(rows) == 4                                   # t = 0 and the three steps
    assert rows[-1][meta["row_columns"].index("t_s")] == pytest.approx(1.25e-4, rel=1e-12)
    if MPI.COMM_WORLD.rank == 0:
        series = io.read_timeseries(f"{out}/timeseries.csv")
        np.testing.assert_allclose(series["t_s"][1:], [s[0] for s in seen], rtol=1e-12)
