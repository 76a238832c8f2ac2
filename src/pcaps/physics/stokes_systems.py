"""The flow operator plus a membrane tangent: its block of the pattern and named systems.

The implicit membrane step solves ``(A + K / shift) v = ...``, the flow operator ``A``
of :class:`pcaps.physics.stokes.StokesProblem` plus a linearized membrane load ``K``
acting on the traces of the velocity at the membrane nodes (module docstring of
:mod:`pcaps.physics.stokes`).  :class:`MembraneTangent` reserves ``K``'s entries in the
flow pattern (node pairs up to a band apart along the curve) and maps between the
membrane nodes and the velocity DOFs; :class:`NamedSystems` keeps each such system by
name (``"step"``), its matrix, its factorization and its tangent, refilled when the
mesh moves.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from pcaps import solvers
from pcaps.fem import assemble as fa


class MembraneTangent:
    """The membrane tangent's block of the flow pattern and the membrane node DOFs (collective).

    Parameters
    ----------
    comm : PETSc.Comm
        Communicator of the mesh.
    curve : pcaps.fem.assemble.CurveIntegrator
        The flow layout's curve integrator on the interface.
    degree : int
        Velocity degree (``degree + 1`` nodes per interface element).
    membrane_nodes : ndarray (ne_owned, degree + 1)
        The membrane node numbers of the owned interface elements (in ``curve``'s order).
    membrane_pairs : ndarray (npairs, 2)
        Node pairs ``(i, j)`` of the tangent's pattern (every rank the same).

    Attributes
    ----------
    node_dofs : ndarray (nn, 2)
        The global velocity DOFs of every membrane node (replicated).
    block : (ndarray, ndarray)
        Row and column maps of the pairs this rank inserts: those whose first node is
        held by it (the lowest rank with an owned element at the node).
    """

    def __init__(self, comm, curve: fa.CurveIntegrator, degree: int,
                 membrane_nodes: np.ndarray, membrane_pairs: np.ndarray | None):
        if membrane_pairs is None:
            raise ValueError("StokesProblem: membrane_nodes need membrane_pairs")
        mcomm = comm.tompi4py()
        nodes = np.asarray(membrane_nodes, np.int64)
        nodes = nodes.reshape(len(nodes), degree + 1)
        udof = curve.dofmap("v").reshape(len(nodes), degree + 1, 2)
        nn = mcomm.allreduce(int(nodes.max()) + 1 if nodes.size else 0, op=MPI.MAX)
        node_dofs = np.full((nn, 2), -1, np.int64)
        node_dofs[nodes.ravel()] = udof.reshape(-1, 2)
        self.node_dofs = np.empty_like(node_dofs)
        mcomm.Allreduce(node_dofs, self.node_dofs, op=MPI.MAX)
        holder = np.full(nn, mcomm.size, np.int64)
        holder[nodes.ravel()] = mcomm.rank
        first = np.empty_like(holder)
        mcomm.Allreduce(holder, first, op=MPI.MIN)
        self._held_nodes = np.flatnonzero(first == mcomm.rank)
        pairs = np.asarray(membrane_pairs, np.int64)
        pairs = pairs[first[pairs[:, 0]] == mcomm.rank]
        self._pair_rows = 2 * pairs[:, :1] + np.array([0, 0, 1, 1])
        self._pair_cols = 2 * pairs[:, 1:] + np.array([0, 1, 0, 1])
        self._zero = np.zeros((len(pairs), 4))
        self.block = (self.node_dofs[pairs[:, 0]].astype(np.int32),
                      self.node_dofs[pairs[:, 1]].astype(np.int32))

    def values(self, tangent: np.ndarray | None) -> np.ndarray:
        """Return the block's values of a tangent (2 nn, 2 nn) (None: zero; not collective)."""
        if tangent is None:
            return self._zero
        return np.asarray(tangent)[self._pair_rows, self._pair_cols]

    def add_nodal(self, vec: PETSc.Vec, values: np.ndarray) -> None:
        """Add per-membrane-node vectors (nn, 2) (replicated) to a global vector (collective)."""
        held = self._held_nodes
        vec.setValues(self.node_dofs[held].ravel().astype(np.int32),
                      np.asarray(values, float)[held].ravel(), addv=PETSc.InsertMode.ADD_VALUES)
        vec.assemble()


class NamedSystems:
    """Systems ``A + tangent`` by name, each with its own factorization (collective).

    Parameters
    ----------
    fill : callable
        ``fill(tangent, out)``: the constrained flow operator plus ``tangent`` on the
        current geometry, refilled into ``out`` (same pattern) or, with ``out=None``, a
        new matrix.
    direct_solver : callable
        ``direct_solver(mat, prefix)``: the factorization of a system.
    """

    def __init__(self, fill: Callable[[np.ndarray, PETSc.Mat | None], PETSc.Mat],
                 direct_solver: Callable[[PETSc.Mat, str], solvers.Factorization]):
        self._fill = fill
        self._direct_solver = direct_solver
        self._systems: dict[str, tuple[PETSc.Mat, solvers.Factorization, np.ndarray]] = {}

    def assemble(self, name: str, tangent: np.ndarray, prefix: str) -> PETSc.Mat:
        """Assemble and factor system ``name`` with ``tangent`` (collective).

        Its factorization (options prefix ``prefix``) is built once and refactored on
        each call.
        """
        old = self._systems.get(name)
        if old is None:
            m = self._fill(tangent, None)
            lu = self._direct_solver(m, prefix)
            self._systems[name] = (m, lu, tangent)
        else:
            self._systems[name] = (old[0], old[1], tangent)
            self.refill(name)
            lu = old[1]
        lu.factor()                       # factor now (the solves are back-substitutions)
        return self._systems[name][0]

    def refill(self, name: str) -> None:
        """Refill system ``name`` on the current geometry, keeping its factorization."""
        m, lu, tangent = self._systems[name]
        self._fill(tangent, m)
        lu.changed()

    def solve(self, name: str, rhs: PETSc.Vec, x: PETSc.Vec) -> None:
        """Solve system ``name`` (lagged on a refilled matrix; collective)."""
        self._systems[name][1].solve(rhs, x, reuse=True, detail=f"Stokes system {name}")

    def matrix(self, name: str) -> PETSc.Mat:
        """Return the (constrained) matrix of system ``name``."""
        return self._systems[name][0]

    def lu(self, name: str) -> solvers.Factorization | None:
        """Return the factorization of system ``name`` (None if not assembled)."""
        entry = self._systems.get(name)
        return entry[1] if entry is not None else None

    def factorizations(self) -> list[solvers.Factorization]:
        """Return the factorizations of every system."""
        return [lu for _, lu, _ in self._systems.values()]

    def destroy(self) -> None:
        """Free the systems' factorizations and matrices (collective)."""
        for mat, lu, _ in self._systems.values():
            solvers.destroy(lu, mat)
        self._systems = {}
