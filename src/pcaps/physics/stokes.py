"""The one Stokes operator: the time-averaged flow (3.4)-(3.6) on B' or the whole box.

Every mean-flow solve of pcaps goes through :class:`StokesProblem` -- the streaming
around a fixed or rigid capsule, the capsule in shear and the coupled capsule (membrane
loads and their tangent), and the manufactured solutions of the verification studies.

Weak form (3.4)-(3.6)
---------------------
Find ``(v, p)`` (P3 vector, P2 -- discontinuous across the membrane by default) on the
active cells (B' = INNER + OUTER; WALL_STRIP cells are left out and their DOFs carry
identity rows; a rigid particle leaves out the INNER cells too) such that for all
``(w, q)``

``int 2 mu eps(v) : eps(w) - int p div w + [tangent] = -int S^a : grad w + int_C f . w
+ int b . w``,  ``-int q div v = 0``.

``S^a : grad w`` is integrated region by region, so the jump of the acoustic stress
(2.11) across the membrane acts on it; ``f`` is a given interface traction or the
membrane load of (3.6) (element vectors from :mod:`pcaps.physics.membrane`); the optional
``[tangent]`` is ``w_C . K v_C``, a linearized membrane load ``K`` (a matrix on the
membrane nodes, coupling nodes up to a band apart along the curve: the tension is local,
the bending moment couples neighbouring elements) acting on the traces of ``v`` and
``w`` at the membrane nodes, the operator of the implicit membrane step.

Constraints
-----------
The velocity on the boundary of B' (the walls where there is no wall strip) is given:
no-slip (3.10) by default, or any ``boundary_velocity`` (e.g. the imposed simple shear
``(k (y - y_c), 0)``).  The interface is ``"fixed"`` (its velocity prescribed: zero, a
rigid rotation) or ``"free"`` (loaded).  The pressure is pinned at the lower-left corner
of B' (3.11); a fixed membrane isolates the inner fluid, whose level is pinned at the
inner node nearest to the centre.  How the pins are imposed is the flow solver's
(:mod:`pcaps.physics.flow_solver`): constraints for the LU preset, the null space of
the levels and a shift after the solve for the Krylov presets.

Fixed membrane and the reaction
-------------------------------
With the interface velocity prescribed, the residual of the unconstrained momentum
equation at the interface DOFs is the reaction ``R(w) = -int_C Delta f . w dl`` with
``Delta f = (<P2_out> - <P2_in>) . n``; :class:`StokesSolution` carries it, the moment
``M^a = -R(e_z x (x - x_c))`` and the net force read exactly from it, and
:func:`pcaps.physics.streaming.traction_jump` projects it onto the curve.

Scaled units (docs/design.md 1.5)
---------------------------------
Lengths in the mesh unit ``l = length_scale_m``, stresses in ``S0 = stress_scale_Pa``,
viscosities in ``mu_ref`` (the outer fluid), velocities in ``U = S0 l / mu_ref``; the
capsule problems use the :class:`pcaps.materials.Scales` (``l = a0``, ``S0 = Es / a0``).

Weak-form blocks and solver
---------------------------
The element matrices are named by block (``("v", "p")``: velocity tests, pressure
trials; :class:`pcaps.physics.blocks.BlockMatrix`).  The linear solver of the flow is a
:class:`pcaps.physics.flow_solver.FlowSolver` of a preset of
:data:`pcaps.solvers.STOKES_PRESETS`, options prefix ``prefix`` (splits
``<prefix>fieldsplit_v_``, ``..._p_``).  A system with the membrane tangent
(:meth:`StokesProblem.assemble_system`) has its own direct solver under its prefix
(:mod:`pcaps.physics.stokes_systems`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from pcaps import solvers
from pcaps.fem import assemble as fa
from pcaps.fem.space import FieldSpec, Layout
from pcaps.mesh import labels
from pcaps.physics.flow_solver import FlowSolver, flow_solver, pressure_levels
from pcaps.physics.membrane import outward_normal
from pcaps.physics.stokes_operator import StokesOperator
from pcaps.physics.stokes_systems import MembraneTangent, NamedSystems


@dataclass
class StokesSolution:
    """Result of one Stokes solve (SI units; per-rank local arrays where noted).

    Attributes
    ----------
    local : ndarray
        Local solution array (scaled units).
    v_max_m_s : float
        Max of ``|<v2>|`` over the velocity nodes of B'.
    moment_N : float
        Fixed interface: ``M^a`` (or the torque on a rigid particle) about the capsule
        centre, per unit length (N), from the reaction; 0 otherwise.
    force_N_m : ndarray (2,)
        Net traction-jump force ``int_C Delta f dl`` per unit length (N/m).
    iterations : int
        Outer Krylov iterations (0 for LU).
    solve_s : float
        Solve time (the first solve includes the solver set-up).
    reaction : PETSc.Vec or None
        ``A x - forcing`` (fixed interface).
    inner_iterations, inner_solves : int
        ``schur-krylov``: velocity-block iterations and solves of this solve.
    """

    local: np.ndarray
    v_max_m_s: float
    moment_N: float
    force_N_m: np.ndarray
    iterations: int
    solve_s: float
    reaction: PETSc.Vec | None = None
    inner_iterations: int = 0
    inner_solves: int = 0

    def destroy(self) -> None:
        """Free the reaction vector (collective)."""
        if self.reaction is not None:
            self.reaction.destroy()
            self.reaction = None


class StokesProblem:
    """Stokes (3.4)-(3.6) on a mesh (collective on the mesh's communicator).

    The problem owns the regions, the constraints, the loads and the observables; it
    composes ``op`` (:class:`~pcaps.physics.stokes_operator.StokesOperator`: the named
    element blocks and the matrices), ``flow`` (its
    :class:`~pcaps.physics.flow_solver.FlowSolver`: the pressure pins or null space and
    level shift, the KSP or factorization, the iteration counts), ``tangent`` and
    ``systems`` (:mod:`pcaps.physics.stokes_systems`: the membrane tangent's block and
    the systems with it).  Attributes ``operator`` (the unconstrained flow operator),
    ``matrix`` (constrained) and ``schur_pre`` (the Schur preconditioner's matrix) are
    ``op``'s, refilled in place with the current geometry's assembly
    (:meth:`update_geometry`).

    Parameters
    ----------
    mesh : pcaps.mesh.plex.Mesh
        Mesh in units of ``length_scale_m``.
    length_scale_m : float
        Mesh unit (m).
    viscosity_outer, viscosity_inner : float
        ``mu`` outside and inside the capsule (Pa s; ``viscosity_outer`` is ``mu_ref``).
    interface : {"fixed", "free"}
        ``"fixed"``: the interface velocity is prescribed; ``"free"``: it is loaded.
    rigid : bool
        The capsule is a rigid body: INNER cells are left out (implies ``"fixed"``).
    include_wall_strip : bool
        Solve on all of B (B' = B), e.g. for Rayleigh streaming.
    stress_scale_Pa : float
        Stress unit ``S0``.
    degree : int
        Velocity degree (pressure ``degree - 1``).
    quadrature_degree : int or None
        Rule exactness (default ``2 degree + 4``).
    discontinuous_pressure : bool
        Pressure discontinuous across the interface (the membrane's Laplace jump).
    membrane_nodes : ndarray (ne_owned, degree + 1) or None
        The membrane node numbers of the owned interface elements (in the curve
        integrator's order, :attr:`pcaps.physics.membrane_state.MembraneState.own_nodes`):
        reserve the membrane tangent's block, on the node pairs ``membrane_pairs``.
    membrane_pairs : ndarray (npairs, 2) or None
        Node pairs ``(i, j)`` of the membrane tangent's pattern (every rank the same).
    solver : str
        Preset of :data:`pcaps.solvers.STOKES_PRESETS`.
    prefix : str
        Options prefix of the flow solver.
    center_m : sequence or None
        Capsule centre for moments and rotation (default: the centroid of the INNER
        cells).
    refine : bool
        LU preset: iterative refinement of the solution (rank-independent to round-off,
        :func:`pcaps.solvers.direct_solver`).
    reuse_factorization : bool
        LU preset: after a geometry update keep the old factorization as the
        preconditioner of GMRES while it converges in a few iterations
        (:class:`pcaps.solvers.LaggedLU`), for slowly moving meshes.
    moving_cells : ndarray of bool or None
        LU preset: the local cells whose geometry may change (a mesh motion confined to
        a disc): the flow operator and the named systems are condensed on the others
        once and refactored on the moving part only (:class:`pcaps.solvers.CondensedLU`,
        exact; ``refine`` and ``reuse_factorization`` then have no effect).
    """

    operator: PETSc.Mat
    matrix: PETSc.Mat
    schur_pre: PETSc.Mat

    def __init__(self, mesh, length_scale_m: float, viscosity_outer: float,
                 viscosity_inner: float | None = None, *, interface: str = "fixed",
                 rigid: bool = False, include_wall_strip: bool = False,
                 stress_scale_Pa: float = 1.0, degree: int = 3,
                 quadrature_degree: int | None = None, discontinuous_pressure: bool = True,
                 membrane_nodes: np.ndarray | None = None,
                 membrane_pairs: np.ndarray | None = None, solver: str = "lu",
                 prefix: str = "stokes_",
                 center_m=None, refine: bool = False, reuse_factorization: bool = False,
                 moving_cells: np.ndarray | None = None):
        if interface not in ("fixed", "free"):
            raise ValueError(f"StokesProblem: interface must be 'fixed' or 'free', "
                             f"got {interface!r}")
        try:
            preset = solvers.stokes_preset(solver)
        except ValueError as err:
            raise ValueError(f"StokesProblem: {err}") from None
        self.mesh = mesh
        self.comm = mesh.comm
        self.length_scale = float(length_scale_m)
        self.viscosity_outer = float(viscosity_outer)
        self.viscosity_inner = float(viscosity_outer if viscosity_inner is None
                                     else viscosity_inner)
        self.rigid = bool(rigid)
        self.interface = "fixed" if rigid else interface
        self.stress_scale = float(stress_scale_Pa)
        self.mu_ref = self.viscosity_outer
        self.velocity_scale = self.stress_scale * self.length_scale / self.mu_ref
        self.degree = degree
        self.prefix = prefix
        self.solver = solver
        #: the solver preset (:data:`pcaps.solvers.STOKES_PRESETS`)
        self.preset = preset
        self.layout = Layout(mesh, [FieldSpec("v", degree, 2),
                                    FieldSpec("p", degree - 1, 1,
                                              discontinuous=discontinuous_pressure)])
        self.integrator = fa.CellIntegrator(self.layout, quadrature_degree or 2 * degree + 4)
        self.curve = fa.CurveIntegrator(self.layout, self.integrator.degree)
        region = mesh.cell_region
        self.inner_cells = region == labels.INNER
        active = np.ones(mesh.num_cells, bool)
        if not include_wall_strip:
            active &= region != labels.WALL_STRIP
        if self.rigid:
            active &= ~self.inner_cells
        self.active = active
        self.include_wall_strip = bool(include_wall_strip)
        mcomm = self.comm.tompi4py()
        self.has_capsule = bool(mcomm.allreduce(int(self.inner_cells.sum())) > 0)
        self.center = self._center(center_m)
        self.timings = {"assembly_s": 0.0, "factorization_s": 0.0, "solve_s": 0.0}
        self.membrane = membrane_nodes is not None
        self._owned = np.zeros(self.layout.local_size, dtype=bool)
        self._owned[self.layout.owned_local] = True
        self._velocity_constraints()
        isolated = self.interface == "fixed" and self.has_capsule and not self.rigid
        #: the flow's linear solver: the pressure pins or null space, the KSP, the counts
        self.flow: FlowSolver = flow_solver(
            self.layout, preset, prefix,
            pressure_levels(self.integrator, active, self.inner_cells, self.center,
                            self.interface == "fixed", isolated), self.center,
            refine=refine, reuse_factorization=reuse_factorization, moving_cells=moving_cells)
        self._bc_local = np.unique(np.concatenate([self._velocity_bc, self.flow.pinned]))
        self._rows = self.layout.local_to_global[
            self._bc_local[self._owned[self._bc_local]]].astype(np.int32)
        #: the membrane tangent's block and node DOFs (None without membrane nodes)
        self.tangent = (None if membrane_nodes is None else MembraneTangent(
            self.comm, self.curve, degree, membrane_nodes, membrane_pairs))
        #: the weak form's element blocks and matrices (:meth:`update_geometry`)
        self.op = StokesOperator(self.layout, self.integrator, active, self._rows, self.tangent)
        #: named systems with a membrane tangent (:meth:`assemble_system`)
        self.systems = NamedSystems(self.op.constrained, self.flow.direct_solver)
        self.update_geometry()
        self.operator, self.matrix, self.schur_pre = (self.op.operator, self.op.matrix,
                                                      self.op.schur_pre)

    # -- set-up -----------------------------------------------------------------------
    def _center(self, center_m) -> np.ndarray:
        """Given centre, or the area centroid of the INNER region (collective)."""
        if center_m is not None:
            return np.asarray(center_m, float) / self.length_scale
        if not self.has_capsule:
            return np.zeros(2)
        ci = self.integrator
        xq, _, _ = ci.geometry()
        ind = np.repeat(self.inner_cells[:, None].astype(float), ci.nq, axis=1)
        area = ci.integrate(ind)
        return np.array([ci.integrate(ind * xq[..., 0]), ci.integrate(ind * xq[..., 1])]) / area

    def _viscosity(self) -> np.ndarray:
        """Scaled viscosity per cell (zero on inactive cells)."""
        mu = np.where(self.inner_cells, self.viscosity_inner, self.viscosity_outer)
        return mu / self.mu_ref * self.active

    def _velocity_constraints(self) -> None:
        """Constrained velocity DOFs: the boundary of B' and the fixed interface."""
        lay = self.layout
        # no-slip (or given velocity) on the boundary of B' (3.10), the fixed interface
        tags = list(labels.WALLS)
        if not self.include_wall_strip:
            tags.append(labels.BPRIME_BOUNDARY)
        vdofs = [lay.boundary_dofs("v", tags)]
        if self.interface == "fixed" and self.has_capsule:
            vdofs.append(lay.boundary_dofs("v", [labels.INTERFACE]))
        self._velocity_bc = np.unique(np.concatenate(vdofs)).astype(np.int32)
        self._interface_v = np.unique(lay.boundary_dofs("v", [labels.INTERFACE]))

    def add_nodal(self, vec: PETSc.Vec, values: np.ndarray) -> None:
        """Add per-membrane-node vectors (nn, 2) (replicated) to a global vector (collective)."""
        assert self.tangent is not None, "StokesProblem.add_nodal: no membrane nodes"
        self.tangent.add_nodal(vec, values)

    def update_geometry(self) -> None:
        """Recompute the element matrices on the mesh's current geometry and reassemble.

        Collective.  Call after the mesh moved; the flow matrix is refilled (same
        pattern) and the next solve refactorizes.
        """
        t0 = time.perf_counter()
        self.op.update(self._viscosity())
        self.flow.changed()
        self.timings["assembly_s"] += time.perf_counter() - t0

    def assemble_system(self, name: str, tangent: np.ndarray, prefix: str) -> PETSc.Mat:
        """Assemble and factor the flow operator plus a membrane tangent (collective).

        ``tangent``: the membrane tangent on the membrane nodes, (2 nn, 2 nn) (the same
        on every rank; entries off ``membrane_pairs`` are ignored), e.g. ``K / shift`` of
        the time step; the system ``name`` gets a MUMPS LU solver with options prefix
        ``prefix`` (built once, refactored on each call).
        """
        return self.systems.assemble(name, tangent, prefix)

    def refill_system(self, name: str) -> None:
        """Refill system ``name`` on the current geometry, keeping its factorization.

        Collective.  After :meth:`update_geometry` (the mesh moved a little since
        :meth:`assemble_system`): the next solves of ``name`` are GMRES on the refilled
        matrix, preconditioned by the factorization of the geometry it was assembled on
        (:class:`pcaps.solvers.LaggedLU`), so they solve the current geometry's system.
        """
        self.systems.refill(name)

    def flow_solver(self) -> PETSc.KSP:
        """Return the KSP of the flow system, built (and for Krylov presets set up) on first use."""
        return self.flow.ksp(self.op)

    # -- right-hand side ------------------------------------------------------------
    def forcing(self, stress_Pa=None, body_force=None, interface_traction=None,
                curve_load: np.ndarray | None = None) -> PETSc.Vec:
        """Return the right-hand side of the momentum equation before constraints (collective).

        ``stress_Pa`` (nc, nq, 2, 2) the acoustic stress at this problem's quadrature
        points; ``body_force(x_m)`` (N/m^3); ``interface_traction(x_m, n)`` (Pa);
        ``curve_load`` element vectors on the owned interface elements in scaled units
        (the membrane load of (3.6)).
        """
        lay, ci = self.layout, self.integrator
        v = lay.fields["v"]
        act = self.active[:, None, None, None]
        parts = []
        if stress_Pa is not None:
            # -int S^a : grad w, region by region (3.5) with (2.11)
            s_hat = np.asarray(stress_Pa, float) / self.stress_scale * act
            parts.append((v.cell_local, -ci.flux("v", s_hat)))
        if body_force is not None:
            xq, _, _ = ci.geometry()
            b = np.asarray(body_force(xq * self.length_scale), float)
            b = b * self.length_scale / self.stress_scale * self.active[:, None, None]
            parts.append((v.cell_local, ci.source("v", b)))
        if interface_traction is not None:
            cu = self.curve
            xq, _, tangent = cu.geometry()
            f = np.asarray(interface_traction(xq * self.length_scale, outward_normal(tangent)),
                           float) / self.stress_scale
            parts.append((cu.local_dofmap("v"), cu.source("v", f)))
        if curve_load is not None:
            parts.append((self.curve.local_dofmap("v"), curve_load))
        return fa.assemble_vector(lay, parts)

    def boundary_values(self, boundary_velocity=None, interface_velocity=None,
                        pressure_value=None) -> np.ndarray:
        """Local array of the constrained values (scaled; collective only via DOFs)."""
        lay, ci = self.layout, self.integrator
        ell, U = self.length_scale, self.velocity_scale
        full = np.zeros(lay.local_size)
        if boundary_velocity is not None:
            ci.interpolate("v", lambda x: np.asarray(boundary_velocity(x * ell)) / U, full)
        vals = np.zeros(lay.local_size)
        vals[self._velocity_bc] = full[self._velocity_bc]
        if interface_velocity is not None and self.interface == "fixed":
            tmp = ci.interpolate("v", lambda x: np.asarray(interface_velocity(x * ell)) / U)
            vals[self._interface_v] = tmp[self._interface_v]
        pins = self.flow.levels.pins
        if pressure_value is not None and len(pins):
            inside = np.repeat(self.inner_cells[:, None], lay.fields["p"].cell_local.shape[1],
                               axis=1)
            tmp = ci.interpolate("p", lambda x: np.asarray(
                pressure_value(x * ell, inside.astype(float))) / self.stress_scale)
            vals[pins] = tmp[pins]
        return vals

    def constrain(self, forcing: PETSc.Vec, values_local: np.ndarray | None = None
                  ) -> PETSc.Vec:
        """Return ``forcing - A x_bc`` with the constrained rows set to ``x_bc`` (collective).

        ``values_local`` from :meth:`boundary_values` (None: homogeneous constraints,
        which only zero the constrained rows).  Returns a new vector.
        """
        rhs = forcing.duplicate()
        r0 = rhs.getOwnershipRange()[0]
        if values_local is None:
            forcing.copy(rhs)
            rhs.getArray()[self._rows - r0] = 0.0
            return rhs
        lift = self.flow.lift(values_local)
        xbc = self.layout.create_vec()
        xbc.zeroEntries()
        self.layout.local_to_global_insert(lift, xbc)
        self.operator.mult(xbc, rhs)
        rhs.aypx(-1.0, forcing)                 # forcing - A x_bc
        rhs.getArray()[self._rows - r0] = xbc.getArray(readonly=True)[self._rows - r0]
        xbc.destroy()
        return rhs

    def rotation(self, omega_rad_s: float) -> Callable[[np.ndarray], np.ndarray]:
        """Rigid rotation ``Omega e_z x (x - x_c)`` (m/s) about the capsule centre."""
        c = self.center * self.length_scale

        def vel(x: np.ndarray) -> np.ndarray:
            d = x - c
            return omega_rad_s * np.stack([-d[..., 1], d[..., 0]], axis=-1)

        return vel

    # -- solve ------------------------------------------------------------------------
    def system_lu(self, name: str) -> solvers.Factorization | None:
        """Return the factorization of the assembled system ``name`` (None if not assembled)."""
        return self.systems.lu(name)

    def factorizations(self) -> list[solvers.Factorization]:
        """Return the factorizations this problem keeps: the flow's and its systems'."""
        return self.flow.factorizations() + self.systems.factorizations()

    def solve_rhs(self, rhs: PETSc.Vec, system: str | None = None,
                  values_local: np.ndarray | None = None) -> PETSc.Vec:
        """Solve the flow system (or ``system``) for a constrained right-hand side.

        Collective; returns a new global vector.  ``values_local``: the constrained
        values, to which the Krylov presets shift the pressure levels.
        """
        t0 = time.perf_counter()
        x = self.layout.create_vec()
        if system is not None:
            self.systems.solve(system, rhs, x)
        else:
            factor0 = self.flow.factorization_s
            self.flow.solve(self.op, rhs, x, values_local)
            self.timings["factorization_s"] += self.flow.factorization_s - factor0
        self.timings["solve_s"] += time.perf_counter() - t0
        return x

    def solve(self, stress_Pa: np.ndarray | None = None,
              body_force: Callable | None = None,
              interface_traction: Callable | None = None,
              boundary_velocity: Callable | None = None,
              interface_velocity: Callable | None = None,
              pressure_value: Callable | None = None,
              curve_load: np.ndarray | None = None) -> StokesSolution:
        """Solve (3.4)-(3.6) with the given forcing and constraints (collective).

        Parameters
        ----------
        stress_Pa : ndarray (nc, nq, 2, 2) or None
            Acoustic stress ``S^a`` (2.11) at this problem's quadrature points (Pa).
        body_force : callable or None
            ``b(x_m) -> (..., 2)`` (N/m^3), for manufactured solutions.
        interface_traction : callable or None
            ``f(x_m, n) -> (..., 2)`` (Pa): a load on a free interface.
        boundary_velocity : callable or None
            ``v(x_m)`` (m/s) on the boundary of B' (default no-slip (3.10)).
        interface_velocity : callable or None
            Prescribed membrane velocity (m/s), e.g. :meth:`rotation`; default zero.
        pressure_value : callable or None
            ``p(x_m, inside) -> (..., 1)`` (Pa) at the pressure points (default 0).
        curve_load : ndarray or None
            Membrane load element vectors (scaled units), see :meth:`forcing`.
        """
        t0 = time.perf_counter()
        forcing = self.forcing(stress_Pa, body_force, interface_traction, curve_load)
        values = self.boundary_values(boundary_velocity, interface_velocity, pressure_value)
        rhs = self.constrain(forcing, values)
        self.timings["assembly_s"] += time.perf_counter() - t0
        self.flow_solver()                       # built (and set up) before the timed solve
        inner0 = (self.flow.inner_solves, self.flow.inner_iterations)
        t0 = time.perf_counter()
        x = self.solve_rhs(rhs, values_local=values)
        elapsed = time.perf_counter() - t0
        reaction = None
        if self.interface == "fixed":
            # reaction: R(w) = A x - forcing at the interface velocity DOFs
            reaction = forcing.duplicate()
            self.operator.mult(x, reaction)
            reaction.axpy(-1.0, forcing)
        local = self.layout.global_to_local(x)
        res = StokesSolution(local=local, v_max_m_s=self.velocity_max(local),
                             moment_N=0.0, force_N_m=np.zeros(2),
                             iterations=self.flow.iterations, solve_s=elapsed,
                             reaction=reaction,
                             inner_iterations=self.flow.inner_iterations - inner0[1],
                             inner_solves=self.flow.inner_solves - inner0[0])
        if reaction is not None:
            res.moment_N, res.force_N_m = self._moment_and_force(reaction)
        solvers.destroy(forcing, rhs, x)
        return res

    def relative_residual(self, system: str | None, rhs: PETSc.Vec, x: PETSc.Vec) -> float:
        """``|| K x - rhs || / || rhs ||`` of the flow system or of ``system`` (collective)."""
        mat = self.matrix if system is None else self.systems.matrix(system)
        r = rhs.duplicate()
        mat.mult(x, r)
        r.axpy(-1.0, rhs)
        bnorm = rhs.norm()
        out = r.norm() / bnorm if bnorm > 0 else r.norm()
        r.destroy()
        return float(out)

    def dissipation(self, local: np.ndarray) -> float:
        """Viscous dissipation ``int 2 mu eps(v) : eps(v) dA`` over B' (scaled; collective).

        In units of ``S0 U l`` (W per unit length: times ``stress_scale * velocity_scale
        * length_scale``) for a local solution array in the problem's units.
        """
        _, grad = self.integrator.evaluate("v", local, gradient=True)
        eps = 0.5 * (grad + np.swapaxes(grad, -1, -2))
        mu = self._viscosity()[:, None]
        return self.integrator.integrate(2.0 * mu * np.einsum("cqab,cqab->cq", eps, eps))

    def velocity_max(self, local: np.ndarray) -> float:
        """Max ``|<v2>|`` over the velocity nodes of the active cells (m/s, collective)."""
        vals = self.layout.fields["v"].cell_values(local)[self.active]
        m = float(np.max(np.linalg.norm(vals, axis=-1))) if vals.size else 0.0
        return self.comm.tompi4py().allreduce(m, op=MPI.MAX) * self.velocity_scale

    def _moment_and_force(self, reaction: PETSc.Vec) -> tuple[float, np.ndarray]:
        """``M^a`` and ``int Delta f dl`` from the reaction (exact test functions)."""
        if not self.has_capsule or self.interface != "fixed":
            return 0.0, np.zeros(2)
        lay, ci = self.layout, self.integrator
        rloc = lay.global_to_local(reaction)
        dofs = self._interface_v[self._owned[self._interface_v]]
        c = self.center
        tests = [lambda x: np.stack([-(x[..., 1] - c[1]), x[..., 0] - c[0]], axis=-1),
                 lambda x: np.stack([np.ones(x.shape[:-1]), np.zeros(x.shape[:-1])], -1),
                 lambda x: np.stack([np.zeros(x.shape[:-1]), np.ones(x.shape[:-1])], -1)]
        vals = []
        for t in tests:
            w = ci.interpolate("v", t)
            vals.append(-float(np.dot(rloc[dofs], w[dofs])))
        tot = np.zeros(3)
        self.comm.tompi4py().Allreduce(np.array(vals), tot, op=MPI.SUM)
        s = self.stress_scale
        ell = self.length_scale
        return tot[0] * s * ell**2, tot[1:] * s * ell

    def destroy(self) -> None:
        """Free the solvers, matrices and index sets (collective)."""
        self.systems.destroy()
        self.flow.destroy()
        self.op.destroy()
        self.layout.destroy()
