"""The one runner as a Python call: any physics order, any communicator.

``pcaps.run(scene, outdir, comm)`` is what ``pcaps run`` calls.  Under ``mpirun -n 2`` the
sub-communicator test splits ``COMM_WORLD`` into one communicator per rank, and each rank
runs the same scene alone; serially the split is ``COMM_WORLD`` itself.
"""

import json

import pytest
from mpi4py import MPI

import pcaps

SMALL_SHEAR = ["time.end_s=1e-3", "time.dt_s=5e-4", "mesh.interface_size_m=0.5e-6",
               "mesh.bulk_size_m=4e-6", "mesh.interface_layer_cells=1",
               "mesh.wall_layer_thickness_m=4e-6", "output.plots=false"]


@pytest.mark.mpi
def test_run_on_a_sub_communicator(shared_outdir):
    world = MPI.COMM_WORLD
    sub = world.Split(color=world.rank, key=0)
    scene = pcaps.Scene.load("scenes/shear.toml").with_overrides(SMALL_SHEAR)
    folder = shared_outdir("sub") + f"-{world.rank}"
    summary = pcaps.run(scene, folder, comm=sub)
    assert summary["ranks"] == 1
    assert json.load(open(f"{folder}/summary.json"))["ranks"] == 1
    d = world.allgather(summary["observables"]["D"])
    assert d[0] == pytest.approx(d[-1], rel=1e-12)          # the same run on every rank
    assert 0.05 < d[0] < 0.2
    sub.Free()


def test_physics_in_another_order(shared_outdir):
    """A scene listing its physics in another order runs the same problem."""
    scene = pcaps.Scene.load("scenes/streaming.toml").with_overrides(
        ["scene.physics=streaming,acoustics", "mesh.bulk_size_m=10e-6",
         "mesh.wall_layer_cells=2", "output.plots=false", "output.fields=false"])
    assert scene.physics == ("streaming", "acoustics")
    summary = pcaps.run(scene, shared_outdir("order"))
    assert summary["streaming"]["moment_acoustic_N"] < 0          # phi = pi/4: clockwise
    assert 1e5 < summary["acoustics"]["p1_wall_mid_left_Pa"] < 1e6


def test_runner_refuses_unsupported_physics(tmp_path):
    from pcaps.scene import SceneError

    scene = pcaps.Scene.load("scenes/capsule.toml").with_overrides(
        ["scene.physics=[\"acoustics\", \"membrane\", \"mesh_motion\"]"])
    with pytest.raises(SceneError, match="scene.physics"):
        pcaps.run(scene, tmp_path / "never")
    assert not (tmp_path / "never").exists()


def test_a_longer_run_keeps_the_derived_step_limit_of_its_checkpoint():
    """--resume with a later time.end_s: time.dt_max_s (end / 20 by default) stays.

    Found continuing a coupled run to a later end: the derived limit followed the new end
    and the resume was refused for a key the user had not touched.
    """
    from pcaps import runner
    from pcaps.scene import load_scene

    first = load_scene("scenes/capsule.toml")
    saved = runner._scene_values(first)
    longer = first.with_overrides(["time.end_s=0.6"])
    assert longer["time.dt_max_s"] == pytest.approx(2 * first["time.dt_max_s"])
    assert [d for d in runner._resumable(longer, saved) if "dt_max_s" in d]
    kept = runner._keep_derived_defaults(longer, saved)
    assert kept["time.dt_max_s"] == first["time.dt_max_s"] and kept["time.end_s"] == 0.6
    assert runner._resumable(kept, saved) == []
    # a value the user sets is compared as given
    asked = first.with_overrides(["time.end_s=0.6", "time.dt_max_s=0.001"])
    diff = runner._resumable(runner._keep_derived_defaults(asked, saved), saved)
    assert len(diff) == 1 and diff[0].startswith("time.dt_max_s")
