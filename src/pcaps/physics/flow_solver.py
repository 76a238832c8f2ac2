"""The linear solver of the flow system ``(v, p)``: pressure levels, pins, KSP, counts.

The Stokes operator (:mod:`pcaps.physics.stokes`) determines its pressure
only up to one constant per fluid region that its velocity constraints isolate (the
outer fluid; with a fixed membrane also the inner one): the *levels*
(:class:`PressureLevels`), each pinned at one pressure DOF (3.11).  How a level is fixed
belongs to the solver, one :class:`FlowSolver` per kind of preset of
:data:`pcaps.solvers.STOKES_PRESETS` (:func:`flow_solver` picks it):

* :class:`DirectFlowSolver` (``preset.direct``): the pins are constraints, rows of the
  constrained system with their prescribed values lifted; one MUMPS LU of the whole
  (condensed on the cells that never move, or lagged as the preconditioner of GMRES on
  a slowly moving mesh, :func:`pcaps.solvers.layout_lu`);
* :class:`FieldSplitFlowSolver` (the Schur presets): the levels are the null space of
  the system (a point pin is a weak, local constraint that leaves the level
  ill-conditioned) and each level is shifted to its pinned value after the solve;
  FGMRES + field-split Schur (:func:`pcaps.solvers.stokes_solver`), the velocity
  block's AMG given the rigid-body modes as near null space and its inner iterations
  counted (``preset.velocity_amg``).

The operator holds the matrices (:class:`FlowOperator`, refilled in place); the solver
is handed it where it builds on them and holds what it builds (factors, KSP, null
spaces, index sets) until :meth:`FlowSolver.destroy`.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from pcaps import solvers
from pcaps.fem import assemble as fa
from pcaps.fem.space import Layout


class FlowOperator(Protocol):
    """What a flow solver reads of its operator, refilled in place by the operator.

    :class:`pcaps.physics.stokes_operator.StokesOperator` is one.
    """

    #: the cell integrator (velocity node coordinates: the rigid-body modes)
    integrator: fa.CellIntegrator
    #: the constrained flow matrix
    matrix: PETSc.Mat
    #: the matrix whose pressure block preconditions the Schur complement
    schur_pre: PETSc.Mat


@dataclass
class PressureLevels:
    """The pressure levels of a flow and their pins (local arrays; not collective).

    Attributes
    ----------
    pins : ndarray of int32
        Local pressure DOFs (owned) pinned to a prescribed value (3.11): the node nearest
        to the lower-left corner of the active region, and with an isolated inner fluid
        the inner node nearest to the centre.  A rank holds some or none of them.
    levels : list of ndarray
        One indicator (local, 1 on the level's pressure DOFs) per region whose level the
        constraints leave free: the outer fluid (or the whole, with a free interface),
        and the isolated inner fluid.
    """

    pins: np.ndarray
    levels: list[np.ndarray] = field(default_factory=list)


def pressure_levels(integrator: fa.CellIntegrator, active: np.ndarray,
                    inner_cells: np.ndarray, center: np.ndarray, fixed: bool,
                    isolated_inner: bool) -> PressureLevels:
    """Return the levels and pins of the pressure of ``integrator``'s layout (collective).

    ``fixed``: the interface velocity is prescribed; ``isolated_inner``: it isolates an
    inner fluid (a fixed membrane around a fluid capsule), which then has its own level.
    """
    lay = integrator.layout
    outer_cells = active & ~inner_cells
    xn = integrator.node_coordinates("p")[active].reshape(-1, 2)
    loc = xn.min(axis=0) if len(xn) else np.full(2, np.inf)
    corner = np.zeros(2)              # the lower-left corner of the active region (3.11)
    lay.mesh.comm.tompi4py().Allreduce(loc, corner, op=MPI.MIN)
    pins = [fa.nearest_dof(integrator, "p", corner, outer_cells)]
    if isolated_inner:
        pins.append(fa.nearest_dof(integrator, "p", center, active & inner_cells))
    p_cells = lay.fields["p"].cell_local
    if fixed:
        regions = [active & ~inner_cells]
        if isolated_inner:
            regions.append(active & inner_cells)
    else:
        regions = [active]
    levels = []
    for cells in regions:
        ind = np.zeros(lay.local_size)
        ind[p_cells[cells].ravel()] = 1.0
        levels.append(ind)
    return PressureLevels(np.concatenate(pins).astype(np.int32), levels)


class FlowSolver(abc.ABC):
    """The linear solver of a flow operator's system (collective on the layout's communicator).

    Parameters
    ----------
    layout : pcaps.fem.space.Layout
        The ``(v, p)`` layout.
    preset : pcaps.solvers.StokesPreset
        The preset.
    prefix : str
        Options prefix of the flow KSP.
    levels : PressureLevels
        The pressure levels and their pins.
    """

    def __init__(self, layout: Layout, preset: solvers.StokesPreset, prefix: str,
                 levels: PressureLevels):
        self.layout = layout
        self.preset = preset
        self.prefix = prefix
        self.levels = levels
        self.comm = layout.mesh.comm
        #: the local cells whose geometry may change (condensed direct solvers)
        self.moving_cells: np.ndarray | None = None

    @property
    @abc.abstractmethod
    def pinned(self) -> np.ndarray:
        """The pins that are rows of the constrained system (local DOFs)."""

    def lift(self, values_local: np.ndarray) -> np.ndarray:
        """Return the constrained values that are lifted into the right-hand side (a copy)."""
        return values_local.copy()

    def direct_solver(self, mat: PETSc.Mat, prefix: str, refine: bool = False
                      ) -> solvers.Factorization:
        """Return an LU of ``mat`` (a named system): condensed on the fixed cells (collective)."""
        return solvers.layout_lu(mat, self.layout, self.moving_cells, prefix, self.comm,
                                 refine=refine)

    @abc.abstractmethod
    def ksp(self, operator: FlowOperator) -> PETSc.KSP | None:
        """Return the KSP of ``operator``'s system, built on first use (collective)."""

    @abc.abstractmethod
    def solve(self, operator: FlowOperator, rhs: PETSc.Vec, x: PETSc.Vec,
              values_local: np.ndarray | None) -> None:
        """Solve ``operator``'s system for a constrained right-hand side into ``x`` (collective).

        ``values_local``: the constrained values
        (:meth:`pcaps.physics.stokes.StokesProblem.boundary_values`;
        None: zero), those of the pins included.
        """

    @abc.abstractmethod
    def changed(self) -> None:
        """Record that the operator was refilled on a new geometry (collective)."""

    @property
    @abc.abstractmethod
    def iterations(self) -> int:
        """Outer Krylov iterations of the last solve (a lagged LU's GMRES; 0 for LU)."""

    @property
    def inner_solves(self) -> int:
        """Velocity-block solves so far (counted with ``preset.velocity_amg``)."""
        return 0

    @property
    def inner_iterations(self) -> int:
        """Velocity-block iterations so far (counted with ``preset.velocity_amg``)."""
        return 0

    @property
    def factorization_s(self) -> float:
        """Time in numerical factorizations of the flow system so far (s)."""
        return 0.0

    def factorizations(self) -> list[solvers.Factorization]:
        """Return the factorizations of the flow system this solver keeps."""
        return []

    @abc.abstractmethod
    def destroy(self) -> None:
        """Free what the solver built (collective; not the operator's matrices)."""


class DirectFlowSolver(FlowSolver):
    """One MUMPS LU of the whole constrained system, the pins constraints (collective).

    Parameters
    ----------
    layout, preset, prefix, levels
        As :class:`FlowSolver`.
    refine : bool
        Iterative refinement of the solution (:func:`pcaps.solvers.direct_solver`).
    reuse_factorization : bool
        After a geometry update keep the old factorization as the preconditioner of GMRES
        while it converges (:class:`pcaps.solvers.LaggedLU`), the last solution the
        initial guess.
    moving_cells : ndarray of bool or None
        The local cells whose geometry may change: the system and the named systems are
        condensed on the others (:class:`pcaps.solvers.CondensedLU`).
    """

    def __init__(self, layout: Layout, preset: solvers.StokesPreset, prefix: str,
                 levels: PressureLevels, refine: bool = False,
                 reuse_factorization: bool = False, moving_cells: np.ndarray | None = None):
        super().__init__(layout, preset, prefix, levels)
        self.refine = bool(refine)
        self.reuse_factorization = bool(reuse_factorization)
        self.moving_cells = None if moving_cells is None else np.asarray(moving_cells, bool)
        self.lu: solvers.Factorization | None = None
        self._last_x: PETSc.Vec | None = None

    @property
    def pinned(self) -> np.ndarray:
        """Every pin (the levels are constrained, not left free)."""
        return self.levels.pins

    def ksp(self, operator: FlowOperator) -> PETSc.KSP | None:
        """Return the KSP of the LU (a :class:`~pcaps.solvers.CondensedLU`'s once it factored)."""
        if self.lu is None:
            self.lu = self.direct_solver(operator.matrix, self.prefix, refine=self.refine)
        return self.lu.ksp

    def solve(self, operator: FlowOperator, rhs: PETSc.Vec, x: PETSc.Vec,
              values_local: np.ndarray | None) -> None:
        """Solve by the LU (lagged with ``reuse_factorization``; collective)."""
        self.ksp(operator)
        assert self.lu is not None
        if self.reuse_factorization and self._last_x is not None:    # initial guess
            self._last_x.copy(x)
        self.lu.solve(rhs, x, reuse=self.reuse_factorization, detail="Stokes flow")
        if self.reuse_factorization:
            if self._last_x is None:
                self._last_x = x.duplicate()
            x.copy(self._last_x)

    def changed(self) -> None:
        """Tell the LU that the matrix changed (not collective)."""
        if self.lu is not None:
            self.lu.changed()

    @property
    def iterations(self) -> int:
        """GMRES iterations of the last lagged solve (0 after a factorization)."""
        return self.lu.iterations if self.lu is not None else 0

    @property
    def factorization_s(self) -> float:
        """Time in the LU's numerical factorizations so far (s)."""
        return self.lu.timings["factorization_s"] if self.lu is not None else 0.0

    def factorizations(self) -> list[solvers.Factorization]:
        """Return the LU, once it exists."""
        return [self.lu] if self.lu is not None else []

    def destroy(self) -> None:
        """Free the LU and the kept solution (collective)."""
        solvers.destroy(self.lu, self._last_x)
        self.lu = self._last_x = None


class FieldSplitFlowSolver(FlowSolver):
    """FGMRES + field-split Schur on the levels' null space, levels shifted (collective).

    Built on first use (:meth:`ksp`) and again after each geometry change (the Schur
    sub-matrix and the AMG hierarchy belong to the geometry).  The named systems get
    plain LUs (no condensation).

    Parameters
    ----------
    layout, preset, prefix, levels
        As :class:`FlowSolver`.
    center : ndarray (2,)
        The rotation pole of the rigid-body modes (scaled units).
    """

    def __init__(self, layout: Layout, preset: solvers.StokesPreset, prefix: str,
                 levels: PressureLevels, center: np.ndarray):
        super().__init__(layout, preset, prefix, levels)
        self.center = center
        self._ksp: PETSc.KSP | None = None
        self._aux: list = []
        self._inner = {"solves": 0, "iterations": 0}
        self._owned = np.zeros(layout.local_size, dtype=bool)
        self._owned[layout.owned_local] = True

    @property
    def pinned(self) -> np.ndarray:
        """None: the levels are the system's null space."""
        return np.zeros(0, np.int32)

    def lift(self, values_local: np.ndarray) -> np.ndarray:
        """Return the constrained values but the pins' (levels are shifted after the solve)."""
        lift = values_local.copy()
        lift[self.levels.pins] = 0.0
        return lift

    def ksp(self, operator: FlowOperator) -> PETSc.KSP:
        """Return the KSP, built and set up on ``operator`` on first use (collective)."""
        if self._ksp is not None:
            return self._ksp
        op, lay = operator, self.layout
        vecs = []
        for ind in self.levels.levels:
            vec = lay.create_vec()
            vec.zeroEntries()
            lay.local_to_global_insert(ind, vec)
            vec.normalize()
            vecs.append(vec)
        nullspace = PETSc.NullSpace().create(vectors=vecs, comm=self.comm)
        for vec in vecs:
            vec.destroy()
        is_v = lay.field_is("v")
        is_v.setBlockSize(2)
        is_p = lay.field_is("p")
        amg = self.preset.velocity_amg
        near = (solvers.rigid_body_modes(lay, "v", op.integrator.node_coordinates("v"),
                                         self.center, is_v) if amg else None)
        schur_sub = op.schur_pre.createSubMatrix(is_p, is_p)
        self._aux = [nullspace, is_v, is_p, near, schur_sub]
        ksp = solvers.stokes_solver(op.matrix, self.preset.name, self.prefix, self.comm,
                                    is_v=is_v, is_p=is_p, schur_pre=schur_sub,
                                    nullspace=nullspace, near_nullspace=near)
        if amg:
            def count(k, it, rnorm, state=self._inner):
                if it == 0:
                    state["solves"] += 1
                else:
                    state["iterations"] += 1
            ksp.getPC().getFieldSplitSubKSP()[0].setMonitor(count)
        self._ksp = ksp
        return ksp

    def solve(self, operator: FlowOperator, rhs: PETSc.Vec, x: PETSc.Vec,
              values_local: np.ndarray | None) -> None:
        """Solve by the KSP, then shift each level to its pin's value (collective)."""
        solvers.solve(self.ksp(operator), rhs, x, detail="Stokes flow")
        self._shift_levels(x, np.zeros(self.layout.local_size)
                           if values_local is None else values_local)

    def _shift_levels(self, x: PETSc.Vec, targets_local: np.ndarray) -> None:
        """Shift each pressure level so that its pin takes its prescribed value."""
        lay = self.layout
        loc = lay.global_to_local(x)
        owned = self._owned
        shift = np.zeros(lay.local_size)
        mcomm = self.comm.tompi4py()
        for ind in self.levels.levels:
            pins = [d for d in self.levels.pins if ind[d] > 0 and owned[d]]
            mine = np.array([targets_local[pins[0]] - loc[pins[0]], 1.0]) if pins \
                else np.zeros(2)
            tot = np.zeros(2)
            mcomm.Allreduce(mine, tot, op=MPI.SUM)
            if tot[1] > 0:
                shift += ind * tot[0] / tot[1]
        vec = lay.create_vec()
        vec.zeroEntries()
        lay.local_to_global_insert(shift, vec)
        x.axpy(1.0, vec)
        vec.destroy()

    def changed(self) -> None:
        """Free the KSP: it is built again on the new geometry at the next solve (collective)."""
        if self._ksp is not None:
            solvers.destroy(self._ksp, *self._aux)
            self._ksp, self._aux = None, []

    @property
    def iterations(self) -> int:
        """FGMRES iterations of the last solve."""
        return self._ksp.getIterationNumber() if self._ksp is not None else 0

    @property
    def inner_solves(self) -> int:
        """Velocity-block solves so far (``preset.velocity_amg``)."""
        return self._inner["solves"]

    @property
    def inner_iterations(self) -> int:
        """Velocity-block iterations so far (``preset.velocity_amg``)."""
        return self._inner["iterations"]

    def destroy(self) -> None:
        """Free the KSP, its null spaces, index sets and Schur sub-matrix (collective)."""
        solvers.destroy(self._ksp, *self._aux)
        self._ksp, self._aux = None, []


def flow_solver(layout: Layout, preset: solvers.StokesPreset, prefix: str,
                levels: PressureLevels, center: np.ndarray, refine: bool = False,
                reuse_factorization: bool = False,
                moving_cells: np.ndarray | None = None) -> FlowSolver:
    """Return the :class:`FlowSolver` of ``preset`` (not collective; built on first use).

    ``center`` is that of :class:`FieldSplitFlowSolver`; ``refine``,
    ``reuse_factorization`` and ``moving_cells`` are those of :class:`DirectFlowSolver`
    (the field-split presets ignore them).
    """
    if preset.direct:
        return DirectFlowSolver(layout, preset, prefix, levels, refine=refine,
                                reuse_factorization=reuse_factorization,
                                moving_cells=moving_cells)
    return FieldSplitFlowSolver(layout, preset, prefix, levels, center)
