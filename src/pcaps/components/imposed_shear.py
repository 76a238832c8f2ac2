"""An imposed simple shear on the outer boundary, as a component of a problem.

Implied by the scene (``flow.shear_rate_1_s`` != 0), not listed in ``scene.physics``:
the walls of the membrane's flow move with ``u = (k (y - y_c), 0)``, ``y_c`` the
capsule's centre, and the run's ``shear`` group gains the capillary number
``Ca = mu k a0 / Es`` (Barthes-Biesel's shear scenes, :mod:`pcaps.verify.shear`).
"""

from __future__ import annotations

import numpy as np

from pcaps.components.base import Component


class ImposedShear(Component):
    """The simple shear ``u = (k (y - y_c), 0)`` on the walls of the membrane's flow."""

    name = "imposed_shear"
    needs = ("membrane",)
    provides = ("wall flow",)
    stage = 25

    @staticmethod
    def implied(scene) -> bool:
        """Whether the scene imposes a shear (``flow.shear_rate_1_s`` != 0)."""
        return scene["flow.shear_rate_1_s"] != 0.0

    def configure(self, pb) -> None:
        """Give the membrane's flow its wall velocity (``pb.wall_velocity``)."""
        k = float(pb.scene["flow.shear_rate_1_s"])
        yc = pb.scene["capsule.center_m"][1]

        def wall_velocity(x_m: np.ndarray) -> np.ndarray:
            """Return ``(k (y - y_c), 0)`` (m/s) at points ``x_m`` (m)."""
            return np.stack([k * (x_m[..., 1] - yc), 0.0 * x_m[..., 0]], axis=-1)

        pb.wall_velocity = wall_velocity

    def finish(self, pb, ctx, summary: dict) -> None:
        """Add the capillary number ``mu k a0 / Es`` to the run's ``shear`` group."""
        sc = pb.scales
        summary["shear"]["capillary_number"] = (sc.viscosity_Pa_s * pb.shear_rate
                                                * sc.length_m / sc.modulus_N_m)
