"""First-order viscous acoustics (issue 3): rates, Stokes layer, resonance, symmetries.

The serial tests use ``PETSc.COMM_SELF``; the ``mpi`` test compares ``COMM_WORLD``
against ``COMM_SELF``.  The cavity tests use the default wall layer (first cell
``delta/2``) with 8 um bulk cells, one factorization for several right-hand sides.
"""

import numpy as np
import pytest
from petsc4py import PETSc

from pcaps.verify import acoustics as va

L = 100e-6


# first in the module: its factors are freed before the module's cavity is factored
# (the peak memory of the suite is that of one such problem, not two)
def test_rigid_capsule_no_slip():
    pb = va.cavity_problem(PETSc.COMM_SELF, "rigid", wall_cells=2, bulk_size_m=8e-6)
    pb.set_phase(0.0)
    pb.solve()
    a0 = 3.1e-6
    theta = np.linspace(0, 2 * np.pi, 9)[:-1]
    ring = np.stack([L / 2 + a0 * np.cos(theta), L / 2 + a0 * np.sin(theta)], axis=1)
    xi, p1 = pb.point_values(ring)
    xi_far, p_far = pb.point_values([[L / 2, L / 2 + 4 * a0]])
    # zero displacement on the body, finite pressure on its surface, zero inside
    assert np.max(np.abs(xi)) < 1e-6 * np.max(np.abs(xi_far))
    assert np.min(np.abs(p1)) > 0.0
    _, p_in = pb.point_values([[L / 2 + 0.5 * a0, L / 2]])
    assert abs(p_in[0]) < 1e-12 * abs(p_far[0]) + 1e-300
    assert pb.mean_energy_density() > 0
    pb.destroy()


@pytest.mark.mpi
def test_ranks_agree():
    # before the module's cavity exists: every rank also holds the whole serial cavity
    case = va.ranks_case(PETSc.COMM_WORLD, capsule="elastic", wall_cells=2, bulk_size_m=8e-6)
    assert case["passed"], case


@pytest.fixture(scope="module")
def cavity():
    """Return the empty default cavity, coarse bulk (one factorization)."""
    pb = va.cavity_problem(PETSc.COMM_SELF, "none", wall_cells=4, bulk_size_m=8e-6)
    yield pb
    pb.destroy()


def test_one_d_rates():
    cases = va.one_d_cases(PETSc.COMM_SELF, sizes=(4, 8, 16))
    xi, p1 = cases
    assert xi["rate"] >= 3.8, xi
    assert p1["rate"] >= 2.8, p1
    # the grad-div term is what makes xi converge: the plain mixed form is far worse
    assert xi["plain_mixed_error_finest"] > 100 * xi["errors"][-1]


def test_wall_conditions_and_corners(cavity):
    cavity.set_phase(0.7)
    cavity.solve()
    xi, _ = cavity.point_values([[0.0, 30e-6], [L, 70e-6], [40e-6, 0.0], [60e-6, L],
                                 [0.0, 0.0]])
    u0 = cavity.amplitude
    e = np.exp(0.7j)
    np.testing.assert_allclose(xi[0] / u0, [1, 0], atol=1e-9)
    np.testing.assert_allclose(xi[1] / u0, [1, 0], atol=1e-9)
    np.testing.assert_allclose(xi[2] / u0, [0, e], atol=1e-9)
    np.testing.assert_allclose(xi[3] / u0, [0, e], atol=1e-9)
    np.testing.assert_allclose(xi[4] / u0, [1, e], atol=1e-9)   # corner: both normals


def test_stokes_layer(cavity):
    case = va.stokes_layer_case(cavity)
    assert case["passed"], case["value"]


def test_resonance_amplitude_near_estimate(cavity):
    cavity.set_phase(0.0)
    cavity.solve()
    obs = va.cavity_observables(cavity)
    fl = cavity.outer
    w = cavity.omega
    delta = fl.stokes_layer(w)
    inv_q = w * (fl.bulk_viscosity + 4 / 3 * fl.viscosity) / fl.bulk_modulus + delta / L
    peak = 4 / (np.pi * inv_q) * fl.density * fl.sound_speed * w * cavity.amplitude
    # at f = c/(2L) the resonance is detuned by about one half-width (shift f delta/(2L)):
    # |p| ~ peak / sqrt(1 + (shift / half-width)^2)
    detune = (delta / (2 * L)) / (inv_q / 2)
    expected = peak / np.sqrt(1 + detune**2)
    assert abs(obs["p1_wall_mid_left_Pa"] / expected - 1) < 0.03, obs


def test_nodal_line_and_rotation(cavity):
    cases = {c["name"]: c for c in va.pattern_cases(cavity, label="none")}
    for c in cases.values():
        assert c["passed"], c


def test_reuse_lagged_factorization(cavity):
    cavity.set_phase(0.0)
    cavity.solve()
    ref = cavity.solution.copy()
    w = cavity.omega
    cavity.set_frequency(w * (1 + 1e-5))
    cavity.set_frequency(w)          # same matrix again, but refilled: "changed"
    cavity.solve(reuse_factorization=True)
    assert cavity.ksp_iterations <= 3
    diff = cavity.solution.copy()
    diff.axpy(-1.0, ref)
    assert diff.norm() <= 1e-9 * ref.norm()


@pytest.mark.slow
def test_resonance_wall_layer_convergence():
    cases, _ = va.resonance_cases(PETSc.COMM_SELF, wall_cells=(2, 4, 8))
    for c in cases:
        assert c["passed"], c


@pytest.mark.slow
def test_sweep_quality_factor():
    pb = va.cavity_problem(PETSc.COMM_SELF, "none", wall_cells=4, bulk_size_m=8e-6)
    for c in va.sweep_cases(pb, offsets=(-2, -1, 0, 1, 2)):
        assert c["passed"], c

