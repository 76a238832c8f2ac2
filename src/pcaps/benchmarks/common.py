"""Shared pieces of the benchmarks: mesh files, timers, memory and machine facts.

Every code in a benchmark (pcaps and the peers) reads the same gmsh files, written once
by :func:`write_disk_msh` with the mesh of :func:`pcaps.verify.fem.disk_mesh` (unit square,
circular interface of radius 0.25 at the centre, cell size ``h``).
"""

from __future__ import annotations

import os
import platform
import resource
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

#: Coefficient inside the disk and outside (piecewise-constant, per cell region).
COEF_IN = 10.0
COEF_OUT = 1.0


def write_disk_msh(h: float, folder: str | Path, order: int = 1, comm=None) -> Path:
    """Write (once) the benchmark mesh of cell size ``h`` as ``disk-<h>[-p<order>].msh``.

    Collective on ``comm`` (an mpi4py communicator, or None for a serial call): rank 0
    runs gmsh unless the file exists already.
    """
    from pcaps.mesh.generate import generate_msh
    from pcaps.verify.fem import disk_spec

    folder = Path(folder)
    path = folder / (f"disk-{h:g}.msh" if order == 1 else f"disk-{h:g}-p{order}.msh")
    rank = comm.rank if comm is not None else 0
    exists = path.exists() if rank == 0 else None
    if comm is not None:
        exists = comm.bcast(exists, root=0)
    if not exists:
        generate_msh(disk_spec(h), path, order=order, comm=comm)
    return path


def mesh_folder(comm, folder: str | Path | None = None) -> Path:
    """Return the given folder, or a fresh temporary one shared by all ranks (collective)."""
    if folder is not None:
        return Path(folder)
    tmp = tempfile.mkdtemp(prefix="pcaps-bench-") if comm.rank == 0 else None
    return Path(comm.bcast(tmp, root=0))


def best_of(func: Callable[[], object], repeat: int, comm=None, warmup: int = 1
            ) -> tuple[float, list[float]]:
    """Best wall time of ``repeat`` calls of ``func`` after ``warmup`` calls.

    With an mpi4py ``comm`` the calls are collective: each is fenced by barriers and
    its time is the maximum over the ranks.

    Returns
    -------
    best : float
        Minimum over the repeats, in seconds.
    times : list of float
        All repeat times.
    """
    for _ in range(warmup):
        func()
    times = []
    for _ in range(repeat):
        if comm is not None:
            comm.Barrier()
        t0 = time.perf_counter()
        func()
        dt = time.perf_counter() - t0
        if comm is not None:
            from mpi4py import MPI

            dt = comm.allreduce(dt, op=MPI.MAX)
        times.append(dt)
    return min(times), times


def copy_bandwidth(nbytes: float = 200e6, repeat: int = 5) -> dict:
    """Memory bandwidth of a numpy copy of an ``nbytes`` array, best of ``repeat``.

    Counted as STREAM "copy" does: bytes read + bytes written = ``2 nbytes`` per copy
    (the write-allocate read of the destination is not counted).
    """
    n = int(nbytes) // 8
    a = np.random.default_rng(0).random(n)
    b = np.empty_like(a)
    best, _ = best_of(lambda: np.copyto(b, a), repeat)
    return {"array_bytes": 8 * n, "copy_s": best, "bytes_per_s": 2 * 8 * n / best}


def rss_bytes() -> int:
    """Return the current resident set size in bytes (Linux ``/proc``; else the peak)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:  # pragma: no cover - non-Linux
        return max_rss_bytes()


def max_rss_bytes() -> int:
    """Peak resident set size of this process so far (``getrusage``), in bytes."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def cpu_model() -> str:
    """CPU model name from ``lscpu`` (or ``platform.processor()``)."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or platform.machine()


def machine_info(comm=None) -> dict:
    """Date, CPU model, core count, PETSc version, BLAS and rank count of this run."""
    from petsc4py import PETSc

    from pcaps.provenance import blas_library

    return {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "cpu": cpu_model(),
            "cores": os.cpu_count(), "machine": platform.machine(),
            "python": platform.python_version(), "numpy": np.__version__,
            "petsc": "{}.{}.{}".format(*PETSc.Sys.getVersion()),
            "blas": blas_library(), "ranks": 1 if comm is None else comm.size,
            "load_average_1min": os.getloadavg()[0]}


def traffic_bytes(cells: int, element_entries: int, geometry_nodes: int, nonzeros: int
                  ) -> int:
    """Minimum memory traffic of one matrix assembly (the model of bench/RESULTS.md).

    Each element-matrix entry is written once and read once by the insertion (16 B);
    each cell's geometry nodes are read once (2 doubles: 16 B per node); each stored
    nonzero of the global matrix is read and written once (16 B).  Index arrays, the
    quadrature tables and any temporaries are not counted, so this is a lower bound and
    the same model is applied to every code.
    """
    return int(cells) * (16 * int(element_entries) + 16 * int(geometry_nodes)) \
        + 16 * int(nonzeros)
