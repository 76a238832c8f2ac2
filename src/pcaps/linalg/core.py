"""The PETSc plumbing every solver shares: options prefixes and defaults, errors, LU.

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
``OptionsManager``).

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
        ksp.setConvergenceTest(refinement_test, kargs={"state": {}})
    else:
        ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    pc.setFactorSolverType("mumps")
    ksp.setFromOptions()
    return ksp


def refinement_test(ksp, its, rnorm, state):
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
