"""Integration on tetrahedral meshes: element matrices and vectors from the 3-D kernels.

:class:`TetIntegrator` is the 3-D counterpart of :class:`pcaps.fem.assemble.CellIntegrator`
(tabulated elements of a layout at one quadrature rule; coefficients, integrals, nodes
and interpolation from their common base,
:class:`~pcaps.fem.assemble.CellIntegration`); its element matrices go into the same
:class:`~pcaps.fem.assemble.CooMatrix` and :func:`~pcaps.fem.assemble.assemble_vector`.
"""

from __future__ import annotations

import numpy as np

from pcaps._kernels import tetra as _k
from pcaps.fem.assemble import CellIntegration
from pcaps.fem.tetra import LagrangeTetrahedron, tetrahedron_rule

MASS = _k.FORM_MASS
LAPLACE = _k.FORM_LAPLACE
SYMGRAD = _k.FORM_SYMGRAD
DIV = _k.FORM_DIV
GRAD = _k.FORM_GRAD
DIVDIV = _k.FORM_DIVDIV


class TetIntegrator(CellIntegration):
    """Tabulated elements of a tetrahedral layout at a rule exact to ``degree`` (local).

    Parameters
    ----------
    layout : pcaps.fem.space3d.TetLayout
        The layout whose fields are integrated.
    degree : int
        Polynomial degree the rule integrates exactly.
    """

    element = LagrangeTetrahedron
    rule = staticmethod(tetrahedron_rule)

    def geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Physical points (nc, nq, 3), |det J| w (nc, nq), inverse Jacobians (nc, nq, 3, 3)."""
        x = self.coords
        xq = np.matmul(self.phig, x)
        jac = np.einsum("cnd,qne->cqde", x, self.dphig)
        det = np.linalg.det(jac)
        return xq, np.abs(det) * self.weights[None, :], np.linalg.inv(jac)

    def matrix(self, form, row: str, col: str, coef=1.0) -> np.ndarray:
        """Element matrices (ncells, R*C) of a form, or a list of (form, coef), row x col.

        The forms are those of :class:`~pcaps.fem.assemble.CellIntegrator`: ``MASS,
        LAPLACE, SYMGRAD, DIV, GRAD, DIVDIV``.
        """
        terms = form if isinstance(form, (list, tuple)) else [(form, coef)]
        fr, fc = self.layout.fields[row], self.layout.fields[col]
        phr, dphr = self.tabulation(fr.degree)
        phc, dphc = self.tabulation(fc.degree)
        nc = self.mesh.num_cells
        out = np.empty((nc, phr.shape[1] * fr.ncomp * phc.shape[1] * fc.ncomp))
        affine = self.mesh.affine_cells()
        for n, (f, c) in enumerate(terms):
            _k.bilinear(f, self.coords, self.dphig, phr, dphr, fr.ncomp, phc, dphc, fc.ncomp,
                        self.weights, self._coef(c), affine, out, n > 0)
        return out

    def source(self, field: str, f_q: np.ndarray) -> np.ndarray:
        """Element vectors of ``int f . v``; ``f_q`` (nc, nq[, ncomp])."""
        fld = self.layout.fields[field]
        ph, _ = self.tabulation(fld.degree)
        nc = self.mesh.num_cells
        f_q = np.ascontiguousarray(np.asarray(f_q, float).reshape(nc, self.nq, fld.ncomp))
        out = np.empty((nc, ph.shape[1] * fld.ncomp))
        _k.linear_source(self.coords, self.dphig, ph, self.weights, f_q, out)
        return out

    def evaluate(self, field: str, local: np.ndarray, gradient: bool = False):
        """Values (nc, nq, ncomp) at quadrature points [and gradients (nc, nq, ncomp, 3)]."""
        fld = self.layout.fields[field]
        ph, dph = self.tabulation(fld.degree)
        u = fld.cell_values(local)
        val = np.matmul(ph, u)
        if not gradient:
            return val
        _, _, inv = self.geometry()
        gref = np.einsum("qnb,cnk->cqkb", dph, u)
        return val, np.einsum("cqkb,cqba->cqka", gref, inv)
