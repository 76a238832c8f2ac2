# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
"""DMPlex topology and PetscSection kernels: the set-up loops over mesh points.

Every function here is local (not collective): it reads or writes the calling rank's
part of a distributed DMPlex.
"""

from petsc4py.PETSc cimport DM, Section

from petsc_api cimport (
    DMPlexGetCone,
    PetscErrorCode,
    PetscInt,
    PetscSectionGetFieldOffset,
    PetscSectionGetOffset,
    PetscSectionSetDof,
    PetscSectionSetFieldDof,
)

import numpy as np


cdef inline int _check(PetscErrorCode ierr) except -1:
    if ierr != 0:
        raise RuntimeError(f"PETSc error code {ierr}")
    return 0


def petsc_int_size():
    """Return ``sizeof(PetscInt)`` of the PETSc the kernels were built against."""
    return sizeof(PetscInt)


def triangle_topology(DM dm, PetscInt c_start, PetscInt c_end, PetscInt e_start,
                      PetscInt v_start, const double[:, ::1] vertex_xy):
    """Return counter-clockwise cell vertices and cell edges in reference order.

    Parameters
    ----------
    dm : petsc4py.PETSc.DMPlex
        Interpolated 2-D simplex plex (cells -> edges -> vertices).
    c_start, c_end : int
        Cell stratum.
    e_start, v_start : int
        First edge and first vertex point.
    vertex_xy : ndarray, shape (nvertices, 2)
        Vertex coordinates, indexed by ``vertex - v_start``.

    Returns
    -------
    cell_vertices : ndarray of PetscInt, shape (ncells, 3)
        Vertex points ``v0, v1, v2`` of each cell, counter-clockwise.
    cell_edges : ndarray of PetscInt, shape (ncells, 3)
        Edge points of the reference edges ``(v0, v1), (v1, v2), (v2, v0)``.
    """
    cdef Py_ssize_t nc = c_end - c_start
    cell_vertices_arr = np.empty((nc, 3), dtype=np.int32)
    cell_edges_arr = np.empty((nc, 3), dtype=np.int32)
    cdef PetscInt[:, ::1] cv = cell_vertices_arr
    cdef PetscInt[:, ::1] ce = cell_edges_arr
    cdef const PetscInt *cone
    cdef const PetscInt *ec
    cdef PetscInt e[3]
    cdef PetscInt a[3]
    cdef PetscInt b[3]
    cdef PetscInt v0, v1, v2, tmp
    cdef Py_ssize_t c, i, j
    cdef double ax, ay, bx, by
    cdef PetscErrorCode ierr = 0
    with nogil:
        for c in range(nc):
            ierr = DMPlexGetCone(dm.dm, c_start + c, &cone)
            if ierr:
                break
            for i in range(3):
                e[i] = cone[i]
                ierr = DMPlexGetCone(dm.dm, e[i], &ec)
                if ierr:
                    break
                a[i] = ec[0]
                b[i] = ec[1]
            if ierr:
                break
            v0 = a[0]
            v1 = b[0]
            # the third vertex: the one of edge 1 that is not on edge 0
            if a[1] != v0 and a[1] != v1:
                v2 = a[1]
            else:
                v2 = b[1]
            ax = vertex_xy[v1 - v_start, 0] - vertex_xy[v0 - v_start, 0]
            ay = vertex_xy[v1 - v_start, 1] - vertex_xy[v0 - v_start, 1]
            bx = vertex_xy[v2 - v_start, 0] - vertex_xy[v0 - v_start, 0]
            by = vertex_xy[v2 - v_start, 1] - vertex_xy[v0 - v_start, 1]
            if ax * by - ay * bx < 0.0:
                tmp = v1
                v1 = v2
                v2 = tmp
            cv[c, 0] = v0
            cv[c, 1] = v1
            cv[c, 2] = v2
            # match reference edges (v0,v1), (v1,v2), (v2,v0) to the cone edges
            for j in range(3):
                for i in range(3):
                    if j == 0 and ((a[i] == v0 and b[i] == v1) or (a[i] == v1 and b[i] == v0)):
                        ce[c, 0] = e[i]
                    elif j == 1 and ((a[i] == v1 and b[i] == v2) or (a[i] == v2 and b[i] == v1)):
                        ce[c, 1] = e[i]
                    elif j == 2 and ((a[i] == v2 and b[i] == v0) or (a[i] == v0 and b[i] == v2)):
                        ce[c, 2] = e[i]
    _check(ierr)
    return cell_vertices_arr, cell_edges_arr


def edge_vertices(DM dm, PetscInt e_start, PetscInt e_end):
    """Return the cone (two vertex points) of every edge, shape (nedges, 2)."""
    cdef Py_ssize_t ne = e_end - e_start
    out_arr = np.empty((ne, 2), dtype=np.int32)
    cdef PetscInt[:, ::1] out = out_arr
    cdef const PetscInt *ec
    cdef Py_ssize_t i
    cdef PetscErrorCode ierr = 0
    with nogil:
        for i in range(ne):
            ierr = DMPlexGetCone(dm.dm, e_start + i, &ec)
            if ierr:
                break
            out[i, 0] = ec[0]
            out[i, 1] = ec[1]
    _check(ierr)
    return out_arr


def set_section_dofs(Section sec, PetscInt p_start, const PetscInt[:, ::1] field_dofs):
    """Set per-point, per-field DOF counts of a section (chart and fields already set).

    Parameters
    ----------
    sec : petsc4py.PETSc.Section
        Section with ``setNumFields`` and ``setChart`` done.
    p_start : int
        First point of the chart.
    field_dofs : ndarray of PetscInt, shape (npoints, nfields)
        DOF count of each field on each point.
    """
    cdef Py_ssize_t n = field_dofs.shape[0]
    cdef Py_ssize_t nf = field_dofs.shape[1]
    cdef Py_ssize_t p, f
    cdef PetscInt total
    cdef PetscErrorCode ierr = 0
    with nogil:
        for p in range(n):
            total = 0
            for f in range(nf):
                total = total + field_dofs[p, f]
                ierr = PetscSectionSetFieldDof(sec.sec, p_start + p, f, field_dofs[p, f])
                if ierr:
                    break
            if ierr:
                break
            ierr = PetscSectionSetDof(sec.sec, p_start + p, total)
            if ierr:
                break
    _check(ierr)


def section_offsets(Section local, Section glob, PetscInt p_start, PetscInt p_end,
                    PetscInt nfields):
    """Return the local field offsets and the global field offsets of every point.

    The global section encodes points owned by another rank as ``-(offset + 1)``; the
    returned global offsets are decoded, and ``owned`` says which points are ours.

    Returns
    -------
    local_field_offset : ndarray of PetscInt, shape (npoints, nfields)
    global_field_offset : ndarray of PetscInt, shape (npoints, nfields)
    owned : ndarray of bool, shape (npoints,)
    """
    cdef Py_ssize_t n = p_end - p_start
    lfo_arr = np.empty((n, nfields), dtype=np.int32)
    gfo_arr = np.empty((n, nfields), dtype=np.int32)
    owned_arr = np.empty(n, dtype=np.uint8)
    cdef PetscInt[:, ::1] lfo = lfo_arr
    cdef PetscInt[:, ::1] gfo = gfo_arr
    cdef unsigned char[::1] owned = owned_arr
    cdef PetscInt lo, go, fo
    cdef Py_ssize_t p, f
    cdef PetscErrorCode ierr = 0
    with nogil:
        for p in range(n):
            ierr = PetscSectionGetOffset(local.sec, p_start + p, &lo)
            if ierr:
                break
            ierr = PetscSectionGetOffset(glob.sec, p_start + p, &go)
            if ierr:
                break
            owned[p] = go >= 0
            if go < 0:
                go = -(go + 1)
            for f in range(nfields):
                ierr = PetscSectionGetFieldOffset(local.sec, p_start + p, f, &fo)
                if ierr:
                    break
                lfo[p, f] = fo
                gfo[p, f] = go + (fo - lo)
            if ierr:
                break
    _check(ierr)
    return lfo_arr, gfo_arr, owned_arr.astype(bool)


def point_offsets(Section sec, PetscInt p_start, PetscInt p_end):
    """Return the offset of every point ``p_start <= p < p_end`` in a section."""
    cdef Py_ssize_t n = p_end - p_start
    out_arr = np.empty(n, dtype=np.int32)
    cdef PetscInt[::1] out = out_arr
    cdef PetscInt off
    cdef Py_ssize_t p
    cdef PetscErrorCode ierr = 0
    with nogil:
        for p in range(n):
            ierr = PetscSectionGetOffset(sec.sec, p_start + p, &off)
            if ierr:
                break
            out[p] = off
    _check(ierr)
    return out_arr
