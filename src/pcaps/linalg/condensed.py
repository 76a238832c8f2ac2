"""Block elimination of the DOFs that never change: :class:`CondensedLU`.

On a mesh of which only a part moves (the disc around the capsule), the rows and
columns of the cells outside never change: they are eliminated once, and a change of
the moving part refactorizes only its Schur complement.
"""

from __future__ import annotations

from typing import Any

from petsc4py import PETSc

from pcaps.linalg.core import destroy, direct_solver, solve
from pcaps.linalg.factorization import Factorization, LaggedLU
from pcaps.memory import trim_heap

#: columns of the fixed-to-changing coupling solved together by :class:`CondensedLU`
CONDENSE_BLOCK = 64


class CondensedLU(Factorization):
    """An LU solver for a matrix of which only a known block changes (collective).

    The DOFs split into *fixed* ones ``f``, whose rows and columns never change (the
    DOFs of cells that never move, e.g. outside the moving part of a mesh), and
    *changing* ones ``c``.  Block elimination of ``f``,

        ``S = A_cc - A_cf A_ff^{-1} A_fc``,

    needs ``A_ff`` factored once: ``A_fc`` is non-zero only in the columns of the
    changing DOFs ``b`` that share a cell with fixed ones (the rim of the moving part),
    so ``A_cf A_ff^{-1} A_fc`` is a dense ``b x b`` block, computed once by solves with
    :data:`CONDENSE_BLOCK` right-hand sides at a time (``MatMatSolve``).  A change of the
    matrix then refills ``S`` only, whose factorization is a :class:`LaggedLU`: with
    ``reuse`` its old factors precondition GMRES on the new ``S`` while that converges
    (the resonant cavity mode, which made lagged factors of the whole acoustic operator
    converge slowly, lives in the eliminated part), else ``S`` is refactorized: the
    changing DOFs plus the dense rim block, a fraction of the whole.  A solve is
    ``y = A_ff^{-1} b_f``, ``x_c = S^{-1} (b_c - A_cf y)``,
    ``x_f = A_ff^{-1} (b_f - A_fc x_c)``: two substitutions with ``A_ff``'s factors and
    one solve with ``S``.

    The owner refills the matrix in place and calls :meth:`changed`; ``everything=True``
    when the fixed block changed too (a new frequency), which redoes the condensation.
    The counters are those of the factorization of ``S`` (one :class:`SolveCounters`,
    shared with it).

    Parameters
    ----------
    mat : PETSc.Mat
        The (constrained) matrix, refilled in place by the owner.
    changing : ndarray of bool
        For each owned row (in the ownership range's order), whether it may change.
    fixed_rim : ndarray of bool
        For each owned row: a changing row that shares a cell with fixed ones.
    prefix : str
        Options prefix; the two LU solvers are ``<prefix>fixed_`` and ``<prefix>condensed_``.
    comm : PETSc.Comm
        Communicator.

    Attributes
    ----------
    condensations : int
        Factorizations of ``A_ff`` (with the rim block).
    timings : dict
        ``factorization_s`` (all of it), ``condensation_s`` (the part of it spent on
        ``A_ff`` and the rim block), ``solve_s``.
    sizes : dict
        ``fixed``, ``changing`` and ``rim`` DOF counts (global).
    """

    def __init__(self, mat: PETSc.Mat, changing, fixed_rim, prefix: str, comm):
        import numpy as np

        super().__init__()
        self.mat = mat
        self.comm = comm
        r0, r1 = mat.getOwnershipRange()
        changing = np.asarray(changing, bool)
        rim = np.asarray(fixed_rim, bool) & changing
        if changing.shape != (r1 - r0,) or rim.shape != (r1 - r0,):
            raise ValueError("CondensedLU: one flag per owned row is needed")
        rows = np.arange(r0, r1, dtype=np.int32)
        self.is_f = PETSc.IS().createGeneral(rows[~changing], comm=comm)
        self.is_c = PETSc.IS().createGeneral(rows[changing], comm=comm)
        mcomm = comm.tompi4py()
        # the changing rows in the numbering of the condensed matrix (the concatenation
        # of every rank's changing rows, in rank order), and the rim among them
        n_c = int(changing.sum())
        c0 = mcomm.exscan(n_c) or 0
        c_index = np.full(r1 - r0, -1, np.int64)
        c_index[changing] = c0 + np.arange(n_c)
        self._rim_full = rows[rim]                                  # owned, full numbering
        self._rim_c = c_index[rim]                                  # owned, condensed
        self.rim_c_all = np.concatenate(mcomm.allgather(self._rim_c)).astype(np.int32)
        self.rim_full_all = np.concatenate(mcomm.allgather(self._rim_full)).astype(np.int32)
        self.sizes = {"fixed": mcomm.allreduce(int((~changing).sum())),
                      "changing": mcomm.allreduce(n_c), "rim": len(self.rim_c_all)}
        self.is_rim = PETSc.IS().createGeneral(self._rim_full.astype(np.int32), comm=comm)
        self.condensations = 0
        self.timings = {"factorization_s": 0.0, "condensation_s": 0.0, "solve_s": 0.0}
        self.max_it = 30                # the lag budget of S's solves (LaggedLU.max_it)
        self._state = 0                 # changes of the changing block
        self._fixed_state = 0           # changes of the fixed block
        self._filled: int | None = None
        self._condensed: int | None = None
        # set by the first use (_condense, _fill_schur)
        self.a_cc: Any = None
        self.schur: Any = None
        self.a_ff: Any = None
        self.a_fc: Any = None
        self.a_cf: Any = None
        self.ksp_f: Any = None
        self._s: Any = None             # LaggedLU of S
        self.prefix = prefix
        self._rim_block: Any = None
        self._coo_count = 0

    # -- the Factorization interface ---------------------------------------------------
    @property
    def ksp(self) -> PETSc.KSP | None:
        """The KSP of the condensed system (None before its first factorization)."""
        return self._s.ksp if self._s is not None else None

    def ksps(self) -> list[PETSc.KSP]:
        """Return the fixed block's KSP and the condensed system's (those that exist)."""
        return [k for k in (self.ksp_f, self.ksp) if k is not None]

    def jump(self) -> None:
        """Announce a large change of the changing block (:meth:`LaggedLU.jump`)."""
        if self._s is not None:
            self._s.jump()

    def changed(self, everything: bool = False) -> None:
        """Record that the changing block changed; ``everything``: the fixed one too."""
        self._state += 1
        if everything:
            self._fixed_state += 1

    @property
    def current(self) -> bool:
        """Whether the factorization belongs to the current matrix."""
        return (self._s is not None and self._condensed == self._fixed_state
                and self._filled == self._state and self._s.current)

    def _prepare(self) -> None:
        """Condense when the fixed block changed, refill ``S`` when the matrix did."""
        import time

        t0 = time.perf_counter()
        if self._condensed != self._fixed_state:
            self._condense()
            self._filled = None
        if self._filled != self._state:
            self._fill_schur()
            self._s.changed()
            self._filled = self._state
        self.timings["factorization_s"] += time.perf_counter() - t0

    def invalidate(self) -> None:
        """Make the next solve refactorize ``S`` (:meth:`LaggedLU.invalidate`; not collective).

        The condensed fixed block is exact and never changes: it is kept.
        """
        self._s.invalidate()

    def factor(self) -> None:
        """Condense (when the fixed block changed) and factor ``S`` (collective)."""
        self._prepare()
        before = self._s.timings["factorization_s"]
        self._s.factor()
        self.timings["factorization_s"] += self._s.timings["factorization_s"] - before

    def solve(self, rhs: PETSc.Vec, x: PETSc.Vec, reuse: bool = False,
              detail: str = "") -> int:
        """Solve ``mat x = rhs`` by block elimination (collective).

        With ``reuse`` the solve of ``S`` may use lagged factors (``x`` the initial
        guess); returns its GMRES iterations (0 after a fresh factorization).
        """
        import time

        fresh_condensation = self._condensed != self._fixed_state
        self._prepare()
        if fresh_condensation:
            self.factor()                 # a new frequency: S is new, lags would fail
        t0 = time.perf_counter()
        b_f = rhs.getSubVector(self.is_f)
        b_c = rhs.getSubVector(self.is_c)
        y_f = b_f.duplicate()
        solve(self.ksp_f, b_f, y_f, detail=f"{detail} (fixed block)")
        r_c = b_c.duplicate()
        self.a_cf.mult(y_f, r_c)
        r_c.aypx(-1.0, b_c)                              # b_c - A_cf y
        x_c = x.getSubVector(self.is_c)
        s_lu = self._s
        s_lu.max_it = self.max_it
        before = s_lu.timings["factorization_s"]
        iterations = s_lu.solve(r_c, x_c, reuse=reuse, detail=f"{detail} (condensed block)")
        factor_s = s_lu.timings["factorization_s"] - before
        self.timings["factorization_s"] += factor_s
        t_f = b_f.duplicate()
        self.a_fc.mult(x_c, t_f)
        t_f.aypx(-1.0, b_f)                              # b_f - A_fc x_c
        x_f = x.getSubVector(self.is_f)
        solve(self.ksp_f, t_f, x_f, detail=f"{detail} (fixed block)")
        x.restoreSubVector(self.is_f, x_f)
        x.restoreSubVector(self.is_c, x_c)
        rhs.restoreSubVector(self.is_f, b_f)
        rhs.restoreSubVector(self.is_c, b_c)
        destroy(y_f, r_c, t_f)
        self.timings["solve_s"] += time.perf_counter() - t0 - factor_s
        return iterations

    # -- condensation -----------------------------------------------------------------
    def _condense(self) -> None:
        """Factor ``A_ff`` and compute the rim block ``A_cf A_ff^{-1} A_fc`` (collective)."""
        import time

        import numpy as np

        t0 = time.perf_counter()
        mat = self.mat
        destroy(self.a_ff, self.a_fc, self.a_cf, self.ksp_f)
        self.a_ff = mat.createSubMatrix(self.is_f, self.is_f)
        self.a_fc = mat.createSubMatrix(self.is_f, self.is_c)
        self.a_cf = mat.createSubMatrix(self.is_c, self.is_f)
        self.ksp_f = direct_solver(self.a_ff, self.prefix + "fixed_", self.comm)
        trim_heap()
        self.ksp_f.setUp()
        factor = self.ksp_f.getPC().getFactorMatrix()
        a_rf = mat.createSubMatrix(self.is_rim, self.is_f)          # rim rows x fixed
        nb = len(self.rim_full_all)
        block = np.zeros((len(self._rim_full), nb))
        r0, r1 = mat.getOwnershipRange()
        for j0 in range(0, nb, CONDENSE_BLOCK):
            cols = self.rim_full_all[j0:j0 + CONDENSE_BLOCK]
            own = cols[(cols >= r0) & (cols < r1)]
            is_cols = PETSc.IS().createGeneral(own, comm=self.comm)
            coupling = mat.createSubMatrix(self.is_f, is_cols)     # fixed x rim columns
            rhs = coupling.convert("dense")
            sol = rhs.duplicate()
            factor.matSolve(rhs, sol)
            prod = a_rf.matMult(sol)                               # rim x block (dense)
            block[:, j0:j0 + len(cols)] = prod.getDenseArray()
            destroy(is_cols, coupling, rhs, sol, prod)
        destroy(a_rf)
        self._rim_block = block
        self._condensed = self._fixed_state
        self.condensations += 1
        self.timings["condensation_s"] += time.perf_counter() - t0

    def _fill_schur(self) -> None:
        """``S = A_cc - rim block`` by COO (the pattern of ``A_cc`` plus the rim's square)."""
        import numpy as np

        from pcaps._kernels import assembly as _kernels

        self.a_cc = self.mat.createSubMatrix(self.is_c, self.is_c, submat=self.a_cc)
        ai, aj, av = self.a_cc.getValuesCSR()
        rim = -self._rim_block.ravel()
        if self.schur is None:
            c0 = self.a_cc.getOwnershipRange()[0]
            rows = np.repeat(np.arange(len(ai) - 1, dtype=np.int32) + c0, np.diff(ai))
            nb = len(self.rim_c_all)
            rim_rows = np.repeat(self._rim_c.astype(np.int32), nb)
            rim_cols = np.tile(self.rim_c_all, len(self._rim_c))
            self.schur = PETSc.Mat().create(comm=self.comm)
            self.schur.setSizes(self.a_cc.getSizes())
            self.schur.setType(PETSc.Mat.Type.AIJ)
            _kernels.coo_preallocate(self.schur,
                                     np.concatenate([rows, rim_rows]).astype(np.int32),
                                     np.concatenate([aj, rim_cols]).astype(np.int32))
            self._coo_count = len(av)
            self._s = LaggedLU(self.schur, self.prefix + "condensed_", self.comm,
                               max_it=self.max_it, counters=self.counters)
        if len(av) != self._coo_count:
            raise RuntimeError("CondensedLU: the pattern of the changing block changed")
        _kernels.coo_set_values(self.schur, np.ascontiguousarray(np.concatenate([av, rim])))

    def destroy(self) -> None:
        """Free the solvers and the blocks (collective; not the matrix)."""
        destroy(self._s, self.ksp_f, self.schur, self.a_cc, self.a_ff, self.a_fc, self.a_cf,
                self.is_f, self.is_c, self.is_rim)
        self._s = self.ksp_f = self.schur = self.a_cc = None
        self.a_ff = self.a_fc = self.a_cf = None
        trim_heap()


def layout_lu(mat: PETSc.Mat, layout, moving_cells, prefix: str, comm,
              refine: bool = False) -> Factorization:
    """Return the LU of a matrix on ``layout``: condensed when ``moving_cells`` is given.

    Collective.  ``moving_cells`` (bool over the local cells, or None): the cells whose
    geometry may change; the DOFs of the others are condensed once
    (:class:`CondensedLU`, ``refine`` then unused), else one :class:`LaggedLU` of the
    whole matrix.
    """
    if moving_cells is None:
        return LaggedLU(mat, prefix, comm, refine=refine)
    changing = layout.owned_dofs_of_cells(moving_cells)
    rim = changing & layout.owned_dofs_of_cells(~moving_cells)
    return CondensedLU(mat, changing, rim, prefix, comm)
