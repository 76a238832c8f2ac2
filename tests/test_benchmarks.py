"""The benchmark harness's pcaps side at a tiny size: JSON shape only, never timings."""

import json

import pytest
from petsc4py import PETSc

from pcaps import benchmarks
from pcaps.benchmarks import assembly, solvers
from pcaps.benchmarks.common import copy_bandwidth, traffic_bytes


@pytest.fixture(scope="module")
def mesh_dir(tmp_path_factory):
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    path = str(tmp_path_factory.mktemp("bench")) if comm.rank == 0 else None
    return comm.bcast(path, root=0)


def _check_common(out, study):
    assert out["study"] == study
    for key in ("date", "cpu", "cores", "petsc", "ranks"):
        assert key in out["machine"]
    json.dumps(out)  # serialisable
    assert out["cases"]
    for c in out["cases"]:
        assert isinstance(c["name"], str)
        assert c["passed"] is True, c


def test_assembly_shape(mesh_dir):
    out = benchmarks.run("assembly", PETSc.COMM_WORLD, quick=True, mesh_dir=mesh_dir)
    _check_common(out, "assembly")
    assert len(out["cases"]) == 2 * len(assembly.OPERATORS)
    for c in out["cases"]:
        for key in ("cells", "dofs", "nonzeros", "assembly_s", "kernel_s", "insert_s",
                    "prealloc_s", "cells_per_s", "dofs_per_s", "nonzeros_per_s",
                    "bytes_per_s"):
            assert c[key] > 0, (c["name"], key)
        assert c["ranks"] == PETSc.COMM_WORLD.getSize()


def test_solvers_shape(mesh_dir):
    out = benchmarks.run("solvers", PETSc.COMM_WORLD, quick=True, mesh_dir=mesh_dir,
                         direct=["mumps", "umfpack"], fieldsplit=["schur"])
    _check_common(out, "solvers")
    for c in out["cases"]:
        if c.get("skipped"):
            continue
        assert c["residual"] < 1e-6, c
        if c["kind"] == "direct":
            assert c["factor_s"] > 0 and c["solve_s"] > 0
            if c["solver"] == "mumps":
                assert set(c["mumps_infog"]) == set(solvers.MUMPS_INFOG.values())
        else:
            assert c["converged"] and c["iterations"] > 0


def test_unknown_benchmark():
    with pytest.raises(ValueError, match="unknown benchmark"):
        benchmarks.run("nope", PETSc.COMM_SELF)


def test_traffic_and_bandwidth():
    assert traffic_bytes(2, 9, 3, 10) == 2 * (16 * 9 + 16 * 3) + 160
    bw = copy_bandwidth(nbytes=8e6, repeat=1)
    assert bw["bytes_per_s"] > 0 and bw["array_bytes"] == 8_000_000


def test_shear_shape():
    from pcaps.benchmarks import shear

    out = benchmarks.run("shear", quick=True)
    assert out["study"] == "shear" and len(out["cases"]) == len(shear.QUICK_SIZES)
    for c in out["cases"]:
        for key in ("D", "wall_s", "step_s", "D_error_discretization", "D_error_unbounded"):
            assert key in c
    assert out["cases"][-1]["D_error_discretization"] == 0.0     # the finest is the reference
    assert "| curve elements |" in shear.table(out["cases"])


def test_capsule_floor_shape():
    """bench/capsule.py's measurement on the demo mesh, one full step: shape only."""
    from mpi4py import MPI

    from pcaps import Scene
    from pcaps.benchmarks import capsule

    if MPI.COMM_WORLD.size > 1:
        pytest.skip("one coupled run is enough (serial)")
    scene = Scene.load("scenes/demo.toml").with_overrides(["time.dt_s=2e-3"])
    out = capsule.run(MPI.COMM_SELF, scene, steps=1, repeats=1)
    f, s = out["floor"], out["step"]
    assert f["floor_s"] == pytest.approx(f["acoustic_substitution_s"]
                                         + f["stokes_substitution_s"]
                                         + f["residual_assembly_s"])
    assert s["full_steps"] == 1 and s["accepted_steps"] == 6      # dt/16 ... dt/2, dt
    assert out["step_over_floor"] > 0          # a ratio of timings: never asserted beyond its sign
    assert [c["name"] for c in out["cases"]] == ["floor", "step"]
    assert out["cases"][1]["ratio_to_floor"] == out["step_over_floor"]
    json.dumps(out, default=float)
    assert "| **step / floor** |" in capsule.table(out)


def test_pareto_front_and_reference():
    """A case is on the front unless another is both faster and more accurate."""
    from pcaps.benchmarks import pareto

    cases = [{"name": "fast rough", "wall_s": 1.0, "error_D_theta": 1e-2},
             {"name": "slow exact", "wall_s": 10.0, "error_D_theta": 1e-5},
             {"name": "dominated", "wall_s": 5.0, "error_D_theta": 2e-2},
             {"name": "middle", "wall_s": 3.0, "error_D_theta": 1e-3}]
    assert pareto.front(cases) == ["fast rough", "slow exact", "middle"]
    ref = pareto.reference()
    assert ref["cells"] > 15000 and 0.17 < ref["D"] < 0.18
    assert {mesh for _, mesh, _ in pareto.CASES} == set(pareto.MESHES)
