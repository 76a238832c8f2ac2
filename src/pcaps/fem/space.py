"""DOF layouts: Lagrange fields on a DMPlex through one PetscSection.

A :class:`Layout` holds one or more fields (a mixed system is one layout with several
fields, so PETSc sees one section, one global numbering and named field splits).  Each
field is continuous Lagrange of degree ``k`` with ``ncomp`` components and lives either on
the cells (``support="cells"``) or only on the interface curve (``support="interface"``).
A cell field may be made discontinuous across the interface: its DOFs on interface
vertices and edges are then duplicated, the first copy seen by ``INNER`` cells and the
second by all other cells.

DOFs per point follow the element: one node per vertex, ``k-1`` per edge,
``(k-1)(k-2)/2`` per cell, each node carrying ``ncomp`` consecutive DOFs.  Edge DOFs are
stored in the direction of the edge's cone; a cell that traverses the edge the other way
reads them reversed, which is what makes them orientation-consistent.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import numpy as np
from petsc4py import PETSc

from pcaps._kernels import plex as _plex
from pcaps.mesh import labels


@dataclass(frozen=True)
class FieldSpec:
    """Description of one field of a layout.

    Parameters
    ----------
    name : str
        Field name (used for field splits: ``-fieldsplit_<name>_...``).
    degree : int
        Lagrange degree 1, 2 or 3.
    ncomp : int
        Number of components.
    support : str
        ``"cells"`` or ``"interface"``.
    discontinuous : bool
        Duplicate the DOFs on the interface (cell fields only).
    """

    name: str
    degree: int
    ncomp: int = 1
    support: str = "cells"
    discontinuous: bool = False

    def __post_init__(self):
        if self.degree not in (1, 2, 3):
            raise ValueError(f"field '{self.name}': degree must be 1, 2 or 3")
        if self.support not in ("cells", "interface"):
            raise ValueError(f"field '{self.name}': support must be 'cells' or 'interface'")
        if self.discontinuous and self.support != "cells":
            raise ValueError(f"field '{self.name}': only cell fields can be discontinuous")


class Field:
    """One field of a :class:`Layout`: its DOF maps and helpers (all local).

    Attributes
    ----------
    cell_local, cell_global : ndarray (ncells, nn*ncomp)
        Local and global DOF indices of each cell, node-major (cell fields).
    edge_local, edge_global : ndarray (nedges, (k+1)*ncomp)
        The same for interface elements (start, end, interior nodes), interface fields
        and cell fields alike.
    owned_local : ndarray
        Local indices of the DOFs this rank owns.
    """

    cell_local: np.ndarray
    cell_global: np.ndarray
    edge_local: np.ndarray
    edge_global: np.ndarray
    owned_local: np.ndarray
    all_local: np.ndarray

    def __init__(self, layout: SectionLayout, index: int, spec: FieldSpec):
        self.layout = layout
        self.index = index
        self.spec = spec
        self.name = spec.name
        self.degree = spec.degree
        self.ncomp = spec.ncomp

    def set_cell_values(self, local: np.ndarray, values: np.ndarray) -> None:
        """Write per-cell nodal values (ncells, nn[, ncomp]) into a local array."""
        local[self.cell_local.ravel()] = np.asarray(values).reshape(-1)

    def cell_values(self, local: np.ndarray) -> np.ndarray:
        """Per-cell nodal values from a local array, shape (ncells, nn, ncomp)."""
        nc, width = self.cell_local.shape
        return local[self.cell_local].reshape(nc, width // self.ncomp, self.ncomp)

    def edge_values(self, local: np.ndarray) -> np.ndarray:
        """Per-interface-element nodal values, shape (nedges, k+1, ncomp)."""
        ne, width = self.edge_local.shape
        return local[self.edge_local].reshape(ne, width // self.ncomp, self.ncomp)


class SectionLayout(abc.ABC):
    """A PetscSection over a mesh's plex with one or more Lagrange fields (base class).

    The subclasses say how many DOFs each mesh point carries and build each field's
    cell maps (:meth:`_build_maps`): :class:`Layout` on triangles,
    :class:`pcaps.fem.space3d.TetLayout` on tetrahedra.  What is common -- the section,
    the global numbering, the vectors, index sets and marks -- lives here.
    """

    mesh: Any
    specs: list[FieldSpec]
    dm: PETSc.DMPlex
    fields: dict[str, Field]
    _point_dofs: np.ndarray

    @abc.abstractmethod
    def _build_maps(self, fld: Field) -> None:
        """Fill ``fld``'s cell (and edge) DOF maps from the section offsets (local)."""

    def _setup_section(self, dofs: np.ndarray) -> None:
        """Create the section from per-point, per-field DOF counts and the maps (collective)."""
        mesh, specs = self.mesh, self.specs
        p0, p1 = mesh.chart
        nf = len(specs)
        dm = self.dm
        sec = PETSc.Section().create(comm=mesh.comm)
        sec.setNumFields(nf)
        for f, s in enumerate(specs):
            sec.setFieldName(f, s.name)
            sec.setFieldComponents(f, s.ncomp)
        sec.setChart(p0, p1)
        _plex.set_section_dofs(sec, p0, dofs)
        sec.setUp()
        dm.setSection(sec)
        self.section = sec
        self.global_section = dm.getGlobalSection()
        self.local_size = sec.getStorageSize()
        self.owned_size = self.global_section.getConstrainedStorageSize()
        lfo, gfo, owned = _plex.section_offsets(sec, self.global_section, p0, p1, nf)
        self._lfo, self._gfo, self._owned_pt = lfo, gfo, owned
        self._point_dofs = dofs
        gvec = dm.createGlobalVec()
        self.ownership_range = gvec.getOwnershipRange()
        self.global_size = gvec.getSize()
        gvec.destroy()
        self.fields: dict[str, Field] = {}
        for f, s in enumerate(specs):
            fld = Field(self, f, s)
            self._build_maps(fld)
            self.fields[s.name] = fld
        owned_dof = np.zeros(self.local_size, dtype=bool)
        glob = np.full(self.local_size, -1, dtype=np.int64)
        for f in range(nf):
            for_points = np.flatnonzero(dofs[:, f])
            counts = dofs[for_points, f]
            start_l = np.repeat(lfo[for_points, f], counts)
            start_g = np.repeat(gfo[for_points, f], counts)
            within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
            glob[start_l + within] = start_g + within
            owned_dof[start_l + within] = np.repeat(owned[for_points], counts)
        self.local_to_global = glob.astype(np.int32)
        self.owned_local = np.flatnonzero(owned_dof).astype(np.int32)
        self.owned_global_offset = (glob[owned_dof] - self.ownership_range[0]).astype(np.int32)
        for fld in self.fields.values():
            mask = np.zeros(self.local_size, dtype=bool)
            mask[fld.all_local] = True
            fld.owned_local = np.flatnonzero(mask & owned_dof).astype(np.int32)

    def destroy(self) -> None:
        """Free the section and the cloned plex of this layout (collective)."""
        for obj in (self.global_section, self.section, self.dm):
            obj.destroy()

    # -- vectors ------------------------------------------------------------------------
    def create_vec(self) -> PETSc.Vec:
        """Create a global vector of this layout (collective)."""
        return self.dm.createGlobalVec()

    def local_to_global_insert(self, local: np.ndarray, vec: PETSc.Vec) -> None:
        """Copy the owned entries of a local array into a global vector (local op)."""
        arr = vec.getArray()
        arr[self.owned_global_offset] = local[self.owned_local]

    def global_to_local(self, vec: PETSc.Vec) -> np.ndarray:
        """Local array (with ghosts) of a global vector (collective)."""
        lvec = self.dm.getLocalVec()
        self.dm.globalToLocal(vec, lvec, addv=PETSc.InsertMode.INSERT_VALUES)
        out = lvec.getArray().copy()
        self.dm.restoreLocalVec(lvec)
        return out

    def owned_dofs_of_cells(self, cells: np.ndarray) -> np.ndarray:
        """Whether each owned DOF belongs to one of ``cells`` on some rank (collective).

        ``cells`` is a boolean array over the local cells; the result has one flag per
        owned DOF, in the order of the global vector's ownership range (every field).
        """
        local = np.zeros(self.local_size)
        for fld in self.fields.values():
            local[fld.cell_local[np.asarray(cells, bool)].ravel()] = 1.0
        vec = self.create_vec()
        vec.zeroEntries()
        self.local_to_global_add(local, vec)
        out = vec.getArray(readonly=True) > 0
        vec.destroy()
        return np.array(out)

    def local_to_global_add(self, local: np.ndarray, vec: PETSc.Vec) -> None:
        """Sum a local array (element contributions) into a global vector (collective)."""
        lvec = self.dm.getLocalVec()
        lvec.getArray()[:] = local
        vec.zeroEntries()
        self.dm.localToGlobal(lvec, vec, addv=PETSc.InsertMode.ADD_VALUES)
        self.dm.restoreLocalVec(lvec)

    def field_is(self, name: str) -> PETSc.IS:
        """Index set (global numbering) of the owned DOFs of a field (collective)."""
        fld = self.fields[name]
        idx = self.local_to_global[fld.owned_local]
        return PETSc.IS().createGeneral(idx.astype(np.int32), comm=self.mesh.comm)

    def marked_on_any_rank(self, dofs: np.ndarray) -> np.ndarray:
        """Local DOFs that some rank's ``dofs`` (local indices) hold (collective).

        A rank selects DOFs from what it holds (its cells, its tagged edges), and a DOF it
        owns may be selected only by the rank that holds the cell or edge that selects it;
        the marks are summed onto the owners and sent back to every copy, so that owners
        and ghosts agree (returned sorted, ``int32``).
        """
        dofs = np.unique(np.asarray(dofs, dtype=np.int64)).astype(np.int32)
        if self.mesh.comm.getSize() == 1:
            return dofs
        marks = np.zeros(self.local_size)
        marks[dofs] = 1.0
        vec = self.create_vec()
        self.local_to_global_add(marks, vec)
        seen = self.global_to_local(vec)
        vec.destroy()
        return np.flatnonzero(seen > 0).astype(np.int32)


class Layout(SectionLayout):
    """A PetscSection over a mesh's plex with one or more Lagrange fields.

    Collective on the mesh's communicator (it creates the global section).

    Parameters
    ----------
    mesh : pcaps.mesh.plex.Mesh
        The mesh (its topology arrays are used; its geometry need not exist yet).
    specs : list of FieldSpec
        The fields, in section order.
    """

    def __init__(self, mesh, specs: list[FieldSpec]):
        self.mesh = mesh
        self.specs = list(specs)
        dm = mesh.dm.clone()
        self.dm = dm
        p0, p1 = mesh.chart
        c0, c1 = mesh.c_range
        e0, e1 = mesh.e_range
        v0, v1 = mesh.v_range
        nf = len(specs)
        on_iface = np.zeros(p1 - p0, dtype=bool)
        on_iface[mesh.interface_edges - p0] = True
        on_iface[mesh.interface_vertices - p0] = True
        self._on_iface = on_iface
        dofs = np.zeros((p1 - p0, nf), dtype=np.int32)
        for f, s in enumerate(specs):
            k, nc = s.degree, s.ncomp
            per_v, per_e, per_c = nc, nc * (k - 1), nc * (k - 1) * (k - 2) // 2
            if s.support == "cells":
                dofs[v0 - p0:v1 - p0, f] = per_v
                dofs[e0 - p0:e1 - p0, f] = per_e
                dofs[c0 - p0:c1 - p0, f] = per_c
                if s.discontinuous:
                    dofs[on_iface, f] *= 2
            else:
                dofs[mesh.interface_vertices - p0, f] = per_v
                dofs[mesh.interface_edges - p0, f] = per_e
        self._setup_section(dofs)

    def boundary_dofs(self, name: str, tags) -> np.ndarray:
        """Local DOF indices of a field on edges with the given ``Face Sets`` tags (collective).

        The DOFs on the tagged edges and on their end vertices, as every rank that holds
        them sees them: a vertex can be a rank's (owned or ghost) through a cell that
        touches the boundary only at that vertex, while the tagged edges at it are on
        another rank; the marks are shared (:meth:`marked_on_any_rank`), so that the
        owner constrains it (a missed owned vertex left one membrane node of a held
        capsule free on some 2-rank partitions).
        """
        mesh = self.mesh
        fld = self.fields[name]
        f = fld.index
        p0 = mesh.chart[0]
        e0 = mesh.e_range[0]
        sel = np.flatnonzero(np.isin(mesh.edge_tag, np.asarray(list(tags))))
        pts = np.unique(np.concatenate([sel + e0, mesh.edge_cone[sel].ravel()]))
        counts = self._point_dofs[pts - p0, f]
        starts = self._lfo[pts - p0, f]
        within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        return self.marked_on_any_rank(np.repeat(starts, counts) + within)

    # -- maps --------------------------------------------------------------------------
    def _node_dofs(self, f: int, pts: np.ndarray, node: np.ndarray, ncomp: int,
                   block: np.ndarray | int = 0):
        """Local and global indices of component-blocks of nodes at points."""
        p0 = self.mesh.chart[0]
        base_l = self._lfo[pts - p0, f] + block + node * ncomp
        base_g = self._gfo[pts - p0, f] + block + node * ncomp
        comp = np.arange(ncomp)
        return base_l[..., None] + comp, base_g[..., None] + comp

    def _build_maps(self, fld: Field) -> None:
        mesh = self.mesh
        s = fld.spec
        k, nc, f = s.degree, s.ncomp, fld.index
        p0 = mesh.chart[0]
        ncell = mesh.num_cells
        # -- edge (curve) maps on the interface, orientation from mesh.interface_edge_flip
        edges = mesh.interface_edges
        ends = mesh.interface_edge_vertices
        flip = mesh.interface_edge_flip
        parts_l, parts_g = [], []
        per_v = nc
        per_e = nc * (k - 1)
        if s.support == "cells" and s.discontinuous:
            # interface elements see the outer copy (block 1) of a discontinuous field
            bv, be = per_v, per_e
        else:
            bv, be = 0, 0
        for j in range(2):
            loc, glo = self._node_dofs(f, ends[:, j], np.zeros(len(edges), np.int64), nc, bv)
            parts_l.append(loc)
            parts_g.append(glo)
        for sidx in range(k - 1):
            node = np.where(flip, k - 2 - sidx, sidx)
            loc, glo = self._node_dofs(f, edges, node, nc, be)
            parts_l.append(loc)
            parts_g.append(glo)
        if len(edges):
            fld.edge_local = np.ascontiguousarray(
                np.stack(parts_l, axis=1).reshape(len(edges), -1), dtype=np.int32)
            fld.edge_global = np.ascontiguousarray(
                np.stack(parts_g, axis=1).reshape(len(edges), -1), dtype=np.int32)
        else:
            fld.edge_local = np.zeros((0, (k + 1) * nc), np.int32)
            fld.edge_global = np.zeros((0, (k + 1) * nc), np.int32)
        if s.support == "interface":
            fld.cell_local = np.zeros((0, 0), np.int32)
            fld.cell_global = np.zeros((0, 0), np.int32)
            fld.all_local = np.unique(fld.edge_local)
            return
        # -- cell maps
        cv, ce = mesh.cell_vertices, mesh.cell_edges
        if s.discontinuous:
            outer = (mesh.cell_region != labels.INNER)
            vblock = np.where(outer[:, None] & self._on_iface[cv - p0], per_v, 0)
            eblock = np.where(outer[:, None] & self._on_iface[ce - p0], per_e, 0)
        else:
            vblock = np.zeros_like(cv)
            eblock = np.zeros_like(ce)
        parts_l, parts_g = [], []
        zeros = np.zeros(ncell, dtype=np.int64)
        for i in range(3):
            loc, glo = self._node_dofs(f, cv[:, i], zeros, nc, vblock[:, i])
            parts_l.append(loc)
            parts_g.append(glo)
        for i, (a, _b) in enumerate(((0, 1), (1, 2), (2, 0))):
            forward = mesh.edge_cone[ce[:, i] - mesh.e_range[0], 0] == cv[:, a]
            for sidx in range(k - 1):
                node = np.where(forward, sidx, k - 2 - sidx)
                loc, glo = self._node_dofs(f, ce[:, i], node, nc, eblock[:, i])
                parts_l.append(loc)
                parts_g.append(glo)
        c0 = mesh.c_range[0]
        cells = np.arange(c0, c0 + ncell)
        for sidx in range((k - 1) * (k - 2) // 2):
            loc, glo = self._node_dofs(f, cells, zeros + sidx, nc)
            parts_l.append(loc)
            parts_g.append(glo)
        width = len(parts_l) * nc
        fld.cell_local = np.ascontiguousarray(
            np.stack(parts_l, axis=1).reshape(ncell, width), dtype=np.int32)
        fld.cell_global = np.ascontiguousarray(
            np.stack(parts_g, axis=1).reshape(ncell, width), dtype=np.int32)
        fld.all_local = np.unique(np.concatenate([fld.cell_local.ravel(),
                                                  fld.edge_local.ravel()]))
