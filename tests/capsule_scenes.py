"""Coarse coupled-capsule scenes shared by the tests (not a test module).

The paper's cavity on a coarse mesh (2 100 cells, 44 interface elements) at
phi = 15 pi/64 (figure 8), fixed 1 ms steps: a few steps take seconds.
"""

import pcaps

#: --set overrides of scenes/capsule.toml that make the coarse scene
COARSE = ["mesh.bulk_size_m=2e-5", "mesh.wall_layer_cells=2", "mesh.growth=1.6",
          "mesh.interface_layer_cells=1", "mesh.interface_size_m=6e-7",
          "drive.phase_rad=0.7363107781851077", "time.dt_s=1e-3", "time.end_s=2e-3",
          "time.adaptive=false", "time.until_steady=false", "output.plots=false"]


def coarse_scene(*more: str) -> "pcaps.Scene":
    """Return the coarse scene with further ``--set`` overrides ``more``."""
    return pcaps.Scene.load("scenes/capsule.toml").with_overrides(COARSE + list(more))
