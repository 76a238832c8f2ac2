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
