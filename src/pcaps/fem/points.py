"""Point location and evaluation of layout fields at physical points (collective).

:class:`PointLocator` finds, once, the cell and the reference coordinates of each point
among the rank's local cells: candidates are the cells whose straight corner triangle
contains the point up to :data:`CANDIDATE_TOLERANCE` in barycentric coordinates (a curved
P2/P3 cell bulges beyond its corner triangle), then Newton's method on the isoparametric
map gives the reference coordinates, accepted within :data:`INSIDE_TOLERANCE`.  A point
on an edge or a vertex takes the mean of the values (and of the gradients, which jump
there) of all the cells that hold it, on the lowest rank that holds it, so the result
does not depend on the partition; every rank receives every value.
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

from pcaps.fem.element import LagrangeTriangle

#: barycentric slack of the candidate cells (curved cells bulge beyond their corners)
CANDIDATE_TOLERANCE = 0.25
#: reference-coordinate slack of an accepted point after Newton's method
INSIDE_TOLERANCE = 1e-9


class PointLocator:
    """Cells and reference coordinates of points of a mesh (collective on its comm).

    Parameters
    ----------
    mesh : pcaps.mesh.plex.Mesh
        The mesh (its current geometry).
    points : array_like (npts, 2)
        Points in mesh units.

    Raises
    ------
    ValueError
        On every rank, naming the points that no rank holds.
    """

    def __init__(self, mesh, points):
        self.mesh = mesh
        pts = np.atleast_2d(np.asarray(points, float))
        self.points = pts
        x = mesh.cell_coords
        xv = x[:, :3]
        a = xv[:, 1] - xv[:, 0]
        b = xv[:, 2] - xv[:, 0]
        det = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        geom = LagrangeTriangle(mesh.order)
        n = len(pts)
        tol = CANDIDATE_TOLERANCE
        pairs: list[tuple[int, int, float, float]] = []      # (point, cell, r, s)
        for i, p in enumerate(pts):
            d = p - xv[:, 0]
            r = (d[:, 0] * b[:, 1] - d[:, 1] * b[:, 0]) / det
            s = (a[:, 0] * d[:, 1] - a[:, 1] * d[:, 0]) / det
            for c in np.flatnonzero((r >= -tol) & (s >= -tol) & (r + s <= 1 + tol)):
                xr = np.array([r[c], s[c]])
                for _ in range(12):
                    res = geom.tabulate(xr[None])[0] @ x[c] - p
                    jac = np.einsum("nd,ne->de", x[c], geom.tabulate_gradients(xr[None])[0])
                    xr = xr - np.linalg.solve(jac, res)
                e = INSIDE_TOLERANCE
                if xr[0] >= -e and xr[1] >= -e and xr.sum() <= 1 + e:
                    pairs.append((i, int(c), float(xr[0]), float(xr[1])))
        found = np.zeros(n, bool)
        if pairs:
            found[[q[0] for q in pairs]] = True
        mcomm = mesh.comm.tompi4py()
        rank = np.where(found, mcomm.rank, mcomm.size)
        winner = np.empty_like(rank)
        mcomm.Allreduce(rank, winner, op=MPI.MIN)
        if np.any(winner == mcomm.size):
            raise ValueError(f"points outside the mesh (mesh units): "
                             f"{pts[winner == mcomm.size].tolist()}")
        keep = [q for q in pairs if winner[q[0]] == mcomm.rank]
        self.point = np.array([q[0] for q in keep], dtype=int)
        self.cell = np.array([q[1] for q in keep], dtype=int)
        self.ref = np.array([q[2:] for q in keep], float).reshape(-1, 2)
        count = np.bincount(self.point, minlength=n).astype(float)
        self.weight = 1.0 / count[self.point] if len(keep) else np.zeros(0)
        if len(keep):
            jac = np.einsum("pnd,pne->pde", x[self.cell], geom.tabulate_gradients(self.ref))
            self.inv = np.linalg.inv(jac)
        else:
            self.inv = np.zeros((0, 2, 2))

    def evaluate(self, fld, local: np.ndarray, gradient: bool = False):
        """Values (npts, ncomp) [and gradients (npts, ncomp, 2)] of a field (collective).

        Parameters
        ----------
        fld : pcaps.fem.space.Field
            A cell field of a layout on this mesh.
        local : ndarray
            The layout's local array.
        gradient : bool
            Also return the gradients.
        """
        el = LagrangeTriangle(fld.degree)
        u = fld.cell_values(local)[self.cell]                       # (p, nn, ncomp)
        val = np.einsum("pn,pnk->pk", el.tabulate(self.ref), u)
        n, k = len(self.points), fld.ncomp
        parts = [val]
        if gradient:
            gref = np.einsum("pnb,pnk->pkb", el.tabulate_gradients(self.ref), u)
            parts.append(np.einsum("pkb,pba->pka", gref, self.inv).reshape(len(self.cell),
                                                                            2 * k))
        both = np.concatenate(parts, axis=1)
        buf = np.zeros((n, both.shape[1]))
        np.add.at(buf, self.point, both * self.weight[:, None])
        out = np.zeros_like(buf)
        self.mesh.comm.tompi4py().Allreduce(buf, out, op=MPI.SUM)
        if not gradient:
            return out[:, :k]
        return out[:, :k], out[:, k:].reshape(n, k, 2)
