"""The one runner as a Python call: any physics order, any communicator.

``pcaps.run(scene, outdir, comm)`` is what ``pcaps run`` calls.  Under ``mpirun -n 2`` the
sub-communicator test splits ``COMM_WORLD`` into one communicator per rank, and each rank
runs the same scene alone; serially the split is ``COMM_WORLD`` itself.
"""

import json

import numpy as np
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
    # what the serial run computes (k t = 0.11 at the start-up steps dt/16 ... dt, measured
    # serially and on a sub-communicator of each of 2 ranks: D 0.0546835, theta 0.758222)
    assert d[0] == pytest.approx(0.05468347185976112, rel=1e-6)
    assert summary["observables"]["theta_rad"] == pytest.approx(0.7582220292079391, rel=1e-6)
    sub.Free()


#: the streaming scene on a coarse mesh (one interface-layer cell, growth 1.5): 68k
#: acoustic dofs, about 7 s a run
COARSE_STREAMING = ["mesh.bulk_size_m=10e-6", "mesh.wall_layer_cells=2",
                    "mesh.interface_layer_cells=1", "mesh.growth=1.5",
                    "output.plots=false", "output.fields=false"]


def _numbers(section: dict) -> dict:
    """Return the computed numbers of a summary section (no timings)."""
    return {k: v for k, v in section.items() if not k.endswith("time_s")}


def test_physics_in_another_order(shared_outdir):
    """A scene listing its physics in another order runs the same problem.

    Compared with the default order (``[acoustics, streaming]``) number by number, and
    with the values the default order computes (stored; measured to agree to 1e-12
    between runs).  At u0 = 1e-11 m at resonance ``max |p1|`` is 0.483 MPa on this coarse
    mesh (0.49-0.52 MPa on the finer ones); at the middle of the left wall 0.261 MPa at
    phi = pi/4.
    """
    base = pcaps.Scene.load("scenes/streaming.toml")
    assert base.physics == ("acoustics", "streaming")
    default = pcaps.run(base.with_overrides(COARSE_STREAMING), shared_outdir("default"))
    scene = base.with_overrides(["scene.physics=streaming,acoustics", *COARSE_STREAMING])
    assert scene.physics == ("streaming", "acoustics")
    summary = pcaps.run(scene, shared_outdir("order"))
    for section in ("acoustics", "streaming"):
        ours, ref = _numbers(summary[section]), _numbers(default[section])
        assert sorted(ours) == sorted(ref)
        for key, value in ref.items():
            if isinstance(value, float | list):
                # p1 at the centre (a node of the phi = pi/4 field, 0.08 Pa) varies by 1e-7
                # Pa between runs on 2 ranks: pressures to 1e-9 of max |p1| too; two 2-rank
                # runs are not bitwise repeatable (the acoustic moment, a small difference
                # of large stresses, by 4e-9): 5e-8 there, 1e-9 serially (bit for bit)
                atol = 1e-9 * default["acoustics"]["p1_max_Pa"] if key.endswith("_Pa") else 0
                rtol = 1e-9 if MPI.COMM_WORLD.size == 1 else 5e-8
                np.testing.assert_allclose(ours[key], value, rtol=rtol, atol=atol,
                                           err_msg=key)
            else:
                assert ours[key] == value, (section, key)
    ac, st = summary["acoustics"], summary["streaming"]
    assert st["moment_acoustic_N"] < 0                            # phi = pi/4: clockwise
    assert st["moment_acoustic_N"] == pytest.approx(-2.2769452033895276e-13, rel=1e-6)
    assert ac["p1_max_Pa"] == pytest.approx(483223.1873893943, rel=1e-6)
    assert ac["p1_wall_mid_left_Pa"] == pytest.approx(261024.76807623263, rel=1e-6)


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
