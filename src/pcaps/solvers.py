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

    def changed(self) -> None:
        """Record that the matrix values changed (not collective)."""
        self._state += 1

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
