"""The FE-core verification study: rates asserted, and 2 ranks equal to 1 rank.

The serial test runs the full study (3 meshes per case) and asserts every rate.  The MPI
test runs it on ``COMM_WORLD`` and again on ``COMM_SELF`` (each rank alone: the serial
result) and checks that every error agrees to 1e-10 relative to the solution's norm.
"""

import numpy as np
import pytest
from petsc4py import PETSc

from pcaps.verify import fem


@pytest.fixture(scope="module")
def world_cases():
    return fem.run(comm=PETSc.COMM_WORLD)


def _by_name(cases):
    return {c["name"]: c for c in cases}


def test_every_case_passes(world_cases):
    failed = [c["name"] for c in world_cases if not c["passed"]]
    assert not failed, failed


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("kind", ["poisson", "elasticity", "curve"])
def test_optimal_rates(world_cases, kind, k):
    cases = _by_name(world_cases)
    assert cases[f"{kind}_P{k}_L2"]["rate"] >= k + 1 - 0.2
    assert cases[f"{kind}_P{k}_H1"]["rate"] >= k - 0.2


def test_stokes_rates(world_cases):
    cases = _by_name(world_cases)
    assert cases["stokes_P3P2_velocity_L2"]["rate"] >= 3.8
    assert cases["stokes_P3P2_pressure_L2"]["rate"] >= 2.8
    assert cases["stokes_P2P1_velocity_L2"]["rate"] >= 2.8
    assert cases["stokes_P2P1_pressure_L2"]["rate"] >= 1.8
    # a pressure discontinuous across the interface carries a jump without loss
    assert cases["stokes_P3P2disc_jump_velocity_L2"]["rate"] >= 3.8
    assert cases["stokes_P3P2disc_jump_pressure_L2"]["rate"] >= 2.8
    # finest error measured 2.43e-6, the same as the continuous pressure's 2.47e-6
    assert cases["stokes_P3P2disc_jump_pressure_L2"]["errors"][-1] < 1e-5


def test_geometry_rates(world_cases):
    cases = _by_name(world_cases)
    for curve in ("circle", "ellipse"):
        assert cases[f"geometry_{curve}_P3_area"]["rate"] >= 4.0
        assert cases[f"geometry_{curve}_P3_perimeter"]["rate"] >= 4.0
        # finest relative area error measured 2.9e-8 (circle), 3.9e-8 (ellipse)
        assert cases[f"geometry_{curve}_P3_area"]["errors"][-1] < 1e-7


#: polynomials of the element's degree, reproduced to round-off: the bound per case is a
#: few times what is measured (serial and 2 ranks: Poisson P1-P3 1e-15, 4e-15, 3e-14;
#: Stokes P3/P2 1.1e-12, relative to the solution's norm)
EXACTNESS = {"exactness_poisson_P1": 1e-13, "exactness_poisson_P2": 1e-13,
             "exactness_poisson_P3": 3e-13, "exactness_stokes_P3P2": 1e-11}


def test_exactness(world_cases):
    ran = {c["name"]: c for c in world_cases if c["name"].startswith("exactness")}
    assert sorted(ran) == sorted(EXACTNESS)           # every case ran, none vacuously
    for name, bound in EXACTNESS.items():
        assert ran[name]["value"] < bound, ran[name]


@pytest.mark.mpi
def test_parallel_matches_serial(world_cases):
    if PETSc.COMM_WORLD.getSize() == 1:
        pytest.skip("needs more than one rank")
    serial = _by_name(fem.run(comm=PETSc.COMM_SELF))
    for c in world_cases:
        s = serial[c["name"]]
        if "rate" in c:
            diff = np.abs(np.subtract(c["errors"], s["errors"])) / np.asarray(s["scale"])
            assert diff.max() < 1e-10, (c["name"], diff)
            np.testing.assert_allclose(c["h"], s["h"], rtol=1e-14)
        else:
            assert abs(c["value"] - s["value"]) < 1e-10, c["name"]
