"""How a time step couples the sound to the membrane: one strategy object per mode.

A time-dependent :class:`~pcaps.problem.CapsuleProblem` chooses its coupling once, from
``time.coupling`` (or :class:`Uncoupled` when the scene has no acoustics), and calls it
at fixed points of a step; the problem itself has no branch on the mode:

============  =====================================================================
hook          when
============  =====================================================================
``freeze``    the step's operator is built, the mesh on the step's geometry
``iterate``   a residual evaluation, before the membrane load (the iterate ``X``)
``forcing``   the right-hand side of the flow is assembled
``flow``      a step is accepted: its flow is that of the last evaluation
``moved``     the mesh followed the accepted membrane (``remeshed``: it was remade)
``settled``   after a remesh for quality, if any: the state of the next step
============  =====================================================================

The modes (the physics in :mod:`pcaps.problem`'s docstring):

* :class:`Extrapolated` (default): the first-order field, its stress and the Stokes
  operator on the step's extrapolated geometry, solved once a step;
* :class:`Implicit`: the whole mesh follows every iterate, the field and the operator
  are re-solved there (one geometry for the forcing and the operator);
* :class:`Partitioned`: the start-of-step field carried with the mesh (a comparison).

Each is stateless but for what one step hands to the next (the extrapolated step's
moment), so a checkpoint needs nothing of it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from petsc4py import PETSc

if TYPE_CHECKING:
    from pcaps.problem import CapsuleProblem

#: Newton's relative tolerance without sound, and with it (the round-off of the lagged
#: acoustic solves, about 1e-9 of the initial residual, is in the residual)
NEWTON_RTOL, NEWTON_RTOL_SOUND = 1e-10, 1e-8


class Uncoupled:
    """A membrane without sound: its flow is forced by the membrane and the walls only."""

    #: the value of ``time.coupling`` (``"none"``: no acoustics)
    name = "none"
    #: the mesh follows every iterate of a step (not only its extrapolated geometry)
    follows_iterates = False
    newton_rtol = NEWTON_RTOL

    def freeze(self, pb: CapsuleProblem) -> None:
        """Prepare the step whose operator is built on the extrapolated geometry (collective)."""

    def iterate(self, pb: CapsuleProblem, positions) -> None:
        """Prepare a residual evaluation at the iterate ``positions`` (collective)."""

    def forcing(self, pb: CapsuleProblem, forcing: PETSc.Vec) -> None:
        """Add the sound's part to the flow's right-hand side ``forcing``."""

    def residuals(self, pb: CapsuleProblem) -> dict[str, float]:
        """Return the relative residuals of the fields this coupling solves (by field)."""
        return {}

    def flow(self, pb: CapsuleProblem) -> dict[str, float]:
        """Return the measures of the accepted step's flow (collective)."""
        return {}

    def moved(self, pb: CapsuleProblem, remeshed: int) -> None:
        """Take note that the mesh followed the accepted membrane (collective)."""

    def settled(self, pb: CapsuleProblem) -> None:
        """Finish the accepted state, final after any remesh (collective)."""


class _Acoustic(Uncoupled):
    """What every coupling with sound shares: the acoustic forcing and its measures."""

    newton_rtol = NEWTON_RTOL_SOUND

    def freeze(self, pb: CapsuleProblem) -> None:
        """Tell the load and the acoustic factorization that the geometry jumped."""
        pb.load.geometry_changed()
        if pb.acoustics.lu is not None:
            pb.acoustics.lu.jump()                # the step's first field: a whole step on

    def forcing(self, pb: CapsuleProblem, forcing: PETSc.Vec) -> None:
        """Add ``-int S^a : grad w`` (3.5) of the current acoustic load."""
        forcing.axpy(1.0, pb.load.vector)

    def residuals(self, pb: CapsuleProblem) -> dict[str, float]:
        """Return the acoustic solve's relative residual."""
        return {"acoustics": pb.acoustics.relative_residual}

    def flow(self, pb: CapsuleProblem) -> dict[str, float]:
        """Return the power of the acoustic stress and the dissipation of the step's flow."""
        return {"power_acoustic": pb.load.power(pb.last_flow),
                "dissipation": pb.stokes.dissipation(
                    pb.stokes.layout.global_to_local(pb.last_flow))}

    def moved(self, pb: CapsuleProblem, remeshed: int) -> None:
        """Tell the acoustic load that its geometry changed."""
        pb.load.geometry_changed()

    def settled(self, pb: CapsuleProblem) -> None:
        """Measure the acoustic moment of the accepted state where it is not known yet."""
        if "moment_acoustic" not in pb.flow_measures:
            pb.load.update()
            pb.flow_measures["moment_acoustic"] = pb.load.moment()


class Extrapolated(_Acoustic):
    """The field, its stress and the operator on the step's extrapolated geometry.

    One acoustic solve a step; the moment reported is that of the step's field.
    """

    name = "extrapolated"

    def __init__(self) -> None:
        self._step_moment = float("nan")

    def freeze(self, pb: CapsuleProblem) -> None:
        """Solve the field on the step's geometry and measure its moment."""
        super().freeze(pb)
        pb.load.update()
        self._step_moment = pb.load.moment()

    def settled(self, pb: CapsuleProblem) -> None:
        """Report the moment of the step's field."""
        pb.flow_measures["moment_acoustic"] = self._step_moment


class Implicit(_Acoustic):
    """Every iterate moves the whole mesh; field, stress and operator are solved there."""

    name = "implicit"
    follows_iterates = True

    def iterate(self, pb: CapsuleProblem, positions) -> None:
        """Move the mesh to the iterate, solve the field and refill the operator there."""
        with pb._timed("mesh_s"):
            pb.motion.move(pb.state.local_slots(positions), check=False)
        pb.load.update()
        with pb._timed("stokes_assembly_s"):
            # the Stokes operator on the iterate's mesh too (the step's factorization
            # preconditions it): the forcing and the operator share one geometry
            pb.stokes.update_geometry()
            pb.stokes.refill_system("step")

    def moved(self, pb: CapsuleProblem, remeshed: int) -> None:
        """Measure the moment: the converged iterate's field is the accepted geometry's."""
        super().moved(pb, remeshed)
        if not remeshed:
            pb.flow_measures["moment_acoustic"] = pb.load.moment()


class Partitioned(_Acoustic):
    """The start-of-step field carried with the mesh to the step's geometry."""

    name = "partitioned"

    def freeze(self, pb: CapsuleProblem) -> None:
        """Carry the field (solve it on the first step and after a remesh)."""
        super().freeze(pb)
        first = pb.load.vector is None            # first step, or after a remesh
        pb.load.update(solve_acoustics=first)

    def settled(self, pb: CapsuleProblem) -> None:
        """Solve the next step's start-of-step field on the final mesh; its moment."""
        pb.load.update()
        pb.flow_measures["moment_acoustic"] = pb.load.moment()


def load_balance(pb: CapsuleProblem) -> dict:
    """``Delta f^a`` on the current shape and its balance with the membrane (collective).

    The first-order field and its stress are solved on the current mesh (one lagged
    acoustic solve), the membrane held in that shape (one held flow solve) gives the
    traction jump ``Delta f^a`` (:meth:`pcaps.physics.coupling.AcousticLoad.traction`),
    and the elastic + bending load of the membrane (3.6) is added to it.  At a steady
    state the membrane is at rest and the sum vanishes pointwise; away from one it is
    the viscous traction of the membrane's motion.  Returns the traction curves (all
    ranks, sorted by the position angle), ``moment_N`` and ``balance_rel`` (max
    ``|membrane load + Delta f^a|`` over max ``|Delta f^a|``, normal parts without their
    curve mean), ``membrane_speed_max_m_s`` (the node velocity of the last step) and
    ``flow_speed_max_m_s`` (that of its mean flow).
    """
    if not pb.has("membrane", "acoustic stress"):
        raise RuntimeError("CapsuleProblem.load_balance: a scene without sound has no "
                           "acoustic load")
    pb.load.update()
    with pb._timed("membrane_s"):
        load, _, _ = pb.membrane.load(pb.state)
    vec = pb.stokes.forcing(curve_load=load)
    out = pb.load.traction(vec)
    vec.destroy()
    jump = np.hypot(out["normal_Pa"], out["tangential_Pa"])
    rest = np.hypot(out["balance_normal_Pa"], out["balance_tangential_Pa"])
    out["balance_rel"] = float(rest.max() / jump.max())
    u = pb.stokes.velocity_scale
    velocity = pb.state.nodal.get("velocity")
    out["membrane_speed_max_m_s"] = (pb.state.allmax(np.linalg.norm(velocity, axis=1)) * u
                                     if velocity is not None else float("nan"))
    out["flow_speed_max_m_s"] = (pb.stokes.velocity_max(
        pb.stokes.layout.global_to_local(pb.last_flow))
        if pb.last_flow is not None else float("nan"))
    return out


#: the strategies by ``time.coupling`` value
COUPLINGS: dict[str, type[Uncoupled]] = {c.name: c for c in (Extrapolated, Implicit,
                                                             Partitioned)}


def coupling_for(coupled: bool, mode: str) -> Uncoupled:
    """Return the strategy of a problem: ``mode`` (``time.coupling``) when it has sound."""
    if not coupled:
        return Uncoupled()
    try:
        return COUPLINGS[mode]()
    except KeyError:
        raise ValueError(f"time.coupling must be one of {', '.join(COUPLINGS)}, "
                         f"got {mode!r}") from None
