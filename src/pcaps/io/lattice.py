"""Lagrange node lattices of triangles: pcaps' ordering, sub-triangles, VTK's ordering."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: VTK cell type of an arbitrary-order Lagrange triangle (vtkCellType.h).
VTK_LAGRANGE_TRIANGLE = 69

def _check_degree(k: int) -> int:
    if isinstance(k, bool) or int(k) != k or int(k) not in (1, 2, 3):
        raise ValueError(f"Lagrange degree k must be 1, 2 or 3, got {k!r}")
    return int(k)


def _lattice_indices(k: int) -> NDArray[np.int64]:
    """Integer lattice coordinates (i, j) = k (xi, eta) of the nodes, in order."""
    k = _check_degree(k)
    ij = [(0, 0), (k, 0), (0, k)]
    ij += [(j, 0) for j in range(1, k)]  # edge 0 -> 1
    ij += [(k - j, j) for j in range(1, k)]  # edge 1 -> 2
    ij += [(0, k - j) for j in range(1, k)]  # edge 2 -> 0
    if k == 3:
        ij.append((1, 1))  # the single interior node
    return np.array(ij, dtype=np.int64)


def lagrange_lattice(k: int) -> NDArray[np.float64]:
    """Return the reference coordinates of the degree-``k`` Lagrange nodes.

    Parameters
    ----------
    k : int
        Polynomial degree, 1, 2 or 3.

    Returns
    -------
    numpy.ndarray
        Array of shape ``(nn, 2)``, ``nn = (k+1)(k+2)/2``, on the reference
        triangle (0,0), (1,0), (0,1): the three vertices, then for each edge
        (0->1), (1->2), (2->0) its ``k-1`` nodes at equal spacing from the edge's
        first vertex to its second, then the interior node (k = 3: (1/3, 1/3)).
    """
    return _lattice_indices(k).astype(np.float64) / float(k)


def subtriangulation(k: int) -> NDArray[np.int64]:
    """Split the degree-``k`` Lagrange lattice into ``k**2`` P1 triangles.

    ``k``: the polynomial degree, 1, 2 or 3 (as for :func:`lagrange_lattice`).

    Returns
    -------
    numpy.ndarray
        Int array of shape ``(k**2, 3)`` of node indices into
        :func:`lagrange_lattice`; every sub-triangle is counter-clockwise on the
        reference cell. The ``k(k+1)/2`` upright triangles come first, then the
        ``k(k-1)/2`` inverted ones. On a straight cell they tile it exactly, each
        with area ``|T| / k**2``.
    """
    ij = _lattice_indices(k)
    index = {(int(i), int(j)): n for n, (i, j) in enumerate(ij)}
    tris = []
    for j in range(k):
        for i in range(k - j):
            tris.append((index[i, j], index[i + 1, j], index[i, j + 1]))
    for j in range(k - 1):
        for i in range(k - 1 - j):
            tris.append((index[i + 1, j], index[i + 1, j + 1], index[i, j + 1]))
    return np.array(tris, dtype=np.int64)


def _vtk_lagrange_triangle_pcoords(k: int) -> NDArray[np.float64]:
    """Parametric node coordinates of a VTK Lagrange triangle of order ``k``.

    This re-implements ``vtkHigherOrderTriangle::SetParametricCoords`` (VTK 9):
    the nodes come in nested triangular "shells"; for each shell its three
    vertices, then for each edge e = 0, 1, 2 (edge e joins vertex e to vertex
    e+1 mod 3) its ``ord - 1`` nodes walking away from vertex e; then the next
    shell (order ``ord - 3``, shrunk into the interior), and a last single
    centre node when the remaining order is 0.
    """
    pts: list[tuple[float, float]] = []
    lo, hi, order = 0.0, float(k), k
    while order > 0:
        pts += [(lo / k, lo / k), (hi / k, lo / k), (lo / k, hi / k)]
        if order > 1:
            for dim in range(3):
                p = [0.0, 0.0, 0.0]
                p[dim] = p[(dim + 1) % 3] = lo / k
                p[(dim + 2) % 3] = hi / k
                for _ in range(order - 1):
                    p[dim] += 1.0 / k
                    p[(dim + 2) % 3] -= 1.0 / k
                    pts.append((p[0], p[1]))
        hi -= 2.0
        lo += 1.0
        order -= 3
    if order == 0:
        pts.append((lo / k, lo / k))
    return np.array(pts, dtype=np.float64)


def vtk_lagrange_triangle_permutation(k: int) -> NDArray[np.int64]:
    """Permutation from pcaps' node ordering to VTK's Lagrange triangle ordering.

    ``k``: the polynomial degree, 1, 2 or 3 (as for :func:`lagrange_lattice`).

    Returns
    -------
    numpy.ndarray
        ``perm`` such that VTK node ``i`` is pcaps node ``perm[i]``.

    Notes
    -----
    VTK (``vtkHigherOrderTriangle``, used by ``vtkLagrangeTriangle``) orders the
    nodes as: vertices (0,0), (1,0), (0,1); edge 0 (vertex 0 -> 1), edge 1
    (1 -> 2), edge 2 (2 -> 0), each walked from its first vertex; then the
    interior nodes as a nested triangle of order ``k - 3`` (a single centroid
    for k = 3). For ``k <= 3`` this coincides with :func:`lagrange_lattice`
    everywhere, interior included, so the permutation is the identity. It is
    computed by matching coordinates (not assumed), so a change on either side
    would show up here and in the tests.
    """
    ours = lagrange_lattice(k)
    vtk = _vtk_lagrange_triangle_pcoords(k)
    dist = np.abs(vtk[:, None, :] - ours[None, :, :]).sum(axis=2)
    perm = np.argmin(dist, axis=1)
    if not np.allclose(dist[np.arange(len(perm)), perm], 0.0, atol=1e-12) or len(
        set(perm.tolist())
    ) != len(ours):
        raise RuntimeError(f"VTK and pcaps Lagrange nodes of degree {k} do not match")
    return perm.astype(np.int64)


