"""Lagrange elements of degree 1-3 and quadrature on the reference tetrahedron.

Node ordering (shared with the 3-D DOF layouts, :mod:`pcaps.fem.space3d`), reference
vertices ``(0,0,0), (1,0,0), (0,1,0), (0,0,1)``:

* the four vertices;
* for each edge of :data:`TET_EDGES` -- ``(0,1), (1,2), (2,0), (0,3), (1,3), (2,3)`` --
  its ``k-1`` nodes equally spaced from the edge's first vertex to its second;
* for each face of :data:`TET_FACES` (face ``i`` is the one opposite vertex ``i``) its
  ``(k-1)(k-2)/2`` nodes: for ``k = 3`` the face's centroid;
* the interior nodes (none for ``k <= 3``).

The nodal basis is the inverse of the Vandermonde matrix of the monomials, exact and well
conditioned for ``k <= 3``, as on the triangle (:mod:`pcaps.fem.element`).
"""

from __future__ import annotations

from functools import cache

import numpy as np
from scipy.special import roots_jacobi

#: the reference edges, in DOF order (first vertex -> second vertex)
TET_EDGES = ((0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3))
#: the reference faces, face ``i`` opposite vertex ``i`` (vertices increasing)
TET_FACES = ((1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2))
#: reference vertices
TET_VERTICES = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0],
                         [0.0, 0.0, 1.0]])


def tetrahedron_nodes(k: int) -> np.ndarray:
    """Return the reference nodes of the degree-``k`` Lagrange tetrahedron, (nn, 3)."""
    if k not in (1, 2, 3):
        raise ValueError(f"Lagrange degree must be 1, 2 or 3, got {k}")
    verts = TET_VERTICES
    nodes = [v for v in verts]
    for a, b in TET_EDGES:
        for s in range(1, k):
            t = s / k
            nodes.append((1 - t) * verts[a] + t * verts[b])
    if k == 3:
        for face in TET_FACES:
            nodes.append(verts[list(face)].mean(axis=0))
    return np.array(nodes)


def _monomials_3d(k: int) -> list[tuple[int, int, int]]:
    return [(i, j, d - i - j) for d in range(k + 1) for i in range(d, -1, -1)
            for j in range(d - i, -1, -1)]


class LagrangeTetrahedron:
    """Nodal Lagrange element of degree ``k`` on the reference tetrahedron.

    Parameters
    ----------
    k : int
        Polynomial degree, 1, 2 or 3.
    """

    dim = 3

    def __init__(self, k: int):
        self.degree = k
        self.nodes = tetrahedron_nodes(k)
        self.ndofs = len(self.nodes)
        self._powers = _monomials_3d(k)
        self._coeffs = np.linalg.inv(self._vandermonde(self.nodes))

    @property
    def dofs_per_entity(self) -> tuple[int, int, int, int]:
        """DOFs per vertex, edge, face and cell interior."""
        k = self.degree
        return 1, k - 1, (k - 1) * (k - 2) // 2, (k - 1) * (k - 2) * (k - 3) // 6

    def _vandermonde(self, pts: np.ndarray) -> np.ndarray:
        x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
        return np.stack([x**i * y**j * z**m for i, j, m in self._powers], axis=1)

    def tabulate(self, pts: np.ndarray) -> np.ndarray:
        """Return basis values at reference points, shape (npts, ndofs)."""
        pts = np.atleast_2d(pts)
        return self._vandermonde(pts) @ self._coeffs

    def tabulate_gradients(self, pts: np.ndarray) -> np.ndarray:
        """Return reference gradients at points, shape (npts, ndofs, 3)."""
        pts = np.atleast_2d(pts)
        x = [pts[:, 0], pts[:, 1], pts[:, 2]]
        out = []
        for d in range(3):
            cols = []
            for powers in self._powers:
                p = powers[d]
                if p == 0:
                    cols.append(0.0 * x[0])
                    continue
                term = p * x[d] ** (p - 1)
                for e in range(3):
                    if e != d:
                        term = term * x[e] ** powers[e]
                cols.append(term)
            out.append(np.stack(cols, axis=1) @ self._coeffs)
        return np.stack(out, axis=2)


@cache
def tetrahedron_rule(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Collapsed Gauss-Jacobi rule on the reference tetrahedron exact for ``degree``.

    The Duffy map ``x = s, y = (1-s) t, z = (1-s)(1-t) r`` has the Jacobian
    ``(1-s)^2 (1-t)``, absorbed by Gauss-Jacobi weights in ``s`` and ``t``; with ``n``
    points per direction every polynomial of total degree ``2n - 1`` is integrated
    exactly.  Weights sum to the reference volume 1/6.

    Returns
    -------
    points : ndarray, shape (nq, 3)
    weights : ndarray, shape (nq,)
    """
    n = max(1, (degree + 2) // 2)
    s, ws = roots_jacobi(n, 2.0, 0.0)
    t, wt = roots_jacobi(n, 1.0, 0.0)
    r, wr = np.polynomial.legendre.leggauss(n)
    s, ws = 0.5 * (s + 1.0), ws / 8.0
    t, wt = 0.5 * (t + 1.0), wt / 4.0
    r, wr = 0.5 * (r + 1.0), wr / 2.0
    S, T, R = (a.ravel() for a in np.meshgrid(s, t, r, indexing="ij"))
    W = (ws[:, None, None] * wt[None, :, None] * wr[None, None, :]).ravel()
    pts = np.stack([S, (1.0 - S) * T, (1.0 - S) * (1.0 - T) * R], axis=1)
    return pts, W
