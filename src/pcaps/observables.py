"""Shape and energy observables of a capsule on the (curved) mesh.

* :func:`shape` -- area, centroid and the second moments of the region enclosed by the
  P_k interface, integrated over the ``INNER`` cells with the isoparametric geometry
  (exact for the discrete curve); the Taylor deformation ``D = (L - B)/(L + B)`` and the
  inclination ``theta`` in (-pi/2, pi/2] of the equivalent ellipse (same moments:
  ``L/B = sqrt(l1/l2)`` for the eigenvalues ``l1 >= l2`` of the central moment tensor),
  as in :mod:`pcaps.reference.bim`.
* :func:`perimeter` and :func:`elastic_energy` ``int W(J_c) dS`` of the tension law
  (``dS = dl / J_c``) from a curve integrator.
"""

from __future__ import annotations

import numpy as np

from pcaps.fem import assemble as fa
from pcaps.mesh import labels


def shape(mesh, integrator: fa.CellIntegrator | None = None) -> dict:
    """Area, centroid, D and theta of the region inside the interface (collective)."""
    ci = integrator or fa.CellIntegrator(mesh.geometry_layout, 2 * mesh.order + 2)
    xq, wdet, _ = ci.geometry()
    inner = (mesh.cell_region == labels.INNER)[:, None]
    comm = mesh.comm.tompi4py()

    def integral(f):
        return comm.allreduce(float(np.sum(np.where(inner, wdet * f, 0.0))))

    x, y = xq[..., 0], xq[..., 1]
    area = integral(np.ones_like(x))
    cx, cy = integral(x) / area, integral(y) / area
    dx, dy = x - cx, y - cy
    ixx, iyy, ixy = integral(dx * dx), integral(dy * dy), integral(dx * dy)
    lam, vec = np.linalg.eigh(np.array([[ixx, ixy], [ixy, iyy]]))
    l2, l1 = lam
    ratio = np.sqrt(l1 / l2)
    d = (ratio - 1.0) / (ratio + 1.0)
    major = vec[:, 1]
    theta = float(np.arctan2(major[1], major[0]))
    if theta <= -np.pi / 2:
        theta += np.pi
    elif theta > np.pi / 2:
        theta -= np.pi
    return {"area": area, "centroid": (cx, cy), "D": float(d), "theta": theta,
            "moments": (ixx, iyy, ixy)}


def perimeter(curve_integrator: fa.CurveIntegrator) -> float:
    """Length of the interface (collective)."""
    ne = int(curve_integrator.owned.sum())
    return curve_integrator.integrate(np.ones((ne, curve_integrator.nq)))


def elastic_energy(curve_integrator: fa.CurveIntegrator, stretch_q: np.ndarray,
                   shear_modulus: float, law: str = "hooke") -> float:
    """Elastic energy ``int_C W(J_c) dS``, ``dS = dl / J_c`` (collective).

    ``W`` is the strain energy of the tension law
    (:func:`pcaps.physics.membrane.strain_energy`; Hooke: ``Es (J_c - 1)^2 / 2``).
    """
    from pcaps.physics.membrane import strain_energy

    j = np.asarray(stretch_q)
    return curve_integrator.integrate(strain_energy(law, j, shear_modulus) / j)


def energy_balance(t: np.ndarray, energy: np.ndarray, power: float,
                   dissipation: float) -> float:
    """Relative residual ``(P - Phi - dE/dt) / P`` of the power balance at ``t[-1]``.

    Not collective.  ``t``, ``energy``: the last three accepted times and membrane
    energies (elastic + bending); ``dE/dt`` is the derivative at ``t[-1]`` of the
    quadratic through them (that of the variable-step BDF2); ``power`` the power the
    acoustic force puts into the flow, ``dissipation`` the viscous dissipation of the
    step's flow.  In Stokes flow the difference is the power the membrane takes up.
    """
    h1, h2 = t[-1] - t[-2], t[-2] - t[-3]
    dedt = (energy[-1] * (2 * h1 + h2) / (h1 * (h1 + h2))
            - energy[-2] * (h1 + h2) / (h1 * h2) + energy[-3] * h1 / (h2 * (h1 + h2)))
    return float((power - dissipation - dedt) / power)


def tank_treading_rate(state, velocity: np.ndarray | None, centroid,
                       transport=None) -> float:
    """Mean angular velocity of the membrane material about ``centroid`` (markers).

    As in :mod:`pcaps.reference.bim`, ``omega_tt`` is the average of ``(r x v) / |r|^2``
    over the material points, counter-clockwise positive.  With Lagrangian nodes the
    nodes of ``state`` (a :class:`~pcaps.physics.membrane_state.MembraneState`) are the
    markers, equally spaced in ``Theta``, and this is their node average; with ALE
    nodes (``transport`` given, a :class:`~pcaps.physics.curve_ale.CurveTransport`) it is
    ``(1 / 2 pi) int (r x v) / |r|^2 dTheta`` along the curve (the same measure).
    ``velocity`` (nn, 2) at the nodes; NaN when None (before the first step).
    """
    if velocity is None:
        return float("nan")
    r = state.positions() - np.asarray(centroid)
    rate = (r[:, 0] * velocity[:, 1] - r[:, 1] * velocity[:, 0]) / np.einsum("nd,nd->n", r, r)
    if transport is None:
        return float(np.mean(rate))
    dtheta = np.einsum("qa,ea->eq", transport.dphi,
                       state.element_labels(state.nodal["labels"]))
    rate_q = np.einsum("qa,ea->eq", transport.phi, rate[state.edge_nodes])
    return float(np.einsum("q,eq,eq->", transport.weights, rate_q, dtheta) / (2 * np.pi))


def material_points(state, positions: np.ndarray, labels_wanted) -> np.ndarray:
    """Positions (n, 2) of the material points with the given labels (not collective).

    The membrane's material label ``Theta`` (``state.nodal["labels"]``, the reference
    angle) is a P3 field along the curve; on the element whose label range holds the
    wanted value the cubic is inverted by bisection and the point evaluated on the P3
    geometry.  These are the markers of figure 12(c-e): with Lagrangian nodes a marker
    at a node's label is that node, with ALE nodes the material slides through the
    nodes and the marker follows the material.  NaN where no element holds the label.
    """
    from pcaps.fem.element import LagrangeLine

    line = LagrangeLine(3)
    nodes = state.edge_nodes
    lab = state.element_labels(state.nodal["labels"], nodes)          # (ne, 4) unwrapped
    pos = np.asarray(positions)[nodes]                                  # (ne, 4, 2)
    out = np.full((len(labels_wanted), 2), np.nan)
    for i, target in enumerate(labels_wanted):
        shifted = lab[:, :1] + np.mod(target - lab[:, :1] + np.pi, 2 * np.pi) - np.pi
        t = shifted[:, 0]
        lo, hi = np.minimum(lab[:, 0], lab[:, 1]), np.maximum(lab[:, 0], lab[:, 1])
        hits = np.flatnonzero((lo <= t) & (t <= hi))
        if not len(hits):
            continue
        e = int(hits[0])
        sign = 1.0 if lab[e, 1] >= lab[e, 0] else -1.0
        a, b = 0.0, 1.0
        for _ in range(60):
            m = 0.5 * (a + b)
            val = float(line.tabulate(np.array([m]))[0] @ lab[e])
            if sign * (val - t[e]) < 0:
                a = m
            else:
                b = m
        out[i] = line.tabulate(np.array([0.5 * (a + b)]))[0] @ pos[e]
    return out


def steady(times, D, theta, omega, window: float, tolerance: float,
           omega_floor: float) -> bool:
    """Whether ``D``, ``theta`` and ``omega_tt`` have settled over the last ``window``.

    The criterion of ``time.until_steady`` (not collective): over the samples with
    ``t >= t_last - window`` (the samples must span the whole window),

    * ``max D - min D <= tolerance * max(mean D, 0.01)``,
    * ``max theta - min theta <= tolerance * pi`` (only while ``mean D >= 0.01``: the
      orientation of a nearly circular shape means nothing),
    * ``max omega - min omega <= tolerance * max(|mean omega|, omega_floor)``.

    The spreads are those of a window, so a slow drift over the window fails the test
    as an oscillation (swinging, tumbling) does.
    """
    return steady_ratio(times, D, theta, omega, window, tolerance, omega_floor) <= 1.0


def steady_ratio(times, D, theta, omega, window: float, tolerance: float,
                 omega_floor: float) -> float:
    """Return how far the test of :func:`steady` is from passing: its worst spread ratio.

    The largest of the three spreads divided by what :func:`steady` allows (steady when
    it is at most 1); infinite while the samples do not span the window.  Not collective.
    """
    t = np.asarray(times, float)
    if len(t) < 3 or t[-1] - t[0] < window * (1 - 1e-9):
        return float("inf")
    sel = t >= t[-1] - window * (1 + 1e-9)
    if t[sel][0] > t[-1] - window * (1 - 1e-9):       # the window starts before a sample
        sel[max(np.flatnonzero(sel)[0] - 1, 0)] = True

    def spread(values) -> tuple[float, float]:
        v = np.asarray(values, float)[sel]
        return float(np.ptp(v)), float(np.mean(v))

    d_spread, d_mean = spread(D)
    ratios = [d_spread / (tolerance * max(abs(d_mean), 0.01))]
    if d_mean >= 0.01:
        ratios.append(spread(theta)[0] / (tolerance * np.pi))
    w_spread, w_mean = spread(omega)
    ratios.append(w_spread / (tolerance * max(abs(w_mean), omega_floor)))
    return float(max(ratios)) if all(np.isfinite(ratios)) else float("inf")


# -- the dynamical state (section 4.3, figure 12) ----------------------------------------
#: net change of theta that makes a tumble: one period of the shape (an ellipse turned by
#: pi is the same ellipse; swinging oscillates with a peak-to-peak amplitude below pi)
TUMBLE_TURN = np.pi
#: marker revolutions relative to the body that decide a circulating membrane (swinging)
CIRCULATION_REVOLUTIONS = 1.0
#: below this D a shape has no orientation (theta means nothing): as ``steady``
ROUND = 0.01
#: the states :func:`dynamical_state` returns
STATES = ("stable", "swinging", "tumbling", "tank-treading", "rotating", "undecided")


def _fit_rate(t: np.ndarray, angle: np.ndarray) -> float:
    """Least-squares slope of ``angle(t)`` (rad per time unit of ``t``)."""
    if len(t) < 2 or np.ptp(t) <= 0:
        return 0.0
    return float(np.polyfit(t - t.mean(), angle, 1)[0])


def _oscillation(t: np.ndarray, theta: np.ndarray) -> tuple[float | None, float | None]:
    """Period and amplitude of an oscillating ``theta(t)`` (None where it cannot tell).

    The upward crossings of the mid-range value, with a hysteresis of a quarter of the
    half range (the signal must fall below ``mid - h`` before the next crossing counts),
    so that the step-to-step noise of a slow swing does not count as oscillations; the
    period is the mean spacing of the crossings, the amplitude half the range over the
    whole periods between them.
    """
    if len(t) < 5:
        return None, None
    mid = 0.5 * (theta.max() + theta.min())
    h = 0.25 * 0.5 * (theta.max() - theta.min())
    if h <= 0:
        return None, None
    crossings, armed = [], theta[0] < mid - h
    for i in range(1, len(t)):
        if armed and theta[i - 1] < mid <= theta[i]:
            frac = (mid - theta[i - 1]) / (theta[i] - theta[i - 1])
            crossings.append(t[i - 1] + frac * (t[i] - t[i - 1]))
            armed = False
        elif theta[i] < mid - h:
            armed = True
    if len(crossings) < 2:
        return None, 0.5 * float(theta.max() - theta.min())
    whole = (t >= crossings[0]) & (t <= crossings[-1])
    return (float(np.mean(np.diff(crossings))),
            0.5 * float(theta[whole].max() - theta[whole].min()))


def dynamical_state(times, D, theta, centroid, marker, *, circular: bool, window: float,
                    tolerance: float, omega, omega_floor: float) -> dict:
    """Classify the dynamical state of a capsule from its time series (not collective).

    Parameters
    ----------
    times, D, theta : array_like
        The rows' time, Taylor deformation and inclination (continuous in time, as
        ``timeseries.csv`` has it).
    centroid, marker : array_like, (n, 2)
        The centroid and one material point of the membrane (figure 12c-e).
    circular : bool
        Whether the rest shape is a circle (``capsule.aspect_ratio = 1``).
    window, tolerance, omega, omega_floor
        The steady-state test of :func:`steady` (``time.steady_window_s``,
        ``time.steady_tolerance``, the ``omega_tt`` series and its floor).

    Returns
    -------
    dict
        ``state`` (one of :data:`STATES`), ``decided_at`` (the time of the last row, when
        decided), ``period`` (time units of ``times``: one full turn of the body when
        tumbling, one oscillation of theta when swinging, one revolution of the markers
        around the contour when tank-treading or rotating; None when not periodic),
        ``theta_amplitude_rad`` (half the peak-to-peak swing; 0 when settled) and
        ``marker_circulation_rate`` (rad per time unit, counterclockwise positive: the
        marker's turn relative to the long axis, in the lab frame for a round shape; the
        slope over the last ``window``, for a swinging capsule the mean over its last
        membrane revolution).

    Notes
    -----
    The criteria, applied in this order (``chi`` is the marker's polar angle about the
    centroid minus theta, i.e. its angle relative to the long axis; for a round shape,
    ``D`` < :data:`ROUND`, the polar angle itself):

    * **tumbling** -- theta has changed by at least :data:`TUMBLE_TURN` (= pi, one period
      of the shape) since the start (the markers then turn with the body; their rate
      relative to it is reported, not tested);
    * **swinging** -- an elliptical rest shape, theta has not made a turn, the markers
      have made :data:`CIRCULATION_REVOLUTIONS` revolutions around the contour relative
      to the body, and theta varies by more than ``tolerance * pi`` over their last half
      revolution (one swing).  Tested before the settled state: at its turning points a
      slow swing looks settled over a short window;
    * settled -- :func:`steady` holds over the last ``window`` (for a round shape it is
      enough that ``D`` has settled: the rate of a rotating circle may still creep); then
      **stable** when the markers are at rest (``chi`` varies by at most
      ``tolerance * pi`` over the window), else **tank-treading** (a deformed shape,
      theta settled, membrane circulating) or, for a round shape, **rotating** (the
      paper's pure rotation at phi = pi/2);
    * **undecided** otherwise (the run is too short to tell).

    So an elliptical capsule that swings is decided after one membrane revolution (two
    swings of theta), a tumbling one after half a turn of its body, and a stable or
    tank-treading one when it is steady.  A circular rest shape that tank-treads is
    ``tank-treading``; an elliptical one whose theta settles while its membrane circulates
    is also ``tank-treading``.
    """
    t = np.asarray(times, float)
    d = np.asarray(D, float)
    th = np.unwrap(2.0 * np.asarray(theta, float)) / 2.0
    rel = np.asarray(marker, float) - np.asarray(centroid, float)
    polar = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
    round_now = bool(len(d)) and float(np.mean(d[t >= t[-1] - window])) < ROUND
    chi = polar if round_now else polar - th
    out: dict = {"state": "undecided", "decided_at": None, "period": None,
                 "theta_amplitude_rad": None, "marker_circulation_rate": None}
    if len(t) < 3:
        return out
    recent = t >= t[-1] - window * (1 + 1e-9)
    out["marker_circulation_rate"] = _fit_rate(t[recent], chi[recent])
    turn = th - th[0]
    last_half = np.abs(chi - chi[-1]) <= np.pi     # the last half revolution: one swing
    swinging = (not circular and not round_now
                and np.max(np.abs(chi - chi[0])) >= 2 * np.pi * CIRCULATION_REVOLUTIONS
                and np.ptp(th[last_half]) > tolerance * np.pi)
    if not round_now and np.max(np.abs(turn)) >= TUMBLE_TURN:
        # the time of the last half turn (theta back by pi, interpolated): a full turn
        # of the body takes twice that
        gone = np.abs(turn - turn[-1])
        back = np.flatnonzero(gone >= TUMBLE_TURN)
        period = None
        if len(back):
            i = int(back[-1])
            t_half = t[i] + (t[i + 1] - t[i]) * (gone[i] - TUMBLE_TURN) / (gone[i] - gone[i + 1])
            period = 2.0 * float(t[-1] - t_half)
        out.update(state="tumbling", period=period, theta_amplitude_rad=None)
    elif swinging:
        # theta's swings after the transient: from the first time theta is within the
        # band it swings in over the last half revolution (one swing)
        lo, hi = th[last_half].min(), th[last_half].max()
        start = int(np.flatnonzero((th >= lo) & (th <= hi))[0])
        period, amplitude = _oscillation(t[start:], th[start:])
        # the membrane's mean rate over its last revolution (it varies along a swing)
        rev = int(np.flatnonzero(np.abs(chi - chi[-1]) <= 2 * np.pi)[0])
        rate = float((chi[-1] - chi[rev]) / (t[-1] - t[rev])) if t[-1] > t[rev] else None
        out.update(state="swinging", period=period, theta_amplitude_rad=amplitude,
                   marker_circulation_rate=rate)
    elif steady(t, d, th, omega, window, tolerance, omega_floor) or (
            round_now and t[-1] - t[0] >= window
            and np.ptp(d[recent]) <= tolerance * max(float(np.mean(d[recent])), ROUND)):
        moving = np.ptp(chi[recent]) > tolerance * np.pi
        rate = out["marker_circulation_rate"]
        if not moving:
            out["state"] = "stable"
        else:
            out["state"] = "rotating" if (circular and round_now) else "tank-treading"
            out["period"] = 2 * np.pi / abs(rate) if rate else None
        out["theta_amplitude_rad"] = 0.0
    if out["state"] != "undecided":
        out["decided_at"] = float(t[-1])
    return out


def bending_barrier(aspect_ratio: float, radius: float = 1.0, bending_modulus: float = 1.0,
                    shifts: int = 64, points: int = 4096) -> dict:
    """Energy barrier W_b (A1) of tank-treading on an elliptical rest shape (not collective).

    The membrane keeps the elliptical shape of aspect ratio ``aspect_ratio`` (equal-area
    radius ``radius``) while its material slides along the contour by ``Delta`` (a
    fraction of the perimeter): the element at arc length ``l`` then has the reference
    curvature of the one that was at ``l - Delta``, and ``W_b(Delta) = E_b/2 int_C
    (h(l) - h_0(l - Delta))^2 dl`` (appendix A).  Returns ``shift`` (fractions of the
    perimeter, ``shifts`` of them over one cycle), ``energy`` at each and ``barrier``, the
    largest (a quarter cycle: the tips' material on the flanks); units of
    ``bending_modulus / radius``.  Spectral accuracy (``points`` equal arc-length samples).
    For ``aspect_ratio -> 1``: ``18 pi E_b eps^2 / a0``, ``eps = (1 - alpha) / (1 + alpha)``.
    """
    a = radius / np.sqrt(aspect_ratio)               # semi-axes a, b = alpha a, pi a b = pi r^2
    b = aspect_ratio * a
    t = np.linspace(0.0, 2 * np.pi, 16 * points, endpoint=False)
    speed = np.hypot(a * np.sin(t), b * np.cos(t))
    curvature = a * b / speed**3
    arc = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * (t[1] - t[0]))])
    perimeter = arc[-1] + 0.5 * (speed[-1] + speed[0]) * (t[1] - t[0])
    s = np.linspace(0.0, perimeter, points, endpoint=False)
    h = np.interp(s, arc, curvature, period=perimeter)
    ds = perimeter / points
    fractions = np.arange(shifts) / shifts
    energy = np.array([0.5 * bending_modulus * np.sum(
        (h - np.interp(s - f * perimeter, s, h, period=perimeter)) ** 2) * ds
        for f in fractions])
    return {"shift": fractions, "energy": energy, "barrier": float(energy.max()),
            "perimeter": float(perimeter)}
