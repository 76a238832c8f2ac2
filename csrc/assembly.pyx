# cython: language_level=3, boundscheck=False, wraparound=False
# cython: cdivision=True, initializedcheck=False
"""Element loops for Lagrange P1-P3 triangles and curve (line) elements.

All kernels are local (not collective) and release the GIL.  Element matrices are
written cell-major into a flat output array in the order that ``coo_pattern`` (in
``pcaps.fem.assemble``) gives the COO indices: for cell ``c``, rows ``i*ncr + a`` (node
``i``, component ``a``) and columns ``j*ncc + b``, row-major.

Geometry is isoparametric: ``coords[c]`` holds the physical positions of the geometry
nodes of cell ``c`` and ``dphig[q, n, :]`` the reference gradients of the geometry basis
at quadrature point ``q``.
"""

from libc.math cimport fabs, sqrt

from petsc4py.PETSc cimport Mat

from petsc_api cimport (
    ADD_VALUES,
    INSERT_VALUES,
    MatSetPreallocationCOO,
    MatSetValuesCOO,
    PetscCount,
    PetscErrorCode,
    PetscInt,
)

import numpy as np

# Bilinear forms on triangles (the integrand; |det J| w_q and the coefficient multiply it)
cdef enum:
    _MASS = 0       # delta_ab phi_i phi_j
    _LAPLACE = 1    # delta_ab grad phi_i . grad phi_j
    _SYMGRAD = 2    # 2 eps(phi_i e_a) : eps(phi_j e_b)
    _DIV = 3        # -q_i d_b phi_j           (rows scalar, columns vector)
    _GRAD = 4       # -d_a phi_i p_j           (rows vector, columns scalar)
    _DIVDIV = 5     # d_a phi_i d_b phi_j      div(phi_i e_a) div(phi_j e_b)

# Bilinear forms on curves (dl = |x'| dxi, d_l = d/dl)
cdef enum:
    _CMASS = 0      # delta_ab phi_i phi_j
    _CSTIFF = 1     # delta_ab d_l phi_i d_l phi_j
    _CGRAD = 2      # delta_ab phi_i d_l phi_j

FORM_MASS = _MASS
FORM_LAPLACE = _LAPLACE
FORM_SYMGRAD = _SYMGRAD
FORM_DIV = _DIV
FORM_GRAD = _GRAD
FORM_DIVDIV = _DIVDIV
CURVE_MASS = _CMASS
CURVE_STIFF = _CSTIFF
CURVE_GRAD = _CGRAD


cdef inline int _check(PetscErrorCode ierr) except -1:
    if ierr != 0:
        raise RuntimeError(f"PETSc error code {ierr}")
    return 0


cdef inline double _jacobian(const double[:, :, ::1] coords, Py_ssize_t c,
                             const double[:, :, ::1] dphig, Py_ssize_t q,
                             double *kinv) noexcept nogil:
    """Return det J at (c, q) and write J^{-1} (row-major 2x2) into kinv."""
    cdef Py_ssize_t n
    cdef Py_ssize_t ng = dphig.shape[1]
    cdef double j00 = 0.0, j01 = 0.0, j10 = 0.0, j11 = 0.0, det
    for n in range(ng):
        j00 += coords[c, n, 0] * dphig[q, n, 0]
        j01 += coords[c, n, 0] * dphig[q, n, 1]
        j10 += coords[c, n, 1] * dphig[q, n, 0]
        j11 += coords[c, n, 1] * dphig[q, n, 1]
    det = j00 * j11 - j01 * j10
    kinv[0] = j11 / det
    kinv[1] = -j01 / det
    kinv[2] = -j10 / det
    kinv[3] = j00 / det
    return det


cdef inline void _physical_gradients(const double[:, :, ::1] dphi, Py_ssize_t q,
                                     const double *kinv, double[:, :, ::1] g) noexcept nogil:
    """g[q, i, a] = sum_b dphi[q, i, b] Kinv[b, a]."""
    cdef Py_ssize_t i
    for i in range(dphi.shape[1]):
        g[q, i, 0] = dphi[q, i, 0] * kinv[0] + dphi[q, i, 1] * kinv[2]
        g[q, i, 1] = dphi[q, i, 0] * kinv[1] + dphi[q, i, 1] * kinv[3]


cdef inline double _gradient_pair(const double *kinv, const double[:, :, :, ::1] ref_s,
                                  Py_ssize_t i, Py_ssize_t j, Py_ssize_t p,
                                  Py_ssize_t q) noexcept nogil:
    """On an affine cell, ``int d_p phi_i d_q phi_j / |det J|`` from reference integrals.

    ``sum_ef Kinv[e, p] Kinv[f, q] S_ef[i, j]`` with ``S_ef = int d_e phi_i d_f phi_j``.
    """
    cdef Py_ssize_t e, f
    cdef double val = 0.0
    for e in range(2):
        for f in range(2):
            val += kinv[e * 2 + p] * kinv[f * 2 + q] * ref_s[e, f, i, j]
    return val


def bilinear(int form, const double[:, :, ::1] coords, const double[:, :, ::1] dphig,
             const double[:, ::1] phi_r, const double[:, :, ::1] dphi_r, int ncr,
             const double[:, ::1] phi_c, const double[:, :, ::1] dphi_c, int ncc,
             const double[::1] wq, const double[:, ::1] coef,
             const unsigned char[::1] affine, double[:, ::1] out, bint accumulate=False):
    """Element matrices of a bilinear form on every cell (local, nogil).

    Two paths give the same matrices to round-off.  A cell flagged ``affine`` (straight
    geometry) whose coefficient is constant over it uses the tensor representation:
    the element matrix is a combination, with the constant inverse Jacobian, of
    reference matrices integrated once per call.  Other cells (curved cells near the
    membrane, coefficients varying at quadrature points) are integrated point by point.

    Parameters
    ----------
    form : int
        One of ``FORM_*``.
    coords : ndarray, shape (ncells, ngeom, 2)
        Geometry node positions.
    dphig : ndarray, shape (nq, ngeom, 2)
        Reference gradients of the geometry basis.
    phi_r, dphi_r : ndarray
        Row (test) basis values (nq, nr) and reference gradients (nq, nr, 2).
    ncr : int
        Components of the row field.
    phi_c, dphi_c, ncc : ndarray, ndarray, int
        The same for the column (trial) field.
    wq : ndarray, shape (nq,)
        Reference quadrature weights.
    coef : ndarray, shape (ncells, nq)
        Coefficient at each quadrature point (piecewise constants broadcast).
    affine : ndarray of uint8, shape (ncells,)
        Nonzero for cells whose geometry is affine.
    out : ndarray, shape (ncells, nr*ncr*nc*ncc)
        Overwritten with the element matrices, row-major.
    accumulate : bool
        Add to ``out`` instead of overwriting it (several forms in one pass).
    """
    cdef Py_ssize_t ncell = coords.shape[0]
    cdef Py_ssize_t nq = wq.shape[0]
    cdef Py_ssize_t nr = phi_r.shape[1]
    cdef Py_ssize_t nb = phi_c.shape[1]
    cdef Py_ssize_t ncol = nb * ncc
    cdef Py_ssize_t c, q, i, j, a, b, e, f, row
    cdef double kinv[4]
    cdef double g[4]
    cdef double det, s, dot, cst, val
    cdef bint fast
    if form < _MASS or form > _DIVDIV:
        raise ValueError(f"bilinear: unknown form {form}")
    if out.shape[0] != ncell or out.shape[1] != nr * ncr * ncol:
        raise ValueError("bilinear: output array has the wrong shape")
    if affine.shape[0] != ncell:
        raise ValueError("bilinear: affine flags have the wrong length")
    if form in (_MASS, _LAPLACE, _SYMGRAD) and ncr != ncc:
        raise ValueError("bilinear: this form needs equal row and column components")
    if (form == _SYMGRAD or form == _DIVDIV) and (ncr != 2 or ncc != 2):
        raise ValueError("bilinear: this form needs 2-component rows and columns")
    if form == _DIV and (ncr != 1 or ncc != 2):
        raise ValueError("bilinear: the divergence form maps vectors to scalars")
    if form == _GRAD and (ncr != 2 or ncc != 1):
        raise ValueError("bilinear: the gradient form maps scalars to vectors")
    gr_arr = np.empty((nq, nr, 2))
    gc_arr = np.empty((nq, nb, 2))
    wd_arr = np.empty(nq)
    cdef double[:, :, ::1] gr = gr_arr
    cdef double[:, :, ::1] gc = gc_arr
    cdef double[::1] wd = wd_arr
    # reference tensors for the affine path: M_ij, S[e, f]_ij, T[e]_ij (see docstring)
    ref_m_arr = np.empty((nr, nb))
    ref_s_arr = np.empty((2, 2, nr, nb))
    ref_t_arr = np.empty((2, nr, nb))
    cdef double[:, ::1] ref_m = ref_m_arr
    cdef double[:, :, :, ::1] ref_s = ref_s_arr
    cdef double[:, :, ::1] ref_t = ref_t_arr
    with nogil:
        for i in range(nr):
            for j in range(nb):
                ref_m[i, j] = 0.0
                for e in range(2):
                    ref_t[e, i, j] = 0.0
                    for f in range(2):
                        ref_s[e, f, i, j] = 0.0
                for q in range(nq):
                    ref_m[i, j] += wq[q] * phi_r[q, i] * phi_c[q, j]
                    for e in range(2):
                        if form == _DIV:   # q_i d_e phi_j
                            ref_t[e, i, j] += wq[q] * phi_r[q, i] * dphi_c[q, j, e]
                        else:              # d_e phi_i p_j
                            ref_t[e, i, j] += wq[q] * dphi_r[q, i, e] * phi_c[q, j]
                        for f in range(2):
                            ref_s[e, f, i, j] += wq[q] * dphi_r[q, i, e] * dphi_c[q, j, f]
        for c in range(ncell):
            if not accumulate:
                for row in range(nr * ncr * ncol):
                    out[c, row] = 0.0
            fast = affine[c] != 0
            if fast:
                for q in range(1, nq):
                    if coef[c, q] != coef[c, 0]:
                        fast = False
                        break
            if fast:
                det = _jacobian(coords, c, dphig, 0, kinv)
                cst = fabs(det) * coef[c, 0]
                # G_ef = sum_a Kinv[e, a] Kinv[f, a]
                g[0] = kinv[0] * kinv[0] + kinv[1] * kinv[1]
                g[1] = kinv[0] * kinv[2] + kinv[1] * kinv[3]
                g[2] = g[1]
                g[3] = kinv[2] * kinv[2] + kinv[3] * kinv[3]
                for i in range(nr):
                    for j in range(nb):
                        if form == _MASS:
                            val = cst * ref_m[i, j]
                            for a in range(ncr):
                                out[c, (i * ncr + a) * ncol + j * ncc + a] += val
                        elif form == _LAPLACE or form == _SYMGRAD:
                            dot = cst * (g[0] * ref_s[0, 0, i, j] + g[1] * ref_s[0, 1, i, j]
                                         + g[2] * ref_s[1, 0, i, j] + g[3] * ref_s[1, 1, i, j])
                            for a in range(ncr):
                                out[c, (i * ncr + a) * ncol + j * ncc + a] += dot
                            if form == _SYMGRAD:
                                # + d_b phi_i d_a phi_j = sum_ef Kinv[e,b] Kinv[f,a] S_ef
                                for a in range(2):
                                    row = (i * 2 + a) * ncol + j * 2
                                    for b in range(2):
                                        out[c, row + b] += cst * _gradient_pair(
                                            kinv, ref_s, i, j, b, a)
                        elif form == _DIVDIV:
                            # d_a phi_i d_b phi_j = sum_ef Kinv[e,a] Kinv[f,b] S_ef
                            for a in range(2):
                                row = (i * 2 + a) * ncol + j * 2
                                for b in range(2):
                                    out[c, row + b] += cst * _gradient_pair(
                                        kinv, ref_s, i, j, a, b)
                        elif form == _DIV:
                            for b in range(2):
                                out[c, i * ncol + j * 2 + b] -= cst * (
                                    kinv[b] * ref_t[0, i, j] + kinv[2 + b] * ref_t[1, i, j])
                        else:
                            for a in range(2):
                                out[c, (i * 2 + a) * ncol + j] -= cst * (
                                    kinv[a] * ref_t[0, i, j] + kinv[2 + a] * ref_t[1, i, j])
                continue
            for q in range(nq):
                det = _jacobian(coords, c, dphig, q, kinv)
                wd[q] = fabs(det) * wq[q] * coef[c, q]
                _physical_gradients(dphi_r, q, kinv, gr)
                _physical_gradients(dphi_c, q, kinv, gc)
            for q in range(nq):
                s = wd[q]
                if form == _MASS or form == _LAPLACE:
                    for i in range(nr):
                        for j in range(nb):
                            if form == _MASS:
                                dot = s * phi_r[q, i] * phi_c[q, j]
                            else:
                                dot = s * (gr[q, i, 0] * gc[q, j, 0] + gr[q, i, 1] * gc[q, j, 1])
                            for a in range(ncr):
                                out[c, (i * ncr + a) * ncol + j * ncc + a] += dot
                elif form == _SYMGRAD:
                    for i in range(nr):
                        for j in range(nb):
                            dot = s * (gr[q, i, 0] * gc[q, j, 0] + gr[q, i, 1] * gc[q, j, 1])
                            for a in range(2):
                                row = (i * 2 + a) * ncol + j * 2
                                for b in range(2):
                                    out[c, row + b] += s * gr[q, i, b] * gc[q, j, a]
                                out[c, row + a] += dot
                elif form == _DIVDIV:
                    for i in range(nr):
                        for j in range(nb):
                            for a in range(2):
                                row = (i * 2 + a) * ncol + j * 2
                                for b in range(2):
                                    out[c, row + b] += s * gr[q, i, a] * gc[q, j, b]
                elif form == _DIV:
                    for i in range(nr):
                        for j in range(nb):
                            for b in range(2):
                                out[c, i * ncol + j * 2 + b] -= s * phi_r[q, i] * gc[q, j, b]
                elif form == _GRAD:
                    for i in range(nr):
                        for j in range(nb):
                            for a in range(2):
                                out[c, (i * 2 + a) * ncol + j] -= s * gr[q, i, a] * phi_c[q, j]


def linear_source(const double[:, :, ::1] coords, const double[:, :, ::1] dphig,
                  const double[:, ::1] phi, const double[::1] wq,
                  const double[:, :, ::1] f, double[:, ::1] out):
    """Element vectors of ``int f . v`` for f given at quadrature points (local, nogil).

    ``f`` has shape (ncells, nq, ncomp); ``out`` (ncells, n*ncomp) is overwritten.
    """
    cdef Py_ssize_t ncell = coords.shape[0]
    cdef Py_ssize_t nq = wq.shape[0]
    cdef Py_ssize_t n = phi.shape[1]
    cdef Py_ssize_t nc = f.shape[2]
    cdef Py_ssize_t c, q, i, a
    cdef double kinv[4]
    cdef double s
    if out.shape[0] != ncell or out.shape[1] != n * nc:
        raise ValueError("linear_source: output array has the wrong shape")
    with nogil:
        for c in range(ncell):
            for i in range(n * nc):
                out[c, i] = 0.0
            for q in range(nq):
                s = fabs(_jacobian(coords, c, dphig, q, kinv)) * wq[q]
                for i in range(n):
                    for a in range(nc):
                        out[c, i * nc + a] += s * phi[q, i] * f[c, q, a]


def linear_flux(const double[:, :, ::1] coords, const double[:, :, ::1] dphig,
                const double[:, :, ::1] dphi, const double[::1] wq,
                const double[:, :, :, ::1] flux, double[:, ::1] out):
    """Element vectors of ``int G : grad v`` for G at quadrature points (local, nogil).

    ``flux`` has shape (ncells, nq, ncomp, 2) (``G[a, b]`` pairs component ``a`` of the
    test function with ``d/dx_b``); ``out`` (ncells, n*ncomp) is overwritten.
    """
    cdef Py_ssize_t ncell = coords.shape[0]
    cdef Py_ssize_t nq = wq.shape[0]
    cdef Py_ssize_t n = dphi.shape[1]
    cdef Py_ssize_t nc = flux.shape[2]
    cdef Py_ssize_t c, q, i, a
    cdef double kinv[4]
    cdef double s
    g_arr = np.empty((nq, n, 2))
    cdef double[:, :, ::1] g = g_arr
    if out.shape[0] != ncell or out.shape[1] != n * nc:
        raise ValueError("linear_flux: output array has the wrong shape")
    with nogil:
        for c in range(ncell):
            for i in range(n * nc):
                out[c, i] = 0.0
            for q in range(nq):
                s = fabs(_jacobian(coords, c, dphig, q, kinv)) * wq[q]
                _physical_gradients(dphi, q, kinv, g)
                for i in range(n):
                    for a in range(nc):
                        out[c, i * nc + a] += s * (flux[c, q, a, 0] * g[q, i, 0]
                                                   + flux[c, q, a, 1] * g[q, i, 1])


cdef inline double _speed(const double[:, :, ::1] coords, Py_ssize_t e,
                          const double[:, ::1] dphig, Py_ssize_t q) noexcept nogil:
    cdef Py_ssize_t n
    cdef double tx = 0.0, ty = 0.0
    for n in range(dphig.shape[1]):
        tx += coords[e, n, 0] * dphig[q, n]
        ty += coords[e, n, 1] * dphig[q, n]
    return sqrt(tx * tx + ty * ty)


def curve_bilinear(int form, const double[:, :, ::1] coords, const double[:, ::1] dphig,
                   const double[:, ::1] phi, const double[:, ::1] dphi, int ncomp,
                   const double[::1] wq, const double[:, ::1] coef, double[:, ::1] out):
    """Element matrices of a bilinear form on curve elements (local, nogil).

    Parameters
    ----------
    form : int
        One of ``CURVE_*``.
    coords : ndarray, shape (nedges, ngeom, 2)
        Geometry node positions of each curve element.
    dphig : ndarray, shape (nq, ngeom)
        Reference derivatives of the geometry basis on [0, 1].
    phi, dphi : ndarray, shape (nq, n)
        Basis values and reference derivatives.
    ncomp : int
        Components of the field (rows and columns alike).
    wq : ndarray, shape (nq,)
        Quadrature weights on [0, 1].
    coef : ndarray, shape (nedges, nq)
        Coefficient at quadrature points.
    out : ndarray, shape (nedges, (n*ncomp)**2)
        Overwritten with the element matrices.
    """
    cdef Py_ssize_t ne = coords.shape[0]
    cdef Py_ssize_t nq = wq.shape[0]
    cdef Py_ssize_t n = phi.shape[1]
    cdef Py_ssize_t ncol = n * ncomp
    cdef Py_ssize_t e, q, i, j, a
    cdef double sp, val
    if form < _CMASS or form > _CGRAD:
        raise ValueError(f"curve_bilinear: unknown form {form}")
    if out.shape[0] != ne or out.shape[1] != ncol * ncol:
        raise ValueError("curve_bilinear: output array has the wrong shape")
    with nogil:
        for e in range(ne):
            for i in range(ncol * ncol):
                out[e, i] = 0.0
            for q in range(nq):
                sp = _speed(coords, e, dphig, q)
                for i in range(n):
                    for j in range(n):
                        if form == _CMASS:
                            val = wq[q] * sp * phi[q, i] * phi[q, j]
                        elif form == _CSTIFF:
                            val = wq[q] * dphi[q, i] * dphi[q, j] / sp
                        else:
                            val = wq[q] * phi[q, i] * dphi[q, j]
                        val = val * coef[e, q]
                        for a in range(ncomp):
                            out[e, (i * ncomp + a) * ncol + j * ncomp + a] += val


def curve_source(const double[:, :, ::1] coords, const double[:, ::1] dphig,
                 const double[:, ::1] phi, const double[::1] wq,
                 const double[:, :, ::1] f, double[:, ::1] out):
    """Element vectors of ``int_C f . v dl`` for f at quadrature points (local, nogil)."""
    cdef Py_ssize_t ne = coords.shape[0]
    cdef Py_ssize_t nq = wq.shape[0]
    cdef Py_ssize_t n = phi.shape[1]
    cdef Py_ssize_t nc = f.shape[2]
    cdef Py_ssize_t e, q, i, a
    cdef double s
    if out.shape[0] != ne or out.shape[1] != n * nc:
        raise ValueError("curve_source: output array has the wrong shape")
    with nogil:
        for e in range(ne):
            for i in range(n * nc):
                out[e, i] = 0.0
            for q in range(nq):
                s = wq[q] * _speed(coords, e, dphig, q)
                for i in range(n):
                    for a in range(nc):
                        out[e, i * nc + a] += s * phi[q, i] * f[e, q, a]


def curve_flux(const double[:, ::1] dphi, const double[::1] wq,
               const double[:, :, ::1] g, double[:, ::1] out):
    """Element vectors of ``int_C g . d_l v dl`` on curve elements (local, nogil).

    With ``dl = |x'| dxi`` and ``d_l = (1/|x'|) d/dxi`` the speed cancels:
    ``out[e, i*nc + a] = sum_q w_q g[e, q, a] dphi[q, i]``.  ``g`` has shape
    (nedges, nq, ncomp); ``out`` (nedges, n*ncomp) is overwritten.
    """
    cdef Py_ssize_t ne = g.shape[0]
    cdef Py_ssize_t nq = wq.shape[0]
    cdef Py_ssize_t n = dphi.shape[1]
    cdef Py_ssize_t nc = g.shape[2]
    cdef Py_ssize_t e, q, i, a
    if out.shape[0] != ne or out.shape[1] != n * nc or g.shape[1] != nq:
        raise ValueError("curve_flux: array shapes do not match")
    with nogil:
        for e in range(ne):
            for i in range(n * nc):
                out[e, i] = 0.0
            for q in range(nq):
                for i in range(n):
                    for a in range(nc):
                        out[e, i * nc + a] += wq[q] * g[e, q, a] * dphi[q, i]


def scatter_add(double[::1] target, const PetscInt[:, ::1] dofmap,
                const double[:, ::1] values):
    """Add element vectors into a local array: ``target[dofmap[c, i]] += values[c, i]``.

    Negative indices in ``dofmap`` are skipped (local, nogil).
    """
    cdef Py_ssize_t c, i
    cdef PetscInt d
    if dofmap.shape[0] != values.shape[0] or dofmap.shape[1] != values.shape[1]:
        raise ValueError("scatter_add: dofmap and values differ in shape")
    with nogil:
        for c in range(dofmap.shape[0]):
            for i in range(dofmap.shape[1]):
                d = dofmap[c, i]
                if d >= 0:
                    target[d] += values[c, i]


def coo_preallocate(Mat mat, const PetscInt[::1] rows, const PetscInt[::1] cols):
    """Set the COO pattern of a matrix (collective on the matrix).

    PETSc sorts the index arrays in place, so copies are passed.  Negative indices are
    ignored by PETSc.
    """
    if rows.shape[0] != cols.shape[0]:
        raise ValueError("coo_preallocate: row and column index arrays differ in length")
    ri = np.array(rows, dtype=np.int32, copy=True)
    ci = np.array(cols, dtype=np.int32, copy=True)
    cdef PetscInt[::1] r = ri
    cdef PetscInt[::1] cc = ci
    cdef PetscCount n = r.shape[0]
    cdef PetscInt *rp = NULL
    cdef PetscInt *cp = NULL
    if n > 0:
        rp = &r[0]
        cp = &cc[0]
    _check(MatSetPreallocationCOO(mat.mat, n, rp, cp))


def coo_set_values(Mat mat, const double[::1] values, bint add=False):
    """Set (or add) the matrix values in COO order (collective on the matrix)."""
    cdef const double *vp = NULL
    if values.shape[0] > 0:
        vp = &values[0]
    _check(MatSetValuesCOO(mat.mat, vp, ADD_VALUES if add else INSERT_VALUES))
