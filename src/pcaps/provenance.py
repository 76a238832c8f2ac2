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


def provenance(comm, command_line=()) -> dict:
    """Return the provenance table: version, commit, command line, PETSc options, date."""
    options = PETSc.Options().getAll()
    return {"pcaps_version": pcaps.__version__, "git_commit": git_commit(),
            "command_line": " ".join(["pcaps", *command_line]) if command_line
            else " ".join(sys.argv),
            "petsc_options": " ".join(f"-{k} {v}".rstrip() for k, v in sorted(options.items())),
            "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "ranks": comm.size}


def write_resolved_scene(outdir: Path, comm, scene, command_line=()) -> None:
    """Write ``outdir/scene.resolved.toml`` on rank 0 (collective: ends with a barrier)."""
    table = provenance(comm, command_line)
    if comm.rank == 0:
        (Path(outdir) / "scene.resolved.toml").write_text(scene.to_toml(table))
    comm.Barrier()
