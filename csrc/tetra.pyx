# cython: language_level=3, boundscheck=False, wraparound=False
# cython: cdivision=True, initializedcheck=False
"""Element kernels on tetrahedra: the 3-D bilinear forms and load vectors (local, nogil).

The forms and their conventions are those of the triangle kernels (``assembly.pyx``):
element matrices row-major over (test node, test component) x (trial node, trial
component), the coefficient given at quadrature points, ``|det J| w_q`` applied here.
COO insertion and scattering reuse the triangle module's functions.
"""

from libc.math cimport fabs

import numpy as np

cdef enum:
    _MASS = 0        # phi_i phi_j (per component)
    _LAPLACE = 1     # grad phi_i . grad phi_j (per component)
    _SYMGRAD = 2     # grad u : grad v + grad u^T : grad v (2 eps(u) : eps(v))
    _DIV = 3         # -q div u (scalar rows, vector columns)
    _GRAD = 4        # -p div v (vector rows, scalar columns)
    _DIVDIV = 5      # div u div v

FORM_MASS = _MASS
FORM_LAPLACE = _LAPLACE
FORM_SYMGRAD = _SYMGRAD
FORM_DIV = _DIV
FORM_GRAD = _GRAD
FORM_DIVDIV = _DIVDIV


cdef inline double _jacobian(const double[:, :, ::1] coords, Py_ssize_t c,
                             const double[:, :, ::1] dphig, Py_ssize_t q,
                             double *kinv) noexcept nogil:
    """Inverse Jacobian ``kinv[e*3 + d] = d xi_e / d x_d`` at a point; return det J."""
    cdef Py_ssize_t n, d, e
    cdef double j[9]
    cdef double det
    for d in range(9):
        j[d] = 0.0
    for n in range(dphig.shape[1]):
        for d in range(3):
            for e in range(3):
                j[d * 3 + e] += coords[c, n, d] * dphig[q, n, e]     # d x_d / d xi_e
    det = (j[0] * (j[4] * j[8] - j[5] * j[7]) - j[1] * (j[3] * j[8] - j[5] * j[6])
           + j[2] * (j[3] * j[7] - j[4] * j[6]))
    kinv[0] = (j[4] * j[8] - j[5] * j[7]) / det
    kinv[1] = (j[2] * j[7] - j[1] * j[8]) / det
    kinv[2] = (j[1] * j[5] - j[2] * j[4]) / det
    kinv[3] = (j[5] * j[6] - j[3] * j[8]) / det
    kinv[4] = (j[0] * j[8] - j[2] * j[6]) / det
    kinv[5] = (j[2] * j[3] - j[0] * j[5]) / det
    kinv[6] = (j[3] * j[7] - j[4] * j[6]) / det
    kinv[7] = (j[1] * j[6] - j[0] * j[7]) / det
    kinv[8] = (j[0] * j[4] - j[1] * j[3]) / det
    return det


cdef inline void _physical(const double[:, :, ::1] dphi, Py_ssize_t q, const double *kinv,
                           double[:, ::1] g) noexcept nogil:
    """``g[i, d] = sum_e dphi[q, i, e] kinv[e, d]``."""
    cdef Py_ssize_t i, d, e
    for i in range(dphi.shape[1]):
        for d in range(3):
            g[i, d] = 0.0
            for e in range(3):
                g[i, d] += dphi[q, i, e] * kinv[e * 3 + d]


cdef inline double _pair(const double *kinv, const double[:, :, :, ::1] ref_s,
                         Py_ssize_t i, Py_ssize_t j, Py_ssize_t a, Py_ssize_t b) noexcept nogil:
    """``int d_a phi_i d_b phi_j / |det J|`` on an affine cell from the reference tensor."""
    cdef Py_ssize_t e, f
    cdef double val = 0.0
    for e in range(3):
        for f in range(3):
            val += kinv[e * 3 + a] * kinv[f * 3 + b] * ref_s[e, f, i, j]
    return val


cdef void _reference_tensors(int form, const double[:, ::1] phi_r,
                             const double[:, :, ::1] dphi_r, const double[:, ::1] phi_c,
                             const double[:, :, ::1] dphi_c, const double[::1] wq,
                             double[:, ::1] ref_m, double[:, :, :, ::1] ref_s,
                             double[:, :, ::1] ref_t) noexcept nogil:
    """Reference integrals M_ij, S[e, f]_ij = (d_e phi_i, d_f phi_j), T[e]_ij."""
    cdef Py_ssize_t i, j, e, f, q
    for i in range(phi_r.shape[1]):
        for j in range(phi_c.shape[1]):
            ref_m[i, j] = 0.0
            for e in range(3):
                ref_t[e, i, j] = 0.0
                for f in range(3):
                    ref_s[e, f, i, j] = 0.0
            for q in range(wq.shape[0]):
                ref_m[i, j] += wq[q] * phi_r[q, i] * phi_c[q, j]
                for e in range(3):
                    if form == _DIV:
                        ref_t[e, i, j] += wq[q] * phi_r[q, i] * dphi_c[q, j, e]
                    else:
                        ref_t[e, i, j] += wq[q] * dphi_r[q, i, e] * phi_c[q, j]
                    for f in range(3):
                        ref_s[e, f, i, j] += wq[q] * dphi_r[q, i, e] * dphi_c[q, j, f]


cdef void _affine_cell(int form, Py_ssize_t c, double cst, const double *kinv, int ncr,
                       int ncc, double[:, ::1] ref_m, double[:, :, :, ::1] ref_s,
                       double[:, :, ::1] ref_t, double[:, ::1] out) noexcept nogil:
    """Add the element matrix of an affine cell with a constant coefficient ``cst``."""
    cdef Py_ssize_t nr = ref_m.shape[0]
    cdef Py_ssize_t nb = ref_m.shape[1]
    cdef Py_ssize_t ncol = nb * ncc
    cdef Py_ssize_t i, j, a, b, e, f, row
    cdef double g[9]
    cdef double val
    for e in range(3):
        for f in range(3):
            g[e * 3 + f] = (kinv[e * 3] * kinv[f * 3] + kinv[e * 3 + 1] * kinv[f * 3 + 1]
                            + kinv[e * 3 + 2] * kinv[f * 3 + 2])
    for i in range(nr):
        for j in range(nb):
            if form == _MASS:
                val = cst * ref_m[i, j]
                for a in range(ncr):
                    out[c, (i * ncr + a) * ncol + j * ncc + a] += val
            elif form == _LAPLACE or form == _SYMGRAD:
                val = 0.0
                for e in range(3):
                    for f in range(3):
                        val += g[e * 3 + f] * ref_s[e, f, i, j]
                val = cst * val
                for a in range(ncr):
                    out[c, (i * ncr + a) * ncol + j * ncc + a] += val
                if form == _SYMGRAD:
                    for a in range(3):
                        row = (i * 3 + a) * ncol + j * 3
                        for b in range(3):
                            out[c, row + b] += cst * _pair(kinv, ref_s, i, j, b, a)
            elif form == _DIVDIV:
                for a in range(3):
                    row = (i * 3 + a) * ncol + j * 3
                    for b in range(3):
                        out[c, row + b] += cst * _pair(kinv, ref_s, i, j, a, b)
            elif form == _DIV:
                for b in range(3):
                    out[c, i * ncol + j * 3 + b] -= cst * (
                        kinv[b] * ref_t[0, i, j] + kinv[3 + b] * ref_t[1, i, j]
                        + kinv[6 + b] * ref_t[2, i, j])
            else:
                for a in range(3):
                    out[c, (i * 3 + a) * ncol + j] -= cst * (
                        kinv[a] * ref_t[0, i, j] + kinv[3 + a] * ref_t[1, i, j]
                        + kinv[6 + a] * ref_t[2, i, j])


cdef void _point(int form, Py_ssize_t c, double s, Py_ssize_t q, int ncr, int ncc,
                 const double[:, ::1] phi_r, const double[:, ::1] phi_c,
                 double[:, ::1] gr, double[:, ::1] gc, double[:, ::1] out) noexcept nogil:
    """Add one quadrature point's contribution (weight ``s``) to a cell's matrix."""
    cdef Py_ssize_t nr = phi_r.shape[1]
    cdef Py_ssize_t nb = phi_c.shape[1]
    cdef Py_ssize_t ncol = nb * ncc
    cdef Py_ssize_t i, j, a, b, row
    cdef double dot
    for i in range(nr):
        for j in range(nb):
            if form == _MASS or form == _LAPLACE or form == _SYMGRAD:
                if form == _MASS:
                    dot = s * phi_r[q, i] * phi_c[q, j]
                else:
                    dot = s * (gr[i, 0] * gc[j, 0] + gr[i, 1] * gc[j, 1] + gr[i, 2] * gc[j, 2])
                for a in range(ncr):
                    out[c, (i * ncr + a) * ncol + j * ncc + a] += dot
                if form == _SYMGRAD:
                    for a in range(3):
                        row = (i * 3 + a) * ncol + j * 3
                        for b in range(3):
                            out[c, row + b] += s * gr[i, b] * gc[j, a]
            elif form == _DIVDIV:
                for a in range(3):
                    row = (i * 3 + a) * ncol + j * 3
                    for b in range(3):
                        out[c, row + b] += s * gr[i, a] * gc[j, b]
            elif form == _DIV:
                for b in range(3):
                    out[c, i * ncol + j * 3 + b] -= s * phi_r[q, i] * gc[j, b]
            else:
                for a in range(3):
                    out[c, (i * 3 + a) * ncol + j] -= s * gr[i, a] * phi_c[q, j]


def bilinear(int form, const double[:, :, ::1] coords, const double[:, :, ::1] dphig,
             const double[:, ::1] phi_r, const double[:, :, ::1] dphi_r, int ncr,
             const double[:, ::1] phi_c, const double[:, :, ::1] dphi_c, int ncc,
             const double[::1] wq, const double[:, ::1] coef,
             const unsigned char[::1] affine, double[:, ::1] out, bint accumulate=False):
    """Element matrices of a bilinear form on every tetrahedron (local, nogil).

    A cell flagged ``affine`` whose coefficient is constant over it takes the tensor
    path (reference integrals combined with its constant inverse Jacobian); the others
    (curved cells, varying coefficients) are integrated point by point.  The arguments
    are those of the triangle kernel (``assembly.bilinear``) with 3-D shapes:
    ``coords`` (ncells, ngeom, 3), gradients (nq, n, 3).
    """
    cdef Py_ssize_t ncell = coords.shape[0]
    cdef Py_ssize_t nq = wq.shape[0]
    cdef Py_ssize_t nr = phi_r.shape[1]
    cdef Py_ssize_t nb = phi_c.shape[1]
    cdef Py_ssize_t c, q, row
    cdef double kinv[9]
    cdef double det
    cdef bint fast
    if form < _MASS or form > _DIVDIV:
        raise ValueError(f"bilinear: unknown form {form}")
    if out.shape[0] != ncell or out.shape[1] != nr * ncr * nb * ncc:
        raise ValueError("bilinear: output array has the wrong shape")
    if affine.shape[0] != ncell or coef.shape[0] != ncell or coef.shape[1] != nq:
        raise ValueError("bilinear: affine flags or coefficients have the wrong shape")
    if coords.shape[2] != 3 or dphig.shape[2] != 3:
        raise ValueError("bilinear: 3-D coordinates and gradients expected")
    if form in (_MASS, _LAPLACE, _SYMGRAD) and ncr != ncc:
        raise ValueError("bilinear: this form needs equal row and column components")
    if (form == _SYMGRAD or form == _DIVDIV) and (ncr != 3 or ncc != 3):
        raise ValueError("bilinear: this form needs 3-component rows and columns")
    if form == _DIV and (ncr != 1 or ncc != 3):
        raise ValueError("bilinear: the divergence form maps vectors to scalars")
    if form == _GRAD and (ncr != 3 or ncc != 1):
        raise ValueError("bilinear: the gradient form maps scalars to vectors")
    gr_arr = np.empty((nr, 3))
    gc_arr = np.empty((nb, 3))
    cdef double[:, ::1] gr = gr_arr
    cdef double[:, ::1] gc = gc_arr
    ref_m_arr = np.empty((nr, nb))
    ref_s_arr = np.empty((3, 3, nr, nb))
    ref_t_arr = np.empty((3, nr, nb))
    cdef double[:, ::1] ref_m = ref_m_arr
    cdef double[:, :, :, ::1] ref_s = ref_s_arr
    cdef double[:, :, ::1] ref_t = ref_t_arr
    with nogil:
        _reference_tensors(form, phi_r, dphi_r, phi_c, dphi_c, wq, ref_m, ref_s, ref_t)
        for c in range(ncell):
            if not accumulate:
                for row in range(out.shape[1]):
                    out[c, row] = 0.0
            fast = affine[c] != 0
            if fast:
                for q in range(1, nq):
                    if coef[c, q] != coef[c, 0]:
                        fast = False
                        break
            if fast:
                det = _jacobian(coords, c, dphig, 0, kinv)
                _affine_cell(form, c, fabs(det) * coef[c, 0], kinv, ncr, ncc,
                             ref_m, ref_s, ref_t, out)
                continue
            for q in range(nq):
                det = _jacobian(coords, c, dphig, q, kinv)
                _physical(dphi_r, q, kinv, gr)
                _physical(dphi_c, q, kinv, gc)
                _point(form, c, fabs(det) * wq[q] * coef[c, q], q, ncr, ncc, phi_r, phi_c,
                       gr, gc, out)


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
    cdef double kinv[9]
    cdef double s
    if out.shape[0] != ncell or out.shape[1] != n * nc or f.shape[1] != nq:
        raise ValueError("linear_source: arrays have inconsistent shapes")
    with nogil:
        for c in range(ncell):
            for i in range(n * nc):
                out[c, i] = 0.0
            for q in range(nq):
                s = fabs(_jacobian(coords, c, dphig, q, kinv)) * wq[q]
                for i in range(n):
                    for a in range(nc):
                        out[c, i * nc + a] += s * f[c, q, a] * phi[q, i]
