"""The membrane's own fields at its nodes, for output: stretch, tension, curvature, load.

What ParaView shows on the membrane grid (``membrane.xdmf``, :mod:`pcaps.io.curve`),
computed on the replicated P3 curve (``ne`` elements, ``nn`` nodes) from its node
positions and material labels alone:

* stretch ``J_c = |x'| / (a_ref |Theta'|)`` (the material description of
  :class:`pcaps.physics.membrane.MembraneModel`) and tension ``tau(J_c)`` (2.14),
  pointwise at the nodes of each element, averaged where two elements meet;
* curvature ``kappa = -h . n`` (positive where the counter-clockwise curve is convex:
  ``1/R`` on a circle) from the weak curvature vector ``int h . psi dl = -int t . d_l psi
  dl``, as the time stepper's (:class:`pcaps.physics.membrane.CurvatureSolver`);
* with ``Eb > 0`` the moment ``m = Eb (h . n - h0)`` of (2.16) (``h . n = -kappa`` with
  the outward normal ``n``), L2-projected as the time stepper's is
  (:class:`pcaps.physics.membrane.BendingLoad`);
* the load of the in-plane tension on the fluid, ``f = d/dl (tau t)`` -- the L2
  projection of the weak form ``-int_C tau t . d_l v dl`` of (3.6) -- as its
  outward-normal and counter-clockwise tangential parts.  A circle under uniform
  tension ``tau`` carries ``f . n = -tau / R``, ``f . t = 0``; the nodal values converge
  at rate 2 or better.  The bending load ``d/dl ((dm/dl) n)`` is not given pointwise:
  the P3 curve resolves it only in the weak sense in which the flow receives it (its
  moments against smooth functions converge at rate 4), while its nodal values keep
  an element-scale pattern of the size of the load itself (the moment's O(h^2)
  error differentiated twice; measured in tests/test_membrane_fields.py).

``D`` maps the nodal values of a P3 polynomial on an element to those of its
derivative in ``xi`` (exact: the derivative, P2, is a P3 polynomial).  Not collective
(the membrane is replicated on every rank).
"""

from __future__ import annotations

import numpy as np

from pcaps.fem.element import LagrangeLine
from pcaps.fem.quadrature import line_rule
from pcaps.physics.membrane import outward_normal, tension

#: the names of :func:`nodal_fields`'s results with their units (SI, per unit length in z)
UNITS = {"material_angle_rad": "rad", "stretch": "1", "tension_N_m": "N/m",
         "curvature_1_m": "1/m", "moment_N": "N", "tension_load_normal_Pa": "Pa",
         "tension_load_tangential_Pa": "Pa", "velocity_m_s": "m/s"}


class _Curve:
    """The P3 curve's tabulations, mass matrix and L2 projection (replicated)."""

    def __init__(self, x: np.ndarray, edge_nodes: np.ndarray):
        line = LagrangeLine(3)
        self.d = line.tabulate_derivatives(line.nodes)          # (4 nodes, 4 basis)
        pts, self.w = line_rule(12)
        self.phi, self.dphi = line.tabulate(pts), line.tabulate_derivatives(pts)
        self.edge_nodes, self.nn = edge_nodes, len(x)
        xe = x[edge_nodes]                                       # (ne, 4, 2)
        self.xe = xe
        self.dx_q = np.einsum("qa,ead->eqd", self.dphi, xe)
        self.speed_q = np.linalg.norm(self.dx_q, axis=2)
        mass_e = np.einsum("q,qa,qb,eq->eab", self.w, self.phi, self.phi, self.speed_q)
        self.mass = np.zeros((self.nn, self.nn))
        np.add.at(self.mass, (edge_nodes[:, :, None], edge_nodes[:, None, :]), mass_e)

    def project(self, values_q: np.ndarray) -> np.ndarray:
        """Nodal values (nn[, 2]) of the L2 projection of values at the points (ne, nq[, 2])."""
        rhs_e = np.einsum("q,qa,eq,eq...->ea...", self.w, self.phi, self.speed_q, values_q)
        return self.solve(rhs_e)

    def solve(self, rhs_e: np.ndarray) -> np.ndarray:
        """Nodal values of ``M^-1 b`` from element vectors ``b`` (ne, 4[, 2])."""
        rhs = np.zeros((self.nn,) + rhs_e.shape[2:])
        np.add.at(rhs, self.edge_nodes, rhs_e)
        return np.linalg.solve(self.mass, rhs)

    def at_points(self, nodal: np.ndarray) -> np.ndarray:
        """Values at the points (ne, nq) of per-node values (nn,)."""
        return np.einsum("qa,ea->eq", self.phi, nodal[self.edge_nodes])


def weak_derivative(cu: _Curve, flux_q: np.ndarray) -> np.ndarray:
    """Element vectors of ``int d_l g . phi_a dl = -int g dphi_a/dxi dxi`` (closed curve).

    ``flux_q``: ``g`` at the points (ne, nq, 2); returns (ne, 4, 2).
    """
    return -np.einsum("q,qa,eqd->ead", cu.w, cu.dphi, flux_q)


def _unwrapped(labels: np.ndarray, edge_nodes: np.ndarray) -> np.ndarray:
    lab = labels[edge_nodes]
    return lab[:, :1] + np.mod(lab - lab[:, :1] + np.pi, 2 * np.pi) - np.pi


def node_mean(edge_nodes: np.ndarray, per_element: np.ndarray, nn: int) -> np.ndarray:
    """Average values at the element slots ``(ne, 4, ...)`` onto the ``nn`` nodes."""
    per_element = np.asarray(per_element, float)
    total = np.zeros((nn,) + per_element.shape[2:])
    count = np.zeros(nn)
    np.add.at(total, edge_nodes, per_element)
    np.add.at(count, edge_nodes, 1.0)
    return total / count.reshape((nn,) + (1,) * (total.ndim - 1))


def nodal_fields(x: np.ndarray, edge_nodes: np.ndarray, labels: np.ndarray, a_ref: float,
                 law: str, shear_modulus: float, bending_modulus: float = 0.0,
                 h0: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Return the module's quantities at the ``nn`` membrane nodes.

    Parameters
    ----------
    x : ndarray (nn, 2)
        Node positions.
    edge_nodes : ndarray (ne, 4)
        Each element's nodes: start, end, the interior ones at xi = 1/3 and 2/3.
    labels : ndarray (nn,)
        The material labels ``Theta`` (rad, any branch).
    a_ref : float
        Radius of the stress-free reference circle.
    law, shear_modulus, bending_modulus
        The membrane's law and moduli, in the unit system of ``x``.
    h0 : ndarray (nn,), optional
        Reference curvature (``h . n`` of the rest shape; needed with bending).

    Returns
    -------
    dict
        ``stretch``, ``tension_N_m``, ``curvature_1_m``, ``moment_N``,
        ``tension_load_normal_Pa``, ``tension_load_tangential_Pa`` (nn,) in the units of
        the input.
    """
    if bending_modulus > 0.0 and h0 is None:
        raise ValueError("nodal_fields: bending needs the reference curvature h0")
    cu = _Curve(np.asarray(x, float), np.asarray(edge_nodes))
    theta_e = _unwrapped(np.asarray(labels, float), cu.edge_nodes)
    dx_nodes = np.einsum("ma,ead->emd", cu.d, cu.xe)
    stretch_nodes = np.linalg.norm(dx_nodes, axis=2) / (
        a_ref * np.abs(np.einsum("ma,ea->em", cu.d, theta_e)))
    stretch_q = cu.speed_q / (a_ref * np.abs(np.einsum("qa,ea->eq", cu.dphi, theta_e)))
    tangent_q = cu.dx_q / cu.speed_q[..., None]
    tangent = node_mean(cu.edge_nodes, dx_nodes / np.linalg.norm(dx_nodes, axis=2)[..., None],
                        cu.nn)
    tangent /= np.linalg.norm(tangent, axis=1)[:, None]
    normal = outward_normal(tangent)
    # the weak curvature vector: int h . psi dl = -int t . d_l psi dl, then kappa = -h . n
    kappa = -np.sum(cu.solve(weak_derivative(cu, tangent_q)) * normal, axis=1)
    moment = np.zeros(cu.nn)
    if bending_modulus > 0.0:
        assert h0 is not None
        moment = cu.project(bending_modulus * (cu.at_points(-kappa) - cu.at_points(h0)))
    load = cu.solve(weak_derivative(cu, tension(law, stretch_q, shear_modulus)[..., None]
                                    * tangent_q))
    stretch = node_mean(cu.edge_nodes, stretch_nodes, cu.nn)
    return {"stretch": stretch, "tension_N_m": tension(law, stretch, shear_modulus),
            "curvature_1_m": kappa, "moment_N": moment,
            "tension_load_normal_Pa": np.sum(load * normal, axis=1),
            "tension_load_tangential_Pa": np.sum(load * tangent, axis=1)}


def segments(edge_nodes: np.ndarray) -> np.ndarray:
    """Return the three straight segments through each element's nodes, ``(3 ne, 2)``.

    ``edge_nodes`` (ne, 4): start, end and the interior nodes at xi = 1/3, 2/3.
    """
    e = np.asarray(edge_nodes)
    chain = e[:, [0, 2, 3, 1]]
    return np.stack([chain[:, :-1], chain[:, 1:]], axis=2).reshape(-1, 2)
