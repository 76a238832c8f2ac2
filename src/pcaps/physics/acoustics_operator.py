"""The real form of the first-order acoustic operator, by named blocks, and its lift.

The discrete problem of :mod:`pcaps.physics.acoustics` (scaled units; the unit element
matrices below, the per-cell coefficients ``m, nu, b, s`` and the grad-div factor ``g``)

``[-m M + i nu K + (g/s) V] xi + (beta - g) G p = 0``,  ``D xi - s Mp p = 0``,
``beta = 1 + i b``.

Real form
---------
PETSc is real: a complex coefficient ``z = zr + i zi`` acting on a form ``F`` becomes
``[[zr F, -zi F], [zi F, zr F]]`` on ``(re, im)``.  The layout has four fields, in
section order ``xi_re, xi_im`` (vector P3) and ``p_re, p_im`` (scalar P2), and the form
the twelve blocks of :data:`BLOCKS`, each named by its (test, trial) fields
(:func:`real_form`).

:class:`AcousticOperator` keeps the constrained matrix (assembled in place, rows and
columns of the wall DOFs replaced by the identity) and the lift, the small rectangular
block ``A[:, wall DOFs]`` of the unconstrained matrix, so that a new phase only needs a
new right-hand side (:meth:`AcousticOperator.lifted`) and a new frequency or geometry
only a refill (``MatSetValuesCOO``).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from petsc4py import PETSc

from pcaps import solvers
from pcaps.fem import assemble as fa
from pcaps.fem.assemble3d import TetIntegrator
from pcaps.fem.space import SectionLayout
from pcaps.physics.blocks import Block, BlockMatrix

#: the blocks of the real form, (test field, trial field), in assembly order: the
#: momentum equation's (xi, xi) and (xi, p) blocks, the constitutive relation's (p, xi)
#: and (p, p) blocks (the real and imaginary parts of ``D`` and ``Mp`` do not couple)
BLOCKS: tuple[Block, ...] = (
    ("xi_re", "xi_re"), ("xi_re", "xi_im"), ("xi_im", "xi_re"), ("xi_im", "xi_im"),
    ("xi_re", "p_re"), ("xi_re", "p_im"), ("xi_im", "p_re"), ("xi_im", "p_im"),
    ("p_re", "xi_re"), ("p_im", "xi_im"), ("p_re", "p_re"), ("p_im", "p_im"))


def unit_matrices(ci: fa.CellIntegrator | TetIntegrator) -> dict[str, np.ndarray]:
    """Return the unit element matrices ``M, K, G, D, Mp, V`` on the current geometry (local).

    Triangles (:class:`~pcaps.fem.assemble.CellIntegrator`) or tetrahedra
    (:class:`~pcaps.fem.assemble3d.TetIntegrator`): the form numbers are shared.
    """
    return {
        "M": ci.matrix(fa.MASS, "xi_re", "xi_re"),      # xi . eta
        "K": ci.matrix(fa.SYMGRAD, "xi_re", "xi_re"),   # 2 eps(xi) : eps(eta)
        "G": ci.matrix(fa.GRAD, "xi_re", "p_re"),       # -p div(eta)
        "D": ci.matrix(fa.DIV, "p_re", "xi_re"),        # -q div(xi)
        "Mp": ci.matrix(fa.MASS, "p_re", "p_re"),       # p q
        "V": ci.matrix(fa.DIVDIV, "xi_re", "xi_re"),    # div(xi) div(eta)
    }


def real_form(unit: Mapping[str, np.ndarray], coefficients: Mapping[str, np.ndarray],
              on: np.ndarray, grad_div: float) -> dict[Block, np.ndarray]:
    """Return the element matrices of the twelve blocks of :data:`BLOCKS`, by name (local).

    ``unit`` from :func:`unit_matrices`; ``coefficients`` the per-cell ``m, nu, b, s``
    (:meth:`pcaps.physics.acoustics.AcousticProblem.coefficients`); ``on`` (nc, 1) 1 on
    the cells of the fluid, 0 on removed ones; ``grad_div`` the factor ``g``.
    """
    u = unit
    m, nu, b, s = (coefficients[k][:, None] for k in ("m", "nu", "b", "s"))
    g = grad_div * on
    # grad-div factor gamma/(rho_ref c_ref^2) = g/s (zero where s = 0: removed cells)
    gs = np.divide(g, s, out=np.zeros_like(s), where=s > 0)
    # eq (3.1): rho0 (i omega)^2 xi . eta -> -m M; P1 : grad eta with
    # P1 = -beta p1 I + i omega mu (grad xi + grad xi^T), beta = 1 + i b (point 0);
    # plus the consistent grad-div term gamma (div xi + p1/(rho0 c0^2)) div eta
    return {("xi_re", "xi_re"): -m * u["M"] + gs * u["V"], ("xi_re", "xi_im"): -nu * u["K"],
            ("xi_im", "xi_re"): nu * u["K"], ("xi_im", "xi_im"): -m * u["M"] + gs * u["V"],
            ("xi_re", "p_re"): (on - g) * u["G"], ("xi_re", "p_im"): -b * u["G"],
            ("xi_im", "p_re"): b * u["G"], ("xi_im", "p_im"): (on - g) * u["G"],
            # eq (2.6): div(xi) + p1 / (rho0 c0^2) = 0, tested with -q
            ("p_re", "xi_re"): on * u["D"], ("p_im", "xi_im"): on * u["D"],
            ("p_re", "p_re"): -s * u["Mp"], ("p_im", "p_im"): -s * u["Mp"]}


class AcousticOperator:
    """The constrained real-form matrix and its lift (collective on the layout's communicator).

    Parameters
    ----------
    layout : pcaps.fem.space.Layout or pcaps.fem.space3d.TetLayout
        The layout of :data:`pcaps.physics.acoustics.FIELDS`.
    prefix : str
        Options prefix of the matrix.
    bc_local : ndarray of int32
        The constrained local DOFs (the walls; a rigid capsule's inside).

    Attributes
    ----------
    matrix : PETSc.Mat
        The constrained matrix, refilled in place (:meth:`refill`).
    lift : PETSc.Mat or None
        The columns of the constrained DOFs of the unconstrained matrix (owned rows).
    rows : ndarray of int32
        The constrained global rows this rank owns.
    """

    def __init__(self, layout: SectionLayout, prefix: str, bc_local: np.ndarray):
        f = layout.fields
        self.layout = layout
        self._coo = BlockMatrix(layout, {(r, c): (f[r].cell_global, f[c].cell_global)
                                         for r, c in BLOCKS}, prefix=prefix)
        self.matrix: PETSc.Mat = self._coo.mat
        self.lift: PETSc.Mat | None = None
        owned = np.zeros(layout.local_size, dtype=bool)
        owned[layout.owned_local] = True
        self.rows = layout.local_to_global[bc_local[owned[bc_local]]].astype(np.int32)
        comm = layout.mesh.comm
        r0, r1 = self.matrix.getOwnershipRange()
        self._owned_is = PETSc.IS().createStride(r1 - r0, r0, 1, comm=comm)
        self._bc_is = PETSc.IS().createGeneral(np.sort(self.rows), comm=comm)

    def refill(self, values: Mapping[Block, np.ndarray]) -> None:
        """Assemble the blocks' element matrices, keep the lift, constrain (collective)."""
        self._coo.assemble(values)
        mat = self.matrix
        mat.assemble()
        if self.lift is None:
            self.lift = mat.createSubMatrix(self._owned_is, self._bc_is)
        else:
            mat.createSubMatrix(self._owned_is, self._bc_is, submat=self.lift)
        mat.zeroRowsColumns(self.rows, 1.0)

    def lifted(self, xbc: PETSc.Vec) -> PETSc.Vec:
        """Return the right-hand side ``-A x_bc``, ``x_bc`` on the constrained rows (collective).

        ``xbc``: the constrained values (zero elsewhere).  Returns a new vector.
        """
        assert self.lift is not None
        b = self.layout.create_vec()
        r0 = b.getOwnershipRange()[0]
        idx = self._bc_is.getIndices() - r0
        wall, _ = self.lift.createVecs()
        wall.setArray(xbc.getArray(readonly=True)[idx])
        self.lift.mult(wall, b)
        b.scale(-1.0)
        b.getArray()[idx] = xbc.getArray(readonly=True)[idx]
        wall.destroy()
        return b

    def destroy(self) -> None:
        """Free the matrices and index sets (collective)."""
        solvers.destroy(self.lift, self._owned_is, self._bc_is)
        self.lift = None
        self._coo.destroy()
