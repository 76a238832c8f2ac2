"""Provenance of a run: ``scene.resolved.toml`` with version, commit, command line, options.

Shared by every command that writes an output folder (docs/design.md section 5).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from petsc4py import PETSc

import pcaps


def git_commit() -> str:
    """Return the short git commit of the pcaps sources, or ``"unknown"``."""
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, cwd=Path(__file__).parent, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


#: mapped-library name fragments of the BLAS implementations :func:`blas_library` names
_BLAS_KINDS = (("openblas", "OpenBLAS"), ("mkl", "Intel MKL"), ("blis", "BLIS"),
               ("atlas", "ATLAS"), ("/blas/", "reference BLAS"))


def blas_library(maps: str = "/proc/self/maps") -> str:
    """Return the BLAS this process has loaded (Linux: from ``/proc/self/maps``).

    MUMPS' factorizations run in its dense kernels: with Debian's reference BLAS (the
    default when no optimized one is installed) the acoustic factorizations take about
    four times longer than with OpenBLAS, so timings carry this name.  Returns e.g.
    ``"OpenBLAS 0.3.21 ... (path)"``, ``"reference BLAS (path)"`` or ``"unknown"``.
    Not collective.

    Parameters
    ----------
    maps : str
        The memory map listing the loaded libraries (a test passes its own file).
    """
    import ctypes

    try:
        with open(maps) as listing:
            paths = {line.split()[-1] for line in listing if "/" in line}
    except OSError:
        return "unknown"
    for fragment, name in _BLAS_KINDS:
        for path in sorted(paths):
            if fragment in path.lower() and ".so" in path:
                if name == "OpenBLAS":
                    try:
                        config = ctypes.CDLL(path).openblas_get_config
                        config.restype = ctypes.c_char_p
                        return f"{config().decode().strip()} ({path})"
                    except (OSError, AttributeError):
                        pass
                return f"{name} ({path})"
    return "unknown"


def provenance(comm, command_line=()) -> dict:
    """Return the provenance table: version, commit, command line, PETSc options, date."""
    options = PETSc.Options().getAll()
    return {"pcaps_version": pcaps.__version__, "git_commit": git_commit(),
            "command_line": " ".join(["pcaps", *command_line]) if command_line
            else " ".join(sys.argv),
            "petsc_options": " ".join(f"-{k} {v}".rstrip() for k, v in sorted(options.items())),
            "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "ranks": comm.size,
            "blas": blas_library()}


def write_resolved_scene(outdir: Path, comm, scene, command_line=()) -> None:
    """Write ``outdir/scene.resolved.toml`` on rank 0 (collective: ends with a barrier)."""
    table = provenance(comm, command_line)
    if comm.rank == 0:
        (Path(outdir) / "scene.resolved.toml").write_text(scene.to_toml(table))
    comm.Barrier()
