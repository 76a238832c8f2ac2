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
    t = np.asarray(times, float)
    if len(t) < 3 or t[-1] - t[0] < window * (1 - 1e-9):
        return False
    sel = t >= t[-1] - window * (1 + 1e-9)
    if t[sel][0] > t[-1] - window * (1 - 1e-9):       # the window starts before a sample
        sel[max(np.flatnonzero(sel)[0] - 1, 0)] = True

    def spread(values) -> tuple[float, float]:
        v = np.asarray(values, float)[sel]
        return float(np.ptp(v)), float(np.mean(v))

    d_spread, d_mean = spread(D)
    if not np.isfinite(d_spread) or d_spread > tolerance * max(abs(d_mean), 0.01):
        return False
    if d_mean >= 0.01:
        t_spread, _ = spread(theta)
        if not t_spread <= tolerance * np.pi:
            return False
    w_spread, w_mean = spread(omega)
    return bool(w_spread <= tolerance * max(abs(w_mean), omega_floor))
