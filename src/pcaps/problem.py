"""CapsuleProblem: the components of a scene's physics, composed into one problem.

One object for every scene.  Each physics of ``scene.physics`` (in any order) is a
component (:mod:`pcaps.components`) that declares what it needs and provides and builds
its part of the problem; the problem checks the set, attaches the parts to the mesh and
asks each for its observables, columns, fields and checkpoint entries.  The sets of the
built-in components:

============================================  =========================================
physics                                       what :class:`CapsuleProblem` solves
============================================  =========================================
``acoustics``                                 the first-order field (3.1)-(3.3), once
``acoustics, streaming``                      + the streaming around the capsule held in
                                              place (a fixed membrane or a rigid
                                              particle), once (quasi-static)
``membrane, mesh_motion``                     the capsule in a Stokes flow (an imposed
                                              shear on the walls), time dependent
``acoustics, streaming, membrane,             the capsule moved and deformed by the
mesh_motion``                                 sound: the acoustic load of
                                              :class:`pcaps.physics.coupling.AcousticLoad`
                                              on the membrane's flow, time dependent
============================================  =========================================

Scaled units: :class:`pcaps.materials.Scales` (length ``a0``, time ``mu a0 / Es``,
stress ``Es / a0``); the acoustic field has its own (:mod:`pcaps.physics.acoustics`).

The time-dependent problem (membrane)
-------------------------------------
The state is the position ``X`` of every membrane node (vertices and P3 edge nodes of
the interface, numbered once by :class:`~pcaps.physics.membrane_state.MembraneState`).
Lagrangian nodes are material points and obey ``X' = V(X)``, ``V`` the interface
velocity of the Stokes flow loaded by the membrane force ``L(X)`` of (3.6):
``V(X) = B A^{-1} (L(X) + lift)``, ``A`` the Stokes operator (3.5)-(3.6), ``B`` the
trace of the velocity at the membrane nodes.  The time stepper
(:class:`pcaps.timestepper.Stepper`) drives it through these callbacks
(:class:`pcaps.stepping.SteppedProblem`), which the problem's
:class:`~pcaps.membrane_step.MembraneStep` implements:

* :meth:`CapsuleProblem.freeze` -- move the mesh to the geometry of a step (the
  stepper's extrapolation through the last k points to the end of the step), assemble
  ``A`` there and factor ``M = A + B^T K0 B / shift`` with the membrane tangent ``K0 = -dL/dX`` on
  the membrane nodes at the stepper's initial guess (reused while the steps converge
  fast, :data:`~pcaps.membrane_step.TANGENT_REUSE_EVALUATIONS`)
  (:meth:`pcaps.physics.membrane.MembraneModel.nodal_tangent`: the tension part exact,
  the bending part a coloured finite-difference Jacobian in a band of
  :data:`~pcaps.membrane_step.TANGENT_BAND` nodes) -- the one factorization of a step;
* :meth:`CapsuleProblem.residual` -- the BDF residual ``shift (X - X*) - V(X)`` in its
  preconditioned form ``G(X) = shift (X - X*) - B M^{-1} (L(X) + lift + K0 (X - X*))``
  (the same roots; the membrane load is evaluated on the curve ``X`` itself, only the
  curve geometry placed at ``X``), whose Jacobian is ``shift I`` at the initial guess:
  Newton's first iteration is the linearly implicit BDF2 step, and every iteration
  costs one back-substitution;
* :meth:`CapsuleProblem.accept` -- move (or remesh) the mesh to the accepted membrane;
  with ALE nodes (``mesh_motion.interface_nodes = "ale"``) slide the nodes back to equal
  arc length and transport the material fields and the stepper's history
  (:func:`pcaps.physics.curve_ale.equal_arclength_remap`).

The coupled capsule
------------------
With acoustics, the flow is also forced by the acoustic stress (2.11) of the first-order
field, ``A v = F^a(X) + L(X) + lift``, and ``F^a`` depends on the membrane through the
mesh: the inner fluid's density and sound speed move with the capsule.  Three couplings
(scene key ``time.coupling``):

* ``"implicit"``: every residual evaluation moves the whole mesh to the iterate ``X``,
  solves the first-order field there (its factorization reused as the preconditioner of
  GMRES), assembles ``F^a(X)`` and refills the Stokes operator on that mesh (GMRES
  preconditioned by the step's factorization, :meth:`StokesProblem.refill_system`) --
  one Newton iteration converges positions, mesh, acoustics, stress and flow together,
  to the SNES tolerance.  The Jacobian ``shift I`` leaves out ``dF^a/dX`` and the
  geometry dependence of ``A`` (small: ``Delta f^a`` is ~1e-2 of the membrane stress
  ``Es / a0``), so Newton converges linearly, fast;
* ``"extrapolated"``: the mesh, the first-order field, ``F^a`` and ``A`` on the step's
  extrapolated geometry (the stepper's prediction of the end of the step, second order),
  the membrane load on the iterate: one acoustic solve per step, second order in time;
* ``"partitioned"``: the first-order field of the start-of-step geometry, carried with
  the mesh to the step's geometry (its stress re-evaluated there); first order in the
  coupling, with a large constant and a stability limit: carrying the field moves the
  interface's acoustic boundary layer with the mesh by a step's displacement, and the
  tank-treading torque is a small difference of the layer's large stresses (circle at
  15 pi/64, coarse mesh: omega_tt -0.73 against -1.38 rad/s at dt = 1.25 ms, a
  step-to-step sign oscillation that grows at 2.5 ms;
  ``docs/results/capsule_partitioned_coupling.json``).  It solves the acoustics once a
  step, as ``"extrapolated"`` does, so it is never the cheaper choice; it is kept as the
  comparison of the coupling study.

The forcing and the Stokes operator always share one mesh.  (They did not before: the
operator was frozen on the extrapolated geometry while the implicit forcing followed the
iterate.  The acoustic stress is mostly a gradient balanced by the pressure, and the
mismatch of the two geometries turned a small part of it into a spurious torque that grew
with the step: at 5 ms steps omega_tt ran away from -2 to -4.2 rad/s within 50 ms; see
``docs/results/capsule_step_consistency.json``.)

After each step :meth:`CapsuleProblem.accept` measures the power of the acoustic stress,
the viscous dissipation and the acoustic moment ``M^a`` (with ``"extrapolated"``: of the
step's field, on the step's geometry).

Remeshing (:meth:`CapsuleProblem.remesh`, when the mesh quality drops below
``remesh_below``) builds a mesh of the scene's spec around the membrane elements
(:func:`pcaps.mesh.build.remesh`), so the membrane carries over node by node; the bulk
unknowns are quasi-static and need no transfer.  With ``mesh_motion.remesh = false``
a step that would degrade a cell raises :class:`~pcaps.physics.meshmotion.MeshQualityError`
instead.

Life cycle
----------
Every PETSc object of the problem is released by :meth:`CapsuleProblem.destroy`
(collective; also a context manager), and a remesh destroys the old mesh and all its
operators and factorizations before it builds the new ones.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np
from petsc4py import PETSc

from pcaps import solvers
from pcaps.components import Component, for_scene
from pcaps.components.membrane import MARKER_LABELS, ORIENTED  # noqa: F401 (re-exported)
from pcaps.couplings import Uncoupled, load_balance
from pcaps.fem import assemble as fa
from pcaps.materials import Fluids, Scales
from pcaps.mesh import build
from pcaps.mesh.generate import MeshSpec
from pcaps.physics import membrane as mb
from pcaps.physics.acoustics import AcousticProblem
from pcaps.physics.coupling import AcousticLoad, peak_frequency
from pcaps.physics.curve_ale import CurveTransport
from pcaps.physics.membrane_state import MembraneState
from pcaps.physics.meshmotion import CannotRemesh, MeshMotion
from pcaps.physics.stokes import StokesProblem
from pcaps.physics.streaming import StreamingResult, solve_streaming
from pcaps.problem_checkpoint import checkpoint_of, restore_problem
from pcaps.stages import stage

if TYPE_CHECKING:
    from pcaps.membrane_step import MembraneStep

#: the log stage of a timed block, by the first word of its name (the rest: the word)
_STAGE_OF = {"remesh": "mesh", "stokes": "streaming"}


class CapsuleProblem:
    """The components of a scene composed into one problem: one state, one residual.

    The components (:mod:`pcaps.components`) of ``scene.physics`` and of ``components``
    build the parts; a part exists for the physics that needs it (accessing another one
    raises AttributeError): ``acoustics``
    (:class:`~pcaps.physics.acoustics.AcousticProblem`) with "acoustics"; ``stokes``
    (:class:`~pcaps.physics.stokes.StokesProblem`) with "streaming" or "membrane";
    ``state``, ``membrane`` (the membrane's nodes and mechanics) and ``step`` with
    "membrane"; ``motion`` (:class:`MeshMotion`) with "mesh_motion"; ``transport`` with
    ALE membrane nodes; ``held`` (the flow with the membrane held in place) and ``load``
    (:class:`~pcaps.physics.coupling.AcousticLoad`) with acoustics and a membrane.

    Parameters
    ----------
    scene : pcaps.scene.Scene
        The resolved scene; a set of ``scene.physics`` whose components' needs are not
        met raises SceneError naming the missing piece, before anything is built.
    comm : PETSc or mpi4py communicator, optional
        Communicator of the run (default ``PETSc.COMM_WORLD``); the bulk is
        distributed over it, the membrane replicated on every rank.
    prefix : str
        Root options prefix (:mod:`pcaps.solvers`).
    mesh : pcaps.mesh.plex.Mesh, optional
        A mesh of the scene to use (default: :func:`pcaps.mesh.build.scene_mesh`).
    positions : ndarray (nn, 2), optional
        With ``mesh``: the membrane node positions in their numbering (a restart, see
        :meth:`restore`); the rest-shape labels are then not set.
    min_scaled_jacobian, remesh_below : float
        Quality threshold of the mesh motion, and the quality below which to remesh.
    frequency_Hz : float, optional
        The drive frequency, when it differs from the scene's (a peak found earlier).
    components : sequence of pcaps.components.Component
        More components (a script's diagnostics, a new physics), composed with the
        scene's.
    """

    acoustics: AcousticProblem
    stokes: StokesProblem
    motion: MeshMotion
    state: MembraneState
    membrane: mb.MembraneModel
    transport: CurveTransport
    held: StokesProblem
    load: AcousticLoad
    step: MembraneStep

    def __init__(self, scene, comm=None, *, prefix: str = "capsule_", mesh=None,
                 positions: np.ndarray | None = None, min_scaled_jacobian: float = 0.1,
                 remesh_below: float = 0.3, frequency_Hz: float | None = None,
                 components: Sequence[Component] = ()):
        #: the components, in attach order, and the pieces they provide
        self.components = for_scene(scene, components)
        self.provided = frozenset(p for c in self.components for p in c.provides)
        self.scene = scene
        self.physics = frozenset(scene.physics)
        self.time_dependent = any(c.owns_state for c in self.components)
        self.prefix = prefix
        self.comm = build.petsc_comm(comm)
        self.scales = Scales.from_scene(scene)
        self.fluids = Fluids.from_scene(scene)
        self.spec = MeshSpec.from_scene(scene)
        self.length = build.scene_length_scale(scene)
        self.curve = build.scene_curve(scene, self.length)
        self.center = (np.asarray(scene["capsule.center_m"], float) / self.length
                       if self.curve is not None else None)
        self.time = 0.0
        self.steps = 0
        self.remeshes = 0
        self.min_scaled_jacobian = float(min_scaled_jacobian)
        self.remesh_below = float(remesh_below)
        self.allow_remesh = bool(scene["mesh_motion.remesh"])
        self.ale = scene["mesh_motion.interface_nodes"] == "ale"
        #: time.coupling: "implicit", "extrapolated" or "partitioned" (module docstring)
        self.coupling = scene["time.coupling"]
        #: its strategy (:mod:`pcaps.couplings`), chosen once by the component that
        #: loads the membrane with the sound; :class:`~pcaps.couplings.Uncoupled` without
        self.couple = Uncoupled()
        self.last_flow: PETSc.Vec | None = None
        #: drive frequency (Hz) when it differs from the scene's (a peak search)
        self.frequency_Hz: float | None = frequency_Hz
        self.frequency_search: dict | None = None
        #: flow measures of the last accepted step (scaled units)
        self.flow_measures: dict[str, float] = {}
        #: wall time (s) of the parts of the time steps, and residual evaluations
        self.timings: dict[str, float] = {}
        self.residual_evaluations = 0
        self.residuals: dict[str, float] = {}
        #: ``flow.shear_rate_1_s``, and the wall velocity of the membrane's flow (m/s at
        #: points in m; None: walls at rest), set by the imposed shear's component
        self.shear_rate = float(scene["flow.shear_rate_1_s"])
        self.wall_velocity = None
        #: time.conserve_area: the enclosed area of the start, restored after every step,
        #: and the relative corrections made (last step, sum); set by the membrane
        self.conserve_area = False
        self.area_start = float("nan")
        self.area_correction, self.area_correction_total = 0.0, 0.0
        self._theta: float | None = None
        self._mesh_positions: np.ndarray | None = None
        self.mesh_stats = None
        for component in self.components:
            component.configure(self)
        #: whether the mesh is the scene's own (not a remesh around the membrane), and the
        #: membrane node positions it was made with: what a checkpoint needs to rebuild it
        self._scene_mesh = mesh is None
        if mesh is None:
            mesh, self.mesh_stats = build.scene_mesh(scene, self.comm)
        self._attach(mesh, positions)
        for component in self.components:
            component.begin(self, fresh=positions is None)

    def has(self, *pieces: str) -> bool:
        """Whether the components provide every one of ``pieces`` (not collective)."""
        return all(p in self.provided for p in pieces)

    # -- mesh and its operators ---------------------------------------------------------
    @staticmethod
    def _mesh_around(scene, elements: np.ndarray, comm):
        """Return a mesh of the scene's spec around membrane elements (mesh units; collective)."""
        return build.remesh(MeshSpec.from_scene(scene), elements, elements[:, 0].mean(axis=0),
                            comm, order=3, scale=build.scene_length_scale(scene))

    def _attach(self, mesh, positions: np.ndarray | None = None) -> None:
        """Build everything that depends on the mesh: each component's part (collective)."""
        self.mesh = mesh
        #: the cells a mesh motion confined to a disc moves (None: all), for the operators
        self.moving_cells = None
        #: the membrane node positions the mesh was made with (None: the scene's)
        self.attach_positions = positions
        for component in self.components:
            component.attach(self)
        self._geometry = fa.CellIntegrator(mesh.geometry_layout, 8)
        self._geometry_curve = fa.CurveIntegrator(mesh.geometry_layout, 10)

    @contextmanager
    def _timed(self, name: str) -> Iterator[None]:
        """Add the wall time of a block to :attr:`timings` [name], in its log stage.

        The stage (:mod:`pcaps.stages`) is the name's first word: ``mesh``, ``remesh``
        -> mesh, ``membrane`` -> membrane, ``stokes`` -> streaming (the mean flow).
        """
        head = name.split("_")[0]
        t0 = time.perf_counter()
        try:
            with stage(_STAGE_OF.get(head, head)):
                yield
        finally:
            self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - t0

    def _detach(self) -> None:
        """Free the mesh and everything built on it, the components last to first (collective)."""
        for component in reversed(self.components):
            component.detach(self)
        self.mesh.destroy()

    def destroy(self) -> None:
        """Free every PETSc object of the problem (collective)."""
        if self.mesh is not None:
            self._detach()
            self.mesh = None
            solvers.collect_garbage(self.comm)

    def __enter__(self) -> CapsuleProblem:
        return self

    def __exit__(self, *exc) -> None:
        self.destroy()

    def remesh(self) -> dict:
        """Mesh the scene's spec anew around the current membrane (collective).

        The new mesh has the same interface elements (vertices kept by
        :class:`~pcaps.mesh.generate.PolygonSpec`, curved nodes reproduced by
        :class:`~pcaps.mesh.curve.NodalCurve`), so the membrane state carries over node
        by node, exactly.  Returns the quality of the new mesh.
        """
        positions = self.state.positions()
        try:
            mesh = self._mesh_around(self.scene, self.state.elements(positions), self.comm)
        except ValueError as err:             # the spec refuses the membrane's place
            raise CannotRemesh(f"cannot remesh around the membrane at t = "
                               f"{self.time * self.scales.time_s:.6g} s: {err}") from err
        self._detach()
        solvers.collect_garbage(self.comm)
        self._attach(mesh, positions)
        self._scene_mesh, self._mesh_positions = False, positions
        self.remeshes += 1
        return self.motion.last_quality

    # -- quasi-static solves ------------------------------------------------------------
    def set_phase(self, phase_rad: float) -> None:
        """Change the drive phase phi (3.3): only the acoustic right-hand side changes."""
        self.acoustics.set_phase(phase_rad)

    def tune_to_peak(self) -> dict:
        """Set the drive to the cavity's peak frequency on the current geometry (collective).

        The frequency of maximum acoustic energy, capsule included
        (:func:`pcaps.physics.coupling.peak_frequency`, starting from the scene's
        frequency, bracket the estimated half-width of the empty cavity, ``f / (2 Q)``
        with ``1/Q`` the bulk damping plus the Stokes layers ``delta / L``); kept across
        remeshes and checkpoints.  Returns the search.
        """
        ac = self.acoustics
        fl = ac.outer
        f0 = ac.omega / (2 * np.pi)
        lx = self.scene.derived["Lx_m"]
        inv_q = ac.omega * (fl.bulk_viscosity + 4.0 / 3.0 * fl.viscosity) / fl.bulk_modulus \
            + fl.stokes_layer(ac.omega) / lx
        self.frequency_search = peak_frequency(ac, 0.5 * f0 * inv_q)
        self.frequency_Hz = self.frequency_search["frequency_Hz"]
        return self.frequency_search

    def solve_acoustics(self) -> np.ndarray:
        """Solve the first-order field on the current geometry (collective)."""
        return self.acoustics.solve()

    def solve_streaming(self, rotation=None, release_acoustics: bool = False
                        ) -> StreamingResult:
        """Acoustics, acoustic stress (2.11) and fixed-capsule streaming (collective).

        ``rotation``: the ``Omega = 1`` solve of a rigid particle from an earlier call
        (it does not depend on the drive).  ``release_acoustics``: free the acoustic
        factors before the flow is solved (a single solve: the memory peak is then one
        factorization, not two; a later acoustic solve refactors).
        """
        self.solve_acoustics()
        if release_acoustics:
            self.acoustics.release_factorization()
        return solve_streaming(self.acoustics, self.stokes, rotation)

    @property
    def implicit(self) -> bool:
        """Whether the step re-solves acoustics and streaming on every iterate's mesh."""
        return self.couple.follows_iterates

    # -- the time-dependent membrane: callbacks of the time stepper ----------------------
    @property
    def state_size(self) -> int:
        """Number of unknowns of the stepper (2 per membrane node)."""
        return 2 * self.state.nn

    def positions(self) -> np.ndarray:
        """Return the current membrane node positions (nn, 2), mesh units (collective)."""
        return self.state.positions()

    @property
    def newton_rtol(self) -> float:
        """Relative tolerance of Newton: 1e-10, 1e-8 with sound.

        With sound the residual carries the round-off of the lagged acoustic solves
        (GMRES to 1e-12 on a field ~1e4 times its boundary data), about 1e-9 of its
        initial value; 1e-8 is the level it reaches reliably (node positions to ~1e-10 a0
        per step).
        """
        return self.couple.newton_rtol

    def freeze(self, geometry: np.ndarray, guess: np.ndarray, shift: float,
               x_star: np.ndarray) -> None:
        """Build and factor the operator of a step (:meth:`MembraneStep.freeze`)."""
        self.step.freeze(geometry, guess, shift, x_star)

    def residual(self, positions: np.ndarray) -> np.ndarray:
        """Return the step's residual (:meth:`MembraneStep.residual`; collective)."""
        return self.step.residual(positions)

    def accept(self, positions: np.ndarray, dt: float, history: list[np.ndarray]
               ) -> tuple[np.ndarray, list[np.ndarray], dict]:
        """Take the accepted membrane (:meth:`MembraneStep.accept`; collective)."""
        return self.step.accept(positions, dt, history)

    def solve_flow(self) -> np.ndarray:
        """Return the Stokes flow of the membrane at rest (:meth:`MembraneStep.solve_flow`)."""
        return self.step.solve_flow()

    def load_balance(self) -> dict:
        """``Delta f^a`` on the current shape and its balance with the membrane (collective).

        :func:`pcaps.couplings.load_balance`.
        """
        return load_balance(self)

    # -- observables ----------------------------------------------------------------
    def observables(self) -> dict:
        """Return the time ``t`` and every component's observables (scaled units; collective).

        With a membrane: D, theta, area, centroid, perimeter, energies, max |J_c - 1|,
        omega_tt, markers; with its acoustic load the moment, powers and ``p1_max``.
        """
        out: dict = {}
        for component in self.components:
            component.observables(self, out)
        out["t"] = self.time
        return out

    # -- checkpoints ------------------------------------------------------------------
    def checkpoint(self) -> dict:
        """Return the time-dependent state (collective; :func:`checkpoint_of`)."""
        return checkpoint_of(self)

    def refresh_solvers(self) -> int:
        """Make every lagged factorization refactorize at its next solve (not collective).

        Called at a checkpoint, so that the run continued from it (which starts with
        fresh factors) and the uninterrupted run take the same path.  Returns the number
        of factorizations marked.
        """
        return solvers.invalidate(f for c in self.components for f in c.factorizations(self))

    @classmethod
    def restore(cls, scene, saved: dict, comm=None, **options) -> CapsuleProblem:
        """Rebuild a problem from :meth:`checkpoint` (collective; :func:`restore_problem`).

        A new mesh around the membrane; the node numbering, the per-node fields and the
        counters are those of the checkpoint.
        """
        return restore_problem(cls, scene, saved, comm, **options)
