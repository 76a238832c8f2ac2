"""Lagrange elements of degree 1-3 on the reference triangle and the reference segment.

Node ordering (shared with :mod:`pcaps.io`):

* triangle, reference vertices ``(0, 0), (1, 0), (0, 1)``: the three vertices; then for
  each edge ``(0->1), (1->2), (2->0)`` its ``k-1`` nodes equally spaced from the edge's
  first vertex to its second; then the interior nodes (``k = 3``: the centroid);
* segment ``[0, 1]``: the two end points ``0, 1``, then the ``k-1`` interior nodes in
  increasing order.

The nodal basis is obtained by inverting the Vandermonde matrix of the monomials, which
is exact and well conditioned for ``k <= 3``.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np


def triangle_nodes(k: int) -> np.ndarray:
    """Return the reference nodes of the degree-``k`` Lagrange triangle, shape (nn, 2)."""
    if k not in (1, 2, 3):
        raise ValueError(f"Lagrange degree must be 1, 2 or 3, got {k}")
    verts = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    nodes = [v for v in verts]
    for a, b in ((0, 1), (1, 2), (2, 0)):
        for s in range(1, k):
            t = s / k
            nodes.append((1 - t) * verts[a] + t * verts[b])
    if k == 3:
        nodes.append(np.array([1.0 / 3.0, 1.0 / 3.0]))
    return np.array(nodes)


def line_nodes(k: int) -> np.ndarray:
    """Return the reference nodes of the degree-``k`` Lagrange segment, shape (k+1,)."""
    if k not in (1, 2, 3):
        raise ValueError(f"Lagrange degree must be 1, 2 or 3, got {k}")
    return np.array([0.0, 1.0] + [s / k for s in range(1, k)])


def _monomials_2d(k: int) -> list[tuple[int, int]]:
    return [(i, d - i) for d in range(k + 1) for i in range(d, -1, -1)]


class LagrangeTriangle:
    """Nodal Lagrange element of degree ``k`` on the reference triangle.

    Parameters
    ----------
    k : int
        Polynomial degree, 1, 2 or 3.
    """

    dim = 2

    def __init__(self, k: int):
        self.degree = k
        self.nodes = triangle_nodes(k)
        self.ndofs = len(self.nodes)
        self._powers = _monomials_2d(k)
        vander = self._vandermonde(self.nodes)
        self._coeffs = np.linalg.inv(vander)  # columns: basis functions

    @property
    def dofs_per_entity(self) -> tuple[int, int, int]:
        """DOFs per vertex, per edge and per cell interior."""
        k = self.degree
        return 1, k - 1, (k - 1) * (k - 2) // 2

    def _vandermonde(self, pts: np.ndarray) -> np.ndarray:
        x, y = pts[:, 0], pts[:, 1]
        return np.stack([x**i * y**j for i, j in self._powers], axis=1)

    def tabulate(self, pts: np.ndarray) -> np.ndarray:
        """Return basis values at reference points, shape (npts, ndofs)."""
        pts = np.atleast_2d(pts)
        return self._vandermonde(pts) @ self._coeffs

    def tabulate_gradients(self, pts: np.ndarray) -> np.ndarray:
        """Return reference gradients at points, shape (npts, ndofs, 2)."""
        pts = np.atleast_2d(pts)
        x, y = pts[:, 0], pts[:, 1]
        dx = np.stack([i * x ** max(i - 1, 0) * y**j if i > 0 else 0.0 * x
                       for i, j in self._powers], axis=1)
        dy = np.stack([j * x**i * y ** max(j - 1, 0) if j > 0 else 0.0 * x
                       for i, j in self._powers], axis=1)
        return np.stack([dx @ self._coeffs, dy @ self._coeffs], axis=2)


class LagrangeLine:
    """Nodal Lagrange element of degree ``k`` on the reference segment [0, 1].

    Parameters
    ----------
    k : int
        Polynomial degree, 1, 2 or 3.
    """

    dim = 1

    def __init__(self, k: int):
        self.degree = k
        self.nodes = line_nodes(k)
        self.ndofs = k + 1
        vander = np.vander(self.nodes, k + 1, increasing=True)
        self._coeffs = np.linalg.inv(vander)

    def tabulate(self, pts: np.ndarray) -> np.ndarray:
        """Return basis values at reference points, shape (npts, ndofs)."""
        pts = np.atleast_1d(pts)
        return np.vander(pts, self.degree + 1, increasing=True) @ self._coeffs

    def tabulate_derivatives(self, pts: np.ndarray) -> np.ndarray:
        """Return reference derivatives at points, shape (npts, ndofs)."""
        pts = np.atleast_1d(pts)
        k = self.degree
        d = np.stack([i * pts ** max(i - 1, 0) if i > 0 else 0.0 * pts
                      for i in range(k + 1)], axis=1)
        return d @ self._coeffs

    @cached_property
    def edge_node_parameters(self) -> np.ndarray:
        """Parameters in (0, 1) of the interior nodes, in node order."""
        return self.nodes[2:]
