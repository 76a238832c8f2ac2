"""Vectorized geometric measures of straight-sided triangles.

Every function takes the vertices of ``ncells`` triangles as one array of shape
``(ncells, 3, 2)`` (``xy[c, i]`` is vertex ``i`` of cell ``c``; a trailing coordinate
axis longer than 2, e.g. ``z = 0`` from gmsh, is accepted and ignored) and returns one
value, or one row, per cell. Nothing loops in Python, so the functions are cheap
enough to run on every accepted step of a moving mesh.

For curved (P2/P3) cells pass the three corner vertices: the measures then describe
the straight-sided cell spanned by them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "QUALITY_NORMALIZATION",
    "edge_lengths",
    "gather_vertices",
    "signed_areas",
    "triangle_quality",
    "unique_edges",
]

#: ``4*sqrt(3)``: makes the shape measure equal to 1 for an equilateral triangle.
QUALITY_NORMALIZATION = 4.0 * np.sqrt(3.0)


def _as_triangles(xy: ArrayLike) -> NDArray[np.float64]:
    """Return ``xy`` as a float array of shape ``(ncells, 3, 2)``."""
    arr = np.asarray(xy, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1] != 3 or arr.shape[2] < 2:
        raise ValueError(f"expected triangle vertices of shape (ncells, 3, 2), got {arr.shape}")
    return arr[:, :, :2]


def signed_areas(xy: ArrayLike) -> NDArray[np.float64]:
    """Signed area of each triangle.

    Parameters
    ----------
    xy : array_like, shape (ncells, 3, 2)
        Vertex coordinates.

    Returns
    -------
    numpy.ndarray, shape (ncells,)
        ``0.5 * ((x1 - x0) (y2 - y0) - (x2 - x0) (y1 - y0))``: positive for
        counter-clockwise vertices, negative for inverted (clockwise) cells, zero for
        degenerate ones.
    """
    t = _as_triangles(xy)
    e1 = t[:, 1] - t[:, 0]
    e2 = t[:, 2] - t[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def edge_lengths(xy: ArrayLike) -> NDArray[np.float64]:
    """Lengths of the three edges of each triangle.

    ``xy``: the vertex coordinates, shape ``(ncells, 3, 2)``, as for :func:`signed_areas`.

    Returns
    -------
    numpy.ndarray, shape (ncells, 3)
        Column ``i`` is the length of the edge from vertex ``i`` to vertex
        ``(i + 1) % 3``, i.e. the edges ``(0, 1)``, ``(1, 2)`` and ``(2, 0)``.
    """
    t = _as_triangles(xy)
    d = np.roll(t, -1, axis=1) - t
    return np.hypot(d[:, :, 0], d[:, :, 1])


def triangle_quality(xy: ArrayLike) -> NDArray[np.float64]:
    """Compute the normalized shape measure of each triangle.

    ``xy``: the vertex coordinates, shape ``(ncells, 3, 2)``, as for :func:`signed_areas`.

    Returns
    -------
    numpy.ndarray, shape (ncells,)
        ``q = 4 sqrt(3) A / (l0^2 + l1^2 + l2^2)`` with the *signed* area ``A``:
        ``q = 1`` for an equilateral triangle, ``q -> 0`` for a degenerate one and
        ``q < 0`` for an inverted one. A right triangle with legs ``a >= b`` has
        ``q = sqrt(3) a b / (a^2 + b^2)``, about ``sqrt(3) b / a`` when thin. Cells of
        zero size (all edges zero) get ``q = 0``.

    Notes
    -----
    The measure is invariant under translation, rotation and uniform scaling, so it
    may be evaluated in any length unit.
    """
    t = _as_triangles(xy)
    area = signed_areas(t)
    l2 = np.sum(edge_lengths(t) ** 2, axis=1)
    q = np.zeros_like(area)
    nz = l2 > 0.0
    q[nz] = QUALITY_NORMALIZATION * area[nz] / l2[nz]
    return q


def gather_vertices(points: ArrayLike, cells: ArrayLike) -> NDArray[np.float64]:
    """Collect the corner coordinates of each cell.

    Parameters
    ----------
    points : array_like, shape (npoints, d)
        Node coordinates, ``d >= 2`` (only the first two columns are used).
    cells : array_like of int, shape (ncells, m)
        Node indices of each cell, corner nodes first (``m >= 3``: the columns past
        the third, e.g. the high-order nodes of a P2/P3 cell, are ignored).

    Returns
    -------
    numpy.ndarray, shape (ncells, 3, 2)
        The array expected by the other functions of this module.
    """
    pts = np.asarray(points, dtype=np.float64)[:, :2]
    conn = np.asarray(cells, dtype=np.int64)
    if conn.ndim != 2 or conn.shape[1] < 3:
        raise ValueError(f"expected cells of shape (ncells, >=3), got {conn.shape}")
    return pts[conn[:, :3]]


def unique_edges(cells: ArrayLike) -> NDArray[np.int64]:
    """Return the unique undirected edges of a triangle mesh.

    Parameters
    ----------
    cells : array_like of int, shape (ncells, m)
        Node indices of each cell, corner nodes first (``m >= 3``).

    Returns
    -------
    numpy.ndarray of int64, shape (nedges, 2)
        Each edge once, as ``(smaller index, larger index)``, sorted
        lexicographically.
    """
    conn = np.asarray(cells, dtype=np.int64)
    if conn.ndim != 2 or conn.shape[1] < 3:
        raise ValueError(f"expected cells of shape (ncells, >=3), got {conn.shape}")
    c = conn[:, :3]
    pairs = np.concatenate([c[:, [0, 1]], c[:, [1, 2]], c[:, [2, 0]]], axis=0)
    pairs.sort(axis=1)
    if pairs.shape[0] == 0:
        return pairs.reshape(0, 2)
    return np.unique(pairs, axis=0)
