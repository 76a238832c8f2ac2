"""The command line: help lists only implemented commands, errors come before any output."""

import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

ROOT = Path(__file__).resolve().parents[1]

# The commands run as processes of their own: under mpirun each rank would run the same
# ones again (no 2-rank coverage, only time); the CLI on 2 ranks is
# test_run_shear_on_two_ranks_matches_serial, which starts its own mpirun.
pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1,
                                reason="runs commands as processes (serial suite)")


def _clean_env():
    """Return the environment without the variables of this process's own MPI job.

    A test process that has initialised MPI (as a singleton or under mpirun) exports
    OpenMPI/PMIx variables; a child that inherits them tries to join that job and fails.
    """
    drop = ("OMPI_", "PMIX_", "PMI_", "ORTE_", "OPAL_", "HYDRA_")
    return {k: v for k, v in os.environ.items()
            if not k.startswith(drop) or k.startswith("OMPI_ALLOW_RUN_AS_ROOT")}


def pcaps(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "pcaps.cli", *args], capture_output=True,
                          text=True, cwd=cwd or ROOT, timeout=600, env=_clean_env())


def test_help_lists_implemented_commands():
    out = pcaps("--help").stdout
    for cmd in ("info", "mesh", "run", "verify", "check"):
        assert cmd in out
    # nothing that is not implemented is advertised
    listed = re.findall(r"^    (\w+)  ", out, flags=re.M)
    assert listed == ["info", "mesh", "run", "sweep", "fit", "verify", "bench", "check"]



def test_version():
    res = pcaps("--version")
    assert res.returncode == 0 and res.stdout.strip() == "pcaps 0.1.0"


def test_info():
    res = pcaps("info")
    assert res.returncode == 0, res.stderr
    assert "PETSc 3." in res.stdout and "mumps=yes" in res.stdout


def test_mesh_prints_statistics(tmp_path):
    res = pcaps("mesh", "scenes/capsule.toml", "-o", str(tmp_path / "m"),
                "--set", "mesh.bulk_size_m=8e-6")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "m" / "mesh.msh").exists()
    for word in ("cells", "worst quality", "DOFs P3 vector", "DOFs P2 discontinuous"):
        assert word in res.stdout


def test_bad_key_is_reported_before_anything_is_written(tmp_path):
    out = tmp_path / "never"
    res = pcaps("mesh", "scenes/capsule.toml", "-o", str(out), "--set", "capsule.radus_m=1e-6")
    assert res.returncode == 2
    assert "capsule.radus_m" in res.stderr and "capsule.radius_m" in res.stderr
    assert not out.exists()


def test_existing_outdir_is_not_overwritten(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    res = pcaps("mesh", "scenes/capsule.toml", "-o", str(out))
    assert res.returncode == 2 and "--force" in res.stderr
    assert (out / "summary.json").read_text() == "{}"


@pytest.mark.parametrize("bad", ["scenes/does-not-exist.toml"])
def test_missing_scene(bad):
    res = pcaps("mesh", bad)
    assert res.returncode == 2 and "does-not-exist" in res.stderr


def test_verify_fem_json_quick():
    res = pcaps("verify", "fem", "--json", "--quick")
    assert res.returncode == 0, res.stderr[-2000:]
    data = json.loads(res.stdout)
    assert data["study"] == "fem" and data["passed"]
    conv = [c for c in data["cases"] if "rate" in c]
    assert len(conv) >= 20
    for c in conv:
        assert {"name", "passed", "h", "errors", "rate", "expected"} <= set(c)
        assert len(c["h"]) >= 3
    comp = [c for c in data["cases"] if "value" in c]
    for c in comp:
        assert {"name", "passed", "value", "reference", "rel_error", "tolerance"} <= set(c)


def test_petsc_options_pass_through():
    res = pcaps("info", "--", "-options_left", "0")
    assert res.returncode == 0, res.stderr


def test_run_refuses_physics_not_implemented(tmp_path):
    out = tmp_path / "cap"
    res = pcaps("run", "scenes/capsule.toml", "-o", str(out),
                "--set", 'scene.physics=["acoustics", "membrane", "mesh_motion"]')
    assert res.returncode == 2
    # the component that is missing its piece, the piece and who provides it
    assert ("'membrane' needs the acoustic stress (add streaming to scene.physics)"
            in res.stderr), res.stderr
    assert not out.exists()


def test_run_acoustics_small(tmp_path):
    out = tmp_path / "ac"
    res = pcaps("run", "scenes/acoustics.toml", "-o", str(out),
                "--set", "mesh.bulk_size_m=10e-6", "--set", "mesh.wall_layer_cells=2")
    assert res.returncode == 0, res.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    ac = summary["acoustics"]
    for key in ("p1_max_Pa", "p1_wall_mid_left_Pa", "p1_center_Pa", "v1_center_m_s",
                "energy_density_mean_J_m3", "dofs", "solve_time_s"):
        assert key in ac
    # the resonant cavity: wall pressure of order 0.3 MPa at u0 = 1e-11 m; measured
    # 261017.99620479532 Pa (one direct solve: the same bit for bit run to run)
    assert ac["p1_wall_mid_left_Pa"] == pytest.approx(261017.99620479532, rel=1e-8)
    assert (out / "fields.xdmf").exists()


def test_bench_assembly_quick_json():
    res = pcaps("bench", "assembly", "--quick", "--json")
    assert res.returncode == 0, res.stderr[-2000:]
    data = json.loads(res.stdout)
    assert data["study"] == "assembly" and data["cases"]
    assert all(c["passed"] for c in data["cases"])


def test_run_streaming_rigid_small(tmp_path):
    out = tmp_path / "rigid"
    res = pcaps("run", "scenes/rigid.toml", "-o", str(out),
                "--set", "mesh.bulk_size_m=8e-6", "--set", "mesh.wall_layer_cells=2")
    assert res.returncode == 0, res.stderr[-3000:]
    st = json.loads((out / "summary.json").read_text())["streaming"]
    # phi = pi/2: a clockwise rotation of the free rigid cylinder, torque when held fixed
    assert st["omega_rigid_rad_s"] < 0 and st["torque_N"] < 0
    assert (out / "plots" / "streaming_speed.png").exists()


#: one cell across the interface layer and wall cells as large as the bulk ones: the
#: small shear runs' coarse mesh
COARSE_LAYERS = ("--set", "mesh.interface_layer_cells=1", "--set",
                 "mesh.wall_layer_thickness_m=4e-6")

SHEAR_COLUMNS = ("t_s", "D", "theta_rad", "omega_tt_rad_s", "area_m2", "perimeter_m",
                 "energy_elastic_J", "energy_bending_J", "max_abs_J_minus_1",
                 "newton_iterations", "linear_iterations", "dt_s")


def test_run_shear_small(tmp_path):
    out = tmp_path / "shear"
    res = pcaps("run", "scenes/shear.toml", "-o", str(out), "--set", "time.end_s=2e-3",
                "--set", "time.dt_s=5e-4", "--set", "mesh.interface_size_m=0.5e-6",
                "--set", "mesh.bulk_size_m=4e-6", *COARSE_LAYERS, "--", "-capsule_snes_monitor",
                "-log_view")
    assert res.returncode == 0, res.stderr[-3000:]
    # the PETSc options after '--' reach the solvers (they did not: PETSc was imported
    # by the scene check before petsc4py.init saw them)
    assert "SNES Function norm" in res.stdout
    # the run's log stages (pcaps.stages): a membrane run has no acoustics
    for name in ("membrane", "mesh", "streaming", "output"):
        assert f"pcaps: {name}:" in res.stdout, name
    assert "pcaps: acoustics" not in res.stdout
    lines = (out / "timeseries.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert all(c in header for c in SHEAR_COLUMNS)
    times = [float(line.split(",")[0]) for line in lines[1:]]
    # BDF start dt/16, dt/8, dt/4, dt/2, then dt: more rows than steps, up to the end
    assert len(times) >= 1 + 4 and np.all(np.diff(times) > 0)
    assert times[-1] == pytest.approx(2e-3, abs=1e-12)
    ob = json.loads((out / "summary.json").read_text())["observables"]
    # fixed steps: measured D = 0.1088164246001049, omega_tt = -53.842017529444135 rad/s
    # (clockwise tank-treading), the same bit for bit run to run
    assert ob["D"] == pytest.approx(0.1088164246001049, rel=1e-8)
    assert ob["omega_tt_rad_s"] == pytest.approx(-53.842017529444135, rel=1e-8)
    assert abs(ob["t_s"] - 2e-3) < 1e-12
    # the end-of-run report is a short table (pcaps -v prints every value), and no
    # progress bar went into the captured (not a terminal) stderr
    report = res.stdout[res.stdout.index("wrote "):].splitlines()
    assert report[1].split() == ["state", "undecided"]
    assert report[2].split() == ["D", f"{0.1088164246001049:.5g}"]
    assert "shear.capillary_number" not in res.stdout and "ETA" not in res.stderr


def test_run_dry_run_prints_values_and_the_mesh_and_writes_nothing(tmp_path):
    out = tmp_path / "never"
    res = pcaps("run", "scenes/demo.toml", "--dry-run", "-o", str(out),
                "--set", "drive.phase_rad=5*pi/64")
    assert res.returncode == 0, res.stderr[-3000:]
    assert f" * drive.phase_rad = {5 * np.pi / 64!r} rad" in res.stdout
    assert "   fluid.outer.density_kg_m3 = 998.0 kg/m^3" in res.stdout   # a default
    assert "delta_outer_m = " in res.stdout                   # a derived value
    assert re.search(r"^cells\s+2104$", res.stdout, re.M)     # the demo mesh
    assert "DOFs acoustics" in res.stdout
    # the demo mesh is the first measured one: its measured step, 30-35 steps to steady
    assert "about 2.1 s a coupled step at 47158 first-order DOFs; to steady: about 62-74 s" \
        in res.stdout
    assert not out.exists()


def test_cost_estimate_counts_the_steps_it_will_take():
    from pcaps.run_report import MEASURED_STEPS, cost_estimate
    from pcaps.scene import load_scene

    scene = load_scene(ROOT / "scenes" / "demo.toml", ["time.until_steady=false",
                                                       "time.adaptive=false",
                                                       "time.end_s=0.01"])
    n1, s1, _ = MEASURED_STEPS[1]
    assert cost_estimate(scene, n1).endswith(f"10 steps: about {10 * s1:.0f} s")
    assert "no estimate" in cost_estimate(load_scene(ROOT / "scenes" / "shear.toml"), 1)


SMALL_SHEAR = ("--set", "mesh.interface_size_m=0.5e-6", "--set", "mesh.bulk_size_m=4e-6",
               *COARSE_LAYERS)


def test_run_shear_ale_elliptical_rest_shape(tmp_path):
    """ALE nodes, linearly implicit BDF2, a stress-free ellipse: runs, no remeshing."""
    out = tmp_path / "ale"
    res = pcaps("run", "scenes/shear.toml", "-o", str(out), "--set", "time.end_s=5e-3",
                "--set", "time.dt_s=5e-4", "--set", "capsule.aspect_ratio=0.8",
                "--set", "mesh_motion.interface_nodes=ale",
                "--set", "membrane.bending_modulus_J=0", *SMALL_SHEAR)
    assert res.returncode == 0, res.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    sh, ob = summary["shear"], summary["observables"]
    assert sh["interface_nodes"] == "ale" and sh["ts_type"] == "pcaps-bdf2"
    # the start dt/16, dt/16, dt/8, dt/4, dt/2 and 9 steps of dt
    assert sh["remeshes"] == 0 and sh["accepted_steps"] == 14
    assert abs(sh["area_drift"]) < 1e-4
    # alpha0 = 0.8 starts at D = 0.111 with its major axis at pi/2 (the scene default)
    # and turns towards the flow: D grows, theta falls below pi/2
    assert ob["D"] > 0.12 and ob["theta_rad"] < np.pi / 2 - 0.05
    assert abs(ob["t_s"] - 5e-3) < 1e-12


@pytest.mark.skipif(shutil.which("mpirun") is None, reason="needs mpirun")
def test_run_shear_on_two_ranks_matches_serial(tmp_path):
    """``mpirun -n 2 pcaps run scenes/shear.toml``: same observables, files written once."""
    from petsc4py import PETSc

    if PETSc.COMM_WORLD.getSize() > 1:
        pytest.skip("spawns its own mpirun (run from the serial suite)")
    args = ("run", "scenes/shear.toml", "--set", "time.end_s=3e-3", "--set",
            "time.dt_s=5e-4", *SMALL_SHEAR)
    assert pcaps(*args, "-o", str(tmp_path / "one")).returncode == 0
    env = _clean_env() | {"OMPI_ALLOW_RUN_AS_ROOT": "1",
                          "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}
    res = subprocess.run(["mpirun", "--oversubscribe", "-n", "2", sys.executable, "-m",
                          "pcaps.cli", *args, "-o", str(tmp_path / "two")],
                         capture_output=True, text=True, cwd=ROOT, timeout=600, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    one = json.loads((tmp_path / "one" / "summary.json").read_text())
    two = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert two["ranks"] == 2
    for key, value in one["observables"].items():
        # J_c ~ 1 (measured 1e-9 apart: the max over quadrature points of |J_c - 1|)
        tol = 1e-8 if key == "max_abs_J_minus_1" else 1e-20
        assert two["observables"][key] == pytest.approx(value, rel=1e-8, abs=tol), key
    rows = (tmp_path / "two" / "timeseries.csv").read_text().splitlines()
    assert len(rows) == len((tmp_path / "one" / "timeseries.csv").read_text().splitlines())
    assert (tmp_path / "two" / "checkpoint" / "state.npz").is_file()


def test_run_shear_ale_with_bending(tmp_path):
    """ALE nodes with the paper's bending modulus: the same Newton-Krylov steps."""
    out = tmp_path / "shear"
    res = pcaps("run", "scenes/shear.toml", "-o", str(out), "--set", "time.end_s=1e-3",
                "--set", "time.dt_s=5e-4", "--set", "mesh_motion.interface_nodes=ale",
                "--set", "membrane.bending_modulus_J=6e-19", "--set", "output.plots=false",
                *SMALL_SHEAR)
    assert res.returncode == 0, res.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["observables"]["energy_bending_J"] > 0
    assert summary["shear"]["remeshes"] == 0 and summary["shear"]["rejected_steps"] == 0


def test_run_shear_stops_with_a_checkpoint_without_remeshing(tmp_path):
    """Remesh = false: the run stops before a cell degenerates, state saved; resume."""
    out = tmp_path / "stop"
    args = ("run", "scenes/shear.toml", "-o", str(out), "--set", "time.end_s=0.03",
            "--set", "time.dt_s=1e-3", "--set", "membrane.bending_modulus_J=0",
            *SMALL_SHEAR)
    res = pcaps(*args, "--set", "mesh_motion.remesh=false")
    assert res.returncode == 3, res.stderr[-3000:]
    assert "stopped at t =" in res.stderr and "--resume" in res.stderr
    assert (out / "checkpoint" / "state.npz").is_file()
    rows = (out / "timeseries.csv").read_text().splitlines()[1:]
    t_stop = float(rows[-1].split(",")[0])
    assert 0.0 < t_stop < 0.03
    with np.load(out / "checkpoint" / "state.npz") as state:     # the last good step
        fluid = tomllib.loads((ROOT / "scenes" / "shear.toml").read_text())
        t_slow = (fluid["fluid"]["outer"]["viscosity_Pa_s"] * fluid["capsule"]["radius_m"]
                  / fluid["membrane"]["shear_modulus_N_m"])
        assert float(state["time"]) * t_slow == pytest.approx(t_stop, rel=1e-12)
    assert not (out / "summary.json").exists()
    res = pcaps(*args, "--resume", "--set", "mesh_motion.remesh=true")
    assert res.returncode == 0, res.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["observables"]["t_s"] == pytest.approx(0.03, abs=1e-12)
    assert summary["shear"]["remeshes"] >= 1


def test_run_shear_resume_continues_the_run(tmp_path):
    small = ["--set", "time.dt_s=5e-4", "--set", "mesh.interface_size_m=0.5e-6",
             "--set", "mesh.bulk_size_m=4e-6", *COARSE_LAYERS]
    out, ref = tmp_path / "a", tmp_path / "b"
    assert pcaps("run", "scenes/shear.toml", "-o", str(out), "--set", "time.end_s=1e-3",
                 *small).returncode == 0
    assert (out / "checkpoint" / "state.npz").is_file()
    res = pcaps("run", "scenes/shear.toml", "-o", str(out), "--resume",
                "--set", "time.end_s=2e-3", *small)
    assert res.returncode == 0, res.stderr[-3000:]
    assert pcaps("run", "scenes/shear.toml", "-o", str(ref), "--set", "time.end_s=2e-3",
                 *small).returncode == 0
    resumed = json.loads((out / "summary.json").read_text())["observables"]
    straight = json.loads((ref / "summary.json").read_text())["observables"]
    assert resumed["t_s"] == pytest.approx(2e-3, abs=1e-12)
    # the resumed run continues with the saved BDF history and step, on a new mesh around
    # the saved membrane: measured 5e-8 from the uninterrupted run (D ~ 0.109)
    assert abs(resumed["D"] - straight["D"]) < 1e-6
    times = [float(line.split(",")[0])
             for line in (out / "timeseries.csv").read_text().splitlines()[1:]]
    assert np.all(np.diff(times) > 0) and times[-1] == pytest.approx(2e-3, abs=1e-12)
    assert any(abs(t - 1e-3) < 1e-12 for t in times)      # the rows up to the checkpoint
    # a changed scene (other than time.end_s) is refused, naming the difference
    res = pcaps("run", "scenes/shear.toml", "-o", str(out), "--resume",
                "--set", "time.end_s=3e-3")
    assert res.returncode == 2 and "mesh.interface_size_m" in res.stderr


def test_run_shear_adaptive_steps_and_resume(tmp_path):
    small = ["--set", "time.dt_s=5e-4", "--set", "mesh.interface_size_m=0.5e-6",
             "--set", "mesh.bulk_size_m=4e-6", *COARSE_LAYERS, "--set", "time.adaptive=true",
             "--set", "time.tolerance=1e-3", "--set", "output.plots=false"]
    out = tmp_path / "a"
    assert pcaps("run", "scenes/shear.toml", "-o", str(out), "--set", "time.end_s=1e-3",
                 *small).returncode == 0
    res = pcaps("run", "scenes/shear.toml", "-o", str(out), "--resume",
                "--set", "time.end_s=3e-3", *small)
    assert res.returncode == 0, res.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    sh, ob = summary["shear"], summary["observables"]
    assert sh["adaptive"] is True and sh["tolerance"] == 1e-3
    assert ob["t_s"] == pytest.approx(3e-3, abs=1e-12)
    # measured D = 0.16050908654273552 (the same bit for bit run to run); adaptive steps:
    # time.tolerance 0.9e-3 / 1.1e-3 (other step sizes) move it by -1.7e-5 / +1.3e-5
    # relative, so to 1e-4
    assert ob["D"] == pytest.approx(0.16050908654273552, rel=1e-4)
    # the resumed part continues with the saved step and grows
    assert sh["accepted_steps"] >= 2 and sh["rejected_steps"] >= sh["newton_failures"] >= 0
    assert sh["max_dt_s"] > sh["min_dt_s"]                 # measured 5.9e-4 .. 7.1e-4 s
    # one row per accepted step, its dt_s the time since the row before
    lines = (out / "timeseries.csv").read_text().splitlines()
    header = lines[0].split(",")
    rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    t, dt = rows[:, header.index("t_s")], rows[:, header.index("dt_s")]
    assert dt[0] == 0.0 and t[-1] == pytest.approx(3e-3, abs=1e-12)
    assert np.allclose(np.diff(t), dt[1:], rtol=1e-9, atol=0)
    assert any(abs(v - 1e-3) < 1e-12 for v in t)           # the rows up to the checkpoint
    # the weighted local error of each accepted step: at most the tolerance (1 = tol)
    err = rows[:, header.index("local_error")]
    assert np.all(err >= 0) and 0.01 < err.max() <= 1.0


def test_verify_table_prints_every_kind_of_case():
    """Rate, comparison and a study's own rows (e.g. pcaps verify capsule's) all print."""
    from pcaps.cli import format_cases

    text = format_cases("capsule", [
        {"name": "rate_case", "rate": 1.98, "errors": [1e-5, 2.5e-6], "expected": 2.0,
         "passed": True},
        {"name": "cmp_case", "value": 1.0, "reference": 1.0, "rel_error": 0.0,
         "tolerance": 1e-8, "passed": True},
        {"name": "row_case", "dt_s": 1e-3, "D": 0.0497768, "steps": 14, "passed": False,
         "note": "not printed"}])
    lines = text.splitlines()
    assert lines[0] == "study capsule" and len(lines) == 4
    assert "rate  1.98 (expected 2.0)" in lines[1]
    assert "value 1.000e+00" in lines[2]
    assert lines[3].split()[:2] == ["FAIL", "row_case"]
    assert "D 0.04978" in lines[3] and "steps 14" in lines[3] and "not printed" not in text


CAPSULE = str(ROOT / "scenes" / "capsule.toml")


@pytest.mark.parametrize("args, expected", [
    (("verify", "nosuch"), ["pcaps verify: error: argument study: invalid choice: 'nosuch'",
                            "'fem'", "'rayleigh'", "'reliability'"]),
    (("verify",), ["pcaps verify: error: the following arguments are required: study",
                   "{fem,acoustics,"]),
    (("verify", "fem", "--quik"), ["pcaps verify: error: unrecognized arguments: --quik",
                                   "[--json] [--quick]"]),
    (("bench", "nosuch"), ["pcaps bench: error: argument name: invalid choice: 'nosuch'",
                           "'assembly'", "'pareto'"]),
    (("bench", "assembly", "--sizes", "3"), [
        "pcaps bench: error: unrecognized arguments: --sizes 3", "[--json] [--quick]"]),
    (("check", "nosuch.toml"), ["pcaps: error: scene file not found: nosuch.toml; the scene "
                                "files in ", "capsule.toml, demo.toml"]),
    (("check", str(ROOT / "scenes")), ["scene file not found: ", "(a folder)", "shear.toml"]),
    (("check", CAPSULE, "--set", "mesh.bulk_sze_m=1e-6"), [
        "unknown key 'mesh.bulk_sze_m'", "did you mean 'mesh.bulk_size_m'?"]),
    (("check", CAPSULE, "--set", "mesh.bulk_size_m=-1"), [
        "'mesh.bulk_size_m' from --set 'mesh.bulk_size_m=-1' must be a number > 0"]),
    (("check", CAPSULE, "--set", "mesh.bulk_size_m"), ["malformed --set 'mesh.bulk_size_m'"]),
    (("check", CAPSULE, "extra"), ["pcaps check: error: unrecognized arguments: extra",
                                   "[--force] [scene]"]),
    (("demo", CAPSULE), ["pcaps: error: 'pcaps demo' is now 'pcaps check'"]),
])
def test_bad_arguments_are_named_and_nothing_is_written(tmp_path, args, expected):
    """verify, bench, check: exit status 2, the bad value and what is allowed, no file."""
    res = pcaps(*args, cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    for text in expected:
        assert text in res.stderr, res.stderr
    assert list(tmp_path.iterdir()) == []                 # no runs/ folder, no output


#: a study, benchmark or check that fails, in a child process (its module patched first)
FAILING = {
    "verify": ("import pcaps.verify as m; m.run_study = lambda name, comm=None, quick=False: "
               "[{'name': 'a', 'passed': True}, {'name': 'b', 'passed': False}]"),
    "bench": ("import pcaps.benchmarks as m; m.run = lambda name, comm=None, quick=False: "
              "{'cases': [{'name': 'b', 'passed': False, 'wall_s': 1.0}]}"),
    "check": ("import pcaps.check as m; m.run_check = lambda scene, out, comm, "
              "command_line=None: {'check': {'cells': 1, 'dofs': 2, 'viscosity_ratio': 1.0, "
              "'passed': False, 'velocity_L2_rel_error': 1.0, 'pressure_L2_rel_error': 1.0}}"),
}


@pytest.mark.parametrize("args", [("verify", "fem"), ("verify", "fem", "--json"),
                                  ("bench", "assembly"), ("bench", "assembly", "--json"),
                                  ("check", CAPSULE)])
def test_a_failing_study_exits_non_zero(tmp_path, args):
    out = ["-o", str(tmp_path / "d")] if args[0] == "check" else []
    code = (f"{FAILING[args[0]]}; from pcaps.cli import main; "
            f"raise SystemExit(main({[*args, *out]!r}))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, timeout=600, env=_clean_env())
    assert res.returncode == 1, res.stderr[-2000:]
    if args == ("verify", "fem"):
        assert "FAIL b" in res.stdout and "1 passed, 1 failed" in res.stdout
    if "--json" in args:
        data = json.loads(res.stdout)
        assert data.get("passed", False) is False and not data["cases"][-1]["passed"]
