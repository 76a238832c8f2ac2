"""The empty cube's first-order field against the exact viscous standing waves (3-D).

Quick sizes here (three meshes); ``pcaps verify cavity3d`` adds the fourth mesh and the
resonant drive (docs/results/cavity3d_verify.json).
"""

import numpy as np
import pytest
from petsc4py import PETSc

from pcaps.physics.acoustics3d import Wall
from pcaps.verify import cavity3d


@pytest.fixture(scope="module")
def world_cases():
    return {c["name"]: c for c in cavity3d.run(comm=PETSc.COMM_WORLD, quick=True)}


def test_rates(world_cases):
    xi = world_cases["cavity3d_off_resonance_xi_L2"]
    p = world_cases["cavity3d_off_resonance_p1_L2"]
    assert p["rate"] >= 1.8                            # measured 2.07 (quick), 2.10 (full)
    assert xi["rate"] >= 2.2                           # measured 2.6 (quick), 2.53 (full)
    # finest quick mesh (4 cubes a side, 14 640 unknowns): measured 6.3e-3 and 1.55e-2
    assert xi["errors"][-1] < 1e-2 and p["errors"][-1] < 2.5e-2
    # the spurious solenoidal part: xi_z (zero exactly) is of the size of the whole error
    assert xi["xi_z_norm"][-1] < xi["errors"][-1]


def test_exact_field_solves_the_1d_wave_equation():
    f = cavity3d.resonance_Hz() * 0.8
    xi, p = cavity3d.exact_field(f)
    k = cavity3d.WATER.damped_wavenumber(2 * np.pi * f) * 1e-6
    x = np.array([[0.0, 0.0, 5.0], [100.0, 100.0, 50.0], [31.0, 62.0, 7.0]])
    np.testing.assert_allclose(xi(x)[0, :2], [1.0, np.exp(1j * cavity3d.PHASE)], atol=1e-12)
    np.testing.assert_allclose(xi(x)[1, :2], [1.0, np.exp(1j * cavity3d.PHASE)], atol=1e-12)
    h = 1e-2
    e = np.array([h, 0.0, 0.0])
    second = (xi(x + e)[:, 0] - 2 * xi(x)[:, 0] + xi(x - e)[:, 0]) / h**2
    np.testing.assert_allclose(second, -k**2 * xi(x)[:, 0], rtol=1e-5)
    div = (xi(x + e)[:, 0] - xi(x - e)[:, 0]) / (2 * h)
    np.testing.assert_allclose(p(x) - (-div), np.exp(1j * cavity3d.PHASE)
                               * k * np.sin(k * (x[:, 1] - 50)) / np.cos(k * 50), rtol=1e-6)


def test_walls_reject_bad_input():
    with pytest.raises(ValueError, match="axis"):
        Wall(3, 1.0)
    with pytest.raises(ValueError, match="kind"):
        Wall(0, 1.0, "sticky")


@pytest.mark.mpi
def test_parallel_matches_serial(world_cases):
    if PETSc.COMM_WORLD.getSize() == 1:
        pytest.skip("needs more than one rank")
    serial = {c["name"]: c for c in cavity3d.run(comm=PETSc.COMM_SELF, quick=True)}
    for name, c in world_cases.items():
        np.testing.assert_allclose(c["errors"], serial[name]["errors"], rtol=1e-8,
                                   atol=1e-13)
