"""``pcaps.solvers.LaggedLU``: lagged factorizations and the step-start predictor."""

from petsc4py import PETSc

from pcaps import solvers


def _refill(mat: PETSc.Mat, diag: float) -> None:
    mat.zeroEntries()
    n = mat.getSize()[0]
    for i in range(n):
        mat.setValue(i, i, diag)
        if i > 0:
            mat.setValue(i, i - 1, -1.0)
        if i < n - 1:
            mat.setValue(i, i + 1, -1.0)
    mat.assemble()


def _tridiagonal(n: int, diag: float) -> PETSc.Mat:
    mat = PETSc.Mat().createAIJ([n, n], nnz=3, comm=PETSc.COMM_SELF)
    _refill(mat, diag)
    return mat


def test_jump_skips_a_lag_that_failed_and_retries_later():
    n = 200
    mat = _tridiagonal(n, 2.5)
    lu = solvers.LaggedLU(mat, "test_lagged_", PETSc.COMM_SELF, max_it=3)
    b = mat.createVecLeft()
    b.set(1.0)
    x = mat.createVecRight()
    lu.solve(b, x, reuse=True)
    assert lu.refactorizations == 1
    # a small change: the old factors precondition GMRES, no refactorization
    _refill(mat, 2.5001)
    lu.changed()
    assert lu.solve(b, x, reuse=True) > 0 and lu.refactorizations == 1
    # large changes announced as jumps: the first lag fails (3 iterations) ...
    diag = 2.5001
    for _ in range(solvers.JUMP_RETRY + 1):
        diag += 1.0
        _refill(mat, diag)
        lu.changed()
        lu.jump()
        lu.solve(b, x, reuse=True)
        r = mat.createVecLeft()
        mat.mult(x, r)
        r.axpy(-1.0, b)
        assert r.norm() < 1e-10 * b.norm()
    # ... the next JUMP_RETRY - 1 are refactorized at once, then GMRES is tried again
    assert lu.skipped_lags == solvers.JUMP_RETRY - 1
    assert lu.refactorizations == 1 + solvers.JUMP_RETRY + 1
    # within a step (no jump) the lag is always tried
    _refill(mat, diag + 1e-4)
    lu.changed()
    assert lu.solve(b, x, reuse=True) > 0
    lu.destroy()
    mat.destroy()


def _grid_operator(comm, n: int, centre_shift: float, outer_shift: float) -> PETSc.Mat:
    """Return a 5-point operator on an n x n grid (by rows), its changing rows and rim.

    The shift is ``centre_shift`` in the central square (the changing block of a
    :class:`~pcaps.solvers.CondensedLU` test) and ``outer_shift`` elsewhere, and the
    coupling across the edge of the square is unsymmetric (as the acoustic operator).
    """
    import numpy as np

    mat = PETSc.Mat().createAIJ([n * n, n * n], nnz=(5, 4), comm=comm)
    r0, r1 = mat.getOwnershipRange()
    for row in range(r0, r1):
        i, j = divmod(row, n)
        centre = n // 4 <= i < 3 * n // 4 and n // 4 <= j < 3 * n // 4
        mat.setValue(row, row, 4.0 + (centre_shift if centre else outer_shift))
        for di, dj, w in ((1, 0, -1.0), (-1, 0, -1.3), (0, 1, -0.9), (0, -1, -1.0)):
            if 0 <= i + di < n and 0 <= j + dj < n:
                mat.setValue(row, (i + di) * n + j + dj, w)
    mat.assemble()
    rows = np.arange(r0, r1)
    i, j = np.divmod(rows, n)
    lo, hi = n // 4 - 1, 3 * n // 4                     # the square plus a ring
    near = (lo <= i) & (i <= hi) & (lo <= j) & (j <= hi)
    edge = near & ((i == lo) | (i == hi) | (j == lo) | (j == hi))   # coupled to the rest
    return mat, near, edge


def test_condensed_lu_is_exact_and_refactors_only_the_changing_block():
    """Block elimination of the fixed rows: the same solution as one LU, to round-off.

    The changing block (the central square plus a ring) is refilled, the condensation of
    the fixed rows is kept; a change of everything (a new frequency) redoes it.  Serial
    and on 2 ranks (the blocks are distributed as the matrix).
    """
    import numpy as np

    comm = PETSc.COMM_WORLD
    n = 40
    same = PETSc.Mat.Structure.SAME_NONZERO_PATTERN
    mat, changing, rim = _grid_operator(comm, n, 0.3, 0.1)
    condensed = solvers.CondensedLU(mat, changing, rim, "test_condensed_", comm)
    full = solvers.LaggedLU(mat, "test_condensed_full_", comm)
    assert condensed.sizes["rim"] > 0 and condensed.sizes["fixed"] > condensed.sizes["changing"]
    b = mat.createVecLeft()
    r0, r1 = b.getOwnershipRange()
    b.setArray(np.sin(np.arange(r0, r1) * 0.37))

    def refill_and_compare(centre_shift, outer_shift, everything=False, reuse=False):
        """Refill ``mat``, solve with both; return the condensed solve's iterations."""
        _grid_operator(comm, n, centre_shift, outer_shift)[0].copy(mat, structure=same)
        condensed.changed(everything=everything)
        full.changed()
        x, y = mat.createVecRight(), mat.createVecRight()
        iterations = condensed.solve(b, x, reuse=reuse)
        full.solve(b, y)
        x.axpy(-1.0, y)
        assert x.norm() <= (1e-10 if reuse else 1e-12) * y.norm()
        return iterations

    for shift in (0.3, 0.7, 2.0):
        refill_and_compare(shift, 0.1)
    assert condensed.condensations == 1 and condensed.refactorizations == 3
    refill_and_compare(2.0, 0.5, everything=True)
    assert condensed.condensations == 2
    # a small change with reuse: the old factors of S precondition GMRES on the new S
    refactorizations = condensed.refactorizations
    assert refill_and_compare(2.001, 0.5, reuse=True) > 0
    assert condensed.refactorizations == refactorizations and condensed.lagged_solves == 1
    # MUMPS' memory counters: the condensed LU's two factorizations against the whole's one
    memory, whole = solvers.mumps_memory(condensed), solvers.mumps_memory(full)
    assert set(memory) == set(solvers.MUMPS_MEMORY.values()) == set(whole)
    assert all(v > 0 for v in memory.values()) and whole["effective_sum_MB"] > 0
    assert memory["effective_max_MB"] <= memory["effective_sum_MB"]
    assert solvers.mumps_memory(None) == {}
    condensed.destroy()
    full.destroy()


def test_the_flow_solver_owns_the_pressure_levels():
    """The LU preset constrains the pins; the Schur presets leave the levels free.

    A fixed membrane around a fluid capsule isolates two levels (outer, inner), each
    pinned at one node.  :class:`~pcaps.physics.flow_solver.DirectFlowSolver` makes the
    pins rows of the constrained system; :class:`FieldSplitFlowSolver` leaves them to
    the null space and shifts each level to its pin's value after the solve: the pins
    take their values and the two flows agree.  The weak-form blocks are named, and a
    refill missing one is refused naming it.
    """
    import numpy as np
    import pytest

    from pcaps.physics.blocks import BlockMatrix
    from pcaps.physics.flow_solver import DirectFlowSolver, FieldSplitFlowSolver
    from pcaps.physics.stokes import StokesProblem
    from pcaps.verify.fem import disk_mesh

    mesh = disk_mesh(0.2, order=3, comm=PETSc.COMM_SELF)

    def body(x):
        return np.stack([np.sin(x[..., 1]) + x[..., 0], np.cos(x[..., 0]) * x[..., 1]], -1)

    flows = {}
    for name, kind in (("lu", DirectFlowSolver), ("schur", FieldSplitFlowSolver)):
        st = StokesProblem(mesh, 1.0, 1.0, 3.0, interface="fixed", solver=name,
                           prefix=f"test_flow_{name}_")
        assert type(st.flow) is kind
        pins = st.flow.levels.pins
        assert len(pins) == len(st.flow.levels.levels) == 2
        assert np.array_equal(st.flow.pinned, pins if name == "lu" else pins[:0])
        res = st.solve(body_force=body,
                       pressure_value=lambda x, inside: 0.5 + 0.25 * inside[..., None])
        np.testing.assert_allclose(res.local[pins], [0.5, 0.75], rtol=1e-12)
        assert (res.iterations > 0) == (name == "schur")
        flows[name] = res.local
        res.destroy()
        if name == "lu":
            v = st.layout.fields["v"].cell_global
            blocks = BlockMatrix(st.layout, {("v", "v"): (v, v)})
            with pytest.raises(ValueError, match=r"missing \[\('v', 'v'\)\]"):
                blocks.assemble({("p", "p"): np.zeros(0)})
            blocks.destroy()
        st.destroy()
    scale = np.abs(flows["lu"]).max()
    assert np.abs(flows["lu"] - flows["schur"]).max() < 1e-8 * scale
