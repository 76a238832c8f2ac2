"""The other files of a run: the output folder, summary, time series, checkpoints."""

from __future__ import annotations

import csv
import io as _stdio
import json
import math
import os
import shutil
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pcaps import faults
from pcaps.io.parallel import _as_comm, _atomic_write_text, _on_root

#: Files (glob patterns, relative to OUTDIR) that pcaps writes and that
#: ``prepare_outdir(..., force=True)`` removes. Nothing else is touched.
OWNED_FILE_PATTERNS: tuple[str, ...] = (
    "fields.*",
    "membrane.*",
    "summary.json",
    "scene.resolved.toml",
    "timeseries.csv",
    "traction_jump.csv",
    "mesh.msh",
)
#: Directories (relative to OUTDIR) that belong to pcaps as a whole and that
#: ``prepare_outdir(..., force=True)`` removes with their contents.
OWNED_DIRS: tuple[str, ...] = ("plots", "checkpoint")

def _owned_entries(path: Path) -> list[Path]:
    """Entries of ``path`` that pcaps owns (see OWNED_FILE_PATTERNS, OWNED_DIRS)."""
    found: set[Path] = set()
    for pattern in OWNED_FILE_PATTERNS:
        found.update(p for p in path.glob(pattern) if p.is_file() or p.is_symlink())
    for name in OWNED_DIRS:
        p = path / name
        if p.exists() or p.is_symlink():
            found.add(p)
    return sorted(found)


def _prepare_outdir_root(path: Path, force: bool) -> Path:
    if path.exists() and not path.is_dir():
        raise FileExistsError(f"output path {str(path)!r} exists and is not a directory")
    if path.is_dir() and any(path.iterdir()):
        if not force:
            raise FileExistsError(
                f"output directory {str(path)!r} exists and is not empty; use --force to "
                "overwrite the pcaps outputs in it (other files are kept), or choose "
                "another directory with -o"
            )
        for entry in _owned_entries(path):
            if entry.is_symlink() or not entry.is_dir():
                entry.unlink()
            else:
                shutil.rmtree(entry)
    try:
        path.mkdir(parents=True, exist_ok=True)
        if not os.access(path, os.W_OK | os.X_OK):
            raise PermissionError(13, "not writable")
    except OSError as err:
        raise OutputDirError(f"cannot use {str(path)!r} as the output directory: "
                             f"{err.strerror or err}; choose another with -o") from None
    return path


class OutputDirError(OSError):
    """An output directory that cannot be created or written (``pcaps`` exits with 2)."""


def prepare_outdir(path: str | os.PathLike[str], force: bool, comm: Any = None) -> Path:
    """Create or reuse the output directory of a run.

    Collective on ``comm``: rank 0 checks and prepares the directory and
    broadcasts the outcome, so every rank returns the same path or raises the
    same error.

    Parameters
    ----------
    path : path-like
        Output directory (rank 0's value is used on all ranks, so a default name
        with a timestamp computed per rank cannot diverge).
    force : bool
        Reuse a non-empty directory. Only the entries pcaps writes are removed
        first: files matching :data:`OWNED_FILE_PATTERNS` (``fields.*``,
        ``summary.json``, ``scene.resolved.toml``, ``timeseries.csv``,
        ``mesh.msh``) and the directories :data:`OWNED_DIRS` (``plots/``,
        ``checkpoint/``, with their contents; a symlink is unlinked, never
        followed). Every other file is kept.
    comm : mpi4py.MPI.Comm or None, optional
        Communicator (None: serial).

    Returns
    -------
    pathlib.Path
        The directory, which exists on return.

    Raises
    ------
    FileExistsError
        If the directory exists, is not empty and ``force`` is False (the
        message names the path and suggests ``--force``), or if the path exists
        and is not a directory.
    """
    comm = _as_comm(comm)
    target = comm.bcast(Path(path) if comm.rank == 0 else None, root=0)
    _on_root(comm, lambda: _prepare_outdir_root(target, bool(force)))
    return target


def _jsonable(obj: Any) -> Any:
    """Convert numpy types, paths and tuples to JSON types; non-finite floats to None."""
    if isinstance(obj, Mapping):
        return {str(key): _jsonable(v) for key, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if obj is None or isinstance(obj, str):
        return obj
    raise TypeError(f"summary value of type {type(obj).__name__} is not JSON serialisable")


def write_summary(outdir: str | os.PathLike[str], comm: Any, summary: Mapping[str, Any]) -> Path:
    """Write ``outdir/summary.json`` (rank 0).

    Collective on ``comm``: an error on rank 0 is raised on every rank.

    Parameters
    ----------
    outdir : path-like
        Output directory (created if missing).
    comm : mpi4py.MPI.Comm or None
        Communicator; only rank 0's ``summary`` is written.
    summary : mapping
        Nested dictionary; numpy scalars and arrays, tuples and paths are
        converted; NaN and infinities become ``null`` (strict JSON).

    Returns
    -------
    pathlib.Path
        Path of the file.
    """
    comm = _as_comm(comm)
    path = Path(outdir) / "summary.json"

    def write() -> None:
        text = json.dumps(_jsonable(summary), indent=2, sort_keys=True, allow_nan=False)
        path.parent.mkdir(parents=True, exist_ok=True)
        _atomic_write_text(path, text + "\n")

    _on_root(comm, write)
    return path


def _csv_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, str):
        return value
    raise TypeError(f"time-series value of type {type(value).__name__} is not a scalar")


def write_timeseries(
    outdir: str | os.PathLike[str], comm: Any, rows: Iterable[Mapping[str, Any]],
    name: str = "timeseries.csv",
) -> Path:
    """Write ``outdir/<name>`` (default ``timeseries.csv``), one row per step (rank 0).

    Collective on ``comm``: an error on rank 0 is raised on every rank.

    Parameters
    ----------
    outdir : path-like
        Output directory (created if missing).
    comm : mpi4py.MPI.Comm or None
        Communicator; only rank 0's ``rows`` are written.
    rows : iterable of mapping
        All rows so far (the file is rewritten atomically). Columns are the union
        of the keys in order of first appearance, ``t_s`` first when present;
        ``name`` is the file name (any table of rows, e.g. ``traction_jump.csv``);
        missing values are empty, floats are written with ``repr`` (exact
        round trip), booleans as 1/0.

    Returns
    -------
    pathlib.Path
        Path of the file.
    """
    comm = _as_comm(comm)
    path = Path(outdir) / name

    def write() -> None:
        rows_l = [dict(r) for r in rows]
        columns: dict[str, None] = {}
        for r in rows_l:
            columns.update(dict.fromkeys(str(c) for c in r))
        cols = list(columns)
        if "t_s" in columns:
            cols = ["t_s"] + [c for c in cols if c != "t_s"]
        buf = _stdio.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(cols)
        for r in rows_l:
            rs = {str(key): v for key, v in r.items()}
            writer.writerow([_csv_cell(rs.get(c)) for c in cols])
        path.parent.mkdir(parents=True, exist_ok=True)
        _atomic_write_text(path, buf.getvalue())

    _on_root(comm, write)
    return path


# --------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------
#: the checkpoint of a time-dependent run, relative to its output directory
CHECKPOINT = Path("checkpoint") / "state.npz"
#: version of the checkpoint layout (arrays and the ``meta`` JSON)
CHECKPOINT_VERSION = 3


def read_timeseries(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read the columns of a ``timeseries.csv`` as float arrays (not collective).

    An empty cell (a column a row did not have: rows written before a resumed run added
    a column, see :func:`write_timeseries`) reads as NaN.
    """
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) if r[k] else np.nan for r in rows]) for k in rows[0]}


def write_checkpoint(outdir: str | os.PathLike[str], comm: Any, arrays: Mapping[str, Any],
                     meta: Mapping[str, Any]) -> Path:
    """Write ``outdir/checkpoint/state.npz`` atomically (rank 0).

    Collective on ``comm``.  The file is written to a temporary name, flushed to disk
    (``fsync``) and renamed, so a crash while writing leaves the previous checkpoint
    valid.  ``arrays``: numpy-convertible values (the problem's and the stepper's
    state); ``meta``: JSON-serialisable values (the scene, the rows so far, versions),
    stored with ``format_version`` = :data:`CHECKPOINT_VERSION`.
    """
    comm = _as_comm(comm)
    path = Path(outdir) / CHECKPOINT

    def write() -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".state.{os.getpid()}.tmp.npz")
        text = json.dumps(_jsonable({**meta, "format_version": CHECKPOINT_VERSION}))
        try:
            with open(tmp, "wb") as fh:
                np.savez(fh, meta=np.array(text), **{k: np.asarray(v) for k, v in arrays.items()})
                fh.flush()
                os.fsync(fh.fileno())
            faults.checkpoint_written()      # an injected crash between write and rename
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()

    _on_root(comm, write)
    return path


def read_checkpoint(outdir: str | os.PathLike[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read ``outdir/checkpoint/state.npz``: its arrays and its ``meta`` (not collective).

    Raises
    ------
    FileNotFoundError
        If there is no checkpoint.
    ValueError
        If the file is not a pcaps checkpoint of this format version.
    """
    path = Path(outdir) / CHECKPOINT
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint {path} (run without --resume first)")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: data[k] for k in data.files if k != "meta"}
    except Exception as exc:  # a truncated or foreign file
        raise ValueError(f"{path} is not a readable pcaps checkpoint ({exc})") from None
    if meta.get("format_version") != CHECKPOINT_VERSION:
        raise ValueError(f"{path} has checkpoint format {meta.get('format_version')!r}; "
                         f"this pcaps reads format {CHECKPOINT_VERSION}")
    return arrays, meta

