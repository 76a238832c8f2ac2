"""Regression values of the coupled capsule: the numbers a refactor must keep.

The paper's scene (acoustics, streaming, membrane, mesh motion; phi = 15 pi/64) run the
way ``pcaps run`` runs it, its observables compared with stored values:

* fixed 1 ms steps on the coarse mesh through the runner (default coupling, mesh motion
  confined to a disc, so the condensed factorizations), serially and on 2 ranks;
* the same steps with a remesh after 2 ms (the new mesh's operators, the membrane
  carried over), serially and on 2 ranks;
* ``--resume`` from a checkpoint equal to the uninterrupted run, row by row;
* the demo scene from rest to steady tank-treading (adaptive steps, ``time.until_steady``),
  then continued with ``time.until_state``, serially;
* ``drive.frequency_Hz = "peak"`` in a run;
* ``pcaps run scenes/capsule.toml`` (the default mesh) through the command line, serially.

Tolerances: 1e-8 relative for fixed steps (2 ranks against the serial values: at most
1.2e-10 measured), 1e-4 (the step tolerance) for the adaptive run.  The stored values
were measured on the 2-core Debian 12 VM (PETSc 3.18.5, MUMPS).  **A change that moves a
stored value must update it in the same commit, with the reason in the commit message.**
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import meshio
import numpy as np
import pytest
from capsule_scenes import coarse_scene
from mpi4py import MPI

import pcaps
from pcaps.io import read_timeseries
from pcaps.problem import ORIENTED, CapsuleProblem
from pcaps.timestepper import Stepper

#: fixed steps (measured 2 ranks against serial: <= 1.2e-10 relative)
REL_FIXED = 1e-8
#: adaptive steps: the step tolerance
REL_ADAPTIVE = 1e-4
#: a remesh on 2 ranks that gmsh meshed differently from the serial one (the remesh test)
REL_OTHER_MESH = 1e-3
SERIAL_ONLY = pytest.mark.skipif(MPI.COMM_WORLD.size > 1,
                                 reason="serial only (the suite's time on 2 ranks)")

#: the coarse scene, fixed 1 ms steps (BDF2 start-up dt/16, dt/16, dt/8, ...) to 3 ms
FIXED_3MS = {"t_s": 3e-3, "D": 0.015623515573396057, "theta_rad": 2.353249877628997,
             "omega_tt_rad_s": -1.9350735705737276,
             "moment_acoustic_N": -2.0877610630182465e-13,
             "area_m2": 3.019070697326656e-11, "p1_max_Pa": 487894.4180821363,
             "power_acoustic_W_m": 3.1431604675056466e-11,
             "dissipation_W_m": 3.098181227250555e-11}
#: the same, remeshed after the step that ends at 2 ms (scaled units, CapsuleProblem)
REMESHED_3MS = {"D": 0.015621848536388913, "theta": 2.3532621516127787,
                "omega_tt": -0.0008895669078856028, "moment_acoustic": -2.08719494287412e-13,
                "area": 3.1415928168548515, "perimeter": 6.284335609421847,
                "energy_bending": 3.5897723083705764e-05, "p1_max": 487893.4178068168}
#: scenes/demo.toml from rest to steady (23 accepted steps, 1 rejected)
DEMO_STEADY = {"t_s": 0.17012172688743044, "D": 0.17311572016836663,
               "theta_rad": 2.3167094355444635, "omega_tt_rad_s": -1.1974773888421024,
               "moment_acoustic_N": -1.31156453634761e-13,
               "area_m2": 3.018871797789699e-11, "p1_max_Pa": 486820.2744462921,
               "energy_elastic_J": 9.021631785570632e-14,
               "energy_bending_J": 8.026662363118016e-14}
#: scenes/capsule.toml (default mesh, 8 750 cells), its first adaptive step of 1 ms
PAPER_1MS = {"t_s": 1e-3, "D": 0.005254652853693588, "theta_rad": 2.354725932924884,
             "omega_tt_rad_s": -2.0224700744064097, "moment_acoustic_N": -2.181637764009825e-13,
             "area_m2": 3.019048868043627e-11, "p1_max_Pa": 488015.9572498898,
             "power_acoustic_W_m": 1.9207607396633484e-11}
#: the coarse scene driven at its peak: the frequency found and the pressure there
PEAK = {"frequency_Hz": 7464763.853016917, "p1_max_start_Pa": 816742.3063264617}


def assert_values(got: dict, stored: dict, rel: float) -> None:
    """Assert every stored value (theta absolutely, in rad; the others relatively)."""
    for key, value in stored.items():
        if key.startswith("theta"):
            assert got[key] == pytest.approx(value, abs=rel), key
        else:
            assert got[key] == pytest.approx(value, rel=rel), key


def shared_dir(factory, name: str) -> Path:
    """Rank 0's ``factory.mktemp(name)`` on every rank (collective)."""
    comm = MPI.COMM_WORLD
    path = str(factory.mktemp(name)) if comm.rank == 0 else None
    return Path(comm.bcast(path, root=0))


def fixed_scene(*more: str):
    return coarse_scene("mesh_motion.disc_radius_m=9.3e-6", "output.fields=false", *more)


@pytest.fixture(scope="module")
def fixed_run(tmp_path_factory):
    out = shared_dir(tmp_path_factory, "fixed")
    summary = pcaps.run(fixed_scene("time.end_s=3e-3", "output.fields=true",
                                    "output.every=2"), out)
    return summary, out


def _check_membrane_grid(path: Path) -> None:
    """Check the membrane grid's series (``membrane.xdmf``, read by meshio): steps, fields."""
    with meshio.xdmf.TimeSeriesReader(path) as reader:
        points, cells = reader.read_points_cells()
        assert reader.num_steps == 5 and cells[0].type == "line"
        t, data, _ = reader.read_data(reader.num_steps - 1)
    assert t == pytest.approx(3e-3)
    assert set(data) == {"material_angle_rad", "stretch", "tension_N_m", "curvature_1_m",
                         "moment_N", "tension_load_normal_Pa", "tension_load_tangential_Pa",
                         "velocity_m_s"}
    assert len(cells[0].data) == 3 * 44 == len(points)     # 44 P3 elements, a closed chain
    assert np.abs(data["material_angle_rad"]).max() <= np.pi
    # stretched along its long axis: the stretch above 1 somewhere
    assert data["stretch"].max() > 1.0
    # nearly the circle of radius a0 = 3.1 um still
    assert np.mean(data["curvature_1_m"]) * 3.1e-6 == pytest.approx(1.0, abs=0.05)
    with h5py.File(path.with_suffix(".h5"), "r") as f:
        assert f["fields/tension_N_m"].attrs["units"] == "N/m"


def test_fixed_steps_keep_their_numbers(fixed_run):
    summary, _ = fixed_run
    assert summary["steps"] == 7
    cap = summary["capsule"]
    assert cap["coupling"] == "extrapolated" and cap["remeshes"] == 0
    assert_values(summary["observables"], FIXED_3MS, REL_FIXED)


def test_runner_outputs(fixed_run):
    """The summary groups, the time-series columns, the fields, and the power balance.

    The power balance ``P_a = Phi + dE/dt`` is recomputed here from the columns
    (``dE/dt`` the derivative of the quadratic through the last three steps, by
    ``numpy.polyfit``), independently of the run's ``energy_balance_rel``, which must
    equal it; measured at most 1.6e-4 of ``P_a`` on these steps.
    """
    summary, out = fixed_run
    cap = summary["capsule"]
    for key in ("steady", "t_steady_s", "p1_wall_mid_left_Pa", "frequency_Hz", "timings",
                "moment_acoustic_held_N", "traction_jump_normal_max_Pa", "load_balance_rel",
                "membrane_speed_max_m_s", "flow_speed_max_m_s", "energy_balance_max_rel",
                "area_correction_total"):
        assert key in cap, key
    assert cap["frequency_Hz"] == pytest.approx(1495.0 / (2 * 100e-6), rel=1e-12)
    assert cap["p1_wall_mid_left_Pa"] == pytest.approx(261061.2639210324, rel=REL_FIXED)
    if MPI.COMM_WORLD.rank != 0:
        return
    header = open(out / "timeseries.csv").readline().strip().split(",")
    for col in ("t_s", "D", "theta_rad", "omega_tt_rad_s", "area_m2", "perimeter_m",
                "centroid_x_m", "marker2_y_m", "moment_acoustic_N", "energy_elastic_J",
                "energy_bending_J", "power_acoustic_W_m", "dissipation_W_m", "p1_max_Pa",
                "newton_iterations", "residual_membrane", "residual_acoustics", "dt_s"):
        assert col in header, col
    xdmf = open(out / "fields.xdmf").read()
    assert xdmf.count('<Grid Name="step_') == 5             # t = 0, steps 2, 4, 6, the end
    with h5py.File(out / "fields.h5", "r") as f:             # the complex first-order field
        for name, unit in (("p1_re", "Pa"), ("p1_im", "Pa"), ("xi_re", "m"), ("v2", "m/s")):
            assert f[f"fields/{name}"].attrs["units"] == unit, name
    _check_membrane_grid(out / "membrane.xdmf")
    assert open(out / "traction_jump.csv").readline().strip().split(",") == [
        "alpha_rad", "normal_Pa", "tangential_clockwise_Pa", "balance_normal_Pa",
        "balance_tangential_clockwise_Pa"]
    s = read_timeseries(out / "timeseries.csv")
    t, energy = s["t_s"], s["energy_elastic_J"] + s["energy_bending_J"]
    balance = []
    for n in range(2, len(t)):
        rate = np.polyfit(t[n - 2:n + 1] - t[n], energy[n - 2:n + 1], 2)[1]
        power = s["power_acoustic_W_m"][n]
        balance.append((power - s["dissipation_W_m"][n] - rate) / power)
    assert np.abs(balance).max() < 5e-4
    assert np.isnan(s["energy_balance_rel"][:2]).all()
    np.testing.assert_allclose(s["energy_balance_rel"][2:], balance, rtol=1e-8, atol=1e-14)


def test_resume_equals_the_uninterrupted_run(fixed_run, tmp_path_factory):
    """A run stopped at 2 ms (its checkpoint) and continued to 3 ms: the same rows.

    Serially bit for bit but for 1e-12 in the acoustic moment (the resumed step starts
    from fresh factorizations); 2-rank runs are not bitwise repeatable (two identical
    runs differ by up to 4e-10 relative), so there the rows agree to :data:`REL_FIXED`.
    """
    summary, full = fixed_run
    out = shared_dir(tmp_path_factory, "resumed")
    first = pcaps.run(fixed_scene("time.end_s=2e-3"), out)
    assert first["steps"] == 6
    resumed = pcaps.run(fixed_scene("time.end_s=3e-3"), out, resume=True)
    assert resumed["resumed"] and resumed["steps"] == summary["steps"]
    # not steady: the resumed run says so as the whole one does (it reported the
    # checkpoint's NaN before)
    assert resumed["capsule"]["t_steady_s"] is summary["capsule"]["t_steady_s"] is None
    assert_values(resumed["observables"], FIXED_3MS, REL_FIXED)
    if MPI.COMM_WORLD.rank != 0:
        return
    rows_rel = 1e-11 if MPI.COMM_WORLD.size == 1 else REL_FIXED
    a, b = read_timeseries(full / "timeseries.csv"), read_timeseries(out / "timeseries.csv")
    assert len(a["t_s"]) == len(b["t_s"]) == 8
    # the wall time of a step, and the solvers' final residuals: round-off, which on
    # 2 ranks differs between two runs of the same steps (MUMPS, reductions; 2.4e-15 in
    # the Stokes residual); the residuals only as converged (measured <= 5.1e-9, 7e-13)
    noise = {"step_s", "residual_membrane", "residual_stokes", "residual_acoustics"}
    for col, bound in (("residual_membrane", 2e-8), ("residual_stokes", 1e-10),
                       ("residual_acoustics", 1e-10)):
        assert np.nanmax(np.abs(np.r_[a[col], b[col]])) < bound, col
    # the orientation of a circle (D < ORIENTED, the first row) is round-off: two 2-rank
    # runs differ by 4e-4 rad there (pcaps.verify.reliability.differences does the same)
    oriented = (a["D"] >= ORIENTED) & (b["D"] >= ORIENTED)
    for col in set(a) - noise:
        # energy_balance_rel is a relative residual already (a difference of nearly
        # equal powers, ~1e-4): compared absolutely
        scale = 1.0 if col == "energy_balance_rel" else (np.nanmax(np.abs(a[col])) or 1.0)
        diff = np.abs(a[col] - b[col])
        if col == "theta_rad":
            diff = diff[oriented]
        assert np.array_equal(np.isnan(a[col]), np.isnan(b[col])), col
        assert np.nanmax(diff, initial=0.0) <= rows_rel * scale, col


def test_a_remesh_keeps_its_numbers():
    """Fixed steps to 2 ms, a new mesh, one more step: the stored values of that path.

    The remesh moves the numbers by 1e-4 relative against the same steps without it
    (a new discretization of the same membrane), far above the tolerance.  Serially the
    path is bit for bit; two 2-rank runs differ by round-off (1e-11: the partition and
    MUMPS' parallel phases vary from run to run), and gmsh, whose decisions are
    discontinuous in its input, then now and then meshes the membrane differently (seen
    once in about twenty 2-rank runs: worst quality 0.92809 instead of 0.92761): on 2
    ranks a different new mesh is compared at the remesh's own size, :data:`REL_OTHER_MESH`.
    """
    with CapsuleProblem(fixed_scene()) as pb:
        unit = pb.scales.time_s
        stepper = Stepper(pb, 1e-3 / unit)
        stepper.solve(2e-3 / unit)
        quality = pb.remesh()
        records = stepper.solve(3e-3 / unit)
        stepper.destroy()
        assert len(records) == 7 and pb.time * unit == pytest.approx(3e-3, rel=1e-12)
        same_mesh = quality["min_scaled_jacobian"] == pytest.approx(0.92761018406, rel=1e-8)
        if MPI.COMM_WORLD.size > 1 and not same_mesh:
            assert quality["min_scaled_jacobian"] == pytest.approx(0.92761018406, rel=1e-2)
            assert_values(pb.observables(), REMESHED_3MS, REL_OTHER_MESH)
            return
        assert same_mesh, quality
        assert_values(pb.observables(), REMESHED_3MS, REL_FIXED)


@SERIAL_ONLY
def test_run_to_steady_keeps_its_numbers(tmp_path):
    """scenes/demo.toml to steady, then ``time.until_state`` stops a resumed run.

    The run stops by ``time.until_steady`` at 0.170 s after 23 accepted steps (one
    rejected: local error 1.85 x tolerance); continued with ``until_steady = false`` and
    ``until_state = true`` it stops after one more step, the state decided (the rows of
    the checkpoint count).
    """
    scene = pcaps.Scene.load("scenes/demo.toml").with_overrides(
        ["output.plots=false", "output.fields=false"])
    summary = pcaps.run(scene, tmp_path)
    cap = summary["capsule"]
    assert (summary["steps"], cap["accepted_steps"], cap["rejected_steps"]) == (23, 23, 1)
    assert cap["steady"] and cap["remeshes"] == 0
    assert cap["t_steady_s"] == pytest.approx(DEMO_STEADY["t_s"], rel=1e-9)
    assert cap["state"] == "tank-treading"
    assert_values(summary["observables"], DEMO_STEADY, REL_ADAPTIVE)
    more = pcaps.run(scene.with_overrides(["time.until_steady=false",
                                           "time.until_state=true"]), tmp_path, resume=True)
    cap = more["capsule"]
    assert more["steps"] == 24 and cap["state"] == "tank-treading"
    assert cap["state_decided_at_s"] == pytest.approx(0.18512172688743042, rel=1e-9)
    assert cap["t_steady_s"] == pytest.approx(DEMO_STEADY["t_s"], rel=1e-9)
    assert more["observables"]["D"] == pytest.approx(DEMO_STEADY["D"], rel=1e-4)


@SERIAL_ONLY
def test_peak_drive_in_a_run(tmp_path_factory):
    """``drive.frequency_Hz = "peak"``: the run is driven at the sampled maximum.

    The wall's Stokes layers shift the resonance down from c/(2L) by about
    ``f delta / (2L)`` (1e-3; 1.37e-3 measured) and the peak pressure is 1.67 x that at
    c/(2L) on this mesh.
    """
    out = shared_dir(tmp_path_factory, "peak")
    summary = pcaps.run(fixed_scene("drive.frequency_Hz=peak", "time.adaptive=true",
                                    "time.dt_s=1e-4", "time.end_s=1e-4"), out)
    cap = summary["capsule"]
    search = cap["frequency_search"]
    energy = dict(zip(search["frequencies_Hz"], search["energy_J_m3"], strict=True))
    assert cap["frequency_mode"] == "peak" and summary["steps"] == 1
    assert energy[search["frequency_Hz"]] == max(energy.values())
    assert cap["frequency_Hz"] == pytest.approx(search["frequency_Hz"], rel=1e-14)
    f0 = 1495.0 / (2 * 100e-6)
    assert 1e-3 < (f0 - cap["frequency_Hz"]) / f0 < 2e-3
    assert_values(cap, PEAK, REL_FIXED)


@SERIAL_ONLY
def test_the_paper_scene_from_the_command_line(tmp_path):
    """``pcaps run scenes/capsule.toml`` (default mesh) for its first step, outputs included."""
    out = tmp_path / "paper"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.run([sys.executable, "-m", "pcaps", "run", "scenes/capsule.toml",
                           "-o", str(out), "--set", "time.end_s=1e-3"],
                          capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    cap = summary["capsule"]
    assert (summary["steps"], cap["cells"], cap["interface_cells"]) == (1, 8750, 84)
    assert_values(summary["observables"], PAPER_1MS, REL_FIXED)
    for name in ("scene.resolved.toml", "timeseries.csv", "traction_jump.csv", "fields.h5",
                 "fields.xdmf", "plots/shape.png", "plots/streaming_speed.png",
                 "plots/p1_rms.png", "plots/traction_jump.png"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "checkpoint").exists()
