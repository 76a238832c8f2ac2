"""The discrete Stokes operator of (3.4)-(3.6): named element blocks and the flow matrices.

The bilinear form of :mod:`pcaps.physics.stokes` on the active cells, block by block
(:class:`pcaps.physics.blocks.BlockMatrix`):

* ``("v", "v")``: ``int 2 mu eps(v) : eps(w)``; ``("v", "p")``: ``-int p div w``;
  ``("p", "v")``: ``-int q div v`` (the sign keeps the form symmetric);
  ``("p", "p")``: an empty pressure mass (the pattern of a discontinuous pressure);
* ``("idle", "idle")``: identity rows of the DOFs that no active cell touches (a wall
  strip or a rigid particle left out);
* ``("tangent", "tangent")``: the membrane tangent on membrane node pairs (reserved
  when membrane nodes are given, :class:`pcaps.physics.stokes_systems.MembraneTangent`).

The Schur complement's preconditioner is the pressure mass scaled by ``-1/mu`` of each
phase (docs/design.md 3), ``("p", "p")``, with ``("diagonal", "diagonal")`` the identity
on the idle rows.  Constrained rows and columns become identity rows in ``matrix`` and
``schur_pre``; ``operator`` keeps them (the reaction, the lift of the constraints).
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from pcaps import solvers
from pcaps.fem import assemble as fa
from pcaps.fem.space import Layout
from pcaps.physics.blocks import Block, BlockMatrix
from pcaps.physics.stokes_systems import MembraneTangent

#: the named blocks that are not a pair of fields: the identity rows of the DOFs no
#: active cell touches, the membrane tangent, the diagonal of the Schur preconditioner
IDLE: Block = ("idle", "idle")
TANGENT: Block = ("tangent", "tangent")
DIAGONAL: Block = ("diagonal", "diagonal")

SAME = PETSc.Mat.Structure.SAME_NONZERO_PATTERN


class StokesOperator:
    """The flow operator, its constrained matrix and the Schur preconditioner (collective).

    Assembled on the mesh's current geometry by :meth:`update` (the matrices are built
    on the first call and refilled in place after).

    Parameters
    ----------
    layout : pcaps.fem.space.Layout
        The ``(v, p)`` layout.
    integrator : pcaps.fem.assemble.CellIntegrator
        Its cell integrator.
    active : ndarray of bool
        The local cells of the flow domain.
    rows : ndarray of int32
        The constrained global rows this rank owns.
    tangent : MembraneTangent or None
        Reserve the membrane tangent's block.

    Attributes
    ----------
    operator : PETSc.Mat
        The unconstrained flow operator.
    matrix : PETSc.Mat
        The constrained one (constrained rows and columns identity).
    schur_pre : PETSc.Mat
        The matrix whose pressure block preconditions the Schur complement.
    idle_local : ndarray
        The owned local DOFs no active cell touches on any rank.
    """

    operator: PETSc.Mat
    matrix: PETSc.Mat
    schur_pre: PETSc.Mat

    def __init__(self, layout: Layout, integrator: fa.CellIntegrator, active: np.ndarray,
                 rows: np.ndarray, tangent: MembraneTangent | None):
        self.layout = layout
        self.integrator = integrator
        self.active = active
        self.rows = rows
        self.tangent = tangent
        owned = np.zeros(layout.local_size, dtype=bool)
        owned[layout.owned_local] = True
        self.idle_local = np.flatnonzero(owned & ~self._used_dofs())
        self._element: dict[Block, np.ndarray] = {}
        v, p = layout.fields["v"], layout.fields["p"]
        vg, pg = v.cell_global[active], p.cell_global[active]
        idle_g = layout.local_to_global[self.idle_local].astype(np.int32)[:, None]
        blocks = {("v", "v"): (vg, vg), ("v", "p"): (vg, pg), ("p", "v"): (pg, vg),
                  ("p", "p"): (pg, pg), IDLE: (idle_g, idle_g)}
        if tangent is not None:
            blocks[TANGENT] = tangent.block
        self._coo = BlockMatrix(layout, blocks)
        diag_l = layout.owned_local
        diag_g = layout.local_to_global[diag_l].astype(np.int32)[:, None]
        self._diag_v = np.zeros((len(diag_l), 1))
        self._diag_v[np.isin(diag_l, self.idle_local), 0] = 1.0
        self._schur_coo = BlockMatrix(layout, {("p", "p"): (pg, pg),
                                               DIAGONAL: (diag_g, diag_g)})

    def _used_dofs(self) -> np.ndarray:
        """Local flags of the DOFs touched by an active cell on any rank (collective)."""
        lay = self.layout
        out = np.zeros(lay.local_size, dtype=bool)
        out[lay.marked_on_any_rank(np.concatenate(
            [lay.fields[name].cell_local[self.active].ravel() for name in ("v", "p")]))] = True
        return out

    def update(self, mu: np.ndarray) -> None:
        """Recompute the element matrices on the current geometry and refill (collective).

        ``mu``: the scaled viscosity per cell (zero on inactive cells).
        """
        ci, act = self.integrator, self.active
        # (3.5): 2 mu eps(v) : eps(w) - p div w; (3.4): -q div v (sign kept symmetric)
        self._element = {("v", "v"): ci.matrix(fa.SYMGRAD, "v", "v", mu)[act],
                         ("v", "p"): ci.matrix(fa.GRAD, "v", "p")[act],
                         ("p", "v"): ci.matrix(fa.DIV, "p", "v")[act],
                         ("p", "p"): ci.matrix(fa.MASS, "p", "p", 0.0)[act],
                         IDLE: np.ones((len(self.idle_local), 1))}
        # Schur preconditioner: -M_p / mu of the phase (docs/design.md 3); constrained rows
        # become identity rows; its pressure block is extracted by the solver
        inv_mu = np.divide(1.0, mu, out=np.zeros_like(mu), where=mu > 0)
        schur = self._schur_coo.assemble({
            ("p", "p"): ci.matrix(fa.MASS, "p", "p", -inv_mu)[act], DIAGONAL: self._diag_v})
        if hasattr(self, "schur_pre"):
            schur.copy(self.schur_pre, structure=SAME)
        else:
            self.schur_pre = schur.copy()
        self.schur_pre.zeroRowsColumns(self.rows, 1.0)
        mat = self.fill(None)
        if not hasattr(self, "operator"):
            self.operator = mat.duplicate(copy=True)
            self.matrix = mat.duplicate(copy=True)
        else:
            mat.copy(self.operator, structure=SAME)
            mat.copy(self.matrix, structure=SAME)
        self.matrix.zeroRowsColumns(self.rows, 1.0)

    def fill(self, tangent: np.ndarray | None) -> PETSc.Mat:
        """Return the unconstrained operator plus ``tangent`` (None: none) (collective).

        ``tangent`` (2 nn, 2 nn) on the membrane nodes; the matrix returned is the
        assembly buffer, overwritten by the next fill.
        """
        values = dict(self._element)
        if self.tangent is not None:
            values[TANGENT] = self.tangent.values(tangent)
        elif tangent is not None:
            raise ValueError("StokesProblem: a membrane tangent needs membrane=True")
        return self._coo.assemble(values)

    def constrained(self, tangent: np.ndarray | None, out: PETSc.Mat | None = None
                    ) -> PETSc.Mat:
        """Return the constrained operator plus ``tangent``, in ``out`` or new (collective)."""
        mat = self.fill(tangent)
        if out is None:
            out = mat.duplicate(copy=True)
        else:
            mat.copy(out, structure=SAME)
        out.zeroRowsColumns(self.rows, 1.0)
        return out

    def destroy(self) -> None:
        """Free the matrices (collective)."""
        solvers.destroy(*(self.__dict__.pop(n, None) for n in ("matrix", "operator", "schur_pre")))
        self._coo.destroy()
        self._schur_coo.destroy()
