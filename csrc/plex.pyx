# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
"""DMPlex topology and PetscSection kernels: the set-up loops over mesh points.

Every function here is local (not collective): it reads or writes the calling rank's
part of a distributed DMPlex.
"""

from petsc4py.PETSc cimport DM, PetscDM, Section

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


# reference edges (v_a, v_b) of the tetrahedron: pcaps.fem.tetra.TET_EDGES
cdef int _TET_EA[6]
cdef int _TET_EB[6]
_TET_EA[:] = [0, 1, 2, 0, 1, 2]
_TET_EB[:] = [1, 2, 0, 3, 3, 3]


cdef struct _TetCone:
    PetscInt faces[4]
    PetscInt face_edges[4][3]
    PetscInt edges[6]
    PetscInt ea[6]
    PetscInt eb[6]
    PetscInt v[4]
    int ne
    int nv


cdef PetscErrorCode _gather_tet(PetscDM dm, PetscInt cell, _TetCone *t) noexcept nogil:
    """Collect a cell's faces, their edges, the six distinct edges and four vertices."""
    cdef const PetscInt *cone
    cdef const PetscInt *fc
    cdef const PetscInt *ec
    cdef int i, i2, j, m, found
    cdef PetscErrorCode ierr = DMPlexGetCone(dm, cell, &cone)
    if ierr:
        return ierr
    t.ne = 0
    t.nv = 0
    for i in range(4):
        t.faces[i] = cone[i]
        ierr = DMPlexGetCone(dm, cone[i], &fc)
        if ierr:
            return ierr
        for j in range(3):
            t.face_edges[i][j] = fc[j]
            found = 0
            for m in range(t.ne):
                if t.edges[m] == fc[j]:
                    found = 1
            if found:
                continue
            ierr = DMPlexGetCone(dm, fc[j], &ec)
            if ierr:
                return ierr
            t.edges[t.ne] = fc[j]
            t.ea[t.ne] = ec[0]
            t.eb[t.ne] = ec[1]
            t.ne += 1
            for m in range(2):
                found = 0
                for i2 in range(t.nv):
                    if t.v[i2] == ec[m]:
                        found = 1
                if not found and t.nv < 4:
                    t.v[t.nv] = ec[m]
                    t.nv += 1
    return 0


cdef void _orient_tet(_TetCone *t, const double[:, ::1] xyz, PetscInt v_start) noexcept nogil:
    """Swap v1 and v2 when the vertex order has a negative Jacobian determinant."""
    cdef double d[3][3]
    cdef int i, j
    cdef PetscInt tmp
    for i in range(3):
        for j in range(3):
            d[i][j] = xyz[t.v[i + 1] - v_start, j] - xyz[t.v[0] - v_start, j]
    if (d[0][0] * (d[1][1] * d[2][2] - d[1][2] * d[2][1])
            - d[0][1] * (d[1][0] * d[2][2] - d[1][2] * d[2][0])
            + d[0][2] * (d[1][0] * d[2][1] - d[1][1] * d[2][0])) < 0.0:
        tmp = t.v[1]
        t.v[1] = t.v[2]
        t.v[2] = tmp


cdef void _match_tet(_TetCone *t, PetscInt *edges, PetscInt *faces) noexcept nogil:
    """Edges in reference order; face ``i``: the one none of whose edges touches v_i."""
    cdef int i, j, m, e, touches
    for m in range(6):
        for j in range(t.ne):
            if ((t.ea[j] == t.v[_TET_EA[m]] and t.eb[j] == t.v[_TET_EB[m]])
                    or (t.ea[j] == t.v[_TET_EB[m]] and t.eb[j] == t.v[_TET_EA[m]])):
                edges[m] = t.edges[j]
    for i in range(4):
        for m in range(4):
            touches = 0
            for j in range(3):
                for e in range(t.ne):
                    if t.edges[e] == t.face_edges[m][j] and (t.ea[e] == t.v[i]
                                                             or t.eb[e] == t.v[i]):
                        touches = 1
            if not touches:
                faces[i] = t.faces[m]


def tetrahedron_topology(DM dm, PetscInt c_start, PetscInt c_end, PetscInt v_start,
                         const double[:, ::1] vertex_xyz):
    """Return positively oriented cell vertices, cell edges and cell faces of tetrahedra.

    Parameters
    ----------
    dm : petsc4py.PETSc.DMPlex
        Interpolated 3-D simplex plex (cells -> faces -> edges -> vertices).
    c_start, c_end : int
        Cell stratum.
    v_start : int
        First vertex point.
    vertex_xyz : ndarray, shape (nvertices, 3)
        Vertex coordinates, indexed by ``vertex - v_start``.

    Returns
    -------
    cell_vertices : ndarray of PetscInt, shape (ncells, 4)
        Vertex points ``v0..v3`` of each cell, with a positive Jacobian determinant.
    cell_edges : ndarray of PetscInt, shape (ncells, 6)
        Edge points of the reference edges ``(0,1), (1,2), (2,0), (0,3), (1,3), (2,3)``.
    cell_faces : ndarray of PetscInt, shape (ncells, 4)
        Face points, face ``i`` opposite vertex ``v_i``.
    """
    cdef Py_ssize_t nc = c_end - c_start
    cv_arr = np.empty((nc, 4), dtype=np.int32)
    ce_arr = np.empty((nc, 6), dtype=np.int32)
    cf_arr = np.empty((nc, 4), dtype=np.int32)
    cdef PetscInt[:, ::1] cv = cv_arr
    cdef PetscInt[:, ::1] ce = ce_arr
    cdef PetscInt[:, ::1] cf = cf_arr
    cdef _TetCone t
    cdef Py_ssize_t c
    cdef int i
    cdef PetscErrorCode ierr = 0
    with nogil:
        for c in range(nc):
            ierr = _gather_tet(dm.dm, c_start + c, &t)
            if ierr:
                break
            _orient_tet(&t, vertex_xyz, v_start)
            for i in range(4):
                cv[c, i] = t.v[i]
            _match_tet(&t, &ce[c, 0], &cf[c, 0])
    _check(ierr)
    return cv_arr, ce_arr, cf_arr
