"""Shared pytest set-up: collect garbage and synchronise ranks after each test.

PETSc objects are destroyed collectively; collecting garbage on every rank after each
test (and a barrier) keeps one rank from waiting in a destructor the others never run.
PETSc 3.18 frees the objects Python dropped only in ``PetscGarbageCleanup``
(:func:`pcaps.solvers.collect_garbage`): without it the suite's processes grew to 4.6 GB.
With ``PCAPS_RSS_LOG=path`` each process appends its resident memory after every test
to ``path.<pid>``.  A process whose peak resident memory exceeds
``PCAPS_PEAK_MEMORY_MB`` (default 2048, the limit of the redesign issue; 0 switches the
check off) fails the session with the number: the suite's memory is part of what CI
checks (measured 1.81 GB serial and on each of 2 ranks, Debian 12 / PETSc 3.18).
"""

import gc
import os

import pytest


def _log_memory(nodeid: str) -> None:
    """Append the resident memory after a test to ``$PCAPS_RSS_LOG`` (MB: current, peak).

    Freed heap is first handed back to the system (glibc ``malloc_trim``), so that the
    current value is the memory still in use.
    """
    path = os.environ.get("PCAPS_RSS_LOG")
    if not path:
        return
    from pcaps.memory import resident_mb

    current, peak = resident_mb()
    with open(f"{path}.{os.getpid()}", "a") as f:
        f.write(f"{nodeid} {current:.0f} {peak:.0f}\n")


@pytest.fixture(autouse=True)
def _collective_cleanup(request):
    yield
    gc.collect()
    try:
        from mpi4py import MPI

        from pcaps.solvers import collect_garbage

        collect_garbage()
        MPI.COMM_WORLD.Barrier()
        _log_memory(request.node.nodeid)
    except ImportError:  # pragma: no cover
        pass


def pytest_sessionfinish(session, exitstatus):
    """Fail the session when this process's peak memory exceeded the limit."""
    limit = float(os.environ.get("PCAPS_PEAK_MEMORY_MB", "2048"))
    if limit <= 0:
        return
    from pcaps.memory import resident_mb

    peak = resident_mb()[1]
    if peak > limit:
        print(f"\npcaps: peak resident memory of this test process {peak:.0f} MB exceeds "
              f"PCAPS_PEAK_MEMORY_MB = {limit:.0f} MB (tests/conftest.py; "
              "PCAPS_RSS_LOG=path logs it per test)")
        if session.exitstatus == 0:
            session.exitstatus = 1


@pytest.fixture
def shared_outdir(tmp_path):
    """Return ``name -> rank 0's tmp_path / name`` on every rank (tmp_path is per rank)."""
    from mpi4py import MPI

    def outdir(name: str) -> str:
        comm = MPI.COMM_WORLD
        path = str(tmp_path / name) if comm.rank == 0 else None
        return comm.bcast(path, root=0)

    return outdir


@pytest.fixture(scope="session")
def comm():
    """Return the PETSc world communicator."""
    from petsc4py import PETSc

    return PETSc.COMM_WORLD
