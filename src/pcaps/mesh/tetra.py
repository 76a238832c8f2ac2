"""Distributed tetrahedral meshes on DMPlex with an isoparametric P1-P3 geometry.

A :class:`TetMesh` wraps an interpolated, distributed 3-D ``DMPlex`` and extracts, once,
the arrays the 3-D kernels need: positively oriented cell vertices, the cell edges and
faces in reference order (:mod:`pcaps.fem.tetra`), edge cones, region tags
(``Cell Sets``) and boundary tags (``Face Sets``).  The geometry is a vector Lagrange
field of degree ``order`` in the mesh's own layout; the high-order nodes of faces tagged
as spheres (``spheres``: tag -> centre, radius) lie on the exact sphere, so curved walls
and particles are isoparametric.

Meshes come from a gmsh file (:meth:`TetMesh.from_file`) or, for verification, from the
Kuhn subdivision of a box into six tetrahedra per cube (:meth:`TetMesh.box`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from petsc4py import PETSc

from pcaps._kernels import plex as _plex
from pcaps.fem.space import FieldSpec
from pcaps.fem.tetra import TET_EDGES, TET_FACES, LagrangeTetrahedron
from pcaps.mesh.plex import _label_values, affine_flags

#: ``Face Sets`` tags of the six sides of a box mesh: x-, x+, y-, y+, z-, z+
BOX_SIDES = {"x-": 1, "x+": 2, "y-": 3, "y+": 4, "z-": 5, "z+": 6}

# the six tetrahedra of a cube along its main diagonal (corner index = x + 2y + 4z)
_KUHN = ((0, 1, 3, 7), (0, 1, 5, 7), (0, 2, 3, 7), (0, 2, 6, 7), (0, 4, 5, 7), (0, 4, 6, 7))


def box_cells(n, lower=(0.0, 0.0, 0.0), upper=(1.0, 1.0, 1.0)):
    """Vertices (nv, 3) and tetrahedra (6 n^3, 4) of the Kuhn subdivision of a box.

    ``n`` is the number of cubes per direction (an int or three ints).  The subdivision
    is conforming: every cube is split along the same main diagonal.
    """
    nx, ny, nz = (int(n),) * 3 if np.isscalar(n) else tuple(int(v) for v in n)
    axes = [np.linspace(lo, hi, m + 1) for lo, hi, m in zip(lower, upper, (nx, ny, nz),
                                                              strict=True)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    coords = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    index = np.arange(coords.shape[0]).reshape(nx + 1, ny + 1, nz + 1)
    i, j, k = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz),
                                              indexing="ij"))
    corners = np.stack([index[i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1)]
                        for c in range(8)], axis=1)
    cells = np.concatenate([corners[:, list(t)] for t in _KUHN], axis=0)
    return coords, cells.astype(np.int32)


def _tag_box_sides(dm: PETSc.DMPlex, lower, upper) -> None:
    """Put the boundary faces of a box plex in ``Face Sets`` (:data:`BOX_SIDES`)."""
    dm.createLabel("boundary")
    dm.markBoundaryFaces("boundary", 1)
    dm.createLabel("Face Sets")
    label = dm.getLabel("boundary")
    if not label.getStratumSize(1):
        return
    coords = dm.getCoordinatesLocal().getArray().reshape(-1, 3)
    v0 = dm.getDepthStratum(0)[0]
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    tol = 1e-9 * float(np.max(hi - lo))
    for face in label.getStratumIS(1).getIndices():
        pts = dm.getTransitiveClosure(int(face))[0]
        verts = pts[(pts >= v0) & (pts < dm.getDepthStratum(0)[1])] - v0
        centre = coords[verts].mean(axis=0)
        for axis in range(3):
            if abs(centre[axis] - lo[axis]) < tol:
                dm.setLabelValue("Face Sets", int(face), 2 * axis + 1)
            elif abs(centre[axis] - hi[axis]) < tol:
                dm.setLabelValue("Face Sets", int(face), 2 * axis + 2)


def _distribute(dm: PETSc.DMPlex, partitioner: str) -> None:
    if dm.getComm().getSize() > 1:
        part = dm.getPartitioner()
        part.setType(partitioner)
        part.setFromOptions()
        dm.distribute()


class TetMesh:
    """A distributed tetrahedral mesh with an isoparametric geometry of degree ``order``.

    Use :meth:`box` or :meth:`from_file`.  Attributes (local to the calling rank):
    ``strata`` the (start, end) points of depth 0-3 (vertices, edges, faces, cells);
    ``cell_vertices`` (ncells, 4), positively oriented; ``cell_edges`` (ncells, 6) and
    ``cell_faces`` (ncells, 4) in reference order; ``edge_cone`` (nedges, 2);
    ``cell_region`` (ncells,) and ``face_tag`` (nfaces,) label values (-1 where none);
    ``vertex_xyz`` (nvertices, 3); ``geometry`` the coordinate field and ``cell_coords``
    (ncells, ngeom, 3) its nodal values per cell.

    Parameters
    ----------
    dm : petsc4py.PETSc.DMPlex
        Interpolated, already distributed 3-D simplex plex.
    order : int
        Geometry degree (1, 2 or 3).
    spheres : dict, optional
        ``{face tag: (centre, radius)}``: tagged faces whose geometry nodes are put on
        the sphere (radial projection).
    """

    def __init__(self, dm: PETSc.DMPlex, order: int = 1, spheres: dict | None = None):
        if dm.getDimension() != 3:
            raise ValueError(f"TetMesh: a 3-D plex is needed, got dimension "
                             f"{dm.getDimension()}")
        self.dm = dm
        self.comm = dm.getComm()
        self.order = int(order)
        self.spheres = dict(spheres or {})
        self.chart = dm.getChart()
        self.strata = [dm.getDepthStratum(d) for d in range(4)]
        self.c_range = self.strata[3]
        v0, v1 = self.strata[0]
        coords = dm.getCoordinatesLocal().getArray()
        offs = _plex.point_offsets(dm.getCoordinateSection(), v0, v1)
        self.vertex_xyz = np.ascontiguousarray(
            np.stack([coords[offs], coords[offs + 1], coords[offs + 2]], axis=1))
        self.cell_vertices, self.cell_edges, self.cell_faces = _plex.tetrahedron_topology(
            dm, self.c_range[0], self.c_range[1], v0, self.vertex_xyz)
        self.edge_cone = _plex.edge_vertices(dm, *self.strata[1])
        self.cell_region = _label_values(dm, "Cell Sets", *self.c_range)
        self.face_tag = _label_values(dm, "Face Sets", *self.strata[2])
        from pcaps.fem.space3d import TetLayout

        self.geometry_layout = TetLayout(self, [FieldSpec("x", self.order, 3)])
        self.geometry = self.geometry_layout.fields["x"]
        self.coordinates_local = np.zeros(self.geometry_layout.local_size)
        self._affine: np.ndarray | None = None
        self.set_geometry(self._build_geometry())

    # -- construction ---------------------------------------------------------------
    @classmethod
    def box(cls, n, comm=None, order: int = 1, lower=(0.0, 0.0, 0.0),
            upper=(1.0, 1.0, 1.0), partitioner: str = "ptscotch") -> TetMesh:
        """Kuhn-subdivided box, built on rank 0 and distributed (collective).

        The sides are tagged in ``Face Sets`` by :data:`BOX_SIDES`.
        """
        comm = PETSc.COMM_WORLD if comm is None else comm
        if comm.getRank() == 0:
            coords, cells = box_cells(n, lower, upper)
        else:
            coords, cells = np.zeros((0, 3)), np.zeros((0, 4), np.int32)
        dm = PETSc.DMPlex().createFromCellList(3, cells, coords, interpolate=True, comm=comm)
        _tag_box_sides(dm, lower, upper)
        _distribute(dm, partitioner)
        return cls(dm, order=order)

    @classmethod
    def from_file(cls, path: str | Path, comm=None, order: int = 1,
                  spheres: dict | None = None, partitioner: str = "ptscotch") -> TetMesh:
        """Read a gmsh file (tetrahedra, order 1) on rank 0 and distribute it (collective)."""
        comm = PETSc.COMM_WORLD if comm is None else comm
        dm = PETSc.DMPlex().createFromFile(str(path), comm=comm, interpolate=True)
        _distribute(dm, partitioner)
        return cls(dm, order=order, spheres=spheres)

    def _build_geometry(self) -> np.ndarray:
        """Nodal geometry per cell: straight cells, tagged faces on their spheres."""
        k = self.order
        nodes = LagrangeTetrahedron(k).nodes
        bary = np.concatenate([1.0 - nodes.sum(axis=1, keepdims=True), nodes], axis=1)
        xv = self.vertex_xyz[self.cell_vertices - self.strata[0][0]]
        x = np.einsum("nv,cvd->cnd", bary, xv)
        if k == 1 or not self.spheres:
            return np.ascontiguousarray(x)
        # the nodes on tagged faces, as every rank holding them sees them (a cell may
        # touch a curved face only along an edge, its face on another rank)
        layout = self.geometry_layout
        cell_dofs = self.geometry.cell_local[:, ::3]                    # (nc, nn)
        on_sphere = np.zeros(x.shape[:2], bool)
        for tag, (centre, radius) in self.spheres.items():
            marked = np.zeros(layout.local_size, bool)
            marked[layout.boundary_dofs("x", [tag])] = True
            sel = marked[cell_dofs]
            sel[:, :4] = False                                          # vertices stay
            centre = np.asarray(centre, float)
            p = x[sel] - centre
            x[sel] = centre + radius * p / np.linalg.norm(p, axis=1, keepdims=True)
            on_sphere |= sel
        if k == 3:
            edge_nodes = {e: 4 + 2 * e + np.arange(2) for e in range(6)}
            # face nodes of the other faces: the blend that reproduces a quadratic map
            # of the face from its (possibly curved) edge nodes
            for i, face in enumerate(TET_FACES):
                edges = [e for e, (a, b) in enumerate(TET_EDGES) if a in face and b in face]
                blend = (0.25 * x[:, np.concatenate([edge_nodes[e] for e in edges])].sum(1)
                         - x[:, list(face)].sum(axis=1) / 6.0)
                plain = ~on_sphere[:, 16 + i]
                x[plain, 16 + i] = blend[plain]
        return np.ascontiguousarray(x)

    def set_geometry(self, cell_coords: np.ndarray) -> None:
        """Replace the geometry by new nodal positions per cell (local)."""
        self.cell_coords = np.ascontiguousarray(cell_coords, dtype=float)
        self.geometry.set_cell_values(self.coordinates_local, self.cell_coords)
        self._affine = None

    def affine_cells(self) -> np.ndarray:
        """Return flags (uint8) of cells whose geometry is affine, cached."""
        if self._affine is None:
            self._affine = affine_flags(self.cell_coords, LagrangeTetrahedron(self.order).nodes)
        return self._affine

    def destroy(self) -> None:
        """Free the geometry layout and the plex (collective)."""
        self.geometry_layout.destroy()
        self.dm.destroy()

    @property
    def num_cells(self) -> int:
        """Number of local cells."""
        return self.c_range[1] - self.c_range[0]

    def global_num_cells(self) -> int:
        """Return the number of cells on all ranks (collective)."""
        return self.comm.tompi4py().allreduce(self.num_cells)
