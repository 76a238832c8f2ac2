"""The DOF layout's selections agree across ranks: every owner sees what any rank selects.

A rank selects DOFs from what it holds (its cells, its tagged edges), and it may own a DOF
that only another rank's cells or edges select: a vertex on a wall or on the membrane that
it holds through a cell touching the boundary at that vertex only.  Such a DOF, left out
by its owner, was a free membrane node of a held capsule on some 2-rank partitions (the
streaming scene's ``v2_max`` ten times too large in about one run in thirty).  These tests
check the selections against the global numbering, independently of the sharing itself.
"""

import numpy as np
import pytest
from mpi4py import MPI
from petsc4py import PETSc

from pcaps.fem.space import FieldSpec, Layout
from pcaps.mesh import labels
from pcaps.verify.fem import disk_mesh


@pytest.fixture(scope="module")
def layout():
    mesh = disk_mesh(0.1, order=3, comm=PETSc.COMM_WORLD)
    return Layout(mesh, [FieldSpec("v", 3, 2), FieldSpec("p", 2, 1)])


def _global_set(lay: Layout, local_dofs: np.ndarray) -> set[int]:
    """Return the global indices of some local DOFs of every rank."""
    mine = lay.local_to_global[np.asarray(local_dofs, int)].tolist()
    return set().union(*MPI.COMM_WORLD.allgather(mine))


def _owned_count(lay: Layout, local_dofs: np.ndarray) -> int:
    owned = np.zeros(lay.local_size, bool)
    owned[lay.owned_local] = True
    return MPI.COMM_WORLD.allreduce(int(owned[local_dofs].sum()))


@pytest.mark.mpi
@pytest.mark.parametrize("tags", [[labels.INTERFACE], list(labels.WALLS)])
def test_boundary_dofs_are_complete_on_every_rank(layout, tags):
    """P3 velocity on a closed curve of n edges: 2 x 3n DOFs, each owned once, seen by all."""
    lay = layout
    dofs = lay.boundary_dofs("v", tags)
    union = _global_set(lay, dofs)
    # every copy of a selected DOF is selected, and the owners count each once
    held = lay.local_to_global[np.flatnonzero(np.isin(lay.local_to_global, list(union)))]
    assert sorted(lay.local_to_global[dofs]) == sorted(held)
    assert _owned_count(lay, dofs) == len(union)
    # a closed curve of n edges holds 3n P3 nodes (a vertex and two edge nodes per edge)
    serial = disk_mesh(0.1, order=3, comm=PETSc.COMM_SELF)
    ref = Layout(serial, [FieldSpec("v", 3, 2), FieldSpec("p", 2, 1)])
    n_edges = int(np.isin(serial.edge_tag, tags).sum())
    assert n_edges > 0
    assert len(ref.boundary_dofs("v", tags)) == len(union) == 2 * 3 * n_edges
    ref.destroy()


@pytest.mark.mpi
def test_marked_on_any_rank_reaches_owners_and_ghosts(layout):
    """Each rank marks only its ghosts; the owners and every other copy then see them."""
    lay = layout
    owned = np.zeros(lay.local_size, bool)
    owned[lay.owned_local] = True
    ghosts = np.flatnonzero(~owned)
    shared = lay.marked_on_any_rank(ghosts)
    union = _global_set(lay, ghosts)
    expected = np.flatnonzero(np.isin(lay.local_to_global, list(union)))
    np.testing.assert_array_equal(shared, expected)
    if MPI.COMM_WORLD.size > 1:
        assert MPI.COMM_WORLD.allreduce(int(owned[shared].sum())) == len(union) > 0
    else:
        assert shared.size == 0
