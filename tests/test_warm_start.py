"""A run started from another run's final state (``pcaps run --start-from``).

The coarse coupled scene for 2 ms from rest, then 1 ms more started from its final
state: the new run begins at t = 0 in that shape (its first row is the other run's
last), follows the run it continues (against 3 ms at once) or a new modulus, and records
where it started.  A scene that changes the mesh is refused, naming the key.
"""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from capsule_scenes import coarse_scene
from mpi4py import MPI

import pcaps
from pcaps.io import read_timeseries
from pcaps.scene import SceneError

ROOT = Path(__file__).resolve().parents[1]


def _shared(factory, name: str) -> Path:
    comm = MPI.COMM_WORLD
    return Path(comm.bcast(str(factory.mktemp(name)) if comm.rank == 0 else None, root=0))


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    out = _shared(tmp_path_factory, "first")
    pcaps.run(coarse_scene("output.fields=false"), out)           # 2 ms from rest
    return out


def _warm(factory, name: str, first: Path, *more: str):
    out = _shared(factory, name)
    summary = pcaps.run(coarse_scene("time.end_s=1e-3", "output.fields=false", *more), out,
                        start_from=first)
    return summary, read_timeseries(out / "timeseries.csv")


#: the warm start's parallel path is the restore that --resume's 2-rank tests cover, and
#: its check reads a file on every rank alike: the runs below are serial (the suite's time)
serial_runs = pytest.mark.skipif(MPI.COMM_WORLD.size > 1,
                                 reason="serial: the restore is covered on 2 ranks by resume")


@pytest.fixture(scope="module")
def same(first, tmp_path_factory):
    return _warm(tmp_path_factory, "same", first)


@serial_runs
def test_a_warm_start_continues_the_run_it_starts_from(first, same, tmp_path_factory):
    """2 ms from rest, then 1 ms from there, against 3 ms at once: the same motion.

    The warm start's stepper starts afresh (its start-up steps dt/16 ... dt/2); measured
    difference in D at 3 ms 3e-5 relative, in theta 2e-7 rad.
    """
    summary, after = same
    # 3 ms at once: the first run continued (--resume is bit for bit the uninterrupted
    # run serially, tests/test_coupled_regression.py), which costs 1 ms instead of 3
    straight = _shared(tmp_path_factory, "straight")
    shutil.copytree(first, straight, dirs_exist_ok=True)
    pcaps.run(coarse_scene("time.end_s=3e-3", "output.fields=false"), straight, resume=True)
    assert summary["capsule"]["warm_start_from"] == str(first)
    assert summary["steps"] == 5               # a fresh stepper's start-up, then 1 ms
    if MPI.COMM_WORLD.rank != 0:
        return
    before = read_timeseries(first / "timeseries.csv")
    at_once = read_timeseries(straight / "timeseries.csv")
    assert after["t_s"][0] == 0.0
    for name in ("D", "theta_rad", "area_m2", "centroid_x_m", "marker1_x_m"):
        assert after[name][0] == pytest.approx(before[name][-1], rel=1e-12, abs=1e-15), name
    print("D at 3 ms:", after["D"][-1], "warm,", at_once["D"][-1], "at once")
    assert after["D"][-1] == pytest.approx(at_once["D"][-1], rel=1e-3)
    assert after["theta_rad"][-1] == pytest.approx(at_once["theta_rad"][-1], abs=1e-4)


@serial_runs
def test_a_warm_start_takes_the_new_modulus(first, same, tmp_path_factory):
    """The same shape under a 3.3 times stiffer membrane: 3.3 times its elastic energy."""
    _, rows = same
    _, stiffer = _warm(tmp_path_factory, "stiffer", first, "membrane.shear_modulus_N_m=2e-5")
    if MPI.COMM_WORLD.rank == 0:
        assert stiffer["D"][0] == rows["D"][0]
        assert stiffer["energy_elastic_J"][0] == pytest.approx(
            rows["energy_elastic_J"][0] * 2e-5 / 6e-6, rel=1e-10)


@serial_runs
def test_a_scene_with_another_mesh_is_refused(first, tmp_path):
    with pytest.raises(SceneError, match="mesh.bulk_size_m: 2e-05 there, 1.5e-05 here"):
        pcaps.run(coarse_scene("mesh.bulk_size_m=1.5e-5"), tmp_path / "other",
                  start_from=first, comm=MPI.COMM_SELF)
    if MPI.COMM_WORLD.size == 1:              # the command line: before any file
        res = subprocess.run([sys.executable, "-m", "pcaps", "run", "scenes/demo.toml", "-o",
                              str(tmp_path / "out"), "--start-from", str(first), "--set",
                              "mesh.bulk_size_m=1.5e-5"], cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
        assert res.returncode == 2 and "the scene must keep the mesh" in res.stderr
        assert not (tmp_path / "out").exists()


@pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="command-line checks: serial")
@pytest.mark.parametrize("extra, message", [
    (["--resume"], "--start-from starts a new run and --resume continues one"),
    ([], "--start-from: no checkpoint"),
])
def test_the_command_line_checks_before_it_starts(tmp_path, extra, message):
    folder = tmp_path / "empty"
    folder.mkdir()
    res = subprocess.run([sys.executable, "-m", "pcaps", "run", "scenes/demo.toml", "-o",
                          str(tmp_path / "out"), "--start-from", str(folder), *extra],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and message in res.stderr, res.stderr
    assert not (tmp_path / "out").exists()
