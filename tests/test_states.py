"""The dynamical-state classifier on synthetic signals (section 4.3, figure 12).

Each state is built from its definition in the paper: theta(t), D(t) and one material
point of the membrane; the classifier must name it and measure its period, amplitude and
marker circulation.  Real runs of the states are in ``pcaps verify states``.
"""

import numpy as np
import pytest

from pcaps.observables import dynamical_state


def classify(t, D, theta, chi, *, circular=False, window=0.1, omega=None):
    """Classify a signal whose marker sits at angle ``chi`` from the long axis."""
    t = np.asarray(t, float)
    polar = (chi if circular and np.mean(D) < 0.01 else theta + chi)
    marker = np.c_[2.0 + np.cos(polar), -1.0 + np.sin(polar)]
    centroid = np.tile([2.0, -1.0], (len(t), 1))
    omega = np.zeros_like(t) if omega is None else omega
    return dynamical_state(t, D, theta, centroid, marker, circular=circular, window=window,
                           tolerance=1e-3, omega=omega, omega_floor=1e-3)


T = np.linspace(0.0, 2.0, 2001)


def test_stable_orientation():
    theta = 0.3 + (np.pi / 2 - 0.3) * np.exp(-T / 0.1)
    out = classify(T, 0.05 + 0 * T, theta, 0.7 + 0 * T)
    assert out["state"] == "stable"
    assert out["theta_amplitude_rad"] == 0.0
    assert out["decided_at"] == pytest.approx(2.0)


def test_tank_treading_of_a_circular_rest_shape():
    theta = 0.6 + 0.2 * np.exp(-T / 0.05)
    out = classify(T, 0.05 + 0 * T, theta, -20.0 * T, circular=True, omega=-20 + 0 * T)
    assert out["state"] == "tank-treading"
    assert out["marker_circulation_rate"] == pytest.approx(-20.0, rel=1e-9)
    assert out["period"] == pytest.approx(2 * np.pi / 20, rel=1e-9)


def test_swinging_period_and_amplitude():
    w = 10.0                                  # membrane revolution 2 pi / w
    theta = 0.5 + 0.2 * np.sin(2 * w * T)
    out = classify(T, 0.08 + 0.01 * np.sin(2 * w * T), theta, -w * T, omega=-w + 0 * T)
    assert out["state"] == "swinging"
    assert out["period"] == pytest.approx(np.pi / w, rel=2e-3)
    assert out["theta_amplitude_rad"] == pytest.approx(0.2, rel=1e-3)
    assert out["marker_circulation_rate"] == pytest.approx(-w, rel=1e-2)


def test_tumbling_markers_turn_with_the_body():
    theta = np.pi / 2 - 3.0 * T + 0.05 * np.sin(6.0 * T)
    out = classify(T, 0.1 + 0.02 * np.cos(6.0 * T), theta, 0.4 + 0.01 * np.sin(6.0 * T))
    assert out["state"] == "tumbling"
    assert out["period"] == pytest.approx(2 * np.pi / 3.0, rel=2e-2)
    assert abs(out["marker_circulation_rate"]) < 0.1


def test_rotation_of_a_round_capsule():
    out = classify(T, 1e-4 + 0 * T, np.pi / 2 + 0 * T, -5.0 * T, circular=True,
                   omega=-5.0 + 0 * T)
    assert out["state"] == "rotating"
    assert out["period"] == pytest.approx(2 * np.pi / 5.0, rel=1e-9)


def test_rotation_whose_rate_still_creeps():
    """A rotating circle (phi = pi/2) is decided once D has settled, not its rate."""
    out = classify(T, 1e-4 + 0 * T, np.pi / 2 + 0 * T, -5.0 * T - 0.5 * T**2, circular=True,
                   omega=-5.0 - T)
    assert out["state"] == "rotating"


def test_a_capsule_starting_to_deform_is_not_rotating():
    D = 0.05 * (1 - np.exp(-T / 0.5))
    short = T <= 0.2
    out = classify(T[short], D[short], 2.3 + 0 * T[short], -5.0 * T[short], circular=True,
                   omega=-5.0 + 0 * T[short])
    assert out["state"] == "undecided"


def test_round_capsule_at_rest_is_stable():
    out = classify(T, 1e-4 + 0 * T, np.pi / 2 + 0 * T, 0 * T, circular=True)
    assert out["state"] == "stable"


def test_too_short_to_tell():
    short = T[T <= 0.3]
    theta = 0.5 + 0.2 * np.sin(20.0 * short)
    out = classify(short, 0.08 + 0 * short, theta, -10.0 * short, omega=-10 + 0 * short)
    assert out["state"] == "undecided"
    assert out["decided_at"] is None


def test_theta_jumps_by_pi_are_no_turn():
    """An inclination in (-pi/2, pi/2] jumping at the wrap is the same orientation, not a tumble."""
    theta = 0.3 + (np.pi / 2 - 0.3) * np.exp(-T / 0.1)
    wrapped = np.where(theta > np.pi / 2 - 0.05, theta - np.pi, theta)
    out = classify(T, 0.05 + 0 * T, wrapped, 0.7 + 0 * T)
    assert out["state"] == "stable"


def test_swing_after_a_transient_with_step_noise():
    """A real run's swing (alpha0 = 0.9, phi = 15 pi/64): period and amplitude.

    A transient from pi/2, then a slow swing of 0.026 rad with wiggles of the steps.
    """
    w = 1.2                                           # membrane revolution 5.2 s
    t = np.linspace(0.0, 6.0, 301)
    wiggle = 2e-4 * np.sin(2 * np.pi * t / 0.06)     # step-to-step noise
    theta = (2.316 - (2.316 - np.pi / 2) * np.exp(-t / 0.03)
             + 0.026 * np.sin(2 * w * t) * (1 - np.exp(-t / 0.3)) + wiggle)
    out = classify(t, 0.18 + 0 * t, theta, -w * t, omega=-w + 0 * t)
    assert out["state"] == "swinging"
    assert out["period"] == pytest.approx(np.pi / w, rel=0.05)
    assert out["theta_amplitude_rad"] == pytest.approx(0.026, rel=0.1)
    assert out["marker_circulation_rate"] == pytest.approx(-w, rel=1e-6)


def test_bending_barrier_of_tank_treading():
    """W_b (A1): zero for a circle, 18 pi Eb eps^2 / a0 for a nearly round ellipse.

    Its maximum is at a quarter cycle (and, by the ellipse's point symmetry, at three
    quarters: the two are equal to round-off, so which one ``argmax`` picks depends on
    the BLAS); it grows as the rest shape gets more elongated.
    """
    from pcaps.observables import bending_barrier

    assert bending_barrier(1.0)["barrier"] < 1e-12
    alpha = 0.99
    eps = (1 - alpha) / (1 + alpha)
    near = bending_barrier(alpha)
    assert near["barrier"] == pytest.approx(18 * np.pi * eps**2, rel=0.02)
    out = bending_barrier(0.8, shifts=16)
    energy, shift = np.asarray(out["energy"]), np.asarray(out["shift"])
    assert shift[int(np.argmax(energy))] % 0.5 == pytest.approx(0.25)
    quarter, three_quarters = (energy[np.isclose(shift, s)][0] for s in (0.25, 0.75))
    assert quarter == pytest.approx(three_quarters, rel=1e-9)
    assert quarter == pytest.approx(energy.max(), rel=1e-9)
    barriers = [bending_barrier(a)["barrier"] for a in (0.95, 0.9, 0.8, 0.7)]
    assert np.all(np.diff(barriers) > 0)
