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
