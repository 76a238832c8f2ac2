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
    """The held rigid cylinder: the first-order velocity vanishes on its surface.

    The velocity is ``i omega xi``; its scale is the tangential velocity just outside the
    Stokes layer (``r = a + 3 delta``).  Measured (8 points on the circle, phase 0):
    ``max |xi(a)| = 3.3e-16 m`` against ``max |xi_t(a + 3 delta)| = 2.2e-9 m`` (1.5e-7,
    the P3 geometry's distance from the exact circle), ``max |xi_n(a)| = 2e-19 m``; a
    quarter of a layer out the tangential velocity is back to 0.33 of it (flat-layer
    ``|1 - exp(-(1 + i)/4)| = 0.31``).  The pressure is continuous onto the surface
    (``max |p1|`` 16912 Pa on it, 16909 Pa at ``a + delta/4``) and zero inside the body.
    """
    pb = va.cavity_problem(PETSc.COMM_SELF, "rigid", wall_cells=2, bulk_size_m=8e-6)
    pb.set_phase(0.0)
    pb.solve()
    a0 = 3.1e-6
    delta = pb.outer.stokes_layer(pb.omega)
    theta = np.linspace(0, 2 * np.pi, 9)[:-1]
    normal = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    tangent = np.stack([-np.sin(theta), np.cos(theta)], axis=1)

    def ring(r):
        xi, p1 = pb.point_values(np.asarray([L / 2, L / 2]) + r * normal)
        return np.sum(xi * tangent, axis=1), np.sum(xi * normal, axis=1), p1

    xt0, xn0, p0 = ring(a0)
    xt_quarter, _, p_quarter = ring(a0 + 0.25 * delta)
    xt_edge, _, _ = ring(a0 + 3 * delta)
    scale = np.max(np.abs(xt_edge))
    assert scale > 1e-10                                 # measured 2.2e-9 m (u0 = 1e-11 m)
    # no slip: tangential and normal velocity zero on the body, relative to the scale
    assert np.max(np.abs(xt0)) < 1e-6 * scale            # measured 1.5e-7
    assert np.max(np.abs(xn0)) < 1e-9 * scale            # measured 1e-10
    # ... and a Stokes layer, not a jump: a quarter delta out, 0.33 of the scale
    assert np.max(np.abs(xt_quarter)) / scale == pytest.approx(0.33, abs=0.03)
    # the pressure is continuous onto the surface (measured 1.8e-4) and zero inside
    assert np.max(np.abs(p0)) == pytest.approx(np.max(np.abs(p_quarter)), rel=1e-3)
    _, p_far = pb.point_values([[L / 2, L / 2 + 4 * a0]])
    _, p_in = pb.point_values([[L / 2 + 0.5 * a0, L / 2]])
    assert abs(p_in[0]) < 1e-12 * abs(p_far[0]) + 1e-300
    # the cavity's mean acoustic energy density with the body (J/m^3), stored value
    assert pb.mean_energy_density() == pytest.approx(0.7890584517313618, rel=1e-6)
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
    # (measured rates 3.89 and 3.20; the plain form's finest error 4057 times larger)
    assert xi["plain_mixed_error_finest"] > 1000 * xi["errors"][-1]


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
    # max deviation from exp(-(1 + i) y / delta) over 6 delta: measured 5.1e-4 (the case
    # itself accepts 1e-2)
    assert case["value"] < 2e-3, case["value"]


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
    # measured -0.31 % (|p1| = 316444 Pa at the left wall's middle)
    assert abs(obs["p1_wall_mid_left_Pa"] / expected - 1) < 0.01, obs


def test_nodal_line_and_rotation(cavity):
    cases = {c["name"]: c for c in va.pattern_cases(cavity, label="none")}
    assert sorted(cases) == ["acoustics_phi0_nodal_line_none", "acoustics_phi90_center_none",
                             "acoustics_phi90_rotation_none"]
    for c in cases.values():
        assert c["passed"], c
    # measured 5.1e-5 (nodal line y = -x at phi = 0), 6.2e-6 (|p1| at the centre at
    # phi = pi/2), winding number 1 to 4e-16 (the cases accept 2e-3, 2e-3, 1e-2)
    assert cases["acoustics_phi0_nodal_line_none"]["value"] < 3e-4
    assert cases["acoustics_phi90_center_none"]["value"] < 5e-5
    assert cases["acoustics_phi90_rotation_none"]["value"] == pytest.approx(1.0, abs=1e-9)


def test_reuse_lagged_factorization(cavity):
    cavity.set_phase(0.0)
    cavity.solve()
    ref = cavity.solution.copy()
    w = cavity.omega
    cavity.set_frequency(w * (1 + 1e-5))
    cavity.set_frequency(w)          # same matrix again, but refilled: "changed"
    cavity.solve(reuse_factorization=True)
    assert cavity.ksp_iterations <= 2                    # measured 1
    diff = cavity.solution.copy()
    diff.axpy(-1.0, ref)
    assert diff.norm() <= 1e-11 * ref.norm()             # measured 2.5e-12


def test_real_form_blocks_are_named_by_field():
    """The twelve blocks of the real form, keyed (test, trial) as the pattern is.

    A complex coefficient ``z`` on a form ``F`` is ``[[Re z F, -Im z F], [Im z F,
    Re z F]]`` on ``(re, im)``: the viscous term ``i nu K`` and the pressure term
    ``(beta - g) G``, ``beta = 1 + i b``, checked block by block on random cells.
    """
    from pcaps.physics.acoustics_operator import BLOCKS, real_form

    rng = np.random.default_rng(3)
    unit = {k: rng.standard_normal((5, 4)) for k in ("M", "K", "G", "D", "Mp", "V")}
    co = {k: rng.uniform(0.5, 2.0, 5) for k in ("m", "nu", "b", "s")}
    on, g = np.ones((5, 1)), 0.7
    form = real_form(unit, co, on, g)
    assert tuple(form) == BLOCKS and len(set(BLOCKS)) == 12
    nu, b = co["nu"][:, None], co["b"][:, None]
    np.testing.assert_array_equal(form[("xi_re", "xi_im")], -nu * unit["K"])
    np.testing.assert_array_equal(form[("xi_im", "xi_re")], nu * unit["K"])
    np.testing.assert_array_equal(form[("xi_re", "p_re")], form[("xi_im", "p_im")])
    np.testing.assert_array_equal(form[("xi_re", "p_re")], (1 - g) * unit["G"])
    np.testing.assert_array_equal(form[("xi_re", "p_im")], -form[("xi_im", "p_re")])
    np.testing.assert_array_equal(form[("xi_im", "p_re")], b * unit["G"])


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

