"""Capsule in simple shear: Stokes flow, Hookean membrane, moving mesh, remeshing (issue 5).

Scaled units: ``a0 = 1``, ``mu = 1``, ``k = 1``, so ``Es = 1 / Ca`` and time is in ``1/k``.
The box ``[0, W]^2`` carries the capsule at its centre ``c``; the velocity
``u = (k (y - c_y), 0)`` is imposed on the walls, and the pressure (P2, discontinuous
across C) is pinned at the corner ``(0, 0)`` (3.11).  The inner fluid has the viscosity
``lambda = viscosity_ratio`` (the outer one is 1).

Membrane state (material description)
-------------------------------------
Every interface geometry node (vertices and P3 edge nodes) carries the *material label*
``Theta`` of the membrane point that currently sits there: the angle of that point on the
stress-free reference circle of radius ``a_ref``.  On a curve element,
``J_c = |dx/dxi| / (a_ref |dTheta/dxi|)`` at the quadrature points (``Theta`` is the P3
interpolant of the labels, unwrapped per element) -- the exact stretch of the discrete
Lagrangian membrane, no advection equation for ``J_c``.

Node motion (``interface_motion``, see :meth:`ShearProblem.step`)
-----------------------------------------------------------------
``"lagrangian"`` (default): the interface nodes are material points, ``x' = u(x)``,
labels fixed -- no remap of the membrane state at all (the ALE advection by
``(v - w) . t`` is exact with ``w = v``).  The time step is a linearly implicit,
variable-step BDF2 (:meth:`ShearProblem._step_lagrangian`; ``scheme = "euler"`` for
implicit Euler).  In steady tank-treading the material points circulate around the
membrane and their spacing follows the stretch ``J_c`` (bounded), so the curve mesh stays
well spaced; the bulk mesh is twisted by the rotation, and is remeshed
(:meth:`ShearProblem.remesh`) whenever its quality falls below ``remesh_below``: the new
mesh keeps the membrane elements node by node, so the membrane state carries over exactly.

``"ale"``: Lagrange-remap ALE on the curve (DESIGN.md 1.4).  Each step is the
Lagrangian step above followed by a remap (:meth:`ShearProblem._remap_ale`): the nodes
slide along the new curve to equal arc-length spacing, anchored in the laboratory frame,
and the material fields at the nodes (labels ``Theta``, so ``J_c``; ``h0``; the BDF2
history; the node velocity) are transported with the relative velocity ``(v - w) . t``
by the P3 Galerkin/SUPG transport of :mod:`pcaps.physics.curve_ale` (two-stage Gauss in
pseudo-time).  The remap is a reparametrization: the uniform normal offset that undoes
the O(h^4) area change of re-interpolating the curve is the only geometric correction.
In steady tank-treading the nodes stand still while the material slides through them,
so the bulk mesh is not twisted: at Ca = 0.05, W = 8, k dt = 0.05 to k t = 6 the
Lagrangian run remeshes 7 times, the ALE run never, and D, theta, omega_tt agree to
1e-4.  (A first variant that integrated the ALE equations within the linearly implicit
step -- nodes with ``w = (v . n) n + w_t t`` and the labels transported with the step --
was unstable at k t ~ 2: its membrane load is implicit only along the Lagrangian
displacement, and the transported labels then feed the stiff intra-element ``J_c`` mode
back explicitly.  The Lagrange-remap split keeps the implicit step exactly Lagrangian.)

``"rays"`` (the first slice, kept for comparison): after a Lagrangian move each node is
slid back along the moved curve to the ray from ``c`` through its initial position and
takes the label interpolated (P3) there (a semi-Lagrangian remap of the material state,
linearly implicit Euler).  Measured: with 96 curve elements this remap is unstable -- a
node-to-node oscillation of ``J_c`` grows at k t ~ 0.4 independently of ``dt`` (0.05,
0.025, 0.0125) -- and it cannot tank-tread without remeshing either.

The bulk mesh follows the interface by a stiffened harmonic extension
(:mod:`pcaps.physics.meshmotion`); the quality monitor triggers the remeshing, or, with
``remesh = False``, stops the run with :class:`~pcaps.physics.meshmotion.MeshQualityError`
before a cell degenerates.

Parallel: the bulk (Stokes, mesh motion, remeshing) is distributed over the mesh's
communicator; the membrane state (nodes, labels, ``h0``, history) is small and
*replicated*: the global membrane elements are the owned interface edges of all ranks
gathered in rank order (:meth:`ShearProblem._global_elements`), and every rank updates
the membrane identically from gathered data, so the membrane steps (and the PETSc TS on
``COMM_SELF`` of :mod:`pcaps.timestepper`) take the same decisions on every rank.
Load vectors are assembled over owned edges only.  2 ranks reproduce the serial run to
1e-10 (Lagrangian), 3e-8 (ALE, whose node anchor depends on the edge order)
(``tests/test_shear_parallel.py``).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mpi4py.MPI import MAX as _MPI_MAX
from petsc4py import PETSc

from pcaps import observables
from pcaps.fem import assemble as fa
from pcaps.fem.element import LagrangeLine
from pcaps.fem.space import FieldSpec, Layout
from pcaps.mesh import labels
from pcaps.mesh.curve import EllipseCurve
from pcaps.mesh.plex import Mesh
from pcaps.physics import membrane as mb
from pcaps.physics.curve_ale import (
    CurveTransport,
    enclosed_area,
    equidistribute,
    node_arclength,
    slide,
)
from pcaps.physics.meshmotion import MeshMotion, MeshQualityError


@dataclass
class ShearSetup:
    """Scaled parameters of the shear problem (a0 = mu = k = 1 unless set)."""

    capillary: float = 0.05          #: Ca = mu k a0 / Es
    box: float = 8.0                 #: W / a0
    shear_rate: float = 1.0          #: k (0: fluid at rest)
    radius: float = 1.0              #: a0, the initial (mesh) radius (equal-area)
    reference_radius: float | None = None   #: stress-free radius (default a0)
    aspect_ratio: float = 1.0        #: alpha0 = a2 / a1 of an elliptical rest shape
    orientation: float = 0.0         #: theta0, angle of its major axis from +x (rad)
    law: str = "hooke"
    viscosity_ratio: float = 1.0     #: lambda = mu_in / mu_out (mu_out = 1)
    bending_modulus: float = 0.0     #: Eb / (mu k a0^3); h0 = the initial curvature
    interface_cells: int = 48        #: curve elements around the capsule
    layer: float = 0.3               #: thickness resolved at the interface size
    bulk_size: float = 1.0
    growth: float = 1.4
    min_scaled_jacobian: float = 0.1   #: the quality monitor stops below this
    remesh_below: float = 0.3          #: remesh when the mesh quality falls below this
    remesh: bool = True                #: False: stop with MeshQualityError instead
    interface_motion: str = "lagrangian"   #: "lagrangian" (material nodes), "ale", "rays"
    scheme: str = "bdf2"               #: "bdf2" or "euler" (Lagrangian and ALE motion)

    @property
    def shear_modulus(self) -> float:
        """``Es = mu k a0 / Ca`` with ``mu = k = 1`` (``k = 1`` also at rest)."""
        return self.radius / self.capillary


def shear_mesh(setup: ShearSetup, comm=None, interface=None, curve=None) -> Mesh:
    """Mesh of the box with the capsule at its centre, P3 geometry (collective).

    By default the capsule is the circle of radius ``setup.radius``; ``interface`` (a
    :class:`~pcaps.mesh.generate.PolygonSpec`) and ``curve`` (its
    :class:`~pcaps.mesh.curve.NodalCurve`) mesh around a deformed membrane instead.
    """
    from pcaps.mesh.generate import EllipseSpec, MeshSpec, generate_msh

    comm = PETSc.COMM_SELF if comm is None else comm
    mcomm = comm.tompi4py()
    w, a = setup.box, setup.radius
    h = 2 * np.pi * a / setup.interface_cells
    center = (0.5 * w, 0.5 * w)
    if interface is None:
        a1, a2 = a / np.sqrt(setup.aspect_ratio), a * np.sqrt(setup.aspect_ratio)
        interface = EllipseSpec(center=center, a1=a1, a2=a2, theta=setup.orientation)
        curve = EllipseCurve(center, a1, a2, setup.orientation)
    spec = MeshSpec(Lx=w, Ly=w, interface=interface,
                    wall_layer=0.0, interface_size=h, interface_layer=setup.layer,
                    interface_layer_cells=max(1, int(round(setup.layer / h))),
                    wall_layer_thickness=setup.bulk_size, wall_layer_cells=1,
                    wall_grading="isotropic", growth=setup.growth,
                    bulk_size=setup.bulk_size)
    folder = tempfile.mkdtemp(prefix="pcaps-shear-") if mcomm.rank == 0 else None
    folder = mcomm.bcast(folder, root=0)
    path = Path(folder) / "shear.msh"
    generate_msh(spec, path, order=1, comm=mcomm)
    mesh = Mesh.from_file(path, comm=comm, order=3, curve=curve)
    mcomm.Barrier()
    if mcomm.rank == 0:
        path.unlink()
        Path(folder).rmdir()
    return mesh


def membrane_mesh(setup: ShearSetup, center, elements: np.ndarray, comm=None) -> Mesh:
    """Mesh of the box around a membrane given by its curve elements (collective)."""
    from pcaps.mesh.curve import NodalCurve
    from pcaps.mesh.generate import PolygonSpec

    poly = PolygonSpec(center=tuple(center), points=elements[:, 0])
    return shear_mesh(setup, comm, interface=poly, curve=NodalCurve(elements))


class ShearProblem:
    """State and one time step of the capsule in shear (collective on the mesh's comm).

    Parameters
    ----------
    setup : ShearSetup
    mesh : Mesh, optional
        A mesh from :func:`shear_mesh` (built when omitted, on ``comm``).
    comm : petsc4py.PETSc.Comm, optional
        Communicator of the mesh built when ``mesh`` is omitted (default
        ``PETSc.COMM_SELF``); remeshing keeps the mesh's communicator.
    """

    def __init__(self, setup: ShearSetup, mesh: Mesh | None = None, comm=None):
        self.setup = setup
        self.center = np.array([0.5 * setup.box, 0.5 * setup.box])
        self.es = setup.shear_modulus
        self.a_ref = setup.reference_radius or setup.radius
        self.time = 0.0
        self.steps = 0
        self.remeshes = 0
        self.last = {}
        self._previous, self._previous_dt = None, None     # x^{n-1} for BDF2
        self._attach(mesh or shear_mesh(setup, comm))
        rel = self.interface_nodes() - self.center
        self.labels = np.arctan2(rel[:, 1], rel[:, 0])      # material angle Theta
        if setup.aspect_ratio != 1.0:
            self._stress_free_ellipse_labels()
        #: reference curvature h0 per node (the initial curvature; material, (3.9))
        self.h0 = self._node_average(self.bending.curvature_nodes()) \
            if self.bending is not None else None
        #: material index of each interface node (a permutation; remeshing renumbers
        #: the nodes, the material index stays): the node order of PETSc TS states
        self.material = np.arange(len(self.labels))

    def _stress_free_ellipse_labels(self) -> None:
        """Labels of a stress-free elliptical rest shape (``J_c = 1``).

        The reference circle has the ellipse's perimeter (``a_ref = P / 2 pi`` unless
        ``reference_radius`` is set) and ``Theta`` is the arc length from the end of the
        major axis over ``a_ref``.  A line membrane without bending only remembers
        lengths, so this rest shape is a circle of the same perimeter (a deflated
        capsule); with ``Eb > 0`` the ellipse's curvature ``h0`` gives it shape memory.
        """
        setup = self.setup
        a1 = setup.radius / np.sqrt(setup.aspect_ratio)
        a2 = setup.radius * np.sqrt(setup.aspect_ratio)
        curve = EllipseCurve(tuple(self.center), a1, a2, setup.orientation)
        if setup.reference_radius is None:
            self.a_ref = curve.perimeter / (2 * np.pi)
        self.labels = curve.arc_length(curve.parameter(self.interface_nodes())) / self.a_ref

    def _attach(self, mesh: Mesh) -> None:
        """Build everything that depends on the mesh (layout, integrators, topology)."""
        setup = self.setup
        self.mesh = mesh
        if mesh.order != 3:
            raise ValueError("ShearProblem needs a P3 geometry")
        self.motion = MeshMotion(mesh, setup.min_scaled_jacobian)
        self.layout = lay = Layout(mesh, [FieldSpec("u", 3, 2),
                                          FieldSpec("p", 2, 1, discontinuous=True)])
        u, p = lay.fields["u"], lay.fields["p"]
        self.ci = fa.CellIntegrator(lay, 8)
        #: viscosity per cell: 1 outside, lambda inside the capsule
        self.viscosity = fa.region_coefficient(
            mesh, {labels.INNER: setup.viscosity_ratio}, default=1.0)
        self.cu = fa.CurveIntegrator(lay, 10)
        self.gi = fa.CellIntegrator(mesh.geometry_layout, 8)
        self.bending = (mb.BendingLoad(mesh, self.cu) if setup.bending_modulus > 0
                        else None)
        udof = self.cu.dofmap("u")
        self._coo = fa.CooMatrix(lay, [(u.cell_global, u.cell_global),
                                       (u.cell_global, p.cell_global),
                                       (p.cell_global, u.cell_global),
                                       (p.cell_global, p.cell_global), (udof, udof)])
        k, yc = setup.shear_rate, self.center[1]
        self._bc = self.ci.interpolate(
            "u", lambda x: np.stack([k * (x[..., 1] - yc), 0.0 * x[..., 0]], axis=-1))
        self._fixed = np.concatenate([lay.boundary_dofs("u", (1, 2, 3, 4)),
                                      fa.nearest_dof(self.ci, "p", (0.0, 0.0))])
        self._ksp = None
        # -- membrane bookkeeping, replicated on every rank: the global membrane elements
        # are the owned interface edges of all ranks (in rank order), their nodes unique
        # by (bitwise equal) coordinates; local edges (ghosts included) map to them
        self._comm = mesh.comm.tompi4py()
        self._owned = mesh.interface_edge_owned
        local_pos = mesh.geometry.edge_values(mesh.coordinates_local)    # (ne_loc, 4, 2)
        elements = self._global_elements(local_pos)
        unique, inverse = np.unique(elements.reshape(-1, 2), axis=0, return_inverse=True)
        self._edge_nodes = inverse.reshape(-1, 4)               # (ne, 4) global nodes
        ne, nn = len(self._edge_nodes), len(unique)
        self._nn = nn
        index = {tuple(x): i for i, x in enumerate(unique)}
        #: global node of each slot of the local interface edges (ghosts included)
        self._loc_nodes = np.array([[index[tuple(x)] for x in edge] for edge in local_pos],
                                   dtype=int).reshape(-1, 4)
        self._own_nodes = self._loc_nodes[self._owned]
        first = np.full(nn, -1)
        first_slot = np.zeros(nn, int)
        for e in range(ne - 1, -1, -1):
            for s in range(4):
                first[self._edge_nodes[e, s]] = e
                first_slot[self._edge_nodes[e, s]] = s
        self._home_edge, self._home_xi = first, LagrangeLine(3).nodes[first_slot]
        start, end = self._edge_nodes[:, 0], self._edge_nodes[:, 1]
        by_start = {int(n): e for e, n in enumerate(start)}
        by_end = {int(n): e for e, n in enumerate(end)}
        self._next = np.array([by_start[int(n)] for n in end])
        self._prev = np.array([by_end[int(n)] for n in start])
        rel = self.interface_nodes() - self.center
        self._ray = rel / np.linalg.norm(rel, axis=1)[:, None]
        # traversal: the elements in order around the curve, each node's position 0..N-1
        order = [0]
        for _ in range(ne - 1):
            order.append(int(self._next[order[-1]]))
        self._order = np.array(order)
        self._traversal = np.zeros(nn)
        for k, e in enumerate(self._order):
            self._traversal[self._edge_nodes[e, [0, 2, 3]]] = 3 * k + np.arange(3)
        self.transport = CurveTransport(self._edge_nodes)

    def remesh(self) -> dict:
        """Mesh the box anew around the current membrane; keep the membrane state.

        The new mesh has the same interface elements (vertices kept by
        :class:`~pcaps.mesh.generate.PolygonSpec`, curved nodes reproduced by
        :class:`~pcaps.mesh.curve.NodalCurve`), so the material labels carry over node
        by node, exactly; the bulk unknowns are quasi-static (Stokes) and need no transfer.
        Returns the quality of the new mesh.
        """
        old_nodes = self.interface_nodes()
        per_node = {"labels": self.labels, "_previous": self._previous,
                    "h0": getattr(self, "h0", None),
                    "node_velocity": getattr(self, "node_velocity", None),
                    "material": getattr(self, "material", None)}
        self._attach(membrane_mesh(self.setup, self.center, self.membrane_elements(),
                                   self.mesh.comm))
        match = self._match_nodes(old_nodes)
        for name, values in per_node.items():
            if values is not None:
                setattr(self, name, values[match])
        self._remesh_map = match
        self.remeshes += 1
        return self.motion.last_quality

    def _global_elements(self, per_local_edge: np.ndarray) -> np.ndarray:
        """Values per global membrane element from values per local edge (collective).

        ``per_local_edge`` (ne_local, 4, ...) in the order of the geometry layout's
        interface edges; the owned edges of all ranks are gathered in rank order.
        """
        own = np.asarray(per_local_edge)[self._owned]
        if self._comm.size == 1:
            return own
        return np.concatenate(self._comm.allgather(own))

    def _nodes_of(self, per_element: np.ndarray) -> np.ndarray:
        """Per-node values (nn, ...) from values at the slots of the global elements."""
        out = np.zeros((self._nn,) + per_element.shape[2:])
        out[self._edge_nodes.ravel()] = per_element.reshape((-1,) + per_element.shape[2:])
        return out

    def node_values(self, local: np.ndarray, field: str = "u") -> np.ndarray:
        """Values of a P3 bulk field at the membrane nodes (nn, ncomp) (collective)."""
        return self._nodes_of(self._global_elements(
            self.layout.fields[field].edge_values(local)))

    def _allmax(self, values: np.ndarray) -> float:
        """Maximum over all ranks (0 where empty) (collective)."""
        return self._comm.allreduce(float(np.max(values, initial=0.0)), op=_MPI_MAX)

    def _node_average(self, per_owned_edge: np.ndarray) -> np.ndarray:
        """Average per-owned-edge nodal values (ne_own, 4) into per-node values (collective).

        Nodes shared by two elements get the mean of their two values.
        """
        per_element = np.asarray(per_owned_edge)
        if self._comm.size > 1:
            per_element = np.concatenate(self._comm.allgather(per_element))
        total = np.zeros(self._nn)
        count = np.zeros(self._nn)
        np.add.at(total, self._edge_nodes.ravel(), per_element.ravel())
        np.add.at(count, self._edge_nodes.ravel(), 1.0)
        return total / count

    def membrane_force(self, field: str = "u") -> tuple[np.ndarray, np.ndarray]:
        """Element load vectors of (3.6) on the current curve and the tension tangent.

        Returns the load (tension (2.14) and, with ``Eb > 0``, the bending moment
        (2.13)/(2.16)) and the tangent tensor of the tension at the curve points.
        """
        cu = self.cu
        jc = self.stretch()
        _, _, tangent = cu.geometry()
        tau = mb.tension(self.setup.law, jc, self.es)
        mtens = mb.tension_tangent_tensor(self.setup.law, jc, self.es, tangent)
        load = mb.membrane_load(cu, field, tau)
        if self.bending is not None:
            load = load + self.bending.load(field, self.h0[self._own_nodes],
                                            self.setup.bending_modulus)
        self.last = {"max_abs_J_minus_1": self._allmax(np.abs(jc - 1))}
        return load, mtens

    def _match_nodes(self, old_nodes: np.ndarray, one_to_one: bool = True) -> np.ndarray:
        """Index of the old node at each current interface node (they must coincide).

        With ``one_to_one = False`` the old points may repeat (element nodes, shared
        vertices listed twice): any copy of a node is taken.
        """
        new_nodes = self.interface_nodes()
        dist = np.linalg.norm(new_nodes[:, None] - old_nodes[None], axis=2)
        match = np.argmin(dist, axis=1)
        gap = float(dist[np.arange(len(match)), match].max())
        bijective = len(np.unique(match)) == len(match) == len(old_nodes)
        if (one_to_one and not bijective) or gap > 1e-9 * self.setup.radius:
            raise RuntimeError(f"the new mesh changed the membrane nodes (gap {gap:.3g})")
        return match

    def membrane_elements(self, values: np.ndarray | None = None) -> np.ndarray:
        """Per-node ``values`` (default: positions) per curve element, counter-clockwise.

        Returns shape (ne, 4, ...) with consecutive elements in order around the
        membrane, node order start, end, interior (as :class:`NodalCurve` expects).
        """
        values = self.interface_nodes() if values is None else values
        return values[self._edge_nodes[self._order]]

    # -- checkpoints --------------------------------------------------------------------
    def state(self) -> dict:
        """Return the time-dependent state as arrays per membrane element (collective)."""
        out = {"elements": self.membrane_elements(),
               "labels": self.membrane_elements(self.labels),
               "time": self.time, "steps": self.steps, "remeshes": self.remeshes}
        if self.h0 is not None:
            out["h0"] = self.membrane_elements(self.h0)
        if self._previous is not None:
            out["previous"] = self.membrane_elements(self._previous)
            out["previous_dt"] = self._previous_dt
        return out

    @classmethod
    def restore(cls, setup: ShearSetup, state: dict, comm=None) -> ShearProblem:
        """Rebuild a problem from :meth:`state` (a new mesh around the saved membrane).

        Collective on ``comm`` (default ``PETSc.COMM_SELF``).
        """
        center = np.array([0.5 * setup.box, 0.5 * setup.box])
        elements = np.asarray(state["elements"], float)
        pb = cls(setup, membrane_mesh(setup, center, elements, comm))
        match = pb._match_nodes(elements.reshape(-1, 2), one_to_one=False)
        pb.labels = np.asarray(state["labels"], float).reshape(-1)[match]
        if "h0" in state:
            pb.h0 = np.asarray(state["h0"], float).reshape(-1)[match]
        if "previous" in state:
            pb._previous = np.asarray(state["previous"], float).reshape(-1, 2)[match]
            pb._previous_dt = float(state["previous_dt"])
        pb.time, pb.steps = float(state["time"]), int(state["steps"])
        pb.remeshes = int(state["remeshes"])
        return pb

    # -- interface data -----------------------------------------------------------------
    def interface_nodes(self) -> np.ndarray:
        """Return the current positions of the unique interface geometry nodes (nn, 2)."""
        g = self.mesh.geometry
        return self._nodes_of(self._global_elements(
            g.edge_values(self.mesh.coordinates_local)))

    def _edge_labels(self, labels: np.ndarray, nodes: np.ndarray | None = None
                     ) -> np.ndarray:
        """Labels per element (ne, 4), unwrapped relative to the start node.

        ``nodes``: the elements' nodes (default the global membrane elements).
        """
        lab = labels[self._edge_nodes if nodes is None else nodes]
        return lab[:, :1] + np.mod(lab - lab[:, :1] + np.pi, 2 * np.pi) - np.pi

    def stretch(self) -> np.ndarray:
        """``J_c`` at the curve quadrature points of the current geometry (ne, nq)."""
        cu = self.cu
        dx = np.einsum("qn,end->eqd", cu.dphig, cu.coords)
        dtheta = np.einsum("qn,en->eq", cu.dphig,
                           self._edge_labels(self.labels, self._own_nodes))
        return np.linalg.norm(dx, axis=2) / (self.a_ref * np.abs(dtheta))

    # -- Stokes with the membrane ---------------------------------------------------------
    def solve_flow(self, dt: float, offset: np.ndarray | None = None) -> np.ndarray:
        """Stokes solve on the current geometry with the linearly implicit membrane load.

        ``(2 mu eps(u), eps(v)) - (p, div v) + dt int_C d_l v . M d_l u dl
        = -int_C tau t . d_l v dl - int_C d_l v . M d_l offset dl`` with ``M`` from
        :func:`~pcaps.physics.membrane.tension_tangent_tensor`: the membrane load at the
        end of the step, linearized about the current geometry, when the membrane nodes
        move to ``current + offset + dt u`` (``offset`` per unique interface node, (nn, 2);
        none: zero).  Returns the local array.
        """
        lay, ci, cu = self.layout, self.ci, self.cu
        load, mtens = self.membrane_force()
        mat = self._coo.assemble([ci.matrix(fa.SYMGRAD, "u", "u", self.viscosity),
                                  ci.matrix(fa.GRAD, "u", "p"), ci.matrix(fa.DIV, "p", "u"),
                                  ci.matrix(fa.MASS, "p", "p", 0.0),
                                  mb.curve_tensor_stiffness(cu, "u", dt * mtens)])
        if offset is not None:
            kmat = mb.curve_tensor_stiffness(cu, "u", mtens)
            n = kmat.shape[1]
            d_e = offset[self._own_nodes].reshape(len(self._own_nodes), -1)
            load = load - np.einsum("eab,eb->ea", kmat.reshape(-1, int(np.sqrt(n)),
                                                               int(np.sqrt(n))), d_e)
        rhs = fa.assemble_vector(lay, [(cu.local_dofmap("u"), load)])
        fa.apply_dirichlet(lay, mat, rhs, self._fixed, self._bc)
        if self._ksp is None:
            self._ksp = fa.direct_solver(mat, "membrane_stokes_", self.mesh.comm)
        else:
            self._ksp.setOperators(mat)
        x = lay.create_vec()
        fa.solve(self._ksp, rhs, x)
        return lay.global_to_local(x)

    # -- node motion --------------------------------------------------------------------
    def _slide_back(self, moved: np.ndarray, labels: np.ndarray):
        """Slide the nodes along the moved curve back to their rays; remap the labels."""
        line = LagrangeLine(3)
        pos_e = moved[self._edge_nodes]                   # (ne, 4, 2)
        lab_e = self._edge_labels(labels)
        e = self._home_edge.copy()
        xi = self._home_xi.copy()
        ray = self._ray
        for _ in range(30):
            phi = line.tabulate(xi)                       # (nn, 4)
            dphi = line.tabulate_derivatives(xi)
            y = np.einsum("na,nad->nd", phi, pos_e[e]) - self.center
            dy = np.einsum("na,nad->nd", dphi, pos_e[e])
            f = y[:, 0] * ray[:, 1] - y[:, 1] * ray[:, 0]
            df = dy[:, 0] * ray[:, 1] - dy[:, 1] * ray[:, 0]
            if np.abs(f).max() < 1e-13 * self.setup.radius:
                break
            step = f / df
            xi = xi - step
            hi, lo = xi > 1.0, xi < 0.0
            e = np.where(hi, self._next[e], np.where(lo, self._prev[e], e))
            xi = np.where(hi, xi - 1.0, np.where(lo, xi + 1.0, xi))
        else:
            raise RuntimeError("membrane node sliding did not converge")
        phi = line.tabulate(xi)
        new_pos = np.einsum("na,nad->nd", phi, pos_e[e])
        if np.any(np.einsum("nd,nd->n", new_pos - self.center, ray) <= 0):
            raise RuntimeError("membrane node left its ray (capsule not star-shaped?)")
        new_lab = np.einsum("na,na->n", phi, lab_e[e])
        return new_pos, new_lab

    def _node_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Return unit tangents and outward normals at the interface nodes, (nn, 2) each.

        At the vertices the tangents of the two elements are averaged.
        """
        line = LagrangeLine(3)
        pos_e = self.interface_nodes()[self._edge_nodes]
        dx = np.einsum("ma,ead->emd", line.tabulate_derivatives(line.nodes), pos_e)
        dx /= np.linalg.norm(dx, axis=2)[..., None]
        tan = np.zeros((self._nn, 2))
        np.add.at(tan, self._edge_nodes.ravel(), dx.reshape(-1, 2))
        tan /= np.linalg.norm(tan, axis=1)[:, None]
        return tan, mb.outward_normal(tan)

    def step(self, dt: float) -> dict:
        """Advance by ``dt``; returns step information.

        ``interface_motion = "lagrangian"``: :meth:`_step_lagrangian` (BDF2 or implicit
        Euler per ``setup.scheme``); ``"rays"``: the linearly implicit Euler step with
        the nodes slid back to their rays (module docstring).
        """
        self.steps += 1
        if self.setup.interface_motion in ("lagrangian", "ale"):
            return self._step_lagrangian(dt)
        loc = self.solve_flow(dt)
        vel = self.node_values(loc)
        x_now = self.interface_nodes()
        moved = x_now + dt * vel
        _, new_lab = self._slide_back(moved, self.labels)
        # positions: along the ray with the normal fluid velocity (u . n) / (n . ray)
        _, normal = self._node_frame()
        un = np.einsum("nd,nd->n", vel, normal)
        # in polar form about c the enclosed area is int r^2/2 dphi: update r^2/2 with
        # the rate r v_r = r (u . n) / (n . ray), so that the area changes only through
        # int u . n dl (zero, the inner pressure contains the constants) at first order
        rel = x_now - self.center
        r = np.linalg.norm(rel, axis=1)
        vr = un / np.einsum("nd,nd->n", normal, self._ray)
        r2 = r**2 + 2.0 * dt * r * vr
        if np.any(r2 <= 0):
            raise RuntimeError("membrane node crossed the capsule centre")
        new_pos = self.center + np.sqrt(r2)[:, None] * self._ray
        return self._finish_step(dt, loc, vel, new_pos, {"labels": new_lab})

    def _step_lagrangian(self, dt: float) -> dict:
        """One linearly implicit BDF2 (or Euler) step of the Lagrangian membrane nodes.

        The nodes are material points (labels fixed) and obey ``x' = u(x)``.  Variable-step
        BDF2 with step ratio ``w = dt_n / dt_{n-1}``:
        ``x^{n+1} = x* + beta dt u^{n+1}``, ``x* = ((1+w)^2 x^n - w^2 x^{n-1}) / (1+2w)``,
        ``beta = (1+w) / (1+2w)`` (``(4 x^n - x^{n-1}) / 3`` and ``2/3`` for equal steps),
        with the flow solved on the extrapolated geometry ``x_p = x^n + w (x^n - x^{n-1})``
        (second-order close to ``x^{n+1}``) and the membrane load linearized about
        ``x_p`` (:meth:`solve_flow` with ``offset = x* - x_p``): one linear Stokes solve
        per step, second order, implicit in the stiff membrane tension.  The first call
        starts with implicit Euler on ``dt/16`` and doubles the step (``dt/16, dt/16,
        dt/8, dt/4, dt/2``, together ``dt``) so that the first-order start costs only
        ``O((dt/16)^2)``; ``scheme = "euler"`` is implicit Euler throughout.
        """
        if self.setup.scheme == "bdf2" and self._previous is None:
            steps = [dt / 16, dt / 16, dt / 8, dt / 4, dt / 2]
        else:
            steps = [dt]
        info = {}
        for h in steps:
            info = self._substep(h)
            if self.setup.interface_motion == "ale":
                self._remap_ale()
        return info

    def _substep(self, dt: float) -> dict:
        x_now = self.interface_nodes()
        prev = self._previous if self.setup.scheme == "bdf2" else None
        if prev is None:
            x_pred, x_star, beta = x_now, x_now, 1.0
        else:
            w = dt / self._previous_dt
            x_pred = x_now + w * (x_now - prev)
            x_star = ((1 + w) ** 2 * x_now - w**2 * prev) / (1 + 2 * w)
            beta = (1 + w) / (1 + 2 * w)
            self.motion.move(x_pred[self._loc_nodes], check=False)
        loc = self.solve_flow(beta * dt, offset=x_star - x_pred)
        vel = self.node_values(loc)
        new_pos = x_star + beta * dt * vel
        if prev is not None:
            self.motion.move(x_now[self._loc_nodes], check=False)
        self._previous, self._previous_dt = x_now, dt
        return self._finish_step(dt, loc, vel, new_pos, {"labels": self.labels})

    def _remap_ale(self) -> None:
        """Remap of the Lagrange-remap ALE step: nodes back to equal arc length.

        After a Lagrangian step (:meth:`_substep`) the nodes are slid along the curve to
        equal arc-length spacing, anchored in the laboratory frame
        (:func:`~pcaps.physics.curve_ale.equidistribute`), and the material fields at
        the nodes -- the labels ``Theta`` (as ``Theta - alpha``, ``alpha`` the lift of
        :mod:`~pcaps.physics.curve_ale`), ``h0``, the BDF2 history (where the material
        point was at the previous step) and the node velocity -- are transported with the
        relative displacement by :meth:`~pcaps.physics.curve_ale.CurveTransport.remap`.
        """
        edges, nn = self._edge_nodes, len(self._traversal)
        x = self.interface_nodes()
        tangent, normal = self._node_frame()
        moved_t = np.einsum("nd,nd->n", x - self._previous, tangent)
        s, length = node_arclength(x[edges], self._order, edges, nn)
        shift = equidistribute(s, length, self._traversal, moved_t)
        new_pos = slide(x[edges], self._order, s + shift)
        # the slide is a reparametrization; re-interpolating the curve through the slid
        # nodes changes it by O(h^4) -- undo its (systematic) area change by a uniform
        # normal offset, so that the remap leaves the enclosed area as it was
        area = enclosed_area(x[edges])
        for _ in range(2):
            gap = area - enclosed_area(new_pos[edges])
            perimeter = node_arclength(new_pos[edges], self._order, edges, nn)[1]
            new_pos = new_pos + (gap / perimeter) * normal
        alpha = 2 * np.pi * self._traversal / nn
        psi = _wrap(self.labels - alpha)
        at = np.argsort(self._traversal)
        psi[at] = np.unwrap(psi[at])
        fields = {"labels": psi[:, None], "_previous": self._previous,
                  "node_velocity": self.node_velocity}
        if self.h0 is not None:
            fields["h0"] = self.h0[:, None]
        names = list(fields)
        values = np.concatenate([fields[k] for k in names], axis=1)
        slope = np.zeros((len(edges), values.shape[1]))
        slope[:, 0] = 2 * np.pi / len(edges)
        curve = x[edges]
        new = self.transport.remap(
            values, lambda f: slide(curve, self._order, s + f * shift), shift, slope=slope)
        col = 0
        for name in names:
            width = fields[name].shape[1]
            part = new[:, col:col + width]
            col += width
            setattr(self, name, part[:, 0] if width == 1 else part)
        self.labels = _wrap(self.labels + alpha)
        try:
            self.motion.move(new_pos[self._loc_nodes])
        except MeshQualityError:
            if not self.setup.remesh:
                raise
            self.remesh()
            self.motion.move(new_pos[self._remesh_map][self._loc_nodes])

    def _finish_step(self, dt, loc, vel, new_pos, new_state: dict) -> dict:
        """Move the mesh to the new membrane nodes (remeshing if needed), advance time.

        ``new_state``: per-node membrane fields at the end of the step (``labels``,
        optionally ``h0``), set once the mesh is final.
        """
        remeshed = 0
        self.node_velocity = vel
        try:
            quality = self.motion.move(new_pos[self._loc_nodes])
        except MeshQualityError:
            if not self.setup.remesh:
                raise
            # the step would degrade the old mesh too far: remesh at the start of the
            # step and move the new mesh (the node numbering changes with the mesh)
            self.remesh()
            remeshed += 1
            new_pos = new_pos[self._remesh_map]
            new_state = {k: v[self._remesh_map] for k, v in new_state.items()}
            quality = self.motion.move(new_pos[self._loc_nodes])
        for name, values in new_state.items():
            setattr(self, name, values)
        if self.setup.remesh and quality["min_scaled_jacobian"] < self.setup.remesh_below:
            quality = self.remesh()
            remeshed += 1
        self.time += dt
        self.velocity_local = None if remeshed else loc      # (old layout after a remesh)
        return {"max_velocity": float(np.abs(vel).max()), **quality, **self.last,
                "remeshed": remeshed}

    # -- observables --------------------------------------------------------------------
    def observables(self) -> dict:
        """D, theta, area, perimeter, elastic energy, max |J_c - 1| (current state)."""
        cg = fa.CurveIntegrator(self.mesh.geometry_layout, 10)
        out = observables.shape(self.mesh, self.gi)
        jc = self.stretch()
        out["perimeter"] = observables.perimeter(cg)
        out["energy_elastic"] = observables.elastic_energy(cg, jc, self.es, self.setup.law)
        out["energy_bending"] = (self.bending.energy(self.h0[self._own_nodes],
                                                     self.setup.bending_modulus)
                                 if self.bending is not None else 0.0)
        out["max_abs_J_minus_1"] = self._allmax(np.abs(jc - 1))
        out["omega_tt"] = self.tank_treading_rate(np.asarray(out["centroid"]))
        out["t"] = self.time
        return out

    def tank_treading_rate(self, centroid: np.ndarray) -> float:
        """Mean angular velocity of the membrane material about ``centroid`` (markers).

        As in :mod:`pcaps.reference.bim`, ``omega_tt`` is the average of
        ``(r x v) / |r|^2`` over the material points.  With Lagrangian nodes the
        interface nodes are the markers (equally spaced in ``Theta``) and this is their
        node average; with ALE nodes it is ``(1 / 2 pi) int (r x v) / |r|^2 dTheta``
        along the curve (the same measure).  NaN before the first step.
        """
        vel = getattr(self, "node_velocity", None)
        if vel is None:
            return float("nan")
        r = self.interface_nodes() - centroid
        rate = (r[:, 0] * vel[:, 1] - r[:, 1] * vel[:, 0]) / np.einsum("nd,nd->n", r, r)
        if self.setup.interface_motion != "ale":
            return float(np.mean(rate))
        tr = self.transport
        dtheta = np.einsum("qa,ea->eq", tr.dphi, self._edge_labels(self.labels))
        rate_q = np.einsum("qa,ea->eq", tr.phi, rate[self._edge_nodes])
        return float(np.einsum("q,eq,eq->", tr.weights, rate_q, dtheta) / (2 * np.pi))

def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to ``[-pi, pi)``."""
    return np.mod(np.asarray(angle) + np.pi, 2 * np.pi) - np.pi
