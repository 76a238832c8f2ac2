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
    ranks = PETSc.COMM_WORLD.getSize()
    assert [c["name"] for c in out["cases"]] == [
        f"{kind} {solver} Stokes P3/P2 h=0.2"
        for kind, solver in (("direct", "mumps"), ("direct", "umfpack"), ("fieldsplit", "schur"))]
    # every case ran, except UMFPACK on more than one rank (serial only); a PETSc without
    # MUMPS or SuiteSparse would skip theirs, and this test says so instead of passing
    skipped = {c["solver"]: c["skipped"] for c in out["cases"] if c.get("skipped")}
    assert skipped == ({} if ranks == 1 else {"umfpack": "serial only"}), skipped
    for c in out["cases"]:
        if c.get("skipped"):
            continue
        # relative residual measured 3.8e-14 (MUMPS), 5.6e-13 (UMFPACK), 7.9e-13 (Schur
        # FGMRES at rtol 1e-12), serial and 2 ranks
        assert c["residual"] < (1e-11 if c["kind"] == "direct" else 3e-12), c
        if c["kind"] == "direct":
            assert c["factor_s"] > 0 and c["solve_s"] > 0
            if c["solver"] == "mumps":
                assert set(c["mumps_infog"]) == set(solvers.MUMPS_INFOG.values())
        else:
            assert c["converged"] and c["iterations"] > 0


def test_solvers3d_shape():
    out = benchmarks.run("solvers3d", PETSc.COMM_WORLD, quick=True)
    assert out["study"] == "solvers3d"
    by = {c["name"]: c for c in out["cases"]}
    for n in (2, 3):
        assert by[f"stokes-lu-{n}"]["mumps_max_rank_MB"] > 0
        fs = by[f"stokes-fieldsplit-{n}"]
        assert fs["converged"] and 30 < fs["iterations"] < 90      # measured 55, 63
        assert fs["velocity_difference_to_mumps"] < 1e-7          # measured 1.3e-9
        for drive in ("resonance", "off"):
            # ILU(0) Schwarz never converges on this indefinite operator (300 iterations);
            # exact subdomain factors reproduce MUMPS (to round-off on one rank, to the
            # Krylov tolerance 1e-8 with two subdomains: measured 4.3e-8)
            assert not by[f"acoustics-{drive}-gmres+asm(ilu0)-{n}"]["converged"]
            lu = by[f"acoustics-{drive}-gmres+asm(lu)-{n}"]
            assert lu["converged"] and lu["difference_to_mumps"] < 1e-6
    from pcaps.benchmarks.solvers3d import table

    lines = table({"cases": out["cases"]})
    assert len(lines) == 2 + len(out["cases"]) and "(failed)" in "".join(lines)


def test_unknown_benchmark():
    with pytest.raises(ValueError, match="unknown benchmark"):
        benchmarks.run("nope", PETSc.COMM_SELF)


def test_traffic_and_bandwidth():
    assert traffic_bytes(2, 9, 3, 10) == 2 * (16 * 9 + 16 * 3) + 160
    bw = copy_bandwidth(nbytes=8e6, repeat=1)
    assert bw["bytes_per_s"] > 0 and bw["array_bytes"] == 8_000_000


def test_shear_shape():
    from pcaps.benchmarks import shear
    from pcaps.reference.bim import simulate_shear

    out = benchmarks.run("shear", quick=True)
    assert out["study"] == "shear"
    assert [(c["interface_cells"], c["dt_kt"]) for c in out["cases"]] == list(shear.QUICK_SIZES)
    # an independent reference: the boundary-integral D, theta at k t = 0.5 in unbounded
    # shear (0.23029, 0.66504).  Measured: D 0.232184 for 16 and 24 curve elements (0.82 %
    # above: the confinement of the W = 16 box and k dt = 0.1), theta 0.66479 (2.5e-4 rad)
    bim = simulate_shear(shear.CAPILLARY, N=64, t_end=0.5)
    for c in out["cases"]:
        assert c["t_end_kt"] == 0.5 and c["steps"] > 0
        assert c["D"] == pytest.approx(bim.D[-1], rel=0.015), c
        assert c["theta_rad"] == pytest.approx(bim.theta[-1], abs=1e-3), c
        assert c["wall_s"] > 0 and c["step_s"] > 0
        # the two errors are what their names say
        finest = out["cases"][-1]["D"]
        assert c["D_error_discretization"] == pytest.approx(abs(c["D"] - finest) / finest,
                                                            rel=1e-12, abs=1e-15)
        assert c["D_error_unbounded"] == pytest.approx(
            abs(c["D"] - c["D_reference_bim"]) / c["D_reference_bim"], rel=1e-12)
    # 16 against 24 curve elements at k t = 0.5: 8.7e-7 relative
    assert 0 < out["cases"][0]["D_error_discretization"] < 1e-5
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
    # the 'fine' run of docs/results/capsule_mesh_convergence.json (15590 cells): a change
    # of the reference run or of its file must show here
    assert ref["cells"] == 15590
    assert ref["D"] == pytest.approx(0.17307741347425293, rel=1e-12)
    assert ref["theta_rad"] == pytest.approx(2.3154530746436484, rel=1e-12)
    assert ref["omega_tt_rad_s"] == pytest.approx(-1.236511001441478, rel=1e-12)
    assert {mesh for _, mesh, _ in pareto.CASES} == set(pareto.MESHES)
