"""Distributed triangle meshes on DMPlex with an isoparametric P1-P3 geometry.

A :class:`Mesh` wraps an interpolated, distributed ``DMPlex`` read from a gmsh file and
extracts, once, the arrays the kernels need: counter-clockwise cell vertices, the cell
edges in reference order, edge cones, region tags (``Cell Sets``) and curve tags
(``Face Sets``, see :mod:`pcaps.mesh.labels`).  The geometry is a vector Lagrange field of
degree ``order`` in the mesh's own DOF layout; the high-order nodes of interface edges lie
on the exact :class:`~pcaps.mesh.curve.EllipseCurve`, so that mesh motion can later update
it like any other field.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from petsc4py import PETSc

from pcaps._kernels import plex as _plex
from pcaps.fem.element import LagrangeLine, LagrangeTriangle
from pcaps.mesh import labels
from pcaps.mesh.curve import EllipseCurve, NodalCurve

if _plex.petsc_int_size() != 4:  # pragma: no cover - depends on the PETSc build
    raise ImportError("pcaps kernels need a PETSc with 32-bit PetscInt")


def affine_flags(cell_coords: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """Return flags (uint8) of the cells whose nodes are the affine map of their vertices.

    ``cell_coords`` (ncells, nn, dim) in reference node order (the vertices first),
    ``nodes`` (nn, dim) the reference nodes; a cell is affine when its nodes coincide,
    to round-off relative to its size, with the linear interpolation of its vertices
    (triangles and tetrahedra alike).
    """
    x = cell_coords
    nv = nodes.shape[1] + 1
    bary = np.concatenate([1.0 - nodes.sum(axis=1, keepdims=True), nodes], axis=1)
    lin = np.matmul(bary[None], x[:, :nv])
    size = np.abs(x[:, 1:nv] - x[:, :1]).max(axis=(1, 2))
    dev = np.abs(x - lin).max(axis=(1, 2))
    return (dev <= 1e-12 * size).astype(np.uint8)


def _label_values(dm: PETSc.DMPlex, name: str, start: int, end: int) -> np.ndarray:
    """Per-point label value on [start, end), -1 where unlabelled (local)."""
    out = np.full(end - start, -1, dtype=np.int32)
    if not dm.hasLabel(name):
        return out
    label = dm.getLabel(name)
    for value in label.getValueIS().getIndices():
        pts = label.getStratumIS(int(value)).getIndices()
        pts = pts[(pts >= start) & (pts < end)]
        out[pts - start] = value
    return out


class Mesh:
    """A distributed 2-D triangle mesh with an isoparametric geometry of degree ``order``.

    Use :meth:`from_file`.  Attributes (all local to the calling rank):

    ``cell_vertices`` (ncells, 3) vertex points, counter-clockwise; ``cell_edges``
    (ncells, 3) edge points of the reference edges (v0,v1), (v1,v2), (v2,v0);
    ``edge_cone`` (nedges, 2) the vertex points of each edge; ``cell_region`` (ncells,)
    ``Cell Sets`` tag; ``edge_tag`` (nedges,) ``Face Sets`` tag (-1 inside);
    ``vertex_xy`` (nvertices, 2) vertex coordinates; ``point_owned`` (npoints,) bool;
    ``geometry`` the :class:`~pcaps.fem.space.Field` of the coordinates and
    ``cell_coords`` (ncells, ngeom, 2) its nodal values per cell.

    Parameters
    ----------
    dm : petsc4py.PETSc.DMPlex
        Interpolated, already distributed plex.
    order : int
        Geometry degree (1, 2 or 3).
    curve : EllipseCurve or None
        Exact interface curve, in the mesh's (scaled) units.
    """

    def __init__(self, dm: PETSc.DMPlex, order: int = 3,
                 curve: EllipseCurve | NodalCurve | None = None):
        self.dm = dm
        self.comm = dm.getComm()
        self.order = order
        self.curve = curve
        self.c_range = dm.getHeightStratum(0)
        self.e_range = dm.getDepthStratum(1)
        self.v_range = dm.getDepthStratum(0)
        self.chart = dm.getChart()
        v0, v1 = self.v_range
        coords = dm.getCoordinatesLocal().getArray()
        offs = _plex.point_offsets(dm.getCoordinateSection(), v0, v1)
        self.vertex_xy = np.ascontiguousarray(
            np.stack([coords[offs], coords[offs + 1]], axis=1))
        self.cell_vertices, self.cell_edges = _plex.triangle_topology(
            dm, self.c_range[0], self.c_range[1], self.e_range[0], v0, self.vertex_xy)
        self.edge_cone = _plex.edge_vertices(dm, *self.e_range)
        self.cell_region = _label_values(dm, "Cell Sets", *self.c_range)
        self.edge_tag = _label_values(dm, "Face Sets", *self.e_range)
        self.point_owned = self._owned_points()
        self._interface_setup()
        from pcaps.fem.space import FieldSpec, Layout

        self.geometry_layout = Layout(self, [FieldSpec("x", order, 2)])
        self.geometry = self.geometry_layout.fields["x"]
        self.coordinates_local = np.zeros(self.geometry_layout.local_size)
        self._affine: np.ndarray | None = None
        self.set_geometry(self._build_geometry())

    # -- construction ---------------------------------------------------------------
    @classmethod
    def from_file(cls, path: str | Path, comm=None, order: int = 3,
                  curve: EllipseCurve | NodalCurve | None = None, scale: float = 1.0,
                  partitioner: str = "ptscotch") -> Mesh:
        """Read a gmsh file on rank 0, distribute it and build the geometry.

        Collective on ``comm``.

        Parameters
        ----------
        path : str or Path
            gmsh ``.msh`` file (4.1 or 2.2), order 1.
        comm : petsc4py.PETSc.Comm or mpi4py communicator, optional
            Communicator (default ``PETSc.COMM_WORLD``).
        order : int
            Geometry degree.
        curve : EllipseCurve, optional
            Interface curve in the file's units.
        scale : float
            The mesh is used in units of ``scale`` (coordinates are divided by it).
        partitioner : str
            PETSc partitioner type.
        """
        comm = PETSc.COMM_WORLD if comm is None else comm
        dm = PETSc.DMPlex().createFromFile(str(path), comm=comm, interpolate=True)
        if scale != 1.0:
            cvec = dm.getCoordinatesLocal()
            cvec.scale(1.0 / scale)
            dm.setCoordinatesLocal(cvec)
        if dm.getComm().getSize() > 1:
            part = dm.getPartitioner()
            part.setType(partitioner)
            part.setFromOptions()
            dm.distribute()
        if curve is not None and scale != 1.0:
            curve = curve.scaled(1.0 / scale)
        return cls(dm, order=order, curve=curve)

    def _owned_points(self) -> np.ndarray:
        p0, p1 = self.chart
        owned = np.ones(p1 - p0, dtype=bool)
        if self.comm.getSize() == 1:
            return owned
        try:
            _, ilocal, _ = self.dm.getPointSF().getGraph()
        except ValueError:  # empty graph on this rank
            ilocal = None
        if ilocal is not None and len(ilocal):
            owned[np.asarray(ilocal) - p0] = False
        return owned

    def _interface_setup(self) -> None:
        e0 = self.e_range[0]
        v0 = self.v_range[0]
        iface = np.flatnonzero(self.edge_tag == labels.INTERFACE)
        self.interface_edges = iface + e0
        cone = self.edge_cone[iface]
        if self.curve is not None and len(iface):
            # orient each curve element counter-clockwise (inner region on its left)
            ta = self.curve.parameter(self.vertex_xy[cone[:, 0] - v0])
            tb = self.curve.parameter(self.vertex_xy[cone[:, 1] - v0])
            dt = np.mod(tb - ta + np.pi, 2.0 * np.pi) - np.pi
            flip = dt < 0
        else:
            flip = np.zeros(len(iface), dtype=bool)
        self.interface_edge_flip = flip
        self.interface_edge_vertices = np.where(flip[:, None], cone[:, ::-1], cone)
        self.interface_vertices = np.unique(cone) if len(iface) else np.zeros(0, np.int32)
        self.interface_edge_owned = self.point_owned[self.interface_edges - self.chart[0]]

    def _build_geometry(self) -> np.ndarray:
        """Nodal geometry per cell: straight cells, interface edges on the exact curve."""
        k = self.order
        el = LagrangeTriangle(k)
        v0 = self.v_range[0]
        xv = self.vertex_xy[self.cell_vertices - v0]  # (nc, 3, 2)
        lam = np.stack([1 - el.nodes[:, 0] - el.nodes[:, 1], el.nodes[:, 0], el.nodes[:, 1]],
                       axis=1)  # barycentric coordinates of the nodes
        x = np.einsum("nv,cvd->cnd", lam, xv)
        if k == 1 or self.curve is None:
            return np.ascontiguousarray(x)
        fractions = np.arange(1, k) / k
        curved = self.edge_tag[self.cell_edges - self.e_range[0]] == labels.INTERFACE
        for local_edge, (a, b) in enumerate(((0, 1), (1, 2), (2, 0))):
            cells = np.flatnonzero(curved[:, local_edge])
            if not len(cells):
                continue
            pts = self.curve.interpolate_between(xv[cells, a], xv[cells, b], fractions)
            first = 3 + local_edge * (k - 1)
            x[cells, first:first + k - 1] = pts
        if k == 3:
            # interior node: (1/4) sum of edge nodes - (1/6) sum of vertices, which
            # reproduces any quadratic map (a blended, well-shaped curved cell)
            x[:, 9] = 0.25 * x[:, 3:9].sum(axis=1) - x[:, 0:3].sum(axis=1) / 6.0
        return np.ascontiguousarray(x)

    def set_geometry(self, cell_coords: np.ndarray) -> None:
        """Replace the geometry by new nodal positions per cell (local).

        Mesh motion goes through here, so that the coordinate field and everything
        derived from it (the affine-cell flags) stay consistent.
        """
        self.cell_coords = np.ascontiguousarray(cell_coords, dtype=float)
        self.geometry.set_cell_values(self.coordinates_local, self.cell_coords)
        self._affine = None

    def affine_cells(self) -> np.ndarray:
        """Return flags (uint8) of cells whose geometry is affine (straight), cached.

        A cell is affine when its geometry nodes coincide, to round-off relative to its
        size, with the linear interpolation of its vertices; the element kernels then use
        the exact tensor representation instead of point-by-point quadrature.
        """
        if self._affine is None:
            x = self.cell_coords
            if self.order == 1:
                self._affine = np.ones(x.shape[0], dtype=np.uint8)
            else:
                self._affine = affine_flags(x, LagrangeTriangle(self.order).nodes)
        assert self._affine is not None
        return self._affine

    def destroy(self) -> None:
        """Free the geometry layout and the plex (collective)."""
        self.geometry_layout.destroy()
        self.dm.destroy()

    # -- queries ---------------------------------------------------------------------
    @property
    def num_cells(self) -> int:
        """Number of local cells."""
        return self.c_range[1] - self.c_range[0]

    def global_num_cells(self) -> int:
        """Return the number of cells on all ranks (collective)."""
        return self.comm.tompi4py().allreduce(self.num_cells)

    def interface_coords(self) -> np.ndarray:
        """Geometry nodes of each local interface element, shape (nedges, k+1, 2).

        Node order: start vertex, end vertex (counter-clockwise), interior nodes.
        """
        k = self.order
        v0 = self.v_range[0]
        ends = self.vertex_xy[self.interface_edge_vertices - v0]
        if k == 1:
            return np.ascontiguousarray(ends)
        if self.curve is not None:
            mid = self.curve.interpolate_between(ends[:, 0], ends[:, 1], np.arange(1, k) / k)
        else:
            f = np.arange(1, k) / k
            mid = ends[:, None, 0] * (1 - f)[None, :, None] + ends[:, None, 1] * f[None, :, None]
        return np.ascontiguousarray(np.concatenate([ends, mid], axis=1))

    def curve_element(self) -> LagrangeLine:
        """Return the line element of the geometry on the interface."""
        return LagrangeLine(self.order)
