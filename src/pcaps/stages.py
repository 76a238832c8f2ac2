"""PETSc log stages of a run, so that ``-log_view`` shows where its time goes.

The stages are the parts of a time step and of a run: ``acoustics`` (the first-order
field: assembly, factorization, solves), ``streaming`` (the acoustic stress (2.11), its
moment and the Stokes flow it drives), ``membrane`` (the membrane load (3.6) and its
tangent), ``mesh`` (mesh motion and remeshing) and ``output`` (rows, fields,
checkpoints).  ``with stage("acoustics"): ...`` pushes the stage for the block (not
collective: PETSc's stages are per process, and ``-log_view`` reduces them at the end).
A block nested in another stage is logged in the inner one.

Run ``pcaps run SCENE -- -log_view`` to see the table.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from petsc4py import PETSc

#: the stages of a run, in the order -log_view lists them
STAGES = ("acoustics", "streaming", "membrane", "mesh", "output")

_registered: dict[str, PETSc.Log.Stage] = {}


def _stage(name: str) -> PETSc.Log.Stage:
    """Return the PETSc stage ``pcaps: name``, registered on first use."""
    if name not in STAGES:
        raise ValueError(f"pcaps.stages: unknown stage {name!r}; one of {', '.join(STAGES)}")
    if name not in _registered:
        _registered[name] = PETSc.Log.Stage(f"pcaps: {name}")
    return _registered[name]


@contextmanager
def stage(name: str) -> Iterator[None]:
    """Log the block in the stage ``name`` of :data:`STAGES` (not collective)."""
    st = _stage(name)
    st.push()
    try:
        yield
    finally:
        st.pop()
