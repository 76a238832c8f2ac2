"""DOF layouts on tetrahedral meshes: continuous Lagrange P1-P3 fields through one section.

The 3-D counterpart of :class:`pcaps.fem.space.Layout` (the same section, numbering,
vectors and marks: :class:`~pcaps.fem.space.SectionLayout`).  A degree-``k`` field with
``ncomp`` components carries ``ncomp`` DOFs per vertex, ``ncomp (k-1)`` per edge and
``ncomp (k-1)(k-2)/2`` per face (``k = 3``: one node, so a face needs no orientation).
Edge DOFs are stored in the direction of the edge's cone; a cell whose reference edge
runs the other way reads them reversed, as on triangles.
"""

from __future__ import annotations

import numpy as np

from pcaps.fem.space import Field, FieldSpec, SectionLayout
from pcaps.fem.tetra import TET_EDGES, TET_FACES


class TetLayout(SectionLayout):
    """A PetscSection over a :class:`~pcaps.mesh.tetra.TetMesh` with Lagrange fields.

    Collective on the mesh's communicator (it creates the global section).

    Parameters
    ----------
    mesh : pcaps.mesh.tetra.TetMesh
        The mesh (its topology arrays; its geometry need not exist yet).
    specs : list of FieldSpec
        The fields, in section order: cell fields, continuous.
    """

    def __init__(self, mesh, specs: list[FieldSpec]):
        for s in specs:
            if s.support != "cells" or s.discontinuous:
                raise ValueError(f"field '{s.name}': tetrahedral layouts hold continuous "
                                 f"cell fields only")
        self.mesh = mesh
        self.specs = list(specs)
        self.dm = mesh.dm.clone()
        p0, p1 = mesh.chart
        dofs = np.zeros((p1 - p0, len(specs)), dtype=np.int32)
        for f, s in enumerate(specs):
            k, nc = s.degree, s.ncomp
            for depth, count in enumerate((1, k - 1, (k - 1) * (k - 2) // 2)):
                a, b = mesh.strata[depth]
                dofs[a - p0:b - p0, f] = nc * count
        self._setup_section(dofs)

    def _node_dofs(self, f: int, pts: np.ndarray, node: np.ndarray, ncomp: int):
        p0 = self.mesh.chart[0]
        base_l = self._lfo[pts - p0, f] + node * ncomp
        base_g = self._gfo[pts - p0, f] + node * ncomp
        comp = np.arange(ncomp)
        return base_l[..., None] + comp, base_g[..., None] + comp

    def _build_maps(self, fld: Field) -> None:
        mesh = self.mesh
        k, nc, f = fld.degree, fld.ncomp, fld.index
        ncell = mesh.num_cells
        cv, ce, cf = mesh.cell_vertices, mesh.cell_edges, mesh.cell_faces
        zeros = np.zeros(ncell, dtype=np.int64)
        parts = [self._node_dofs(f, cv[:, i], zeros, nc) for i in range(4)]
        for i, (a, _b) in enumerate(TET_EDGES):
            forward = mesh.edge_cone[ce[:, i] - mesh.strata[1][0], 0] == cv[:, a]
            for sidx in range(k - 1):
                node = np.where(forward, sidx, k - 2 - sidx)
                parts.append(self._node_dofs(f, ce[:, i], node, nc))
        if k == 3:
            parts += [self._node_dofs(f, cf[:, i], zeros, nc) for i in range(4)]
        width = len(parts) * nc
        fld.cell_local = np.ascontiguousarray(
            np.stack([p[0] for p in parts], axis=1).reshape(ncell, width), dtype=np.int32)
        fld.cell_global = np.ascontiguousarray(
            np.stack([p[1] for p in parts], axis=1).reshape(ncell, width), dtype=np.int32)
        fld.edge_local = np.zeros((0, 0), np.int32)
        fld.edge_global = np.zeros((0, 0), np.int32)
        fld.all_local = np.unique(fld.cell_local.ravel())

    def boundary_dofs(self, name: str, tags) -> np.ndarray:
        """Local DOF indices of a field on faces with the given ``Face Sets`` tags.

        Collective.  The DOFs of the tagged faces and of the edges and vertices in their
        closure, shared across ranks (:meth:`marked_on_any_rank`) so that owners and
        ghosts agree.
        """
        mesh = self.mesh
        fld = self.fields[name]
        k, nc = fld.degree, fld.ncomp
        tagged = np.isin(mesh.face_tag[mesh.cell_faces - mesh.strata[2][0]],
                         np.asarray(list(tags)))                     # (ncells, 4)
        nodes_of_face = _face_nodes(k)
        picked = []
        for i in range(4):
            cells = np.flatnonzero(tagged[:, i])
            if len(cells):
                cols = (nodes_of_face[i][:, None] * nc + np.arange(nc)).ravel()
                picked.append(fld.cell_local[np.ix_(cells, cols)].ravel())
        dofs = np.concatenate(picked) if picked else np.zeros(0, np.int32)
        return self.marked_on_any_rank(dofs)


def _face_nodes(k: int) -> list[np.ndarray]:
    """Return the reference node indices (degree ``k``) on each face of :data:`TET_FACES`."""
    out = []
    for i, face in enumerate(TET_FACES):
        nodes = list(face)
        for e, (a, b) in enumerate(TET_EDGES):
            if a in face and b in face:
                nodes += [4 + e * (k - 1) + s for s in range(k - 1)]
        if k == 3:
            nodes.append(4 + 6 * 2 + i)
        out.append(np.array(nodes, dtype=np.int64))
    return out


__all__ = ["FieldSpec", "TetLayout"]
