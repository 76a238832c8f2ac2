"""Tests of the scene schema: defaults, derived values, validation, overrides, TOML output."""

import datetime
import math
import tomllib
from pathlib import Path

import pytest

from pcaps.scene import (
    KEYS,
    PHYSICS,
    SCHEMA,
    Scene,
    SceneError,
    load_scene,
    scene_from_dict,
    schema_markdown,
)

SCENE_DIR = Path(__file__).resolve().parents[1] / "scenes"
SCENES = sorted(SCENE_DIR.glob("*.toml"))


def write(tmp_path: Path, text: str, name: str = "x.toml") -> Path:
    """Write a scene file into the test's folder and return its path."""
    path = tmp_path / name
    path.write_text(text)
    return path


def errors_of(data: dict, overrides: tuple = ()) -> str:
    """Return the SceneError message that ``data`` (and ``overrides``) produce."""
    with pytest.raises(SceneError) as info:
        scene_from_dict(data, overrides=overrides, source="scenes/x.toml")
    return str(info.value)


# ------------------------------------------------------------------------ defaults


def test_defaults_are_table_1():
    """Every default of the paper's Table 1 (and section 3), plus mu_b of water."""
    s = scene_from_dict({})
    expected = {
        "capsule.radius_m": 3.1e-6,
        "fluid.outer.density_kg_m3": 998.0,
        "fluid.inner.density_kg_m3": 1139.0,
        "fluid.outer.sound_speed_m_s": 1495.0,
        "fluid.inner.sound_speed_m_s": 1680.0,
        "fluid.outer.viscosity_Pa_s": 0.89e-3,
        "fluid.inner.viscosity_Pa_s": 6e-3,
        "fluid.outer.bulk_viscosity_Pa_s": 2.47e-3,
        "fluid.inner.bulk_viscosity_Pa_s": 2.47e-3,
        "membrane.shear_modulus_N_m": 6e-6,
        "membrane.bending_modulus_J": 6e-19,
        "membrane.law": "neo-hookean",
        "domain.size_m": 100e-6,
        "drive.amplitude_m": 1e-11,
        "drive.phase_rad": 0.0,
        "capsule.kind": "elastic",
        "capsule.aspect_ratio": 1.0,
        "capsule.orientation_rad": math.pi / 2,
        "capsule.center_m": [50e-6, 50e-6],
        "scene.physics": [],
        "flow.shear_rate_1_s": 0.0,
        "time.end_s": 0.2,
        "time.dt_s": 1e-3,
        "time.adaptive": False,
        "time.tolerance": 1e-4,
        "mesh.order": 3,
        "mesh.interface_layer_cells": 2,
        "mesh.wall_layer_cells": 4,
        "mesh.wall_grading": "anisotropic",
        "mesh.growth": 1.25,
        "mesh.bulk_size_m": 4e-6,
        "output.fields": True,
        "output.plots": True,
    }
    for name, value in expected.items():
        assert s[name] == value, name
    assert s.name == "scene"
    assert set(s) == set(KEYS)


def test_derived_values_at_resonance():
    """At resonance f = c_out/(2L) = 7.475 MHz, delta_out ~ 0.195 um, delta_in ~ 0.474 um."""
    s = scene_from_dict({})
    d = s.derived
    assert s["drive.frequency_Hz"] == pytest.approx(7.475e6, rel=1e-12)
    assert d["frequency_Hz"] == s["drive.frequency_Hz"]
    assert d["omega_rad_s"] == pytest.approx(4.697e7, rel=1e-3)
    assert d["delta_outer_m"] == pytest.approx(0.195e-6, rel=0.01)
    assert d["delta_inner_m"] == pytest.approx(0.474e-6, rel=0.01)
    assert (d["Lx_m"], d["Ly_m"]) == (100e-6, 100e-6)
    assert d["a1_m"] == d["a2_m"] == 3.1e-6


def test_derived_defaults_follow_other_keys():
    """Layer thicknesses, sizes and the centre derive from materials, drive and domain."""
    s = scene_from_dict({})
    d_out, d_in = s.derived["delta_outer_m"], s.derived["delta_inner_m"]
    assert s["domain.wall_layer_m"] == pytest.approx(3 * d_out, rel=1e-14)
    assert s["mesh.wall_layer_thickness_m"] == pytest.approx(2 * d_out, rel=1e-14)
    assert s["mesh.interface_layer_m"] == pytest.approx(d_in, rel=1e-14)
    assert s["mesh.interface_size_m"] == pytest.approx(2 * math.pi * 3.1e-6 / 64, rel=1e-14)
    slow = scene_from_dict({"drive": {"frequency_Hz": 7.475e6 / 4}})
    assert slow.derived["delta_outer_m"] == pytest.approx(2 * d_out, rel=1e-12)
    assert slow["domain.wall_layer_m"] == pytest.approx(6 * d_out, rel=1e-12)


def test_rectangle_and_ellipse():
    """[Lx, Ly] sets the resonance along x and the centre; a1 a2 = a0^2 (equal area)."""
    s = scene_from_dict({"domain": {"size_m": [80e-6, 60e-6]},
                         "capsule": {"aspect_ratio": 0.64}})
    assert (s.derived["Lx_m"], s.derived["Ly_m"]) == (80e-6, 60e-6)
    assert s["capsule.center_m"] == [40e-6, 30e-6]
    assert s.derived["frequency_Hz"] == pytest.approx(1495 / (2 * 80e-6), rel=1e-12)
    a1, a2 = s.derived["a1_m"], s.derived["a2_m"]
    assert a1 == pytest.approx(3.1e-6 / 0.8, rel=1e-14)
    assert a2 / a1 == pytest.approx(0.64, rel=1e-14)
    assert a1 * a2 == pytest.approx(3.1e-6**2, rel=1e-14)


def test_int_is_accepted_for_float_and_converted():
    """TOML integers are accepted for number keys and held as floats."""
    s = scene_from_dict({"drive": {"amplitude_m": 0, "frequency_Hz": 7000000}})
    assert s["drive.amplitude_m"] == 0.0 and isinstance(s["drive.amplitude_m"], float)
    assert isinstance(s["drive.frequency_Hz"], float)


def test_scene_is_a_read_only_mapping():
    """Values come back as copies; unknown names raise KeyError with a suggestion."""
    s = scene_from_dict({})
    s["capsule.center_m"].append(1.0)
    s.as_dict()["capsule"]["radius_m"] = 1.0
    assert s["capsule.center_m"] == [50e-6, 50e-6]
    assert s["capsule.radius_m"] == 3.1e-6
    with pytest.raises(KeyError, match="capsule.radius_m"):
        s["capsule.radus_m"]
    assert isinstance(s, Scene) and repr(s) == "Scene('scene', source=None)"


def test_as_dict_is_nested_by_section():
    """as_dict has one table per section, fluid phases nested."""
    nested = scene_from_dict({}).as_dict()
    assert set(nested) == {"scene", "domain", "capsule", "fluid", "membrane", "drive",
                           "flow", "time", "mesh", "mesh_motion", "output", "solver"}
    assert nested["fluid"]["inner"]["viscosity_Pa_s"] == 6e-3
    assert nested["drive"]["frequency_Hz"] == pytest.approx(7.475e6)


def test_schema_is_well_formed():
    """Unique names, a doc line per key, units in the names, a Markdown table."""
    assert len(KEYS) == len(SCHEMA)
    for key in SCHEMA:
        assert key.doc and "\n" not in key.doc, key.name
        if key.unit:
            assert key.name.endswith(("_m", "_Hz", "_rad", "_s", "_kg_m3", "_m_s", "_Pa_s",
                                      "_N_m", "_J", "_1_s")), key.name
    table = schema_markdown()
    assert all(f"`{name}`" in table for name in KEYS)
    assert "| 3 delta_out |" in table and '| "resonance" |' in table
    assert all(key.default_doc for key in SCHEMA if callable(key.default))


# ---------------------------------------------------------------------- validation


def test_unknown_key_suggests_the_nearest(tmp_path):
    """A typo names the file, the key and the nearest known key."""
    path = write(tmp_path, "[capsule]\nradus_m = 3e-6\n")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(info.value) == (
        f"unknown key 'capsule.radus_m' in {path}; did you mean 'capsule.radius_m'?")


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        ({"capsul": {"radius_m": 3e-6}}, ["unknown section 'capsul'", "'capsule'"]),
        ({"radius_m": 3e-6}, ["unknown key 'radius_m'", "did you mean 'capsule.radius_m'"]),
        ({"fluid": {"outter": {}}}, ["unknown section 'fluid.outter'", "'fluid.outer'"]),
        ({"fluid": {"x": 1}}, ["unknown key 'fluid.x'", "outer, inner"]),
        ({"membrane": {"shear_modulus": 1}}, ["'membrane.shear_modulus_N_m'"]),
        ({"provenance": 3}, ["'provenance'", "must be a table"]),
    ],
)
def test_unknown_names(data, expected):
    """Unknown sections and keys are named, with a suggestion where one is close."""
    message = errors_of(data)
    assert "scenes/x.toml" in message
    for text in expected:
        assert text in message


@pytest.mark.parametrize(
    ("data", "key", "expected"),
    [
        ({"capsule": {"radius_m": "big"}}, "capsule.radius_m", "got the string 'big'"),
        ({"capsule": {"radius_m": True}}, "capsule.radius_m", "got the boolean true"),
        ({"mesh": {"order": True}}, "mesh.order", "got the boolean true"),
        ({"mesh": {"order": 2.0}}, "mesh.order", "one of 1, 2, 3"),
        ({"mesh": {"wall_layer_cells": 2.5}}, "mesh.wall_layer_cells", "an integer"),
        ({"output": {"plots": 1}}, "output.plots", "true or false"),
        ({"scene": {"physics": "acoustics"}}, "scene.physics", "a list of strings"),
        ({"scene": {"name": 3}}, "scene.name", "a string"),
        ({"capsule": {"center_m": [1e-5]}}, "capsule.center_m", "a list of 2 numbers"),
        ({"capsule": {"radius_m": {"a": 1}}}, "capsule.radius_m", "got a table"),
        ({"domain": {"size_m": [1e-4, "a"]}}, "domain.size_m", "a number or a list of 2"),
        ({"drive": {"frequency_Hz": "resonant"}}, "drive.frequency_Hz", '"resonance"'),
        ({"capsule": {"aspect_ratio": 1.5}}, "capsule.aspect_ratio", "> 0 and <= 1"),
        ({"capsule": {"aspect_ratio": 0}}, "capsule.aspect_ratio", "got 0.0"),
        ({"capsule": {"radius_m": -1e-6}}, "capsule.radius_m", "> 0"),
        ({"capsule": {"radius_m": math.nan}}, "capsule.radius_m", "got nan"),
        ({"drive": {"amplitude_m": math.inf}}, "drive.amplitude_m", "got inf"),
        ({"domain": {"size_m": [1e-4, 0]}}, "domain.size_m", "each > 0"),
        ({"domain": {"wall_layer_m": -1e-7}}, "domain.wall_layer_m", ">= 0"),
        ({"mesh": {"growth": 1.0}}, "mesh.growth", "> 1 and <= 2"),
        ({"mesh": {"interface_layer_cells": 0}}, "mesh.interface_layer_cells", ">= 1"),
        ({"membrane": {"bending_modulus_J": -1.0}}, "membrane.bending_modulus_J", ">= 0"),
        ({"time": {"dt_s": 0}}, "time.dt_s", "> 0"),
        ({"time": {"tolerance": 0}}, "time.tolerance", "> 0"),
        ({"time": {"adaptive": "yes"}}, "time.adaptive", "true or false"),
    ],
)
def test_wrong_types_and_ranges(data, key, expected):
    """Wrong types (bool is not a number) and out-of-range values name the key."""
    message = errors_of(data)
    assert f"'{key}' in scenes/x.toml must be" in message
    assert expected in message


@pytest.mark.parametrize(
    ("data", "key", "expected"),
    [
        ({"capsule": {"kind": "soft"}}, "capsule.kind", "'elastic', 'rigid', 'none'"),
        ({"membrane": {"law": "hook"}}, "membrane.law", "did you mean 'hooke'?"),
        ({"mesh": {"wall_grading": "graded"}}, "mesh.wall_grading", "'anisotropic'"),
        ({"mesh": {"order": 4}}, "mesh.order", "one of 1, 2, 3; got the integer 4"),
        ({"scene": {"physics": ["acoustic"]}}, "scene.physics", "did you mean 'acoustics'?"),
        ({"solver": {"nonlinear": "newton"}}, "solver.nonlinear",
         "'anderson', 'picard', 'newton-krylov'"),
    ],
)
def test_bad_choices_list_the_choices(data, key, expected):
    """A value outside the choices lists them (and suggests the nearest)."""
    message = errors_of(data)
    assert f"'{key}'" in message and expected in message


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        ({"time": {"dt_s": 0.5, "end_s": 0.1}}, ["'time.dt_s'", "<= 'time.end_s'"]),
        ({"scene": {"physics": ["acoustics", "acoustics"]}}, ["'acoustics' 2 times"]),
        ({"scene": {"physics": ["streaming"]}}, ["'streaming' requires 'acoustics'"]),
        ({"scene": {"physics": ["mesh_motion"]}}, ["'mesh_motion' requires 'membrane'"]),
        ({"scene": {"physics": ["membrane"]}, "capsule": {"kind": "rigid"}},
         ["'membrane' requires 'capsule.kind'", "'rigid'"]),
        ({"capsule": {"radius_m": 49e-6}}, ["'capsule.radius_m'", "'capsule.center_m'",
                                            "does not fit"]),
        ({"capsule": {"center_m": [3e-6, 50e-6]}}, ["'capsule.center_m'", "left wall"]),
        ({"capsule": {"radius_m": 10e-6, "aspect_ratio": 0.25, "orientation_rad": 0.0,
                      "center_m": [50e-6, 82e-6]}}, ["top wall"]),
        ({"mesh": {"interface_layer_m": 1.6e-6}}, ["'mesh.interface_layer_m'", "a2/2"]),
        ({"domain": {"wall_layer_m": 50e-6}, "capsule": {"kind": "none"}},
         ["'domain.wall_layer_m'", "half the smaller cavity side"]),
    ],
)
def test_cross_key_rules(data, expected):
    """Rules that tie keys together name every key involved."""
    message = errors_of(data)
    for text in expected:
        assert text in message


def test_cross_key_rules_respect_the_capsule_kind():
    """Without a capsule its size does not matter; an ellipse is bounded by a1."""
    scene_from_dict({"capsule": {"kind": "none", "radius_m": 60e-6}})
    # a1 = 2 a0 = 6.2 um: fits with the default centre, not 5 um from a wall.
    scene_from_dict({"capsule": {"aspect_ratio": 0.25}})
    message = errors_of({"capsule": {"aspect_ratio": 0.25, "center_m": [50e-6, 7e-6]}})
    assert "bottom wall" in message


def test_all_errors_are_reported_together():
    """One SceneError carries every problem, one per line, each naming its key."""
    with pytest.raises(SceneError) as info:
        scene_from_dict(
            {"capsule": {"radus_m": 1e-6, "kind": "soft"}, "mesh": {"order": 5},
             "time": {"dt_s": 1.0}},
            overrides=["drive.amplitude_m=loud"], source="scenes/x.toml")
    lines = str(info.value).splitlines()
    assert lines == info.value.errors
    assert len(lines) == 5
    for key in ("capsule.radus_m", "capsule.kind", "mesh.order", "time.dt_s",
                "drive.amplitude_m"):
        assert sum(key in line for line in lines) == 1, key
    assert isinstance(info.value, ValueError)


def test_toml_syntax_error_names_file_and_line(tmp_path):
    """A TOML syntax error gives the file and the line."""
    path = write(tmp_path, "[capsule]\nradius_m = 3e-6\nkind = rigid\n")
    with pytest.raises(SceneError, match=r"TOML syntax error in .*x\.toml.*line 3"):
        load_scene(path)


def test_missing_and_unreadable_files(tmp_path):
    """A missing file, a folder and non-UTF-8 bytes are SceneErrors naming the path."""
    with pytest.raises(SceneError, match="scene file not found: .*nope.toml"):
        load_scene(tmp_path / "nope.toml")
    with pytest.raises(SceneError, match="cannot read scene file"):
        load_scene(tmp_path)
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'[scene]\ndescription = "\xe9"\n')
    with pytest.raises(SceneError, match="latin1.toml"):
        load_scene(path)


# ----------------------------------------------------------------------- overrides


def test_overrides_are_parsed_as_toml_or_bare_strings(tmp_path):
    """--set values: TOML when they parse, else bare strings; they win over the file."""
    path = write(tmp_path, '[capsule]\nradius_m = 2e-6\nkind = "rigid"\n')
    s = load_scene(path, [
        "capsule.radius_m=4e-6",
        "capsule.kind=elastic",
        'membrane.law="hooke"',
        "capsule.center_m=[40e-6, 45e-6]",
        "output.plots=false",
        "mesh.order = 2",
        "scene.physics=acoustics,streaming",
        "scene.description=a run with spaces",
        "drive.frequency_Hz=resonance",
        "scene.name=2024",
    ])
    assert s["capsule.radius_m"] == 4e-6
    assert s["capsule.kind"] == "elastic"
    assert s["membrane.law"] == "hooke"
    assert s["capsule.center_m"] == [40e-6, 45e-6]
    assert s["output.plots"] is False
    assert s["mesh.order"] == 2
    assert s.physics == ("acoustics", "streaming")
    assert s["scene.description"] == "a run with spaces"
    assert s["drive.frequency_Hz"] == pytest.approx(7.475e6)
    assert s.name == "2024" and s.source == path
    assert "capsule.radius_m" in s.explicit and "mesh.growth" not in s.explicit


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("capsule.radius_m", "malformed --set 'capsule.radius_m'"),
        ("=3e-6", "malformed --set '=3e-6'"),
        ("capsule.radus_m=3e-6", "did you mean 'capsule.radius_m'?"),
        ("radius_m=3e-6", "did you mean 'capsule.radius_m'?"),
        ("fluid.outer=2", "names the section [fluid.outer], not a key"),
        ("capsule.radius_m=big", "'capsule.radius_m' from --set 'capsule.radius_m=big'"),
        ("mesh.order=true", "'mesh.order' from --set"),
        ("capsule.aspect_ratio=2", "> 0 and <= 1"),
        ("scene.physics=acoustic", "did you mean 'acoustics'?"),
        ("time.end_s=1e-4", "'time.dt_s'"),
    ],
)
def test_overrides_are_validated(override, expected):
    """Malformed, unknown and invalid overrides are errors naming the --set string."""
    assert expected in errors_of({}, (override,))


def test_with_overrides_rederives_defaults():
    """with_overrides re-resolves: derived defaults follow, explicit values stay."""
    s = scene_from_dict({"mesh": {"bulk_size_m": 3e-6}})
    t = s.with_overrides(["drive.frequency_Hz=1e6", "domain.size_m=[60e-6, 80e-6]"])
    delta = math.sqrt(2 * 0.89e-3 / (998 * 2 * math.pi * 1e6))
    assert t["domain.wall_layer_m"] == pytest.approx(3 * delta, rel=1e-12)
    assert t["capsule.center_m"] == [30e-6, 40e-6]
    assert t["mesh.bulk_size_m"] == 3e-6
    assert s["drive.frequency_Hz"] == pytest.approx(7.475e6)
    with pytest.raises(SceneError, match="capsule.kind"):
        s.with_overrides(["capsule.kind=soft"])



def test_set_takes_expressions_of_pi_as_vary_does():
    """``--set drive.phase_rad=5*pi/64`` is the number; a broken one is an error naming it."""
    s = scene_from_dict({})
    assert s.with_overrides(["drive.phase_rad=5*pi/64"])["drive.phase_rad"] == \
        5 * math.pi / 64
    assert s.with_overrides(["drive.phase_rad=-pi/2"])["drive.phase_rad"] == -math.pi / 2
    with pytest.raises(SceneError, match=r"drive.phase_rad=pi/.*must be a number"):
        s.with_overrides(["drive.phase_rad=pi/"])
    # a string key keeps the text
    assert s.with_overrides(["scene.name=pi"])["scene.name"] == "pi"


# --------------------------------------------------------------------- TOML output

PROVENANCE = {
    "version": "0.1.0",
    "git_commit": "0123456789abcdef",
    "command_line": ["pcaps", "run", 'say "hi"\\', "tab\tnew\nline", "é ü ∂", "\x01\x7f"],
    "petsc_options": "-snes_monitor -ksp_type gmres",
    "date": datetime.datetime(2024, 5, 1, 12, 30, 5, tzinfo=datetime.UTC),
    "ranks": 2,
    "not known": None,
    "petsc": {"version": [3, 18, 5], "with mumps": True},
}


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
def test_to_toml_round_trips(path, tmp_path):
    """A load -> to_toml -> tomllib -> load cycle gives identical values; floats are exact."""
    s = load_scene(path, ["capsule.radius_m=3.3e-6", "drive.phase_rad=0.1"])
    text = s.to_toml(PROVENANCE)
    assert text.index("[provenance]") < text.index("[scene]")
    data = tomllib.loads(text)
    again = scene_from_dict(data, name="other")
    assert again.as_dict() == s.as_dict()
    assert again.derived == s.derived
    assert again.name == s.name
    expected = {k: v for k, v in PROVENANCE.items() if v is not None}
    expected["petsc"] = {"version": [3, 18, 5], "with mumps": True}
    assert data["provenance"] == expected
    resolved = write(tmp_path, text, "scene.resolved.toml")
    reloaded = load_scene(resolved)
    assert reloaded.as_dict() == s.as_dict()
    assert reloaded.provenance == expected
    assert reloaded.to_toml(PROVENANCE).partition("[scene]")[2] == (
        text.partition("[scene]")[2].replace("; default", ""))


def test_to_toml_floats_are_exact_and_defaults_are_marked():
    """Awkward floats survive exactly; keys the scene did not set are marked default."""
    values = {"capsule": {"radius_m": (0.1 + 0.2) * 1e-5, "orientation_rad": -0.0},
              "drive": {"phase_rad": 5e-324, "amplitude_m": 1.7976931348623157e308}}
    s = scene_from_dict(values)
    text = s.to_toml()
    assert "[provenance]" not in text
    again = tomllib.loads(text)
    assert again["capsule"]["radius_m"] == (0.1 + 0.2) * 1e-5
    assert math.copysign(1.0, again["capsule"]["orientation_rad"]) == -1.0
    assert again["drive"]["phase_rad"] == 5e-324
    assert again["drive"]["amplitude_m"] == 1.7976931348623157e308
    lines = dict(line.split(" = ", 1) for line in text.splitlines() if " = " in line)
    assert lines["radius_m"].endswith("[m]")
    assert lines["bulk_size_m"].endswith("; default")


def test_to_toml_rejects_values_toml_cannot_hold():
    """A provenance value with no TOML form is a TypeError, not silent garbage."""
    with pytest.raises(TypeError, match="object"):
        scene_from_dict({}).to_toml({"bad": object()})
    text = scene_from_dict({}).to_toml({"source": Path("scenes/capsule.toml")})
    assert tomllib.loads(text)["provenance"]["source"] == "scenes/capsule.toml"


# ------------------------------------------------------------------ shipped scenes


def test_scenes_are_shipped():
    """The three scenes of the task are there."""
    assert {p.stem for p in SCENES} >= {"capsule", "shear", "acoustics"}


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
def test_shipped_scene_loads(path):
    """Every shipped scene loads, names itself after its file and describes itself."""
    s = load_scene(path)
    assert s.name == path.stem
    assert s["scene.description"]
    assert s.source == path


def test_capsule_scene_is_the_paper_setup():
    """capsule.toml: all physics, Table 1 values, phi = 15 pi/64, resonance drive."""
    s = load_scene(SCENE_DIR.joinpath("capsule.toml"))
    defaults = scene_from_dict({})
    assert s.physics == PHYSICS
    assert s["drive.phase_rad"] == pytest.approx(15 * math.pi / 64, rel=1e-15)
    for name in KEYS:
        if name == "time.dt_s" or name.startswith(("fluid.", "membrane.", "capsule.",
                                                    "domain.", "drive.f", "drive.a", "mesh.")):
            assert s[name] == pytest.approx(defaults[name], rel=1e-15), name
    # to steady tank-treading (about 0.2 s, section 4.2), at most 0.3 s
    assert s["time.until_steady"] and s["time.end_s"] == 0.3


def test_shear_scene_is_section_4_1():
    """shear.toml: Hooke, no bending, equal viscosities, Ca = 0.05, no sound."""
    s = load_scene(SCENE_DIR.joinpath("shear.toml"))
    assert s.physics == ("membrane", "mesh_motion")
    assert s["membrane.law"] == "hooke"
    assert s["membrane.bending_modulus_J"] == 0.0
    assert s["drive.amplitude_m"] == 0.0
    mu = s["fluid.outer.viscosity_Pa_s"]
    assert s["fluid.inner.viscosity_Pa_s"] == mu == 0.89e-3
    ca = mu * s["flow.shear_rate_1_s"] * s["capsule.radius_m"] / s["membrane.shear_modulus_N_m"]
    assert ca == pytest.approx(0.05, rel=1e-12)
    assert (s.derived["Lx_m"], s.derived["Ly_m"]) == (40e-6, 40e-6)
    assert s["domain.wall_layer_m"] == 0.0


def test_acoustics_scene_is_first_order_only():
    """acoustics.toml: only the acoustic field, at resonance."""
    s = load_scene(SCENE_DIR.joinpath("acoustics.toml"))
    assert s.physics == ("acoustics",)
    assert s["drive.frequency_Hz"] == pytest.approx(7.475e6)
    assert s["drive.amplitude_m"] == 1e-11
