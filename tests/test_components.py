"""Physics as components: the sets a scene may compose, and a component added by a script.

A component (:class:`pcaps.components.Component`) declares what it needs and provides;
:func:`pcaps.components.for_scene` refuses a set whose needs are not met, naming the
missing piece, before anything is built or written.  A script adds its own component to
``pcaps.run`` -- here a diagnostic that records a column every step, keeps a counter in
the checkpoint and writes a summary group -- without touching the problem or the runner.
"""

import csv
import itertools
import json

import numpy as np
import pytest

import pcaps
from pcaps.components import BUILTIN, Component, for_scene
from pcaps.scene import SceneError

SMALL_SHEAR = ["time.end_s=1e-3", "time.dt_s=5e-4", "mesh.interface_size_m=0.5e-6",
               "mesh.bulk_size_m=4e-6", "mesh.interface_layer_cells=1",
               "mesh.wall_layer_thickness_m=4e-6", "output.plots=false"]

#: the sets the built-in components compose (any order): exactly these
COMPOSABLE = {frozenset({"acoustics"}), frozenset({"acoustics", "streaming"}),
              frozenset({"membrane", "mesh_motion"}),
              frozenset({"acoustics", "streaming", "membrane", "mesh_motion"})}


class _Physics:
    """A stand-in scene: a physics list and the two keys the components read."""

    def __init__(self, physics, shear_rate=0.0):
        self.physics = tuple(physics)
        self.values = {"capsule.kind": "elastic", "flow.shear_rate_1_s": shear_rate}

    def __getitem__(self, key):
        return self.values[key]


def test_the_composable_sets():
    """Of the 15 non-empty sets of the four physics, the needs admit exactly four."""
    names = list(BUILTIN)
    accepted = set()
    for n in range(1, len(names) + 1):
        for subset in itertools.combinations(names, n):
            try:
                for_scene(_Physics(subset))
            except SceneError:
                continue
            accepted.add(frozenset(subset))
    assert accepted == COMPOSABLE


def test_an_empty_set_is_refused():
    with pytest.raises(SceneError, match="scene.physics is empty"):
        for_scene(_Physics([]))


def test_a_missing_piece_is_named():
    """The acoustic field of a membrane that no stress loads, and a piece nobody provides."""
    with pytest.raises(SceneError, match="'membrane' needs the acoustic stress "
                                         r"\(add streaming to scene.physics\)"):
        for_scene(_Physics(["acoustics", "membrane", "mesh_motion"]))

    class Heat(Component):
        name = "heat"
        needs = ("temperature field",)

    with pytest.raises(SceneError, match="'heat' needs the temperature field "
                                         r"\(no built-in physics provides it\)"):
        for_scene(_Physics(["membrane", "mesh_motion"]), [Heat()])


def test_an_imposed_shear_is_implied_and_needs_a_membrane():
    """``flow.shear_rate_1_s`` != 0 adds the imposed shear; without a membrane, refused."""
    names = [c.name for c in for_scene(_Physics(["membrane", "mesh_motion"], 100.0))]
    assert names == ["mesh_motion", "membrane", "imposed_shear"]          # attach order
    assert "imposed_shear" not in [c.name for c in for_scene(_Physics(["membrane",
                                                                       "mesh_motion"]))]
    with pytest.raises(SceneError, match="'imposed_shear' needs the membrane"):
        for_scene(_Physics(["acoustics"], 100.0))


def test_refused_before_anything_is_written(tmp_path):
    scene = pcaps.Scene.load("scenes/shear.toml")

    class NeedsSound(Component):
        name = "needs-sound"
        needs = ("acoustic field",)

    out = tmp_path / "run"
    with pytest.raises(SceneError, match="'needs-sound' needs the acoustic field "
                                         r"\(add acoustics to scene.physics\)"):
        pcaps.run(scene, out, components=[NeedsSound()])
    assert not out.exists()


class AreaRatio(Component):
    """A diagnostic: the enclosed area over the start's, every step; counts its rows."""

    name = "area-ratio"
    needs = ("membrane",)

    def __init__(self):
        self.rows = 0

    def row(self, pb, ob, info, row, previous):
        row["area_ratio"] = ob["area"] / pb.area_start
        self.rows += 1

    def checkpoint(self, pb):
        return {"area_ratio_rows": self.rows}

    def restore(self, pb, saved):
        self.rows = int(saved["area_ratio_rows"])

    def finish(self, pb, ctx, summary):
        summary["area_ratio"] = {"rows": self.rows,
                                 "last": ctx.run.rows[-1]["area_ratio"]}


def _columns(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def test_a_script_adds_a_component(shared_outdir):
    """Its column, checkpoint entry and summary group, through a stop and a resume."""
    scene = pcaps.Scene.load("scenes/shear.toml").with_overrides(SMALL_SHEAR)
    out = shared_outdir("area-ratio")
    half = scene.with_overrides(["time.end_s=5e-4"])
    pcaps.run(half, out, components=[AreaRatio()])
    resumed = AreaRatio()
    summary = pcaps.run(scene, out, resume=True, components=[resumed])
    col = _columns(f"{out}/timeseries.csv")
    # the column is the area over the first row's: computed here from area_m2 alone
    np.testing.assert_allclose(col["area_ratio"], col["area_m2"] / col["area_m2"][0],
                               rtol=1e-12, atol=0)
    assert abs(col["area_ratio"][-1] - 1) > 1e-9            # the area did drift
    # the counter came back from the checkpoint: one row per row of the whole run
    assert resumed.rows == len(col["t_s"]) == summary["steps"] + 1
    group = json.load(open(f"{out}/summary.json"))["area_ratio"]
    assert group == {"rows": len(col["t_s"]), "last": col["area_ratio"][-1]}
