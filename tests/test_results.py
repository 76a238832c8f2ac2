"""Results you can hold: ``pcaps.Run``, ``pcaps.open``, mapping overrides, the README example."""

import json
import os
import re
import shutil
from pathlib import Path

import pytest
from mpi4py import MPI

import pcaps
from pcaps.scene import SceneError

ROOT = Path(__file__).resolve().parents[1]
serial_only = pytest.mark.skipif(MPI.COMM_WORLD.size > 1,
                                 reason="reads and writes one process's folders")


def _fake_run(folder: Path, summary: dict | None = None) -> Path:
    folder.mkdir(parents=True)
    shutil.copy(ROOT / "scenes" / "demo.toml", folder / "scene.resolved.toml")
    (folder / "timeseries.csv").write_text("t_s,D,theta_rad\n0.0,0.0,1.1\n0.001,0.005,2.35\n")
    (folder / "plots").mkdir()
    (folder / "plots" / "shape.png").write_bytes(b"")
    if summary is not None:
        (folder / "summary.json").write_text(json.dumps(summary))
    return folder


def test_public_names_are_visible_to_dir():
    names = dir(pcaps)
    for name in ("run", "Scene", "open", "Run", "SweepResults", "__version__"):
        assert name in names
    assert "Any" not in names
    assert pcaps.open.__module__ == "pcaps.results"


@serial_only
def test_a_run_folder_opens_as_its_summary_with_its_outputs(tmp_path):
    folder = _fake_run(tmp_path / "r", {"observables": {"D": 0.17}, "capsule":
                                        {"state": "tank-treading", "steady": True}})
    run = pcaps.open(folder)
    assert isinstance(run, pcaps.Run) and isinstance(run, dict)
    assert run.status == "done"
    assert run.observables.D == 0.17 == run["observables"]["D"]
    assert run.capsule.state == "tank-treading"
    assert json.loads(json.dumps(run)) == dict(run)         # still the summary dict
    with pytest.raises(AttributeError, match="has no 'acoustics'; it has: observables"):
        _ = run.acoustics
    ts = run.timeseries()
    assert list(ts.columns) == ["t_s", "D", "theta_rad"] and len(ts) == 2
    assert ts["D"].iloc[-1] == 0.005
    assert run.scene["drive.phase_rad"] == pytest.approx(15 * 3.141592653589793 / 64)
    assert run.plots == {"shape": folder / "plots" / "shape.png"}
    with pytest.raises(FileNotFoundError, match="traction_jump.csv"):
        run.traction_jump()
    with pytest.raises(FileNotFoundError, match="membrane.h5"):
        run.membrane()


@serial_only
def test_the_membrane_comes_back_in_order_round_the_curve(tmp_path):
    import numpy as np

    from pcaps.io.curve import write_curve

    folder = _fake_run(tmp_path / "r", {"observables": {}})
    n = 6
    phi = 2 * np.pi * np.arange(n) / n
    points = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    shuffle = np.array([3, 0, 4, 1, 5, 2])                  # node numbers not in order
    seg = np.stack([shuffle, np.roll(shuffle, -1)], axis=1)
    for t in (0.0, 1e-3):
        write_curve(folder, None, points, seg, {"tension_N_m": phi + t, "velocity_m_s":
                                                points * t}, {"tension_N_m": "N/m",
                                                              "velocity_m_s": "m/s"}, time=t)
    frame = pcaps.open(folder).membrane()
    assert list(frame.columns) == ["x_m", "y_m", "tension_N_m", "velocity_m_s_x",
                                   "velocity_m_s_y"]
    np.testing.assert_array_equal(frame["tension_N_m"], phi[shuffle] + 1e-3)
    assert frame.attrs == {"time_s": 1e-3, "units": {"tension_N_m": "N/m",
                                                     "velocity_m_s": "m/s"}}
    assert pcaps.open(folder).membrane(step=0)["velocity_m_s_x"].abs().max() == 0.0
    with pytest.raises(IndexError, match="step 2 of 2"):
        pcaps.open(folder).membrane(step=2)


@serial_only
def test_an_interrupted_run_and_a_sweep_folder(tmp_path):
    folder = _fake_run(tmp_path / "sweep" / "cases" / "000-phase_rad=0")
    (folder / "checkpoint").mkdir()
    run = pcaps.open(folder)
    assert run.status == "interrupted" and dict(run) == {}
    assert len(run.timeseries()) == 2                       # the rows so far
    (tmp_path / "sweep" / "sweep.json").write_text(json.dumps(
        {"definition": {"vary": [["drive.phase_rad", ["0"]]]},
         "cases": [{"case": 0, "status": "pending", "folder": "cases/000-phase_rad=0"}]}))
    (tmp_path / "sweep" / "sweep.csv").write_text("case,drive.phase_rad,status\n0,0,pending\n")
    sweep = pcaps.open(tmp_path / "sweep")
    assert isinstance(sweep, pcaps.SweepResults)
    assert [c.status for c in sweep.cases] == ["interrupted"]
    assert sweep.table()["status"].tolist() == ["pending"]
    with pytest.raises(FileNotFoundError, match="no such run folder"):
        pcaps.open(tmp_path / "nothing")


def test_with_overrides_takes_a_mapping():
    base = pcaps.Scene.load(ROOT / "scenes" / "demo.toml")
    scene = base.with_overrides({"drive.phase_rad": "5*pi/64", "time.end_s": 0.01,
                                 "output.plots": False})
    assert scene["drive.phase_rad"] == pytest.approx(5 * 3.141592653589793 / 64)
    assert scene["time.end_s"] == 0.01 and scene["output.plots"] is False
    assert scene == base.with_overrides(["drive.phase_rad=5*pi/64", "time.end_s=0.01",
                                         "output.plots=false"])
    with pytest.raises(SceneError, match="did you mean 'drive.phase_rad'"):
        base.with_overrides({"drive.phase": 1.0})
    with pytest.raises(SceneError, match="time.end_s"):
        base.with_overrides({"time.end_s": -1.0})


@serial_only
def test_the_readme_python_example_runs_as_written(tmp_path, monkeypatch, capsys):
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## From Python"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    os.symlink(ROOT / "scenes", tmp_path / "scenes")
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "t_s" in out and "omega_tt_rad_s" in out
    run = pcaps.open(tmp_path / "runs" / "python-demo")
    assert run.status == "done" and len(run.timeseries()) >= 4
    assert run.observables.t_s == pytest.approx(3e-3)
