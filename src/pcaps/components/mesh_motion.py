"""The motion of the mesh with the membrane, as a component of a problem.

Builds :class:`~pcaps.physics.meshmotion.MeshMotion` (``pb.motion``) first, on the
reference geometry: a motion confined to a disc (``mesh_motion.disc_radius_m`` > 0)
tells the operators built after it which cells never move (``pb.moving_cells``, their
condensation, :class:`~pcaps.linalg.condensed.CondensedLU`).
"""

from __future__ import annotations

import numpy as np

from pcaps.components.base import Component
from pcaps.physics.meshmotion import MeshMotion


class MeshMotionComponent(Component):
    """The bulk nodes follow the membrane (an elastic extension, ALE)."""

    name = "mesh_motion"
    needs = ("membrane",)
    provides = ("mesh motion",)
    stage = 0

    def attach(self, pb) -> None:
        """Build the mesh motion of ``pb.mesh``; ``pb.moving_cells`` of a disc (collective)."""
        scene = pb.scene
        radius = scene["mesh_motion.disc_radius_m"]
        pb.motion = MeshMotion(pb.mesh, pb.min_scaled_jacobian, prefix=pb.prefix + "mesh_",
                               radius=radius / pb.length if radius > 0 else None,
                               center=np.asarray(scene["capsule.center_m"], float)
                               / pb.length)
        if radius > 0:
            pb.moving_cells = pb.motion.moving_cells

    def detach(self, pb) -> None:
        """Free the mesh motion (collective)."""
        pb.__dict__.pop("motion").destroy()
