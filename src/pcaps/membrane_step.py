"""The time step of the membrane: what the stepper calls, as one part of the problem.

:class:`MembraneStep` holds the state of the step operator of a time-dependent
:class:`~pcaps.problem.CapsuleProblem` (the membrane tangent and its age, the step's
shift, ``X*`` and boundary values) and implements the callbacks of
:class:`pcaps.stepping.SteppedProblem` on the problem's parts (mesh motion, Stokes flow,
membrane, and the sound through the problem's coupling strategy, :mod:`pcaps.couplings`):

* :meth:`MembraneStep.freeze` -- move the mesh to the geometry of a step (the
  stepper's extrapolation through the last k points to the end of the step), assemble
  ``A`` there and factor ``M = A + B^T K0 B / shift`` with the membrane tangent ``K0 = -dL/dX`` on
  the membrane nodes at the stepper's initial guess (reused while the steps converge
  in at most :data:`TANGENT_REUSE_EVALUATIONS` evaluations, at most
  :data:`TANGENT_REUSE` steps;
  :meth:`pcaps.physics.membrane.MembraneModel.nodal_tangent`: the tension part exact,
  the bending part a coloured finite-difference Jacobian in a band of
  :data:`TANGENT_BAND` nodes) -- the one factorization of a step;
* :meth:`MembraneStep.residual` -- the BDF residual in its preconditioned form, one
  back-substitution per evaluation;
* :meth:`MembraneStep.accept` -- move (or remesh) the mesh to the accepted membrane,
  with ALE nodes slide them back to equal arc length and transport the material fields
  and the stepper's history.

The equations are in :mod:`pcaps.problem`'s docstring.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

from pcaps.physics.curve_ale import equal_arclength_remap
from pcaps.physics.meshmotion import MeshQualityError

if TYPE_CHECKING:
    from pcaps.problem import CapsuleProblem

#: half-width (in membrane nodes) of the band of the membrane tangent (nodal_tangent)
TANGENT_BAND = 24
#: least distance (nodes) between nodes perturbed together in the tangent's colouring
TANGENT_SPACING = 50
#: accepted steps for which a membrane tangent is reused at most: it only preconditions
#: the step (the roots of :meth:`MembraneStep.residual` do not depend on it).  A step
#: after one that needed more than :data:`TANGENT_REUSE_EVALUATIONS` residual
#: evaluations, and a step retried after a solve that needed more (a failed solve), get
#: a fresh one; a step retried for its local error or the mesh converged with the old
#: one and keeps it.  A tangent costs ~130 bending-load evaluations (~0.35 s on the
#: coarse swinging capsule), an extra iteration one evaluation and one
#: back-substitution (~25 ms): the tangent is renewed by the convergence it gives, not
#: by its age (measured in docs/results/step_cost_swinging.json)
TANGENT_REUSE = 64
TANGENT_REUSE_EVALUATIONS = 4


class MembraneStep:
    """The step operator of a time-dependent problem and the stepper's callbacks.

    Parameters
    ----------
    pb : pcaps.problem.CapsuleProblem
        The problem whose parts the step works on.

    Attributes
    ----------
    tangent : ndarray or None
        The membrane tangent ``K0`` of the step operator (2 nn, 2 nn).
    tangent_age : int
        Accepted steps since it was computed.
    retry : bool
        Whether the next :meth:`freeze` retries a step (a fresh tangent then).
    evaluations_at_freeze : int
        The problem's residual evaluations at the last :meth:`freeze`.
    """

    def __init__(self, pb: CapsuleProblem):
        self.pb = pb
        self.tangent: np.ndarray | None = None
        self.tangent_age, self.retry, self.evaluations_at_freeze = 0, False, 0
        #: membrane tangents computed
        self.tangents = 0
        self.shift = 1.0
        self.x_star = np.zeros((0, 2))
        self.values: np.ndarray | None = None

    @contextmanager
    def curve_at(self, positions: np.ndarray) -> Iterator[None]:
        """Temporarily place the membrane curve (only its geometry nodes) at ``positions``."""
        pb = self.pb
        g = pb.mesh.geometry
        loc = pb.mesh.coordinates_local
        saved = loc[g.edge_local].copy()
        loc[g.edge_local] = pb.state.local_slots(positions).reshape(g.edge_local.shape)
        try:
            yield
        finally:
            loc[g.edge_local] = saved

    def trace(self, x) -> np.ndarray:
        """Velocity at the membrane nodes (nn, 2) of a global Stokes vector (collective)."""
        pb = self.pb
        lay = pb.stokes.layout
        return pb.state.node_values(lay.fields["v"], lay.global_to_local(x))

    def freeze(self, geometry: np.ndarray, guess: np.ndarray, shift: float,
               x_star: np.ndarray) -> None:
        """Assemble and factor the operator of a step (collective; see :meth:`residual`).

        The mesh moves to the membrane ``geometry`` (the extrapolated end of the step;
        not checked: the bulk operators only), the Stokes operator ``A`` is assembled
        there, and ``M = A + K0 B / shift`` with the membrane tangent ``K0`` on the
        curve ``guess`` (that of up to :data:`TANGENT_REUSE` steps ago) is factored: the
        one factorization of a step.
        """
        pb = self.pb
        with pb._timed("mesh_s"):
            pb.motion.move(pb.state.local_slots(geometry), check=False)
        with pb._timed("stokes_assembly_s"):
            pb.stokes.update_geometry()
            self.values = pb.stokes.boundary_values(pb.wall_velocity)
        pb.couple.freeze(pb)
        self.shift, self.x_star = float(shift), np.asarray(x_star)
        if self.tangent is None or self.tangent_age >= TANGENT_REUSE or (
                self.retry and self._converged_slowly()):
            self.tangents += 1
            with pb._timed("membrane_tangent_s"):
                self.tangent = pb.membrane.nodal_tangent(
                    pb.state, guess, self.curve_at, band=TANGENT_BAND,
                    spacing=TANGENT_SPACING)
            self.tangent_age = 0
        self.retry = True                # until accept: a second freeze is a retry
        self.evaluations_at_freeze = pb.residual_evaluations
        with pb._timed("stokes_factorization_s"):
            pb.stokes.assemble_system("step", self.tangent / self.shift,
                                      pb.prefix + "stokes_step_")

    def _converged_slowly(self) -> bool:
        """Whether the attempt since the last freeze took over the evaluation budget."""
        return (self.pb.residual_evaluations - self.evaluations_at_freeze
                > TANGENT_REUSE_EVALUATIONS)

    def residual(self, positions: np.ndarray) -> np.ndarray:
        """``G(X) = shift (X - X*) - B M^{-1} (L(X) + lift + K0 (X - X*))`` (collective).

        After :meth:`freeze`.  ``G`` has the roots of the BDF residual
        ``shift (X - X*) - V(X)``, ``V = B A^{-1} (L + lift)``: with ``B v = shift (X - X*)``,
        ``M v = L + lift + K0 (X - X*)`` is ``A v = L + lift``.  Its Jacobian
        ``shift I - B M^{-1} (K0 - K(X))`` is ``shift I`` at the initial guess (to the
        finite-difference and band error of the bending part of ``K0``), so Newton's
        first iteration is the linearly implicit step and the next ones converge fast,
        with one back-substitution each.  The flow of the last evaluation is kept
        (:attr:`last_flow`; its trace is the node velocity).
        """
        pb = self.pb
        d = positions - self.x_star
        pb.couple.iterate(pb, positions)
        with pb._timed("membrane_s"), self.curve_at(positions):
            load, _, _ = pb.membrane.load(pb.state)
        with pb._timed("stokes_solve_s"):
            forcing = pb.stokes.forcing(curve_load=load)
            pb.stokes.add_nodal(forcing, (self.tangent @ d.ravel()).reshape(-1, 2))
            pb.couple.forcing(pb, forcing)
            rhs = pb.stokes.constrain(forcing, self.values)
            x = pb.stokes.solve_rhs(rhs, system="step")
            pb.residuals = {"stokes": pb.stokes.relative_residual("step", rhs, x)}
        pb.residual_evaluations += 1
        pb.residuals.update(pb.couple.residuals(pb))
        forcing.destroy()
        rhs.destroy()
        if pb.last_flow is not None:
            pb.last_flow.destroy()
        pb.last_flow = x
        return self.shift * d - self.trace(x)

    def accept(self, positions: np.ndarray, dt: float, history: list[np.ndarray]
               ) -> tuple[np.ndarray, list[np.ndarray], dict]:
        """Take the accepted membrane ``positions`` after a step ``dt`` (collective).

        The node velocity is the trace of :attr:`last_flow`.  The mesh follows (is
        remeshed when a move would degrade it, or when its quality falls below
        ``remesh_below``); with ALE nodes the nodes slide back to equal arc length and
        the material fields and the stepper's ``history`` (node positions of earlier
        steps) are transported.  Returns the final positions, the history and the step
        information (mesh quality, remeshes); the time advances only once the mesh has
        followed, so a :class:`MeshQualityError` leaves a consistent state.
        """
        pb = self.pb
        state = pb.state
        state.nodal["velocity"] = self.trace(pb.last_flow)
        self.retry = False
        self.tangent_age += 1
        if self._converged_slowly():
            self.tangent_age = TANGENT_REUSE        # a fresh tangent for the next step
        # the step's flow on the step's operator (with sound: power in, dissipation out)
        pb.flow_measures = pb.couple.flow(pb)
        start = history[0] if history else positions
        pb.area_correction = 0.0
        positions = self.conserve_area(positions)
        transported: dict[str, np.ndarray] = {}
        if pb.ale:
            # the nodes slide back to equal arc length from their Lagrangian positions
            # (no mesh needed for that); the fields are kept until the mesh has followed,
            # so that a move that fails leaves the state of the start of the step
            fields = {"labels": state.nodal["labels"], "velocity": state.nodal["velocity"]}
            if "h0" in state.nodal:
                fields["h0"] = state.nodal["h0"]
            fields.update({f"history{k}": h for k, h in enumerate(history)})
            positions, transported = equal_arclength_remap(
                state, pb.transport, fields, positions - start, positions=positions)
            positions = self.conserve_area(positions)
        with pb._timed("mesh_s"):
            remeshed = self.move(positions, start)
        if pb.ale:
            for name in ("labels", "velocity", "h0"):
                if name in transported:
                    state.nodal[name] = transported[name]
            history = [transported[f"history{k}"] for k in range(len(history))]
        pb.couple.moved(pb, remeshed)
        quality = pb.motion.last_quality
        if pb.allow_remesh and quality["min_scaled_jacobian"] < pb.remesh_below:
            with pb._timed("remesh_s"):
                quality = pb.remesh()
            remeshed += 1
        pb.couple.settled(pb)
        pb.time += dt
        pb.steps += 1
        jc = pb.membrane.stretch(state)
        pb.area_correction_total += abs(pb.area_correction)
        return positions, history, {
            "area_correction": pb.area_correction,
            "max_velocity": float(np.abs(state.nodal["velocity"]).max()),
            "max_abs_J_minus_1": state.allmax(np.abs(jc - 1)), "remeshed": remeshed,
            **{k: v for k, v in quality.items() if k != "worst_cell"}}

    def conserve_area(self, positions: np.ndarray) -> np.ndarray:
        """With ``time.conserve_area``: ``positions`` dilated to the area of the start.

        Not collective.  The interior is incompressible, so the enclosed area is an
        invariant of the model, but not of the time step: on the shear scene (Ca = 0.05,
        tolerance 1e-4) the area grows by 3.2e-5 per step of k dt = 0.12 (about dt^3 per
        step: a second-order error of its rate), 2.7e-3 over 12 shear times.  It is not
        BDF2's damping of the revolution of the material points (amplification
        ``1 - (w dt)^4 / 4`` in modulus: -1.8e-4, the wrong sign and 15x smaller); most
        likely it is the step's flow, divergence-free on the geometry extrapolated to the
        end of the step (:meth:`freeze`), not on the curve the nodes move to (issue 15's
        note).  The correction dilates the curve about its centroid by
        ``sqrt(A_start / A)``: the shape (D, theta) and the centroid are unchanged, the area
        is exact; about 1 ms a step.  The relative change ``A_start / A - 1`` is added to
        :attr:`area_correction`.
        """
        pb = self.pb
        if not pb.conserve_area:
            return positions
        area, centroid = pb.state.enclosed_area(positions)
        ratio = pb.area_start / area
        pb.area_correction += ratio - 1.0
        return centroid + np.sqrt(ratio) * (positions - centroid)

    def move(self, positions: np.ndarray, start: np.ndarray) -> int:
        """Move the mesh to ``positions``, remeshing first if the move would degrade it.

        Without remeshing a degrading move raises :class:`MeshQualityError` with the
        mesh back at ``start`` (the last accepted state, consistent for a checkpoint).
        """
        pb = self.pb
        try:
            pb.motion.move(pb.state.local_slots(positions))
            return 0
        except MeshQualityError:
            if not pb.allow_remesh:
                pb.motion.move(pb.state.local_slots(start), check=False)
                raise
        # remesh at the current (start-of-move) membrane, then move the new mesh
        pb.remesh()
        pb.motion.move(pb.state.local_slots(positions))
        return 1

    def solve_flow(self) -> np.ndarray:
        """Return the Stokes flow with the membrane load on the current geometry (local).

        Collective; a quasi-static solve of the membrane problem (e.g. a capsule at rest):
        :meth:`residual` at the current positions with an infinitely small step.
        """
        pb = self.pb
        x = pb.positions()
        self.freeze(x, x, 1e300, x)
        self.residual(x)
        return pb.stokes.layout.global_to_local(pb.last_flow)
