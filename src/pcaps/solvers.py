"""Solvers in one place: options prefixes, in-code defaults, presets, convergence errors.

Options prefixes
----------------
Every problem has one *root* prefix (``capsule_`` for :class:`pcaps.problem.CapsuleProblem`)
and its solver objects derive theirs from it with :func:`prefix`::

    capsule_ts_          the time stepper (pcaps.timestepper.Stepper)
    capsule_snes_        its nonlinear solve (Newton), capsule_ksp_ / capsule_pc_ inside
    capsule_stokes_      the Stokes / streaming solve (fieldsplit v | p:
                         capsule_stokes_fieldsplit_v_*, capsule_stokes_fieldsplit_p_*)
    capsule_jacobian_    the Stokes + membrane-tangent solve of the Newton preconditioner
    capsule_acoustics_   the first-order acoustic solve (MUMPS LU)
    capsule_membrane_    the membrane's curve solves (curvature, moment projection)
    capsule_mesh_        the mesh motion (harmonic extension)

In-code settings are *defaults*: :class:`OptionsManager` puts them into PETSc's options
database under the object's prefix only while the object reads its options
(``setFromOptions``) and removes them afterwards, so that the command line always wins
and nothing leaks from one object into the next (the pattern of Firedrake's
``OptionsManager``, STYLE.md 14).

Presets
-------
:data:`STOKES_PRESETS` are the linear solvers of the Stokes / streaming saddle point
``(v, p)`` (iteration tables in ``docs/results/streaming_solvers.json``):

* ``"lu"``: MUMPS LU of the whole system;
* ``"schur"``: FGMRES (rtol 1e-12) + ``PCFIELDSPLIT`` Schur, upper factorization, the
  Schur complement preconditioned by the pressure mass scaled by ``-1/mu`` of each phase
  (DESIGN.md 3), applied by LU; the velocity block by LU;
* ``"schur-krylov"``: the same with the velocity block solved by CG (rtol 1e-6)
  preconditioned by BoomerAMG (GAMG where PETSc has no hypre), since one AMG cycle is not
  enough for P3 (REFERENCES.md, solver facts).

They are chosen by the scene key ``solver.stokes`` (validated with the scene), and
:func:`stokes_solver` is the one place that builds them: the streaming problem and the
solver benchmark use it.

Errors
------
A failed linear or nonlinear solve raises :class:`ConvergenceError`, which names the
solver's prefix and PETSc's converged reason; the time stepper retries a step with a
smaller step on this error and on nothing else.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any

from petsc4py import PETSc

from pcaps.memory import trim_heap

#: the linear-solver presets of the Stokes / streaming saddle point (module docstring)
STOKES_PRESETS = ("lu", "schur", "schur-krylov")


def prefix(root: str, *names: str) -> str:
    """Return the options prefix derived from ``root``: ``prefix("capsule_", "ts")``.

    >>> prefix("capsule_", "stokes", "fieldsplit_v")
    'capsule_stokes_fieldsplit_v_'
    """
    return root + "".join(f"{n}_" for n in names)


def invalidate_factorizations(*owners) -> int:
    """Call ``invalidate`` on every LaggedLU / CondensedLU held by ``owners``; return how many.

    Looks at the owners' attributes and one level into their dicts, lists and tuples (the
    systems of a :class:`~pcaps.physics.stokes.StokesProblem`).  Not collective.
    """
    found = []
    for owner in owners:
        if owner is None:
            continue
        for value in vars(owner).values():
            items = (list(value.values()) if isinstance(value, dict)
                     else list(value) if isinstance(value, (list, tuple)) else [value])
            for item in items:
                inner = list(item) if isinstance(item, tuple) else [item]
                found += [x for x in inner if isinstance(x, (LaggedLU, CondensedLU))]
    unique = {id(x): x for x in found}
    for lu in unique.values():
        lu.invalidate()
    return len(unique)


class ConvergenceError(RuntimeError):
    """A linear or nonlinear solve that did not converge.

    Parameters
    ----------
    kind : {"linear", "nonlinear"}
        A KSP or a SNES.
    prefix : str
        The solver's options prefix.
    reason : int
        PETSc's converged reason (negative).
    detail : str
        What was being solved (appended to the message).
    """

    def __init__(self, kind: str, prefix: str, reason: int, detail: str = ""):
        self.kind = kind
        self.prefix = prefix
        self.reason = int(reason)
        self.reason_name = reason_name(kind, reason)
        text = (f"{kind} solve '{prefix}' did not converge: {self.reason_name}"
                + (f" ({detail})" if detail else ""))
        super().__init__(text)


def reason_name(kind: str, reason: int) -> str:
    """Name of a KSP (``kind="linear"``) or SNES converged reason."""
    from pcaps.faults import INJECTED_REASON

    if int(reason) == INJECTED_REASON:
        return "INJECTED_FAILURE (PCAPS_FAULT)"
    enum = PETSc.KSP.ConvergedReason if kind == "linear" else PETSc.SNES.ConvergedReason
    names = {v: k for k, v in vars(enum).items() if isinstance(v, int) and not k.startswith("_")}
    return names.get(int(reason), str(reason))


def solve(ksp: PETSc.KSP, rhs: PETSc.Vec, x: PETSc.Vec, detail: str = "") -> None:
    """Solve ``ksp`` and raise :class:`ConvergenceError` when it diverged (collective)."""
    ksp.solve(rhs, x)
    reason = ksp.getConvergedReason()
    if reason < 0:
        raise ConvergenceError("linear", ksp.getOptionsPrefix() or "", reason, detail)


class OptionsManager:
    """In-code defaults of one PETSc object's options, inserted only while it reads them.

    ``with OptionsManager(prefix, defaults).inserted(): obj.setFromOptions()``: each
    ``key -> value`` of ``defaults`` is put into the options database as
    ``-<prefix><key>`` unless the user gave that option, and removed again when the
    block ends (not collective; every rank does the same).

    Parameters
    ----------
    prefix : str
        The object's options prefix.
    defaults : mapping
        Option names without the prefix (``"ksp_type"``) and their default values.
    """

    def __init__(self, prefix: str, defaults: Mapping[str, Any] | None = None):
        self.prefix = prefix
        self.defaults = dict(defaults or {})

    def given(self, key: str) -> bool:
        """Whether the user set ``-<prefix><key>`` (or a default is being inserted)."""
        return PETSc.Options().hasName(self.prefix + key)

    @contextmanager
    def inserted(self) -> Iterator[None]:
        """Insert the defaults the user did not give; remove them on exit."""
        opts = PETSc.Options()
        added = []
        for key, value in self.defaults.items():
            name = self.prefix + key
            if not opts.hasName(name):
                opts[name] = _option_text(value)
                added.append(name)
        try:
            yield
        finally:
            for name in added:
                opts.delValue(name)


def _option_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def direct_solver(mat: PETSc.Mat, prefix: str, comm, refine: bool = False) -> PETSc.KSP:
    """Create a KSP preset to a MUMPS LU solve; options under ``prefix`` win (collective).

    With ``refine`` the LU factors precondition a Richardson iteration (classic iterative
    refinement, residual reduced by 1e-14, at most 4 steps): the answer then no longer
    depends on the pivot order, so runs on different rank counts agree to round-off even
    for ill-scaled saddle-point systems.
    """
    ksp = PETSc.KSP().create(comm=comm)
    ksp.setOptionsPrefix(prefix)
    ksp.setOperators(mat)
    if refine:
        ksp.setType("richardson")
        ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
        ksp.setTolerances(rtol=1e-14, atol=0.0, max_it=4)
        ksp.setConvergenceTest(_refinement_test, kargs={"state": {}})
    else:
        ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    pc.setFactorSolverType("mumps")
    ksp.setFromOptions()
    return ksp


#: jumps after which a lagged solve is tried again (:meth:`LaggedLU.jump`), doubled after
#: each failed retry up to the maximum
JUMP_RETRY, JUMP_RETRY_MAX = 4, 32


class LaggedLU:
    """A MUMPS LU whose factorization may lag behind a matrix that changes in place.

    The owner refills the matrix (same pattern: a moving mesh, a new frequency) and
    calls :meth:`changed`.  :meth:`solve` with ``reuse=True`` then keeps the old
    factorization as the preconditioner of GMRES (``rtol``, at most ``max_it``
    iterations, the previous solution as the initial guess) and refactorizes only when
    that fails; without ``reuse`` a changed matrix is refactorized.  Collective on the
    matrix's communicator.

    A failed lagged solve costs ``max_it`` iterations on top of the factorization.  The
    owner may announce a larger change than usual (:meth:`jump`: a new time step moves
    the mesh by a whole step, the iterates within a step by much less); when the lagged
    solve after the last jump failed, the solve after the next jump refactorizes at once;
    it tries GMRES again after :data:`JUMP_RETRY` skipped jumps, twice as many after each
    failed retry (at most :data:`JUMP_RETRY_MAX`).  (Coupled demo,
    dt = 2 ms: the first acoustic solve of every step failed after 30 iterations, 0.8 s
    of a 4.5 s step, while the others of the step needed 2-4.)

    Parameters
    ----------
    mat : PETSc.Mat
        The (constrained) matrix; refilled in place by the owner.
    prefix : str
        Options prefix of the KSP (:func:`direct_solver`).
    comm : PETSc.Comm
        Communicator.
    refine : bool
        Iterative refinement of fresh factorizations (:func:`direct_solver`).
    rtol : float
        Relative tolerance of a lagged solve (preconditioned residual).
    max_it : int
        Iteration budget of a lagged solve.

    Attributes
    ----------
    iterations : int
        GMRES iterations of the last solve (0 after a fresh factorization).
    refactorizations, lagged_solves : int
        Counts over the object's life.
    timings : dict
        ``factorization_s`` and ``solve_s``.
    """

    def __init__(self, mat: PETSc.Mat, prefix: str, comm, refine: bool = False,
                 rtol: float = 1e-12, max_it: int = 30):
        self.mat = mat
        self.ksp = direct_solver(mat, prefix, comm, refine=refine)
        self._base_type = self.ksp.getType()
        self.rtol, self.max_it = float(rtol), int(max_it)
        self._state = 0
        self._factored: int | None = None
        self.iterations = 0
        self.refactorizations = 0
        self.lagged_solves = 0
        self.skipped_lags = 0
        self.timings = {"factorization_s": 0.0, "solve_s": 0.0}
        self._jump = False
        self._jump_failed = False
        self._jumps_skipped = 0
        self._retry_after = JUMP_RETRY

    def jump(self) -> None:
        """Announce that the next change of the matrix is a large one (not collective)."""
        self._jump = True

    def changed(self, everything: bool = True) -> None:
        """Record that the matrix values changed (not collective; ``everything``: unused)."""
        self._state += 1

    def invalidate(self) -> None:
        """Make the next solve refactorize, with the lag policy as new (not collective).

        At a checkpoint: a run continued from it starts with fresh factors, so the
        uninterrupted run does too and the two take the same path (exact restart).
        """
        self._factored = None
        self._jump = self._jump_failed = False
        self._jumps_skipped, self._retry_after = 0, JUMP_RETRY

    @property
    def current(self) -> bool:
        """Whether the factorization belongs to the current matrix."""
        return self._factored == self._state

    def solve(self, rhs: PETSc.Vec, x: PETSc.Vec, reuse: bool = False,
              detail: str = "") -> int:
        """Solve ``mat x = rhs``; return the GMRES iterations of a lagged solve (collective).

        With ``reuse`` and an outdated factorization, ``x`` is the initial guess.
        Raises :class:`ConvergenceError` when the final (direct) solve fails.
        """
        import time

        ksp = self.ksp
        t0 = time.perf_counter()
        jump, self._jump = self._jump, False
        lag = reuse and not self.current and self._factored is not None
        if lag and jump and self._jump_failed:
            self._jumps_skipped += 1
            if self._jumps_skipped < self._retry_after:
                lag = False                      # it failed after the last jump
                self.skipped_lags += 1
            else:
                self._jumps_skipped = 0
                self._retry_after = min(2 * self._retry_after, JUMP_RETRY_MAX)
        if lag:
            pc = ksp.getPC()
            ksp.setType("gmres")
            if self._base_type == "richardson":      # its norm and test are refinement's
                ksp.setNormType(PETSc.KSP.NormType.PRECONDITIONED)
                ksp.setConvergenceTest(None)
            pc.setReusePreconditioner(True)
            ksp.setInitialGuessNonzero(True)
            ksp.setTolerances(rtol=self.rtol, atol=1e-300, max_it=self.max_it)
            ksp.solve(rhs, x)
            ok = ksp.getConvergedReason() > 0
            self.iterations = ksp.getIterationNumber()
            if jump:
                self._jump_failed = not ok
                if ok:
                    self._retry_after = JUMP_RETRY
            pc.setReusePreconditioner(False)
            ksp.setInitialGuessNonzero(False)
            self._restore_type()
            if ok:
                self.lagged_solves += 1
                self.timings["solve_s"] += time.perf_counter() - t0
                return self.iterations
        self.iterations = 0
        self.factor()
        t0 = time.perf_counter()
        solve(ksp, rhs, x, detail=detail)
        self.timings["solve_s"] += time.perf_counter() - t0
        return 0

    def factor(self) -> None:
        """Factor the current matrix unless its factorization is current (collective)."""
        import time

        if self.current:
            return
        t0 = time.perf_counter()
        trim_heap()    # the free heap back to the system before the factors are allocated
        self.ksp.setOperators(self.mat)
        self.ksp.setUp()
        self._factored = self._state
        self.refactorizations += 1
        self.timings["factorization_s"] += time.perf_counter() - t0

    def _restore_type(self) -> None:
        ksp = self.ksp
        ksp.setType(self._base_type)
        if self._base_type == "richardson":
            ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
            ksp.setTolerances(rtol=1e-14, atol=0.0, max_it=4)
            ksp.setConvergenceTest(_refinement_test, kargs={"state": {}})

    def destroy(self) -> None:
        """Free the KSP and its factorization (collective; not the matrix)."""
        destroy(self.ksp)
        self.ksp = None
        trim_heap()        # the factors are the largest buffers of a run


#: columns of the fixed-to-changing coupling solved together by :class:`CondensedLU`
CONDENSE_BLOCK = 64


class CondensedLU:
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
    The interface is :class:`LaggedLU`'s (``solve``, ``factor``, ``changed``, ``jump``,
    the counters), so either serves a problem.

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

    # -- the LaggedLU interface -------------------------------------------------------
    @property
    def ksp(self) -> PETSc.KSP | None:
        """The KSP of the condensed system (None before its first factorization)."""
        return self._s.ksp if self._s is not None else None

    @property
    def refactorizations(self) -> int:
        """Factorizations of ``S``."""
        return self._s.refactorizations if self._s is not None else 0

    @property
    def lagged_solves(self) -> int:
        """Solves of ``S`` with lagged factors."""
        return self._s.lagged_solves if self._s is not None else 0

    @property
    def skipped_lags(self) -> int:
        """Lagged solves of ``S`` skipped after a failed one (:meth:`LaggedLU.jump`)."""
        return self._s.skipped_lags if self._s is not None else 0

    @property
    def iterations(self) -> int:
        """GMRES iterations of the last solve of ``S`` (0 after a fresh factorization)."""
        return self._s.iterations if self._s is not None else 0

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
                               max_it=self.max_it)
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


#: MUMPS' own memory counters (``INFOG``): MB on the largest rank / summed over ranks
MUMPS_MEMORY = {16: "estimated_max_MB", 17: "estimated_sum_MB", 21: "effective_max_MB",
                22: "effective_sum_MB"}


def mumps_memory(lu: LaggedLU | CondensedLU | None) -> dict[str, int]:
    """Return MUMPS' memory counters of the factors of ``lu``, summed over its factors.

    A :class:`CondensedLU` holds two (the fixed block's and the condensed system's).
    Empty when nothing is factored or the factorization is not MUMPS'.  Not collective
    (the ``INFOG`` values are global already).
    """
    if lu is None:
        return {}
    ksps = [lu.ksp_f, lu.ksp] if isinstance(lu, CondensedLU) else [lu.ksp]
    out: dict[str, int] = {}
    for ksp in ksps:
        if ksp is None or ksp.getPC().getType() != "lu":
            continue
        if ksp.getPC().getFactorSolverType() != "mumps":
            continue
        factor = ksp.getPC().getFactorMatrix()
        for index, name in MUMPS_MEMORY.items():
            out[name] = out.get(name, 0) + int(factor.getMumpsInfog(index))
    return out


def layout_lu(mat: PETSc.Mat, layout, moving_cells, prefix: str, comm,
              refine: bool = False) -> LaggedLU | CondensedLU:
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


def _refinement_test(ksp, its, rnorm, state):
    """Stop refinement at rtol * ||r0|| or after max_it steps; both count as converged."""
    rtol, _, _, max_it = ksp.getTolerances()
    if its == 0:
        state["r0"] = rnorm
        return PETSc.KSP.ConvergedReason.CONVERGED_ATOL if rnorm == 0.0 else False
    if rnorm <= rtol * state["r0"]:
        return PETSc.KSP.ConvergedReason.CONVERGED_RTOL
    if its >= max_it:
        return PETSc.KSP.ConvergedReason.CONVERGED_ITS
    return False


def _velocity_defaults(preset: str) -> dict[str, str]:
    """Options of the velocity block (``fieldsplit_v_``) of the Schur presets."""
    if preset == "schur":
        return {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"}
    # "schur-krylov": BoomerAMG with its defaults (Falgout coarsening, classical
    # interpolation): on the wall-graded anisotropic scene meshes it beat HMIS/ext+i (2x
    # fewer inner iterations) and GAMG with the rigid-body near null space (3x), which is
    # the fallback where PETSc has no hypre; rtol 1e-4 instead of 1e-6 costs 1.5x outer
    # iterations there (docs/results/streaming_solvers.json)
    amg = ({"pc_type": "hypre", "pc_hypre_type": "boomeramg"}
           if PETSc.Sys.hasExternalPackage("hypre") else {"pc_type": "gamg"})
    return {"ksp_type": "cg", "ksp_rtol": "1e-6", "ksp_atol": "1e-50", "ksp_max_it": "500",
            "ksp_norm_type": "unpreconditioned", **amg}


def stokes_solver(matrix: PETSc.Mat, preset: str, prefix: str, comm,
                  is_v: PETSc.IS | None = None, is_p: PETSc.IS | None = None,
                  schur_pre: PETSc.Mat | None = None, nullspace: PETSc.NullSpace | None = None,
                  near_nullspace: PETSc.NullSpace | None = None,
                  rtol: float = 1e-12) -> PETSc.KSP:
    """Build (and set up) the KSP of a Stokes preset of :data:`STOKES_PRESETS` (collective).

    Parameters
    ----------
    matrix : PETSc.Mat
        The constrained saddle-point matrix (constrained rows are identity rows).
    preset : str
        ``"lu"``, ``"schur"`` or ``"schur-krylov"``.
    prefix : str
        Options prefix; the splits are ``<prefix>fieldsplit_v_`` and ``..._p_``.
    comm : PETSc.Comm
        Communicator.
    is_v, is_p : PETSc.IS
        Velocity (block size 2) and pressure index sets (Schur presets).
    schur_pre : PETSc.Mat
        The pressure block that preconditions the Schur complement, ``-M_p / mu``.
    nullspace : PETSc.NullSpace, optional
        Pressure levels left free by the constraints (set on ``matrix``).
    near_nullspace : PETSc.NullSpace, optional
        Rigid-body modes on the velocity index set (``schur-krylov``: AMG).
    rtol : float
        Relative tolerance of the outer FGMRES.
    """
    if preset not in STOKES_PRESETS:
        raise ValueError(f"Stokes solver preset must be one of {', '.join(STOKES_PRESETS)}, "
                         f"got {preset!r}")
    if preset == "lu":
        return direct_solver(matrix, prefix, comm)
    assert is_v is not None and is_p is not None and schur_pre is not None
    ksp = PETSc.KSP().create(comm=comm)
    ksp.setOptionsPrefix(prefix)
    ksp.setOperators(matrix)
    ksp.setType("fgmres")
    ksp.setTolerances(rtol=rtol, atol=1e-50, max_it=1000)
    ksp.setGMRESRestart(200)
    if nullspace is not None:
        matrix.setNullSpace(nullspace)
    if near_nullspace is not None:
        is_v.compose("nearnullspace", near_nullspace)
    pc = ksp.getPC()
    pc.setType("fieldsplit")
    pc.setFieldSplitIS(("v", is_v), ("p", is_p))
    pc.setFieldSplitType(PETSc.PC.CompositeType.SCHUR)
    pc.setFieldSplitSchurFactType(PETSc.PC.SchurFactType.UPPER)
    pc.setFieldSplitSchurPreType(PETSc.PC.SchurPreType.USER, schur_pre)
    defaults = {f"fieldsplit_v_{k}": v for k, v in _velocity_defaults(preset).items()}
    defaults.update({"fieldsplit_p_ksp_type": "preonly", "fieldsplit_p_pc_type": "lu",
                     "fieldsplit_p_pc_factor_mat_solver_type": "mumps"})
    # the sub-solvers read their options at KSPSetUp
    with OptionsManager(prefix, defaults).inserted():
        ksp.setFromOptions()
        ksp.setUp()
    return ksp


def rigid_body_modes(layout, field: str, node_coords, center, is_v: PETSc.IS
                     ) -> PETSc.NullSpace:
    """Rigid-body modes ``(1, 0), (0, 1), (-y, x)`` of a 2-D vector field on ``is_v``.

    Collective.  ``node_coords`` (nc, nn, 2) are the field's node positions per cell,
    ``center`` the rotation pole; the orthonormalized modes are restricted to the index
    set ``is_v`` (to be composed on it as ``"nearnullspace"`` for smoothed-aggregation
    AMG of the velocity block).
    """
    import numpy as np

    fld = layout.fields[field]
    xn = np.asarray(node_coords)
    nn = xn.shape[1]
    coords = np.zeros((layout.local_size, 2))
    comp = np.zeros(layout.local_size, dtype=int)
    dofs = fld.cell_local.reshape(-1, nn, 2)
    for c in range(2):
        coords[dofs[..., c].ravel()] = xn.reshape(-1, 2)
        comp[dofs[..., c].ravel()] = c
    x = coords - np.asarray(center)
    modes = [(comp == 0).astype(float), (comp == 1).astype(float),
             np.where(comp == 0, -x[:, 1], x[:, 0])]
    vecs = []
    for m in modes:
        full = layout.create_vec()
        full.zeroEntries()
        layout.local_to_global_insert(m, full)
        sub = full.getSubVector(is_v)
        vec = sub.copy()
        full.restoreSubVector(is_v, sub)
        full.destroy()
        vecs.append(vec)
    # orthonormalize (MatNullSpaceCreate wants orthonormal vectors)
    for i, v in enumerate(vecs):
        for w in vecs[:i]:
            v.axpy(-v.dot(w), w)
        v.normalize()
    out = PETSc.NullSpace().create(vectors=vecs, comm=layout.mesh.comm)
    destroy(*vecs)
    return out


def destroy(*objects: Any) -> None:
    """Destroy PETSc objects (skipping None) (collective on each object's communicator)."""
    for obj in objects:
        if obj is not None:
            obj.destroy()


def collect_garbage(comm: Any = None) -> None:
    """Free the PETSc objects that Python dropped without ``destroy()`` (collective on ``comm``).

    PETSc 3.18 does not destroy an object whose petsc4py wrapper the garbage collector
    frees: it stashes it (``PetscObjectDelayedDestroy``), serial objects included, until
    ``PetscGarbageCleanup`` runs on its communicator.  Without this call every such
    object (a temporary vector, a sub-matrix, a KSP inside a helper) lives until the
    process ends.  Cleans ``comm`` (default ``COMM_WORLD``) and ``COMM_SELF``.
    """
    import gc

    gc.collect()
    PETSc.garbage_cleanup(PETSc.COMM_SELF)
    PETSc.garbage_cleanup(comm if comm is not None else PETSc.COMM_WORLD)
    trim_heap()
