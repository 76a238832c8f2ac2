"""Tests of the boundary-integral reference solver (pcaps.reference.bim).

Serial numpy only: every MPI rank runs the same small problems independently.
"""

import numpy as np
import pytest

from pcaps.reference import bim

CA_VALUES = (0.0125, 0.025, 0.05, 0.1)


def _polar_frames(n):
    s = 2.0 * np.pi * np.arange(n) / n
    er = np.stack([np.cos(s), np.sin(s)], axis=1)
    ephi = np.stack([-np.sin(s), np.cos(s)], axis=1)
    return s, er, ephi


def _ellipse_problem(n):
    s = 2.0 * np.pi * np.arange(n) / n
    x = np.stack([1.5 * np.cos(s), 0.6 * np.sin(s) + 0.1 * np.cos(3.0 * s)], axis=1)
    phi = np.stack([np.exp(np.cos(s)), np.sin(s) * np.cos(2.0 * s)], axis=1)
    return x, phi


# ---------------------------------------------------------------------------------------
# Quadrature
# ---------------------------------------------------------------------------------------


def test_spectral_derivative_and_log_convolution_exact():
    n = 32
    s = 2.0 * np.pi * np.arange(n) / n
    f = np.cos(3.0 * s) + 0.5 * np.sin(7.0 * s)
    df = -3.0 * np.sin(3.0 * s) + 3.5 * np.cos(7.0 * s)
    assert np.abs(bim.spectral_derivative(f) - df).max() < 1e-12
    # ln|2 sin(t/2)| = -sum cos(m t)/m  =>  L cos(m s) = -(pi/m) cos(m s).
    lf = -(np.pi / 3.0) * np.cos(3.0 * s) - 0.5 * (np.pi / 7.0) * np.sin(7.0 * s)
    assert np.abs(bim.log_sine_convolution(f) - lf).max() < 1e-13


@pytest.mark.parametrize("n", [8, 16, 64])
def test_single_layer_circle_modes_match_analytic(n):
    """Mode-2 normal plus mode-3 tangential load on a circle against the exact solution."""
    a, mu = 0.7, 1.3
    s, er, ephi = _polar_frames(n)
    x = a * er
    force = np.cos(2.0 * s)[:, None] * er + 0.5 * np.sin(3.0 * s)[:, None] * ephi
    u = bim.single_layer(x, force * a, mu)  # density per unit parameter = F |x_s|
    ur2, up2 = bim.circle_mode_velocity(2, 1.0, 0.0, a, mu)
    ur3, up3 = bim.circle_mode_velocity(3, 0.0, 0.5, a, mu)
    assert ur2 == pytest.approx(a / (6.0 * mu)) and up2 == pytest.approx(-a / (12.0 * mu))
    exact = ((ur2 * np.cos(2 * s) + ur3 * np.cos(3 * s))[:, None] * er
             + (up2 * np.sin(2 * s) + up3 * np.sin(3 * s))[:, None] * ephi)
    assert np.abs(u - exact).max() < 1e-13 * np.abs(exact).max()


def test_single_layer_converges_spectrally_on_an_ellipse():
    """Self-convergence for a non-circular curve and non-polynomial density: geometric."""
    ref = bim.single_layer(*_ellipse_problem(768), 1.0)
    ns = [12, 16, 24, 32, 48]
    errs = []
    for n in ns:
        u = bim.single_layer(*_ellipse_problem(n), 1.0)
        errs.append(np.abs(u - ref[:: 768 // n]).max() / np.abs(ref).max())
    errs = np.array(errs)
    assert np.all(np.diff(np.log(errs)) < 0.0)
    # Geometric decay, error ~ 10^(-c N): measured 8e-4, 1e-4, 2e-6, 3e-8, 7e-12, i.e.
    # c ~ 0.22 (an algebraic rate N^-p would give a flattening log-linear fit).
    slope = np.polyfit(ns, np.log10(errs), 1)[0]
    assert slope < -0.15, errs
    assert errs[-1] < 1e-10, errs
    # The product quadrature matters: a punctured trapezoidal rule is only ~1/N accurate.
    x, phi = _ellipse_problem(48)
    u_naive = _punctured_trapezoid(x, phi)
    assert np.abs(u_naive - ref[:: 768 // 48]).max() / np.abs(ref).max() > 1e-3


def _punctured_trapezoid(x, phi):
    n = x.shape[0]
    d = x[:, None, :] - x[None, :, :]
    r2 = np.einsum("ijk,ijk->ij", d, d)
    np.fill_diagonal(r2, 1.0)
    g = -0.5 * np.log(r2)[:, :, None] * phi[None] + d * (
        np.einsum("ijk,jk->ij", d, phi) / r2)[:, :, None]
    g[np.arange(n), np.arange(n)] = 0.0
    return g.sum(axis=1) * (2.0 * np.pi / n) / (4.0 * np.pi)


# ---------------------------------------------------------------------------------------
# Statics and sign of the load
# ---------------------------------------------------------------------------------------


def test_pretensioned_circle_at_rest_and_laplace_pressure():
    n, a0, a, Es, mu = 64, 1.0, 1.2, 2.0, 0.7
    x_ref = bim.circle(n, a0)
    x = bim.circle(n, a)
    metric = bim.reference_metric(x_ref)
    tau = Es * (a / a0 - 1.0)
    phi, stretch, tension = bim.membrane_load(x, metric, Es)
    assert np.allclose(stretch, a / a0, atol=1e-14) and np.allclose(tension, tau, atol=1e-13)
    # The membrane pulls the fluid inward: F = d(tau t)/dl = -(tau/a) n.
    _, er, _ = _polar_frames(n)
    assert np.abs(phi / a - (-(tau / a) * er)).max() < 1e-12 * tau
    u = bim.membrane_velocity(x, metric, Es=Es, mu=mu, grad=np.zeros((2, 2)))
    assert np.abs(u).max() < 1e-10 * tau / mu
    # Interior pressure higher by the Laplace jump; the exterior pressure is zero.
    pts = np.array([[0.0, 0.0], [0.3, -0.2], [2.5, 1.0], [-3.0, 0.5]])
    _, p = bim.single_layer_at(pts, x, phi, mu)
    assert p[0] == pytest.approx(tau / a, rel=1e-12)
    assert p[1] == pytest.approx(tau / a, rel=1e-10)
    assert np.abs(p[2:]).max() < 1e-12 * tau / a
    # Marching it keeps it in place.
    res = bim.simulate(x, x_ref, Es=Es, mu=mu, grad=np.zeros((2, 2)), t_end=5.0 * mu * a0 / Es,
                       dt=bim.stable_time_step(Es=Es, mu=mu, a0=a0, N=n), record_every=50)
    assert np.abs(res.x - x).max() < 1e-10 * a
    assert np.abs(res.D).max() < 1e-12


def test_stretched_capsule_relaxes_with_decreasing_energy():
    """Sign check under load: a stretched ellipse relaxes back to its stress-free circle."""
    n, a0, Es, mu = 64, 1.0, 1.0, 1.0
    s = 2.0 * np.pi * np.arange(n) / n
    x_ref = bim.circle(n, a0)
    x0 = np.stack([1.25 * np.cos(s), 0.8 * np.sin(s)], axis=1)
    res = bim.simulate(x0, x_ref, Es=Es, mu=mu, grad=np.zeros((2, 2)), t_end=20.0,
                       dt=bim.stable_time_step(Es=Es, mu=mu, a0=a0, N=n), record_every=5)
    assert res.energy[0] > 0.05
    assert np.all(np.diff(res.energy) <= 1e-14 * res.energy[0])
    # The stretch relaxes quickly (tangential modes, rate ~ Es m / (4 mu a0)), the shape
    # slowly: an area-preserving ellipse is isometric to first order, so its restoring
    # velocity is third order in D (see bim.small_deformation_estimate).
    assert res.energy[-1] < 0.05 * res.energy[0]
    assert np.all(np.diff(res.D) < 0.0) and res.D[-1] < 0.8 * res.D[0]
    assert res.area_drift < 1e-6


# ---------------------------------------------------------------------------------------
# Kinematics
# ---------------------------------------------------------------------------------------


def test_tension_free_capsule_is_a_material_line_in_shear():
    """Es = 0: markers follow the affine shear exactly, D = g/sqrt(g^2+4), g = k t.

    (A tension-free capsule does not rotate rigidly in shear: the strain part of the flow
    deforms it like any material circle; rigid rotation is tested separately below.)
    """
    k, n = 2.0, 32
    res = bim.simulate_shear(np.inf, k=k, N=n, t_end=1.5, dt=0.01, record_every=10)
    g = k * res.t
    assert np.abs(res.D - g / np.sqrt(g ** 2 + 4.0)).max() < 1e-12
    assert np.abs(res.theta[1:] - 0.5 * np.arctan(2.0 / g[1:])).max() < 1e-12
    x0 = bim.circle(n, 1.0)
    exact = x0 + k * 1.5 * np.stack([x0[:, 1], 0.0 * x0[:, 1]], axis=1)
    assert np.abs(res.x - exact).max() < 1e-12
    assert res.area_drift < 1e-13


@pytest.mark.parametrize("Es", [0.0, 1.0])
def test_circle_rotates_rigidly_in_the_rotational_part_of_shear(Es):
    """Far field (k/2)(y, -x) (the vorticity of (k y, 0)): rigid rotation at -k/2."""
    k, n, a0 = 1.0, 32, 1.0
    x_ref = bim.circle(n, a0)
    x0 = bim.circle(n, 1.1)  # pre-tensioned when Es > 0
    grad = np.array([[0.0, 0.5 * k], [-0.5 * k, 0.0]])
    t_end = 4.0
    res = bim.simulate(x0, x_ref, Es=Es, mu=1.0, grad=grad, t_end=t_end, dt=0.01,
                       record_every=20, time_unit=1.0 / k)
    assert np.abs(res.omega_tt + 0.5 * k).max() < 1e-10
    assert res.marker_angle[-1] == pytest.approx(-0.5 * k * t_end, abs=1e-9)
    ang = -0.5 * k * t_end
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    assert np.abs(res.x - x0 @ rot.T).max() < 1e-9
    assert np.abs(res.D).max() < 1e-12


def test_initial_tank_treading_rate_is_half_the_vorticity():
    res = bim.simulate_shear(0.1, N=32, t_end=0.2, record_every=1)
    assert res.omega_tt[0] == pytest.approx(-0.5, abs=1e-12)


# ---------------------------------------------------------------------------------------
# Dynamics: stability, conservation, convergence
# ---------------------------------------------------------------------------------------


def test_time_step_estimate_is_the_stability_limit():
    kw = {"N": 64, "t_end": 3.0, "record_every": 50}
    ok = bim.simulate_shear(0.1, safety=0.9, **kw)
    assert np.isfinite(ok.D).all() and ok.max_abs_stretch[-1] < 0.5
    with pytest.raises(FloatingPointError), np.errstate(all="ignore"):
        bim.simulate_shear(0.1, safety=1.5, **kw)


def test_area_conserved_and_transient_converges_in_n():
    """Ca = 0.1 to k t = 3: area drift < 1e-6; D(t) self-converges geometrically in N."""
    dt = bim.stable_time_step(Es=10.0, mu=1.0, a0=1.0, N=96, k=1.0)
    runs = {n: bim.simulate_shear(0.1, N=n, t_end=3.0, dt=dt, record_every=10 ** 6)
            for n in (24, 32, 48, 96)}
    for n in (48, 96):
        assert runs[n].area_drift < 1e-6
    d_ref = runs[96].D[-1]
    errs = [abs(runs[n].D[-1] - d_ref) for n in (24, 32, 48)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 1e-6 and errs[0] / errs[2] > 30.0, errs
    # The optional de-aliasing filter is not needed and costs a little accuracy
    # (measured at N = 64: error 6.6e-7 with p = 36 against 6.5e-8 without).
    filtered = bim.simulate_shear(0.1, N=64, t_end=3.0, dt=dt, record_every=10 ** 6,
                                  filter_order=36)
    assert abs(filtered.D[-1] - d_ref) < 2e-6


def test_trends_with_ca_at_low_resolution():
    """D grows and theta falls with Ca (N = 48, k t = 8); compare with small-Ca theory."""
    out = [bim.simulate_shear(ca, N=48, t_end=8.0, record_every=25) for ca in CA_VALUES]
    d = np.array([r.steady_D for r in out])
    th = np.array([r.steady_theta for r in out])
    assert np.all(np.diff(d) > 0.0) and np.all(np.diff(th) < 0.0)
    assert np.all(th < 0.25 * np.pi) and np.all(th > 0.0)
    # Not D ~ Ca: the local exponent d ln D / d ln Ca is close to 1/3 (measured 0.31,
    # 0.30, 0.29), and the weakly nonlinear D = (4 Ca / 3)^(1/3) is approached from below
    # with a relative deficit ~ 0.43 D^2 (measured 0.973 ... 0.912 of it).
    est = np.array([bim.small_deformation_estimate(ca)[0] for ca in CA_VALUES])
    ratio = d / est
    assert np.all(ratio < 1.0) and np.all(np.diff(ratio) < 0.0), ratio
    assert np.all(np.abs(1.0 - ratio) < 0.6 * d ** 2), ratio
    exponents = np.diff(np.log(d)) / np.diff(np.log(CA_VALUES))
    assert np.all(np.abs(exponents - 1.0 / 3.0) < 0.06), exponents
    for r in out:
        assert r.area_drift < 1e-6
        assert r.steady_omega_tt < 0.0


def test_uniform_tension_restoring_velocity_of_mode_2():
    """Normal velocity of a uniformly tensioned r = a(1 + eps cos 2 phi): -tau eps / (2 mu).

    The mode-2 part of the load alone gives -tau eps / (3 mu) (circle_mode_velocity); the
    rest comes from the uniform part of the load acting on the perturbed geometry. This
    coefficient sets the small-Ca law in bim.small_deformation_estimate.
    """
    n, eps, tau, mu = 64, 1e-4, 1.0, 1.0
    s = 2.0 * np.pi * np.arange(n) / n
    r = 1.0 + eps * np.cos(2.0 * s)
    x = np.stack([r * np.cos(s), r * np.sin(s)], axis=1)
    xs = bim.spectral_derivative(x)
    phi = tau * bim.spectral_derivative(xs / np.linalg.norm(xs, axis=1)[:, None])
    u = bim.single_layer(x, phi, mu)
    ur = u[:, 0] * np.cos(s) + u[:, 1] * np.sin(s)
    coef = 2.0 * np.mean(ur * np.cos(2.0 * s)) / eps
    assert coef == pytest.approx(-0.5 * tau / mu, rel=1e-3)
    f_r, f_phi = -3.0 * tau * eps, -2.0 * tau * eps  # mode-2 part of -tau kappa n
    assert bim.circle_mode_velocity(2, f_r, f_phi, 1.0, mu)[0] == pytest.approx(
        -tau * eps / (3.0 * mu))


def test_small_ca_limit_matches_weakly_nonlinear_theory():
    """Ca = 3e-3: D within 1.5 % of (4 Ca/3)^(1/3), theta within 0.01 rad of pi/4 - D."""
    res = bim.simulate_shear(3e-3, N=32, t_end=8.0, stop_when_steady=True, record_every=20)
    d0, th0 = bim.small_deformation_estimate(3e-3)
    assert res.steady_reached
    assert res.steady_D == pytest.approx(d0, rel=0.015)
    assert abs(res.steady_theta - th0) < 0.01
    assert res.steady_omega_tt == pytest.approx(-0.5, rel=0.06)


# ---------------------------------------------------------------------------------------
# Long studies (pytest -m slow)
# ---------------------------------------------------------------------------------------


@pytest.mark.slow
def test_steady_state_ca_005_converges_in_n_and_dt():
    """Measured: all of N = 64..256 and dt/dt0 = 1, 1/2, 1/4 agree to < 1e-8 in D, theta."""
    runs = {}
    for n, safety in ((64, 0.6), (96, 0.6), (128, 0.6), (128, 0.3), (192, 0.6)):
        runs[n, safety] = bim.simulate_shear(0.05, N=n, t_end=20.0, safety=safety)
    ref = runs[192, 0.6]
    assert ref.steady_reached and ref.area_drift < 1e-6
    for key, res in runs.items():
        assert res.steady_reached, key
        assert abs(res.steady_D - ref.steady_D) < 1e-7, key
        assert abs(res.steady_theta - ref.steady_theta) < 1e-7, key
        assert abs(res.steady_omega_tt - ref.steady_omega_tt) < 1e-7, key


@pytest.mark.slow
def test_steady_table_at_n128():
    """The reference table (N = 128, default dt, k t = 20)."""
    table = {0.0125: (0.248650, 0.552722), 0.025: (0.309067, 0.503724),
             0.05: (0.381598, 0.448174), 0.1: (0.465771, 0.386458)}
    out = [bim.simulate_shear(ca, N=128, t_end=20.0) for ca in CA_VALUES]
    d = np.array([r.steady_D for r in out])
    th = np.array([r.steady_theta for r in out])
    assert all(r.steady_reached for r in out)
    assert np.all(np.diff(d) > 0.0) and np.all(np.diff(th) < 0.0)
    for ca, r in zip(CA_VALUES, out, strict=True):
        assert r.steady_D == pytest.approx(table[ca][0], abs=2e-6)
        assert r.steady_theta == pytest.approx(table[ca][1], abs=2e-6)
        assert r.area_drift < 1e-6


@pytest.mark.slow
def test_material_marker_period_matches_tank_treading_rate():
    """Steady tank-treading: the revolution time of marker 0 equals 2 pi / |omega_tt|."""
    res = bim.simulate_shear(0.1, N=64, t_end=60.0)
    assert res.steady_reached
    ang = res.marker_angle
    start = np.searchsorted(res.t, 15.0)
    # Time for marker 0 to turn by -2 pi once the shape is steady (linear interpolation).
    target = ang[start] - 2.0 * np.pi
    j = start + np.argmax(ang[start:] <= target)
    frac = (ang[j - 1] - target) / (ang[j - 1] - ang[j])
    period = res.t[j - 1] + frac * (res.t[j] - res.t[j - 1]) - res.t[start]
    assert period == pytest.approx(2.0 * np.pi / abs(res.steady_omega_tt), rel=1e-3)


def test_ellipse_markers_equal_arc_length_and_area():
    """Markers of the elliptical rest shape: equal spacing, area pi a0^2, orientation."""
    x = bim.ellipse(128, 1.0, 0.8, np.pi / 4)
    metric = bim.reference_metric(x)
    assert np.ptp(metric) < 1e-10 * metric.mean()
    shape = bim.shape_of(x)
    assert abs(shape.area - np.pi) < 1e-10
    assert abs(shape.theta - np.pi / 4) < 1e-10
    a1, a2 = 1 / np.sqrt(0.8), np.sqrt(0.8)
    assert abs(shape.D - (a1 - a2) / (a1 + a2)) < 1e-10
