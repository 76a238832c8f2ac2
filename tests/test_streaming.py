"""Second-order time-averaged flow (issue 4): GLM forcing, jumps, solver, ranks.

Serial tests run on ``COMM_SELF`` (the suite also runs under ``mpirun -n 2``); the MPI
test compares ``COMM_WORLD`` against ``COMM_SELF``.
"""

import numpy as np
import pytest
from petsc4py import PETSc

from pcaps.physics.stress import acoustic_stress
from pcaps.verify import streaming as vs

SELF = PETSc.COMM_SELF


def _by_name(cases):
    return {c["name"]: c for c in cases}


def test_acoustic_stress_plane_wave_limits():
    """Inviscid 1-D wave: S^a = diag(0, K <xi'^2>) (Lagrangian radiation stress)."""
    g = np.zeros((4, 2, 2), complex)
    g[:, 0, 0] = np.array([0.3, 1.0 + 2j, -0.5j, 2.0])
    kb = 7.0
    p1 = -kb * g[:, 0, 0]
    s = acoustic_stress(g, p1, omega=2.0, mu=0.0, mu_b=0.0, bulk_modulus=kb)
    np.testing.assert_allclose(s[:, 0, 0], 0.0, atol=1e-14)
    np.testing.assert_allclose(s[:, 0, 1], 0.0, atol=1e-14)
    np.testing.assert_allclose(s[:, 1, 1], 0.5 * kb * np.abs(g[:, 0, 0]) ** 2, rtol=1e-14)
    # in-phase (real) fields carry no viscous mean stress
    gr = np.array([[[0.2, -0.4], [0.7, 0.1]]])
    s_visc = acoustic_stress(gr, np.zeros(1), 1.5, 2.0, 3.0, 1e300)
    s_ref = 0.5 * np.einsum("ik,kj->ij", 1j * 1.5 * 2.0 * (gr[0] + gr[0].T), -gr[0].T).real
    np.testing.assert_allclose(s_visc[0], s_ref, atol=1e-14)


@pytest.fixture(scope="module")
def mms_cases():
    return _by_name(vs.mms_cases(SELF, sizes=vs.QUICK_SIZES[1:] + (0.035,)))


def test_manufactured_rates(mms_cases):
    assert mms_cases["streaming_mms_stress_transcription"]["value"] < 1e-12
    assert mms_cases["streaming_mms_velocity_L2"]["rate"] >= 3.8
    assert mms_cases["streaming_mms_pressure_L2"]["rate"] >= 2.8
    assert mms_cases["streaming_mms_traction_jump_L2"]["rate"] >= 2.8
    assert mms_cases["streaming_mms_moment"]["rel_error"] < 1e-4


@pytest.mark.parametrize("name", ["streaming_schur_iterations",
                                  "streaming_schur_krylov_iterations"])
def test_schur_iterations(mms_cases, name):
    """Outer FGMRES counts within +-20 % over 3 refinements; same solution as LU."""
    c = mms_cases[name]
    assert c["passed"], c
    assert max(c["lu_difference"]) < 1e-7
    its = np.asarray(c["iterations"])
    assert np.all(np.abs(its - its.mean()) <= 0.2 * its.mean()), its
    if name == "streaming_schur_krylov_iterations":
        # an inner Krylov solve per outer iteration, converged in a few AMG-CG steps
        assert all(i > 0 for i in c["inner_iterations"]), c
        assert max(c["inner_per_outer"]) < 30, c


def test_one_d_standing_wave_has_no_lagrangian_flow():
    cases = _by_name(vs.one_d_cases(SELF, cells=(8, 16)))
    assert cases["streaming_1d_velocity"]["value"] < 1e-8
    assert cases["streaming_1d_pressure"]["value"] < 1e-8


def test_uniform_normal_load_gives_exact_jump():
    cases = _by_name(vs.laplace_cases(SELF))
    assert cases["streaming_laplace_jump"]["value"] < 1e-10
    assert cases["streaming_spurious_velocity"]["value"] < 1e-8


@pytest.mark.slow
def test_full_study_passes():
    failed = [c["name"] for c in vs.run(comm=SELF) if not c["passed"]]
    assert not failed, failed


@pytest.mark.mpi
def test_parallel_matches_serial():
    if PETSc.COMM_WORLD.getSize() == 1:
        pytest.skip("needs more than one rank")
    sizes = (0.2, 0.1)
    world = _by_name(vs.mms_cases(PETSc.COMM_WORLD, sizes=sizes))
    serial = _by_name(vs.mms_cases(SELF, sizes=sizes))
    for name in ("streaming_mms_velocity_L2", "streaming_mms_pressure_L2",
                 "streaming_mms_traction_jump_L2"):
        diff = np.abs(np.subtract(world[name]["errors"], serial[name]["errors"]))
        assert (diff / np.asarray(serial[name]["scale"])).max() < 1e-10, name
    m_w, m_s = world["streaming_mms_moment"]["value"], serial["streaming_mms_moment"]["value"]
    assert abs(m_w - m_s) < 1e-10 * abs(m_s)
    lw = _by_name(vs.laplace_cases(PETSc.COMM_WORLD))
    assert lw["streaming_laplace_jump"]["value"] < 1e-10
