"""Helpers of the output files: the communicator, errors together, rank 0, atomic writes."""

from __future__ import annotations

import os
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

_T = TypeVar("_T")

def _as_comm(comm: Any) -> Any:
    """Return an mpi4py communicator for ``comm`` (None means COMM_SELF)."""
    if comm is None:
        from mpi4py import MPI

        return MPI.COMM_SELF
    if hasattr(comm, "tompi4py"):  # a petsc4py PETSc.Comm
        return comm.tompi4py()
    return comm


def _portable_exception(exc: BaseException) -> BaseException:
    """Return ``exc`` if it survives pickling, else a RuntimeError carrying its text."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return RuntimeError(f"{type(exc).__name__}: {exc}")


def _raise_together(comm: Any, local_error: BaseException | None) -> None:
    """Raise on every rank if any rank has an error (Collective).

    A failing rank raises its own error; the others raise (a copy of) the error
    of the lowest failing rank, with a note naming that rank.
    """
    errors = comm.allgather(None if local_error is None else _portable_exception(local_error))
    if local_error is not None:
        raise local_error
    for rank, err in enumerate(errors):
        if err is not None:
            if hasattr(err, "add_note"):  # Python >= 3.11
                err.add_note(f"(raised on rank {rank} of {comm.size})")
            raise err


def _on_root(comm: Any, fn: Callable[[], _T]) -> _T | None:
    """Run ``fn`` on rank 0 and raise its exception on every rank (Collective).

    Returns the result of ``fn`` on rank 0 and None elsewhere.
    """
    if comm.rank == 0:
        try:
            result = fn()
        except Exception as exc:
            comm.bcast(_portable_exception(exc), root=0)
            raise
        comm.bcast(None, root=0)
        return result
    error = comm.bcast(None, root=0)
    if error is not None:
        if hasattr(error, "add_note"):
            error.add_note(f"(raised on rank 0 of {comm.size})")
        raise error
    return None


def gather_cells(comm: Any, *arrays: ArrayLike) -> list[NDArray[Any]] | None:
    """Concatenate per-rank cell arrays on rank 0 (Collective).

    Parameters
    ----------
    comm : mpi4py.MPI.Comm or None
        Communicator (None: serial).
    *arrays : array_like
        Arrays whose first axis runs over the rank's cells.

    Returns
    -------
    list of numpy.ndarray or None
        On rank 0 the arrays of all ranks concatenated in rank order along the
        first axis; None on the other ranks.
    """
    comm = _as_comm(comm)
    local = [np.ascontiguousarray(a) for a in arrays]
    if comm.size == 1:
        return local
    parts = comm.gather(local, root=0)
    if comm.rank != 0:
        return None
    return [np.concatenate([p[i] for p in parts], axis=0) for i in range(len(local))]


def _atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and an atomic rename."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
