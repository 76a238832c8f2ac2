"""ALE on the membrane curve: transport of material fields, tangential node motion.

docs/design.md 1.4: the nodes of the curve ``C`` need to follow the fluid only in the normal
direction; their tangential velocity ``w . t`` is free.  A material field ``f`` carried
by the membrane (the reference map ``Theta``, whose derivative gives the stretch ``J_c``
(2.15), and the reference curvature ``h0`` (2.16)) then obeys, at a mesh node moving
with ``w``,

    df/dt|_w + c d_l f = 0,      c = (v - w) . t,                          (ALE)

``v`` the fluid (material) velocity, ``d_l`` the arc-length derivative.  Here ``f`` is a
P3 field on the closed curve (the interface geometry nodes), discretized by continuous
Galerkin (``M df/dt + C f = 0``, ``M_ij = int phi_i phi_j dl``,
``C_ij = int phi_i c d_l phi_j dl``; for constant ``c`` on a closed curve ``C`` is
skew, so the semi-discrete transport conserves ``f^T M f``) and integrated over a step
with the two-stage Gauss (Gauss-Legendre) collocation method: fourth order,
A-stable, and norm-preserving for a skew operator, so a profile survives many
revolutions (``tests/test_curve_ale.py``: 10 revolutions).  For the linear problem
``f' = A f + b`` (``A = -M^{-1} C``) one Gauss step is exactly

    f^{n+1} = f^n + dt P(dt A)^{-1} (A f^n + b),   P(z) = 1 - z/2 + z^2/12,

the (2, 2) Pade approximant of the exponential.  ``c`` and the curve are frozen over
the step (the caller passes the mid-step values, which keeps the coupled step second
order).

``Theta`` is an angle, winding once around the curve.  It is transported as the
periodic ``psi = Theta - alpha`` with the *lift* ``alpha`` the node's position along the
curve times ``2 pi / N`` (``N`` nodes); ``d_l alpha`` enters as a source.

Why transport ``Theta`` rather than ``J_c`` itself: ``J_c = |dx/dxi| / (a_ref
|dTheta/dxi|)`` then follows from the transported reference map exactly, also its own
ALE equation ``dJ_c/dt|_w + c d_l J_c = J_c t . d_l v`` (differentiate (ALE) for
``Theta`` along the curve), and the material markers (points of given ``Theta``) come
for free; ``h0`` is transported directly.

Tangential node motion (:func:`equidistributing_velocity`): the nodes relax towards
equal arc-length spacing with the time scale ``relaxation``; in steady tank-treading the
shape is steady, ``v . n = 0`` and the nodes (hence the bulk mesh) stand still while the
material slides through them.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import splu

from pcaps.fem.element import LagrangeLine
from pcaps.fem.quadrature import line_rule


class CurveTransport:
    """P3 Galerkin transport on a closed curve of P3 elements (serial, not collective).

    Parameters
    ----------
    edge_nodes : ndarray of int, shape (ne, 4)
        Unique node index of each element's nodes (start, end, interior at xi = 1/3,
        2/3 -- the order of the geometry layout).
    degree : int
        Degree the Gauss rule integrates exactly.
    """

    def __init__(self, edge_nodes: np.ndarray, degree: int = 12):
        self.edge_nodes = np.asarray(edge_nodes, int)
        self.nn = int(self.edge_nodes.max()) + 1
        self.points, self.weights = line_rule(degree)
        line = LagrangeLine(3)
        self.phi = line.tabulate(self.points)                  # (nq, 4)
        self.dphi = line.tabulate_derivatives(self.points)     # (nq, 4), d/dxi
        idx = self.edge_nodes
        self._rows = np.repeat(idx[:, :, None], 4, axis=2).ravel()
        self._cols = np.repeat(idx[:, None, :], 4, axis=1).ravel()

    def _scatter(self, element: np.ndarray) -> np.ndarray:
        """Sparse (nn, nn) matrix from element matrices (ne, 4, 4)."""
        return sparse.csr_matrix((element.ravel(), (self._rows, self._cols)),
                                 shape=(self.nn, self.nn))

    def geometry(self, positions: np.ndarray):
        """Arc-length weights (ne, nq) and unit tangents (ne, nq, 2) of element nodes."""
        dx = np.einsum("qa,ead->eqd", self.dphi, positions)
        speed = np.linalg.norm(dx, axis=2)
        return speed * self.weights[None, :], dx / speed[..., None]

    def mass(self, positions: np.ndarray) -> np.ndarray:
        """Curve mass matrix ``int phi_i phi_j dl`` (nn, nn, sparse) on the curve ``positions``."""
        dl, _ = self.geometry(positions)
        return self._scatter(np.einsum("eq,qa,qb->eab", dl, self.phi, self.phi))

    def convection(self, speed_q: np.ndarray) -> np.ndarray:
        """Return ``int phi_i c d_l phi_j dl`` (nn, nn, sparse); ``c`` per point (ne, nq).

        ``d_l phi dl = dphi/dxi dxi``: the curve metric cancels.
        """
        return self._scatter(np.einsum("q,eq,qa,qb->eab", self.weights, speed_q,
                                       self.phi, self.dphi))

    def relative_speed(self, positions: np.ndarray, relative_velocity: np.ndarray
                       ) -> np.ndarray:
        """``c = (v - w) . t`` at the quadrature points from nodal ``v - w`` (nn, 2)."""
        _, tangent = self.geometry(positions)
        rel_q = np.einsum("qa,ead->eqd", self.phi, relative_velocity[self.edge_nodes])
        return np.einsum("eqd,eqd->eq", rel_q, tangent)

    def remap(self, values: np.ndarray, path, arc_shift: np.ndarray,
              slope: np.ndarray | None = None, courant: float = 0.5) -> np.ndarray:
        """Material fields at nodes slid along the curve by ``arc_shift`` (nn,).

        The remap of a Lagrange-remap ALE step: the material stands still while the
        nodes slide along the curve by the arc lengths ``arc_shift``, i.e. (ALE) with
        ``c = -arc_shift`` (interpolated, P3) over a unit pseudo-time, in sub-steps of
        at most ``courant`` times the smallest node spacing.  ``path(f)`` returns the
        node positions (nn, 2) after the fraction ``f`` of the slide (the operators of
        each sub-step are built on its mid-point curve).
        """
        start = path(0.0)
        spacing = np.linalg.norm(start[self.edge_nodes[:, 2]]
                                 - start[self.edge_nodes[:, 0]], axis=1).min()
        nsub = max(1, int(np.ceil(np.abs(arc_shift).max() / (courant * spacing))))
        speed = -np.einsum("qa,ea->eq", self.phi, arc_shift[self.edge_nodes])
        for k in range(nsub):
            mid = path((k + 0.5) / nsub)[self.edge_nodes]
            values = self.step(values, mid, speed, 1.0 / nsub, slope=slope)
        return values

    def stabilization(self, positions: np.ndarray, speed_q: np.ndarray):
        """SUPG terms for P3: mass ``B``, diffusion ``D`` and the test-function weights.

        With ``tau = h_e / (2 p |c|)`` (``p = 3``, ``h_e`` the element length) the test
        function ``phi_i + tau c d_l phi_i`` adds ``B_ij = int tau c d_l phi_i phi_j dl``
        to the mass and ``D_ij = int tau c^2 d_l phi_i d_l phi_j dl`` (a diffusion
        ``h_e |c| / 6``) to the convection.  Returns ``B``, ``D`` (sparse) and the
        per-point factor ``tau c`` (ne, nq) for sources.
        """
        dl, _ = self.geometry(positions)
        h_e = dl.sum(axis=1)
        tau_c = h_e[:, None] * np.sign(speed_q) / 6.0           # tau c
        speed = dl / self.weights[None, :]                       # |dx/dxi|
        bmat = np.einsum("q,eq,qa,qb->eab", self.weights, tau_c, self.dphi, self.phi)
        dmat = np.einsum("q,eq,qa,qb->eab", self.weights, tau_c * speed_q / speed,
                         self.dphi, self.dphi)
        return self._scatter(bmat), self._scatter(dmat), tau_c

    def step(self, values: np.ndarray, positions: np.ndarray, speed_q: np.ndarray,
             dt: float, slope: np.ndarray | None = None) -> np.ndarray:
        """One two-stage Gauss step of the SUPG-stabilized transport (module docstring).

        Parameters
        ----------
        values : ndarray, shape (nn,) or (nn, m)
            Nodal values of one or ``m`` fields at the start of the step.
        positions : ndarray, shape (ne, 4, 2)
            The curve (element nodes) the operators are built on.
        speed_q : ndarray, shape (ne, nq)
            The relative tangential speed ``c``.
        dt : float
        slope : ndarray, shape (ne,) or (ne, m), optional
            ``dalpha/dxi`` of a lift per element (and field): the transported
            values are ``f - alpha`` and ``c d_l alpha`` is a source.
        """
        bmat, dmat, tau_c = self.stabilization(positions, speed_q)
        mass = self.mass(positions) + bmat
        conv = self.convection(speed_q) + dmat
        shape = values.shape
        values2 = values.reshape(self.nn, -1)
        rhs = -(conv @ values2)
        if slope is not None:
            slope = np.asarray(slope, float).reshape(len(self.edge_nodes), -1)
            # int (phi_i + tau c d_l phi_i) c d_l alpha dl, d_l alpha dl = slope dxi
            elem = np.einsum("q,eq,qa,em->eam", self.weights, speed_q, self.phi, slope)
            dl, _ = self.geometry(positions)
            jac = dl / self.weights[None, :]                       # |dx/dxi|
            elem = elem + np.einsum("q,eq,qa,em->eam", self.weights,
                                    tau_c * speed_q / jac, self.dphi, slope)
            src = np.zeros((self.nn, elem.shape[2]))
            np.add.at(src, self.edge_nodes, elem)
            rhs = rhs - src
        # the stages k_i of M k_i = -C (f + dt sum_j a_ij k_j) - g, solved together
        a = _GAUSS2
        system = sparse.bmat([[mass + a[0, 0] * dt * conv, a[0, 1] * dt * conv],
                              [a[1, 0] * dt * conv, mass + a[1, 1] * dt * conv]],
                             format="csc")
        stages = splu(system).solve(np.concatenate([rhs, rhs]))
        incr = 0.5 * (stages[:self.nn] + stages[self.nn:])
        return values + dt * incr.reshape(shape)


#: Butcher matrix of the two-stage Gauss-Legendre method (weights 1/2, 1/2)
_GAUSS2 = np.array([[0.25, 0.25 - np.sqrt(3.0) / 6.0],
                    [0.25 + np.sqrt(3.0) / 6.0, 0.25]])


def node_arclength(positions: np.ndarray, order: np.ndarray, slots: np.ndarray,
                   nn: int, degree: int = 12) -> tuple[np.ndarray, float]:
    """Arc length of every node from the first vertex of element ``order[0]``.

    Parameters
    ----------
    positions : ndarray, shape (ne, 4, 2)
        Element nodes (start, end, interior at 1/3, 2/3).
    order : ndarray of int, shape (ne,)
        The elements in order around the curve.
    slots : ndarray of int, shape (ne, 4)
        Unique node index of each element slot.
    nn : int
        Number of unique nodes.

    Returns
    -------
    s : ndarray, shape (nn,)
        Arc length to each node along the curve, in ``[0, L)``.
    length : float
        The perimeter ``L``.
    """
    partial = _partial_arcs(positions[order], degree)       # to xi = 1/3, 2/3, 1
    start = np.concatenate([[0.0], np.cumsum(partial[:, 2])[:-1]])
    s = np.zeros(nn)
    s[slots[order, 0]] = start
    s[slots[order, 2]] = start + partial[:, 0]
    s[slots[order, 3]] = start + partial[:, 1]
    return s, float(start[-1] + partial[-1, 2])


def _partial_arcs(positions: np.ndarray, degree: int = 12) -> np.ndarray:
    """Arc length from each element's start to xi = 1/3, 2/3 and 1 (ne, 3)."""
    pts, wts = line_rule(degree)
    fractions = np.array([1.0 / 3.0, 2.0 / 3.0, 1.0])
    dphi = LagrangeLine(3).tabulate_derivatives((fractions[:, None] * pts).ravel())
    dx = np.einsum("fqa,ead->efqd", dphi.reshape(3, len(pts), 4), positions)
    return fractions[None, :] * (np.linalg.norm(dx, axis=3) @ wts)


def enclosed_area(positions: np.ndarray, degree: int = 12) -> float:
    """Area enclosed by the closed P3 curve ``positions`` (ne, 4, 2), counter-clockwise."""
    return curve_moments(positions, degree)[0]


def curve_moments(positions: np.ndarray, degree: int = 12,
                  velocity: np.ndarray | None = None) -> np.ndarray:
    """Area, centroid and area rate of the closed P3 curve ``positions`` (ne, 4, 2).

    Green's theorem on each element: ``A = 1/2 oint (x dy - y dx)``, the centroid
    ``1/(2A) oint (x^2 dy, -y^2 dx)``; with ``velocity`` (ne, 4, 2) at the nodes (P3 along
    the elements) also ``dA/dt = oint (v_x dy - v_y dx)``.  The default rule (degree 12)
    is exact for the polynomial curve.  Returns ``[A, cx, cy]`` (and ``dA/dt``).
    """
    pts, wts = line_rule(degree)
    line = LagrangeLine(3)
    x = np.einsum("qa,ead->eqd", line.tabulate(pts), positions)
    dx = np.einsum("qa,ead->eqd", line.tabulate_derivatives(pts), positions)
    area = 0.5 * float(np.einsum("q,eq->", wts, x[..., 0] * dx[..., 1]
                                 - x[..., 1] * dx[..., 0]))
    cx = 0.5 * float(np.einsum("q,eq->", wts, x[..., 0] ** 2 * dx[..., 1])) / area
    cy = -0.5 * float(np.einsum("q,eq->", wts, x[..., 1] ** 2 * dx[..., 0])) / area
    out = [area, cx, cy]
    if velocity is not None:
        v = np.einsum("qa,ead->eqd", line.tabulate(pts), velocity)
        out.append(float(np.einsum("q,eq->", wts, v[..., 0] * dx[..., 1]
                                   - v[..., 1] * dx[..., 0])))
    return np.array(out)


def slide(positions: np.ndarray, order: np.ndarray, target: np.ndarray,
          degree: int = 12) -> np.ndarray:
    """Points of the P3 curve at the arc lengths ``target`` (nn,) from node ``order[0]``.

    The arc length is measured as in :func:`node_arclength`; each point is found by
    Newton's method on ``int_0^xi |dx/dxi| dxi`` within its element.
    """
    pts, wts = line_rule(degree)
    line = LagrangeLine(3)
    pos = positions[order]                                   # (ne, 4, 2) in order
    lengths = _partial_arcs(pos, degree)[:, 2]
    start = np.concatenate([[0.0], np.cumsum(lengths)])
    total = start[-1]
    sigma = np.mod(target, total)
    elem = np.clip(np.searchsorted(start, sigma, side="right") - 1, 0, len(order) - 1)
    rest = sigma - start[elem]
    xi = rest / lengths[elem]
    for _ in range(8):
        q = xi[:, None] * pts[None, :]                       # (nn, nq)
        dq = np.einsum("nqa,nad->nqd", line.tabulate_derivatives(q.ravel()).reshape(
            len(xi), len(pts), 4), pos[elem])
        arc = xi * (np.linalg.norm(dq, axis=2) @ wts)
        speed = np.linalg.norm(line.tabulate_derivatives(xi) [:, None, :]
                               @ pos[elem], axis=2)[:, 0]
        xi = np.clip(xi - (arc - rest) / speed, 0.0, 1.0)
    return np.einsum("na,nad->nd", line.tabulate(xi), pos[elem])


def equidistribute(arclength: np.ndarray, length: float, traversal: np.ndarray,
                   displacement_t: np.ndarray) -> np.ndarray:
    """Arc-length shift (nn,) that puts the nodes at equal arc-length spacing.

    ``arclength`` and ``length``: the nodes' arc lengths and the perimeter
    (:func:`node_arclength`).  Node ``j`` (traversal position ``p_j`` of ``N``) goes to
    ``p_j L / N + s_shift``.
    The constant ``s_shift`` anchors the nodes in the laboratory frame: it makes the mean
    shift cancel the mean tangential displacement ``displacement_t`` the nodes had in
    the Lagrangian step, so the nodes do not circulate with the tank-treading material.
    """
    even = traversal * length / len(traversal)
    s_shift = np.mean(arclength - displacement_t - even)
    shift = even + s_shift - arclength
    return np.mod(shift + 0.5 * length, length) - 0.5 * length


def equal_arclength_remap(state, transport: CurveTransport, fields: dict[str, np.ndarray],
                          displacement: np.ndarray, lifted: str = "labels",
                          positions: np.ndarray | None = None
                          ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Return the remap of a Lagrange-remap ALE step: the nodes back to equal arc length.

    After a Lagrangian step the nodes of ``state`` (a
    :class:`~pcaps.physics.membrane_state.MembraneState`, at their new positions) are slid
    along the curve to equal arc-length spacing, anchored in the laboratory frame
    (:func:`equidistribute`, with the step's Lagrangian ``displacement`` (nn, 2)), and the
    material fields at the nodes (``fields``: name -> (nn,) or (nn, m)) are transported
    with the relative displacement (:meth:`CurveTransport.remap`); the angle ``lifted``
    (the labels ``Theta``) is transported as ``Theta - alpha`` with the winding lift
    ``alpha``.  The slide is a reparametrization: re-interpolating the curve through the
    slid nodes changes it by O(h^4), and its (systematic) area change is undone by a
    uniform normal offset, the only geometric correction.  ``positions`` (nn, 2): the
    nodes' new positions (default: those of the state's mesh, collective).  Returns the new
    positions (nn, 2) and the transported fields (not collective: the membrane is
    replicated).
    """
    edges, nn = state.edge_nodes, state.nn
    x = state.positions() if positions is None else positions
    tangent, normal = state.frame(x)
    moved_t = np.einsum("nd,nd->n", displacement, tangent)
    s, length = node_arclength(x[edges], state.order, edges, nn)
    shift = equidistribute(s, length, state.traversal, moved_t)
    new_pos = slide(x[edges], state.order, s + shift)
    area = enclosed_area(x[edges])
    for _ in range(2):
        gap = area - enclosed_area(new_pos[edges])
        perimeter = node_arclength(new_pos[edges], state.order, edges, nn)[1]
        new_pos = new_pos + (gap / perimeter) * normal
    alpha = 2 * np.pi * state.traversal / nn
    names = list(fields)
    columns = []
    for name in names:
        value = np.asarray(fields[name], float).reshape(nn, -1)
        if name == lifted:
            psi = _wrap(value[:, 0] - alpha)
            at = np.argsort(state.traversal)
            psi[at] = np.unwrap(psi[at])
            value = psi[:, None]
        columns.append(value)
    values = np.concatenate(columns, axis=1)
    slope = np.zeros((len(edges), values.shape[1]))
    if lifted in names:
        k = names.index(lifted)
        slope[:, sum(c.shape[1] for c in columns[:k])] = 2 * np.pi / len(edges)
    curve = x[edges]
    new = transport.remap(values, lambda f: slide(curve, state.order, s + f * shift), shift,
                          slope=slope)
    out, col = {}, 0
    for name, value in zip(names, columns, strict=True):
        width = value.shape[1]
        part = new[:, col:col + width]
        col += width
        out[name] = part.reshape(np.shape(fields[name]))
    if lifted in out:
        out[lifted] = _wrap(out[lifted] + alpha)
    return new_pos, out


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to ``[-pi, pi)``."""
    return np.mod(np.asarray(angle) + np.pi, 2 * np.pi) - np.pi
