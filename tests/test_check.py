"""``pcaps check`` at a small size: a verified Stokes solution on the scene's geometry."""

import json

import numpy as np
import pytest
from mpi4py import MPI

from pcaps import io
from pcaps.check import run_check
from pcaps.scene import load_scene

#: serial computations (COMM_SELF): under mpirun each rank would repeat them alone
pytestmark = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial (COMM_SELF) tests")


def test_check_small(tmp_path):
    comm = MPI.COMM_SELF
    scene = load_scene("scenes/capsule.toml", ["mesh.bulk_size_m=8e-6",
                                                "mesh.wall_layer_cells=2"])
    out = io.prepare_outdir(tmp_path / "demo", force=False, comm=comm)
    summary = run_check(scene, out, comm)
    d = summary["check"]
    assert d["passed"]
    assert d["velocity_L2_rel_error"] < 5e-3 and d["pressure_L2_rel_error"] < 1e-2
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["check"]["dofs"] == d["dofs"]
    assert (out / "scene.resolved.toml").exists()
    for png in ("velocity", "pressure", "mesh"):
        assert (out / "plots" / f"{png}.png").stat().st_size > 10_000
    data = io.read_fields(out)
    # the written pressure jumps across the membrane by the prescribed amount
    err = data["fields"]["pressure_error"]
    assert np.abs(err).max() < 0.05 * np.abs(data["fields"]["pressure"]).max()
    reread = load_scene(out / "scene.resolved.toml")
    assert reread.as_dict() == scene.as_dict()
