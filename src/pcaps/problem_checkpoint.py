"""Checkpoints of a time-dependent :class:`~pcaps.problem.CapsuleProblem`: save, rebuild.

What an exact restart needs: the membrane state (positions, per-node fields, the node
numbering), the time and counters, the drive frequency of a peak search, the mesh as the
run made it (the scene's own mesh or a remesh around the membrane, with the membrane
positions it was made at) and the state of the step operator's membrane tangent.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pcaps.mesh import build

if TYPE_CHECKING:
    from pcaps.problem import CapsuleProblem


def checkpoint_of(pb: CapsuleProblem) -> dict:
    """Return the time-dependent state of ``pb`` (collective).

    The time, the counters, the drive frequency and the mesh as it was made, and every
    component's entries (:meth:`pcaps.components.Component.checkpoint`: the membrane's
    nodes, fields and tangent).
    """
    out: dict = {}
    for component in pb.components:
        out.update(component.checkpoint(pb))
    out.update(time=pb.time, steps=pb.steps, remeshes=pb.remeshes,
               frequency_Hz=pb.frequency_Hz if pb.frequency_Hz is not None else np.nan,
               # the mesh as it was made (scene mesh or remesh): an exact restart
               # rebuilds it
               scene_mesh=pb._scene_mesh, mesh_positions=pb._mesh_positions,
               mesh_elements=pb.state.elements(pb._mesh_positions),
               residual_evaluations=pb.residual_evaluations)
    return out


def restore_problem(cls: type[CapsuleProblem], scene, saved: dict, comm=None,
                    **options) -> CapsuleProblem:
    """Rebuild a problem of class ``cls`` from :func:`checkpoint_of` (collective).

    The mesh is the one the run made, moved to the checkpoint's membrane; the node
    numbering, the per-node fields and the counters are those of the checkpoint.
    """
    comm = build.petsc_comm(comm)
    frequency = float(saved.get("frequency_Hz", np.nan))
    positions = np.asarray(saved["positions"], float)
    if "mesh_positions" in saved:
        # the mesh as the run made it, moved to the checkpoint's membrane
        if bool(saved["scene_mesh"]):
            mesh, _ = build.scene_mesh(scene, comm)
        else:
            mesh = cls._mesh_around(scene, np.asarray(saved["mesh_elements"], float), comm)
        made = np.asarray(saved["mesh_positions"], float)
    else:                                  # an older checkpoint: a mesh around it
        mesh = cls._mesh_around(scene, np.asarray(saved["elements"], float), comm)
        made = positions
    pb = cls(scene, comm, mesh=mesh, positions=made,
             frequency_Hz=frequency if np.isfinite(frequency) else None, **options)
    pb._scene_mesh = bool(saved.get("scene_mesh", False))
    if made is not positions:
        pb.motion.move(pb.state.local_slots(positions), check=False)
    pb.residual_evaluations = int(saved.get("residual_evaluations", 0))
    for component in pb.components:
        component.restore(pb, saved)
    pb.time, pb.steps = float(saved["time"]), int(saved["steps"])
    pb.remeshes = int(saved["remeshes"])
    return pb
