"""Shared pytest set-up: collect garbage and synchronise ranks after each test.

PETSc objects are destroyed collectively; collecting garbage on every rank after each
test (and a barrier) keeps one rank from waiting in a destructor the others never run.
"""

import gc

import pytest


@pytest.fixture(autouse=True)
def _collective_cleanup():
    yield
    gc.collect()
    try:
        from mpi4py import MPI

        MPI.COMM_WORLD.Barrier()
    except ImportError:  # pragma: no cover
        pass


@pytest.fixture(scope="session")
def comm():
    """Return the PETSc world communicator."""
    from petsc4py import PETSc

    return PETSc.COMM_WORLD
