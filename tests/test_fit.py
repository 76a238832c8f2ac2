"""``pcaps fit``: the estimator on exact models, the input checks, one fit end to end."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from pcaps.fit.estimate import FitFailed, least_squares
from pcaps.fit.problem import FitProblem, difference
from pcaps.scene import SceneError

#: a fit is a serial driver of separate processes (no MPI): its tests run serially only
pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1,
                                reason="pcaps fit runs no MPI; its tests run serially")
ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "scenes" / "demo.toml"


# -- the estimator on models with known answers ------------------------------------------
def _power_law(exponents, truth, sigma, noise):
    """Return a model y_k = prod_i p_i^(a_ki) (in logs: linear), observed with noise."""
    a = np.asarray(exponents, float)
    y = np.exp(a @ np.log(truth)) * (1 + sigma * noise)
    calls = []

    def model(points):
        calls.append(len(points))
        return [(np.exp(a @ z) - y) / (sigma * y) for z in points]
    return model, calls


def test_recovers_a_power_law_with_its_covariance():
    a = [[-1.0, 0.0, 0.3], [0.5, 1.0, 0.0], [0.0, -1.0, 1.0], [1.0, 1.0, 1.0]]
    truth = np.array([8e-6, 1.2e-18, 4.5e-3])
    model, calls = _power_law(a, truth, 0.01, np.zeros(4))
    start = np.log([6e-6, 6e-19, 6e-3])
    est = least_squares(model, start, [(-math.inf, math.inf)] * 3, known_sigma=True,
                        fd_step=1e-4)
    assert est.converged
    # converged: within sqrt(CONVERGED_CHI2) = 0.32 standard errors of the optimum (the
    # truth, without noise)
    assert np.all(np.abs(est.z - np.log(truth)) <= 0.35 * est.stderr_log)
    # the covariance of ln p of a log-linear model with 1 % relative noise: (A^T A)^-1 s^2
    # (the Jacobian may be that of the point one last, small step before: 0.1 %)
    expected = np.linalg.inv(np.asarray(a).T @ np.asarray(a)) * 1e-4
    assert np.allclose(est.covariance, expected, rtol=3e-3, atol=3e-3 * expected.max())
    assert est.identifiable.all() and not est.undetermined
    assert sum(calls) <= 20


def test_intervals_cover_the_truth_95_percent_of_the_time():
    a = [[-1.0, 0.2], [0.5, 1.0], [1.0, -1.0]]
    truth = np.array([8e-6, 4.5e-3])
    rng = np.random.default_rng(7)
    inside = 0
    trials = 300
    for _ in range(trials):
        model, _ = _power_law(a, truth, 0.01, rng.standard_normal(3))
        est = least_squares(model, np.log([6e-6, 6e-3]), [(-math.inf, math.inf)] * 2,
                            known_sigma=True, fd_step=1e-4)
        z = np.log(truth)
        half = est.quantile * est.stderr_log
        inside += bool(np.all(np.abs(est.z - z) <= half))
    # each interval 95 %: both together ~ 90 % (the two errors are nearly independent
    # here); a wrong covariance by a factor 2 would give ~ 50 % or ~ 99.9 %
    assert 0.85 <= inside / trials <= 0.96, inside


def test_unknown_sigma_estimates_the_noise_and_widens_by_student():
    a = [[-1.0, 0.2], [0.5, 1.0], [1.0, -1.0], [0.3, 0.3], [0.0, 1.0]]
    rng = np.random.default_rng(3)
    model, _ = _power_law(a, np.array([8e-6, 4.5e-3]), 0.02, rng.standard_normal(5))
    est = least_squares(model, np.log([6e-6, 6e-3]), [(-math.inf, math.inf)] * 2,
                        known_sigma=False, fd_step=1e-4)
    assert est.dof == 3
    assert est.s2 == pytest.approx(est.chi2 / 3)
    assert est.quantile == pytest.approx(3.182446305284263)       # t(0.975, 3)


def test_a_combination_the_data_do_not_fix_is_reported_not_fitted():
    # the observables depend on G and u0 only through u0^2 / G (a capillary number)
    def model(points):
        return [np.array([(z[1] * 2 - z[0]) - math.log(3.0), 0.5 * (z[1] * 2 - z[0]) - 0.4])
                / 0.01 for z in points]
    start = np.array([0.0, 0.0])
    est = least_squares(model, start, [(-math.inf, math.inf)] * 2, known_sigma=True,
                        fd_step=1e-3)
    assert not est.identifiable.any()
    assert len(est.undetermined) == 1
    v = est.directions[est.undetermined[0]]
    assert abs(v[0] / v[1]) == pytest.approx(2.0, rel=1e-6)     # along G ~ u0^2
    # the undetermined direction is not moved along: the start's G u0^2 is kept
    assert 2 * est.z[0] + est.z[1] == pytest.approx(0.0, abs=1e-9)


def test_bounds_hold_and_are_reported():
    model, _ = _power_law([[1.0], [1.0]], np.array([5.0]), 0.01, np.zeros(2))
    est = least_squares(model, [0.0], [(-1.0, math.log(2.0))], known_sigma=True,
                        fd_step=1e-3)
    assert est.z[0] == pytest.approx(math.log(2.0))
    assert est.at_bound[0]


def test_a_failed_run_is_survived_and_a_failed_start_stops():
    model, _ = _power_law([[1.0, 0.0], [0.0, 1.0]], np.array([2.0, 3.0]), 0.01, np.zeros(2))
    calls = {"n": 0}

    def flaky(points):
        # calls: 1 the start, 2 the Jacobian (its run along z_0 fails), 3 the other
        # side of z_0, 4 the first trial step (fails: a rejected step)
        calls["n"] += 1
        out = model(points)
        if calls["n"] in (2, 4):
            out[0] = None
        return out
    est = least_squares(flaky, [0.0, 0.0], [(-math.inf, math.inf)] * 2, known_sigma=True,
                        fd_step=1e-3)
    assert est.converged and calls["n"] > 4
    # converged: within a small fraction of the standard error (0.01) of the optimum
    assert np.allclose(est.z, np.log([2.0, 3.0]), atol=1e-3)
    with pytest.raises(FitFailed, match="start"):
        least_squares(lambda pts: [None] * len(pts), [0.0], [(-5.0, 5.0)], known_sigma=True)


def test_orientation_residuals_wrap_modulo_pi():
    assert difference("theta_rad", 0.05, math.pi - 0.05) == pytest.approx(0.1)
    assert difference("theta_rad", 3.0, 0.1) == pytest.approx(3.0 - 0.1 - math.pi)
    assert difference("D", 0.3, 0.1) == pytest.approx(0.2)


# -- input checks: every problem named, nothing written -----------------------------------
def _define(tmp_path, text, free=("membrane.shear_modulus_N_m",), sets=(), files=None):
    obs = tmp_path / "obs.csv"
    obs.write_text(text)
    for name, content in (files or {}).items():
        (tmp_path / name).write_text(content)
    out = tmp_path / "out"
    problem = FitProblem.define(DEMO, obs, list(free), list(sets), out)
    assert not out.exists()
    return problem


@pytest.mark.parametrize("text, free, message", [
    ("drive.phase_rad,D,wobble\n0.1,0.2,3\n", ("membrane.shear_modulus_N_m",),
     "column 'wobble' is neither a scene key"),
    ("drive.phase_rad,sigma_D\n0.1,0.2\n", ("membrane.shear_modulus_N_m",),
     "'sigma_D' without the column 'D'"),
    ("drive.phase_rad,D\n0.1,abc\n", ("membrane.shear_modulus_N_m",), "'abc' is not a number"),
    ("drive.phase_rad,D\n0.1,\n", ("membrane.shear_modulus_N_m",), "observes nothing"),
    ("drive.phase_rad,D,sigma_D\n0.1,0.2,0.01\n",
     ("membrane.shear_modulus_N_m,fluid.inner.viscosity_Pa_s",), "1 observed values for 2"),
    ("drive.phase_rad,D\n0.1,0.2\n", ("membrane.shear_modulus_N_m",),
     "needs more observed values than free parameters"),
    ("drive.phase_rad,D,sigma_D\n0.1,0.2,0.01\n", ("membrane.shear_modulus_N_m=1e-5:1e-4",),
     "the bounds exclude the start value"),
    ("drive.phase_rad,D,sigma_D\n0.1,0.2,0.01\n", ("membrane.shear_modulus_Nm",),
     "unknown key 'membrane.shear_modulus_Nm'"),
    ("drive.phase_rad,D,sigma_D\n0.1,0.2,0.01\n", ("mesh.order",), "'mesh.order' is a int"),
    ("drive.phase_rad,D,sigma_D\n0.1,0.2,0.01\n", ("drive.phase_rad",),
     "settings of the rows and free parameters at once"),
    ("drive.phase_rad,D,sigma_D,theta_rad\n0.1,0.2,0.01,2.3\n0.2,0.2,0.01,2.2\n",
     ("membrane.shear_modulus_N_m",), "give sigma_<name> for every observed value"),
    ("drive.phase_rad,D,sigma_D\n0.1,0.2,-1\n", ("membrane.shear_modulus_N_m",),
     "must be > 0"),
    ("drive.amplitude_m,D,sigma_D\n-1e-11,0.2,0.01\n", ("membrane.shear_modulus_N_m",),
     "row 1 (drive.amplitude_m=-1e-11)"),
    ("series\ns.csv\n", ("membrane.shear_modulus_N_m",), "has no column 't_s'"),
])
def test_bad_input_is_named_before_anything_is_written(tmp_path, text, free, message):
    with pytest.raises(SceneError) as err:
        _define(tmp_path, text, free, files={"s.csv": "time,D\n0.1,0.2\n"})
    assert message in str(err.value)


def test_a_good_definition_and_a_folder_of_another_fit(tmp_path):
    text = "drive.phase_rad,D,sigma_D,theta_rad,sigma_theta_rad\n5*pi/64,0.1,0.001,2.3,0.02\n"
    problem = _define(tmp_path, text, ("membrane.shear_modulus_N_m=1e-6:1e-4",))
    assert problem.known_sigma
    assert problem.observations.rows[0].settings == {"drive.phase_rad": repr(5 * math.pi / 64)}
    assert problem.parameters[0].start == 6e-6
    problem.write_definition()
    assert problem.check_outdir()                      # the same fit: a resume
    with pytest.raises(SceneError, match="holds another fit"):
        FitProblem.define(DEMO, tmp_path / "obs.csv", ["fluid.inner.viscosity_Pa_s"], [],
                          tmp_path / "out")


def test_cli_names_the_problem_and_exits_2(tmp_path):
    obs = tmp_path / "obs.csv"
    obs.write_text("drive.phase_rad,D\n0.1,0.2\n")
    run = subprocess.run([sys.executable, "-m", "pcaps", "fit", str(DEMO), "--observed",
                          str(obs), "--free", "membrane.shear_modulus_N_m", "-o",
                          str(tmp_path / "out")], capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 2
    assert "needs more observed values than free parameters" in run.stderr
    assert not (tmp_path / "out").exists()
    helped = subprocess.run([sys.executable, "-m", "pcaps", "--help"], capture_output=True,
                            text=True, cwd=ROOT)
    assert "fit" in helped.stdout


# -- end to end: the drive amplitude from a 2 ms series (about a minute) ------------------
SERIES_SETS = ["mesh.bulk_size_m=2e-5", "mesh.wall_layer_cells=2", "mesh.growth=1.6",
               "mesh.interface_layer_cells=1", "mesh.interface_size_m=6e-7",
               "time.dt_s=1e-3", "time.adaptive=false", "drive.phase_rad=15*pi/64"]
#: D and omega_tt at 1 and 2 ms of a run at u0 = 1.2e-11 m (what pcaps computes, stored;
#: 1 % sigma): the fit from u0 = 1e-11 m must find 1.2e-11 m within its interval
SERIES = "t_s,D,sigma_D,omega_tt_rad_s,sigma_omega_tt_rad_s\n" \
         "0.001,0.007582119104035291,7.6e-05,-2.792787441948484,0.028\n" \
         "0.002,0.015066885479268174,1.5e-04,-2.7865937318783978,0.028\n"


def test_fit_end_to_end_with_resume_and_a_failing_run(tmp_path):
    from pcaps.fit.driver import run_fit

    (tmp_path / "s.csv").write_text(SERIES)
    (tmp_path / "obs.csv").write_text("series\ns.csv\n")
    scene = ROOT / "scenes" / "capsule.toml"
    out = tmp_path / "fit"
    # from 1.15e-11 m (the suite's time: fewer steps than from the scene's 1e-11 m)
    start = [*SERIES_SETS, "drive.amplitude_m=1.15e-11"]
    problem = FitProblem.define(scene, tmp_path / "obs.csv", ["drive.amplitude_m"], start,
                                out)
    with pytest.raises(FitFailed, match="start failed"):        # an injected crash
        run_fit(FitProblem.define(scene, tmp_path / "obs.csv", ["drive.amplitude_m"],
                                  SERIES_SETS, tmp_path / "crash"), 2,
                env={"PCAPS_FAULT": "attempt=1-,kind=exception"})
    records = json.loads((tmp_path / "crash" / "runs.json").read_text())
    assert [r["predicted"] for r in records.values()] == [None]
    result = run_fit(problem, 2, log=print)
    p = result["parameters"]["drive.amplitude_m"]
    print(json.dumps({k: result[k] for k in ("forward_runs", "wall_s", "chi2")}), p)
    assert result["converged"]
    assert p["ci95"][0] <= 1.2e-11 <= p["ci95"][1]
    assert p["ci95"][1] / p["estimate"] < 1.02               # sigma 1 % on 4 values
    assert result["forward_runs"] <= 10
    assert (out / "fit.md").is_file() and (out / "plots" / "profiles.png").is_file()
    again = run_fit(FitProblem.define(scene, tmp_path / "obs.csv", ["drive.amplitude_m"],
                                      start, out), 2)
    assert again["forward_runs_started"] == 0                 # resumed from runs.json
    assert again["parameters"] == result["parameters"]


# -- the experiment designer ---------------------------------------------------------------
def test_design_ranks_sets_by_their_standard_errors(tmp_path):
    from pcaps.fit.design import DesignProblem, _rank, read_candidates

    cands = tmp_path / "c.csv"
    cands.write_text("drive.phase_rad,sigma_D,sigma_omega_tt_rad_s\n0,0.001,\n"
                     "5*pi/64,1%,2%\n10*pi/64,0.002,0.01\n")
    candidates = read_candidates(cands)
    assert candidates[1].relative == {"D": True, "omega_tt_rad_s": True}
    assert candidates[1].sigma["D"] == pytest.approx(0.01)
    design = DesignProblem.define(DEMO, cands, ["membrane.shear_modulus_N_m,"
                                                "fluid.inner.viscosity_Pa_s"], [],
                                  tmp_path / "out", None)
    assert design.choose == 2                  # 2 parameters, at least 1 value a candidate
    assert not (tmp_path / "out").exists()
    # sensitivities (scaled): row 1 sees only G, rows 2 and 3 both, row 3 twice as well
    sens = [({"D": [0.1]}, np.array([[10.0, 0.0]]), ""),
            ({"D": [0.1]}, np.array([[10.0, 10.0], [0.0, 10.0]]), ""),
            ({"D": [0.1]}, np.array([[20.0, 20.0], [0.0, 20.0]]), "")]
    ranked = _rank(design, sens)
    # worst standard errors (by hand): {1, 3} 0.0577, {2, 3} 0.0632, {1, 2} 0.0816
    assert [s["rows"] for s in ranked] == [[1, 3], [2, 3], [1, 2]]
    assert ranked[0]["worst"] == pytest.approx(math.sqrt(800 / 240000))
    best = ranked[0]["stderr_relative"]
    fisher = sens[0][1].T @ sens[0][1] + sens[2][1].T @ sens[2][1]
    assert best["fluid.inner.viscosity_Pa_s"] == pytest.approx(
        math.sqrt(np.linalg.inv(fisher)[1, 1]))
    design.choose = 1
    alone = {tuple(s["rows"]): s for s in _rank(design, sens)}
    # row 1 alone sees G and nothing of the viscosity
    assert alone[(1,)]["identifiable"] == {"membrane.shear_modulus_N_m": True,
                                          "fluid.inner.viscosity_Pa_s": False}
    assert alone[(1,)]["stderr_relative"]["membrane.shear_modulus_N_m"] == pytest.approx(0.1)
    with pytest.raises(SceneError, match="measures nothing"):
        cands.write_text("drive.phase_rad,sigma_D\n0,\n")
        read_candidates(cands)


# -- the forward runs' commands --------------------------------------------------------------
def test_steady_rows_run_on_ale_nodes_and_settle_further_unless_the_scene_says(tmp_path):
    from pcaps.fit.forward import STEADY_NODES, STEADY_TOLERANCE, ForwardRuns, Request
    from pcaps.fit.observations import Row

    steady = Request(Row(0, {"drive.phase_rad": "0.1"}, {"D": [0.0]}, {}), {})
    series = Request(Row(1, {}, {"D": [0.0]}, {}, times=[1e-3]), {})
    default = ForwardRuns(DEMO, [], tmp_path)
    cmd = default.command(steady, tmp_path / "a")
    assert STEADY_NODES in cmd and "time.until_steady=true" in cmd
    # the row's own settings come after it: a row column may still choose the nodes
    assert cmd.index(STEADY_NODES) < cmd.index("drive.phase_rad=0.1")
    assert STEADY_TOLERANCE in cmd
    assert STEADY_NODES not in default.command(series, tmp_path / "b")
    # the mesh is the scene's: the inner Stokes layer at the scene's viscosity, whatever
    # the viscosity of the run
    from pcaps.scene import load_scene

    layer = load_scene(DEMO)["mesh.interface_layer_m"]
    moved = Request(steady.row, {"fluid.inner.viscosity_Pa_s": 9e-3})
    cmd = default.command(moved, tmp_path / "d")
    assert f"mesh.interface_layer_m={layer!r}" in cmd
    assert cmd.index(f"mesh.interface_layer_m={layer!r}") < cmd.index(
        "fluid.inner.viscosity_Pa_s=0.009")
    assert not any(t.startswith("mesh.bulk_size_m") for t in cmd)     # the file's own
    said = ForwardRuns(DEMO, ["mesh_motion.interface_nodes=lagrangian",
                              "time.steady_tolerance=1e-3"], tmp_path)
    cmd = said.command(steady, tmp_path / "c")
    assert STEADY_NODES not in cmd and STEADY_TOLERANCE not in cmd


def test_a_steady_run_starts_from_the_nearest_run_of_an_earlier_batch(tmp_path):
    from pcaps.fit.forward import ForwardRuns, Request
    from pcaps.fit.observations import Row

    key = "membrane.shear_modulus_N_m"
    rows = [Row(0, {"drive.phase_rad": "0.1"}, {"D": [0.0]}, {}),
            Row(1, {"drive.phase_rad": "0.2"}, {"D": [0.0]}, {})]
    runs = ForwardRuns(DEMO, [], tmp_path)
    done = {"D": [0.1]}
    for i, (row, es, batch, predicted) in enumerate([
            (0, 1e-5, 1, done), (0, 2e-5, 1, done), (1, 1.1e-5, 1, done),
            (0, 1.1e-5, 2, done),                  # this batch: not a start
            (0, 1.09e-5, 1, None)]):               # failed: not a start
        folder = f"runs/{i:04d}"
        (tmp_path / folder / "checkpoint").mkdir(parents=True)
        runs.records[f"k{i}"] = {"folder": folder, "row": row, "values": {key: es},
                                 "batch": batch, "predicted": predicted}
    runs.batch = 2
    near = Request(rows[0], {key: 1.1e-5})
    assert runs.start_for(near) == tmp_path / "runs/0000"
    cmd = runs.command(near, tmp_path / "runs/0009")
    assert cmd[-3:] == ["--force", "--start-from", str(tmp_path / "runs/0000")]
    assert runs.start_for(Request(rows[0], {key: 1.9e-5})) == tmp_path / "runs/0001"
    assert runs.start_for(Request(rows[1], {key: 3e-5})) == tmp_path / "runs/0002"
    (tmp_path / "runs/0000/checkpoint").rmdir()          # no checkpoint: not a start
    assert runs.start_for(near) == tmp_path / "runs/0001"
    series = Request(Row(2, {}, {"D": [0.0]}, {}, times=[1e-3]), {key: 1.1e-5})
    assert runs.start_for(series) is None                # a series starts from rest
    runs.warm = False
    assert runs.start_for(near) is None
    runs.batch = 1
    runs.warm = True
    assert runs.start_for(near) is None                  # nothing from before batch 1


def test_a_free_capsule_key_never_warm_starts(tmp_path):
    """A free parameter a warm start must keep (the radius): every run from rest."""
    from pcaps.fit.forward import ForwardRuns, Request
    from pcaps.fit.observations import Row

    runs = ForwardRuns(DEMO, [], tmp_path)
    (tmp_path / "runs/0000/checkpoint").mkdir(parents=True)
    runs.records["k"] = {"folder": "runs/0000", "row": 0, "batch": 1, "predicted": {"D": [1]},
                         "values": {"capsule.radius_m": 3e-6}}
    runs.batch = 2
    row = Row(0, {}, {"D": [0.0]}, {})
    assert runs.start_for(Request(row, {"capsule.radius_m": 3.1e-6})) is None
