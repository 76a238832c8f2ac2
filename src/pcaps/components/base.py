"""The component contract: one physics of a problem, what it needs and what it gives.

A :class:`~pcaps.problem.CapsuleProblem` is the composition of the components of its
scene (``scene.physics``, plus any a script passes): it checks that every piece a
component needs is provided by one of them, attaches them to the mesh in the order of
their :attr:`Component.stage`, and asks each for its share of every service -- the
observables, the time-series columns, the field series, the checkpoint entries, the
summary groups.  Neither the problem nor the runner names a physics; a new one is a
new subclass (its module, its scene keys, its tests).

Pieces are plain names (``"acoustic field"``, ``"membrane"``, ...): a component lists
what it ``needs`` and ``provides``, and what it needs only when another piece is there
(``needs_with``: the acoustic field of a moving membrane must load it).

Every hook has a default that does nothing, so a component implements only what it
contributes.  The hooks that take the problem are collective on its communicator unless
their docstring says otherwise.  This module imports no PETSc.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class RunContext:
    """What the run hooks of a component see (not collective).

    Attributes
    ----------
    scene : pcaps.scene.Scene
        The run's scene.
    outdir : pathlib.Path
        Its output folder.
    comm : mpi4py communicator
        Its ranks (rank 0 writes the files).
    stepper, run, records
        At the end of a time-dependent run: the stepper, the monitors' shared
        :class:`~pcaps.monitors.RunState` (``run.rows``) and this run's step records.
    phases : dict
        Wall times (s) of a quasi-static run's phases, by name (the ``timings`` group).
    """

    scene: Any
    outdir: Path
    comm: Any
    stepper: Any = None
    run: Any = None
    records: Sequence[dict] = ()
    phases: dict = field(default_factory=dict)


class Component:
    """One physics of a problem (the base: every hook a no-op)."""

    #: the name of the physics (the ``scene.physics`` entry of a built-in one)
    name = ""
    #: the pieces this component needs another one to provide
    needs: tuple[str, ...] = ()
    #: the pieces it provides
    provides: tuple[str, ...] = ()
    #: pieces it needs only when a piece is provided: ``{present: needed}``
    needs_with: Mapping[str, str] = {}
    #: attach order: mesh motion 0, fields 10, membrane flow 20, loads 30, the rest after
    stage = 100
    #: whether it carries the state of a time stepper (the problem is then time dependent)
    owns_state = False

    @staticmethod
    def implied(scene: Any) -> bool:
        """Whether ``scene`` implies this component by its values (``IMPLIED``)."""
        return False

    def check(self, scene: Any) -> list[str]:
        """Return what is wrong with ``scene`` for this component (not collective)."""
        return []

    # -- the problem's life cycle ---------------------------------------------------
    def configure(self, pb: Any) -> None:
        """Set up what does not depend on the mesh (once, at construction)."""

    def attach(self, pb: Any) -> None:
        """Build what depends on ``pb.mesh`` (at construction and after every remesh).

        ``pb.moving_cells``: the cells a mesh motion confined to a disc moves (``None``:
        all of them), set by the component that moves the mesh (stage 0).
        """

    def begin(self, pb: Any, fresh: bool) -> None:
        """Finish the construction; ``fresh``: a new problem, not a restart."""

    def detach(self, pb: Any) -> None:
        """Free what :meth:`attach` built (before a remesh, and at the end)."""

    def factorizations(self, pb: Any) -> Iterable[Any]:
        """Return the lagged factorizations this component owns (not collective)."""
        return ()

    # -- a state and its services -----------------------------------------------------
    def observables(self, pb: Any, out: dict) -> None:
        """Add this component's observables (scaled units) to ``out``."""

    def row(self, pb: Any, ob: Mapping, info: Mapping, row: dict,
            previous: Sequence[Mapping]) -> None:
        """Add this component's time-series columns of a step to ``row`` (SI units).

        ``ob``: :meth:`CapsuleProblem.observables`; ``info``: the stepper's record of
        the step (empty at t = 0); ``row``: the columns of the components before this
        one; ``previous``: the rows before this one.  Every row must have the same
        columns (the row at t = 0 included).
        """

    def field_space(self, pb: Any) -> tuple[int, Any] | None:
        """Return ``(degree, nodes)`` of the field series this component defines, if any.

        The series of a time-dependent run has one space: the first component's that
        has one (not collective).
        """
        return None

    def fields(self, pb: Any) -> dict:
        """Return nodal fields (on the series' space) for the field series, by name."""
        return {}

    def curve(self, pb: Any) -> tuple[str, Any, Any, dict, dict] | None:
        """Return a curve grid of the field series: name, points, segments, fields, units.

        Written next to the bulk fields as ``<name>.h5``/``.xdmf`` at every output step
        (:func:`pcaps.io.curve.write_curve`); collective.
        """
        return None

    def checkpoint(self, pb: Any) -> dict:
        """Return this component's checkpoint entries (arrays and scalars by name)."""
        return {}

    def restore(self, pb: Any, saved: Mapping) -> None:
        """Take back :meth:`checkpoint`'s entries from ``saved`` (after construction)."""

    # -- a run ----------------------------------------------------------------------
    def solve_once(self, pb: Any, ctx: Any) -> dict:
        """Solve a quasi-static problem's share, write its outputs, return summary groups."""
        return {}

    def start(self, pb: Any, ctx: Any) -> dict:
        """Return the start values of a new time-dependent run (kept across resumes)."""
        return {}

    def finish(self, pb: Any, ctx: Any, summary: dict) -> None:
        """Add this component's groups to a time-dependent run's ``summary``."""


def missing(components: Sequence[Component]) -> list[str]:
    """Return one message per piece a component needs and no component provides.

    Not collective.
    """
    provided = {p for c in components for p in c.provides}
    out = []
    for c in components:
        needed = list(c.needs) + [need for present, need in c.needs_with.items()
                                  if present in provided]
        for piece in needed:
            if piece not in provided:
                out.append(f"{c.name!r} needs the {piece} ({_provider_hint(piece)})")
    return out


#: which built-in physics provides each piece (for the messages of :func:`missing`)
PROVIDERS = {"acoustic field": "acoustics", "acoustic stress": "streaming",
             "membrane": "membrane", "mesh motion": "mesh_motion"}


def _provider_hint(piece: str) -> str:
    """Return where a piece comes from, for an error message."""
    who = PROVIDERS.get(piece)
    return f"add {who} to scene.physics" if who else "no built-in physics provides it"


def ordered(components: Iterable[Component]) -> list[Component]:
    """Return the components in attach order (stage, then their given order)."""
    return sorted(components, key=lambda c: c.stage)
