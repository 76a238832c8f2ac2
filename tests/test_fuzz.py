"""Hostile inputs: every bad scene file, option and folder gives a clear error, exit 2.

Each case is a command line given to :func:`pcaps.cli.main` in this process; it must
return 2 with a message on stderr that names what is wrong (a key, a file, an option),
write nothing (the output folder is not created) and leave what the user had unchanged.
A last part gives every scene key every value of a wrong kind listed for its kind.
"""

import json

import numpy as np
import pytest
from mpi4py import MPI

from pcaps.cli import main
from pcaps.io import CHECKPOINT_VERSION
from pcaps.scene import KEYS

#: cases that create folders or start a sweep run serially (the sweep refuses mpirun;
#: each rank of a parallel pytest has its own temporary folder)
serial_only = pytest.mark.skipif(MPI.COMM_WORLD.size > 1, reason="serial: folders, sweeps")

SHEAR = "scenes/shear.toml"
CAPSULE = "scenes/capsule.toml"


class WouldRun(BaseException):
    """The input passed validation: the command would have started PETSc and run.

    A BaseException, so that ``pcaps.cli.main`` does not take it for an error of one rank
    (which aborts every rank under mpirun).
    """


@pytest.fixture
def no_petsc(monkeypatch):
    """Stop at once where validation lets a case through to PETSc (instead of running it)."""
    def refuse():
        raise WouldRun()
    monkeypatch.setattr("pcaps.cli._init_petsc", refuse)


def bad_files(tmp):
    """Scene files written for the cases below."""
    files = {
        "broken.toml": "[scene\nname = 1\n",
        "unknown_section.toml": "[scene]\nname = 'x'\n[capsul]\nradius_m = 1e-6\n",
        "string_for_float.toml": "[capsule]\nradius_m = 'three microns'\n",
        "list_for_float.toml": "[capsule]\nradius_m = [1e-6]\n",
        "physics_magic.toml": "[scene]\nphysics = ['magic']\n",
        "empty_physics.toml": "[scene]\nphysics = []\n",
        "nan.toml": "[capsule]\nradius_m = nan\n",
        "inf.toml": "[drive]\namplitude_m = inf\n",
        "bool_for_int.toml": "[mesh]\norder = true\n",
    }
    for name, text in files.items():
        (tmp / name).write_text(text)
    (tmp / "adir.toml").mkdir()
    return tmp


def checkpoint(folder, meta=None, raw=None):
    """Make a checkpoint folder holding ``raw`` bytes or an npz with ``meta``."""
    (folder / "checkpoint").mkdir(parents=True)
    path = folder / "checkpoint" / "state.npz"
    if raw is not None:
        path.write_bytes(raw)
    else:
        np.savez(path, meta=np.array(json.dumps(meta)), x=np.zeros(3))
    return folder


def valid_npz_bytes(tmp):
    np.savez(tmp / "v.npz", meta=np.array("{}"), x=np.zeros(1000))
    return (tmp / "v.npz").read_bytes()


S = "--set"
CASES = [
    # values of keys on the command line
    ([SHEAR, S, "capsule.radus_m=1e-6"], ["capsule.radus_m"]),
    ([SHEAR, S, "capsule.radius_m=big"], ["capsule.radius_m"]),
    ([SHEAR, S, "capsule.radius_m=-3e-6"], ["capsule.radius_m", "> 0"]),
    ([SHEAR, S, "capsule.radius_m=nan"], ["capsule.radius_m"]),
    ([CAPSULE, S, "drive.amplitude_m=inf"], ["drive.amplitude_m"]),
    ([SHEAR, S, "fluid.outer.viscosity_Pa_s=0"], ["fluid.outer.viscosity_Pa_s"]),
    ([SHEAR, S, "time.dt_s=-1e-4"], ["time.dt_s"]),
    ([SHEAR, S, "time.dt_s=1"], ["time.dt_s", "time.end_s"]),
    ([SHEAR, S, "membrane.law=hook"], ["membrane.law", "neo-hookean"]),
    ([SHEAR, S, "mesh.order=5"], ["mesh.order"]),
    ([SHEAR, S, "mesh.order=2.5"], ["mesh.order"]),
    ([SHEAR, S, "capsule.aspect_ratio=1.5"], ["capsule.aspect_ratio"]),
    ([SHEAR, S, "capsule.aspect_ratio=0"], ["capsule.aspect_ratio"]),
    ([SHEAR, S, "scene.physics=magic"], ["scene.physics", "magic"]),
    ([SHEAR, S, "scene.physics=membrane,membrane"], ["'membrane' 2 times"]),
    ([SHEAR, S, "scene.physics=streaming"], ["'streaming' requires 'acoustics'"]),
    ([SHEAR, S, "time.coupling=loose"], ["time.coupling"]),
    ([CAPSULE, S, "drive.frequency_Hz=loud"], ["drive.frequency_Hz"]),
    ([SHEAR, S, "domain.size_m=[1e-4]"], ["domain.size_m"]),
    ([SHEAR, S, "capsule.center_m=[1e-5, 2e-5, 3e-5]"], ["capsule.center_m"]),
    ([SHEAR, S, "output.every=0"], ["output.every"]),
    ([SHEAR, S, "membrane.shear_modulus_N_m=-6e-6"], ["membrane.shear_modulus_N_m"]),
    ([SHEAR, S, "membrane.bending_modulus_J=-1e-19"], ["membrane.bending_modulus_J"]),
    ([SHEAR, S, "time.scheme=rk4"], ["time.scheme"]),
    ([SHEAR, S, "solver.nonlinear=magic"], ["solver.nonlinear"]),
    ([SHEAR, S, "mesh_motion.interface_nodes=floating"], ["mesh_motion.interface_nodes"]),
    # inconsistent values
    ([CAPSULE, S, "capsule.radius_m=49e-6"], ["capsule.radius_m", "does not fit"]),
    ([CAPSULE, S, "capsule.center_m=[3e-6, 50e-6]"], ["capsule.center_m", "left wall"]),
    ([CAPSULE, S, "domain.wall_layer_m=47e-6"], ["domain.wall_layer_m", "does not fit"]),
    ([CAPSULE, S, "domain.wall_layer_m=60e-6"], ["domain.wall_layer_m",
                                                 "half the smaller cavity side"]),
    ([CAPSULE, S, "mesh.interface_layer_m=1.6e-6"], ["mesh.interface_layer_m", "a2/2"]),
    ([CAPSULE, S, "capsule.aspect_ratio=0.05"], ["mesh.interface_layer_m"]),
    ([CAPSULE, S, "mesh_motion.disc_radius_m=4e-6"], ["mesh_motion.disc_radius_m"]),
    ([SHEAR, S, "drive.amplitude_m=1e-11"], ["drive.amplitude_m", "no acoustic field"]),
    # malformed options
    ([SHEAR, S, "capsule.radius_m"], ["malformed --set"]),
    ([SHEAR, S, "capsule=1"], ["names the section [capsule]"]),
    # files
    (["{tmp}/broken.toml"], ["broken.toml", "line"]),
    (["{tmp}/missing.toml"], ["missing.toml"]),
    (["{tmp}/adir.toml"], ["adir.toml"]),
    (["{tmp}/unknown_section.toml"], ["capsul"]),
    (["{tmp}/string_for_float.toml"], ["capsule.radius_m"]),
    (["{tmp}/list_for_float.toml"], ["capsule.radius_m"]),
    (["{tmp}/physics_magic.toml"], ["scene.physics", "magic"]),
    (["{tmp}/empty_physics.toml"], ["scene.physics"]),
    (["{tmp}/nan.toml"], ["capsule.radius_m"]),
    (["{tmp}/inf.toml"], ["drive.amplitude_m"]),
    (["{tmp}/bool_for_int.toml"], ["mesh.order"]),
]


@pytest.mark.parametrize("args, words", CASES,
                         ids=[f"{i:02d}-{' '.join(a)[-40:]}" for i, (a, _) in enumerate(CASES)])
def test_bad_run_input(args, words, tmp_path, capsys, no_petsc):
    bad_files(tmp_path)
    out = tmp_path / "never"
    argv = ["run", *[a.replace("{tmp}", str(tmp_path)) for a in args], "-o", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("pcaps: error: ")
    for word in words:
        assert word in err, (word, err)
    assert not out.exists()


@serial_only
def test_existing_folders_and_files_are_left_as_they_were(tmp_path, capsys):
    """A non-empty folder without --force, a file as the folder, an uncreatable one."""
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("my notes")
    (mine / "summary.json").write_text("{\"mine\": true}")
    afile = tmp_path / "afile"
    afile.write_text("data")
    for target, word in ((mine, "exists and is not empty"), (afile, "not a directory"),
                         (afile / "sub", "cannot use"), ("/proc/pcaps-never", "cannot use")):
        assert main(["run", SHEAR, "-o", str(target)]) == 2
        err = capsys.readouterr().err
        assert word in err and str(target) in err, err
    assert (mine / "notes.txt").read_text() == "my notes"
    assert (mine / "summary.json").read_text() == "{\"mine\": true}"
    assert afile.read_text() == "data"
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt", "summary.json"]


@serial_only
def test_bad_checkpoints_are_refused_before_any_work(tmp_path, capsys):
    from pcaps.scene import load_scene

    good_meta = {"format_version": CHECKPOINT_VERSION,
                 "scene": {k: v for k, v in load_scene(SHEAR).items()}}
    other = dict(good_meta["scene"], **{"capsule.radius_m": 4e-6})
    cases = {
        "garbage": (dict(raw=b"not a zip file"), "not a readable pcaps checkpoint"),
        "truncated": (dict(raw=valid_npz_bytes(tmp_path)[:200]),
                      "not a readable pcaps checkpoint"),
        "empty": (dict(raw=b""), "not a readable pcaps checkpoint"),
        "version": (dict(meta={**good_meta, "format_version": 999}), "checkpoint format 999"),
        "other_scene": (dict(meta={**good_meta, "scene": other}), "capsule.radius_m"),
    }
    for name, (kw, word) in cases.items():
        folder = checkpoint(tmp_path / name, **kw)
        before = (folder / "checkpoint" / "state.npz").read_bytes()
        assert main(["run", SHEAR, "-o", str(folder), "--resume"]) == 2, name
        err = capsys.readouterr().err
        assert word in err, (name, err)
        assert (folder / "checkpoint" / "state.npz").read_bytes() == before
        assert sorted(p.name for p in folder.iterdir()) == ["checkpoint"], name
    for argv, word in ((["run", SHEAR, "--resume"], "needs -o"),
                       (["run", SHEAR, "--resume", "-o", str(tmp_path / "none")],
                        "no checkpoint"),
                       (["run", "scenes/acoustics.toml", "--resume", "-o",
                         str(tmp_path / "garbage")], "quasi-static")):
        assert main(argv) == 2
        assert word in capsys.readouterr().err


@serial_only
@pytest.mark.parametrize("argv, word", [
    (["--vary", "flow.shear_rat=1,2"], "unknown key 'flow.shear_rat'"),
    (["--vary", "flow.shear_rate_1_s=1,1"], "given twice"),
    (["--vary", "flow.shear_rate_1_s=1,,2"], "empty value"),
    (["--vary", "membrane.law=hooke,hook"], "membrane.law"),
    (["--vary", "flow.shear_rate_1_s=1", "-j", "0"], "-j 0"),
    ([], "at least one --vary"),
])
def test_bad_sweeps(argv, word, tmp_path, capsys, no_petsc):
    out = tmp_path / "sw"
    assert main(["sweep", SHEAR, *argv, "-o", str(out)]) == 2
    assert word in capsys.readouterr().err
    assert not out.exists()


@serial_only
def test_plot_of_a_folder_that_is_no_sweep(tmp_path, capsys, no_petsc):
    assert main(["sweep", str(tmp_path), "--plot", "a", "b"]) == 2
    assert "not a sweep folder" in capsys.readouterr().err


def test_stokes_layer_warning_names_the_numbers(tmp_path, capsys, no_petsc):
    """Allowed, but the wall cells do not resolve delta_out: a warning with the numbers."""
    out = tmp_path / "never"
    assert main(["run", CAPSULE, S, "mesh.wall_layer_cells=1", S, "time.end_s=-1",
                 "-o", str(out)]) == 2                  # stopped by the bad end time
    err = capsys.readouterr().err
    assert "time.end_s" in err
    from pcaps.runner import scene_warnings
    from pcaps.scene import load_scene

    warn = scene_warnings(load_scene(CAPSULE, ["mesh.wall_layer_cells=1"]))
    assert len(warn) == 1 and "thicker than the Stokes layer delta_out" in warn[0]
    assert "mesh.wall_layer_cells >= 2" in warn[0]
    assert scene_warnings(load_scene(CAPSULE)) == []


# -- every key given values of the wrong kind --------------------------------------------
WRONG = {"float": ["'text'", "[1.0]", "true", "nan", "-inf"],
         "int": ["'text'", "1.5", "[1]", "-7"],
         "bool": ["'yes'", "2", "[true]"],
         "str": ["[1, 2]", "{a = 1}"],
         "str_list": ["42", "[1, 2]"],
         "float_pair": ["'text'", "1e-5", "[1e-5]", "[1e-5, 'a']", "[1e-5, 2e-5, 3e-5]"],
         "float_or_pair": ["'text'", "[1e-4]", "[true, 1e-4]", "[1e-4, nan]", "-1e-4"]}

#: keys that take any text: ``--set scene.name=2024`` names the scene "2024" (the value
#: after ``=`` is the text itself, whatever it parses as), so no value is of a wrong kind
FREE_TEXT = {"scene.name", "scene.description"}


def test_wrong_values_for_every_key(tmp_path, capsys, no_petsc):
    """Every value of a wrong kind for every key: exit 2, the key named, nothing written.

    Measured: all 55 keys but the 2 free-text ones refuse every value listed for their
    kind (220 cases); the free-text ones accept theirs (4).
    """
    assert set(KEYS[name].kind for name in KEYS) <= set(WRONG)     # no key left untried
    assert FREE_TEXT <= set(KEYS) and all(KEYS[n].kind == "str" for n in FREE_TEXT)
    accepted, refused = [], 0
    for i, (name, key) in enumerate(KEYS.items()):
        for j, value in enumerate(WRONG[key.kind]):
            out = tmp_path / f"k{i}-{j}"
            try:
                code = main(["run", CAPSULE, S, f"{name}={value}", "-o", str(out)])
            except WouldRun:                       # accepted: validation passed
                code = None
            err = capsys.readouterr().err
            if code is None:
                accepted.append((name, value))
            else:
                assert code == 2, (name, value, code, err)
                assert err.startswith("pcaps: error: ") and name in err, (name, value, err)
                refused += 1
            assert not out.exists()
    assert sorted({name for name, _ in accepted}) == sorted(FREE_TEXT), accepted
    assert refused == sum(len(WRONG[k.kind]) for n, k in KEYS.items() if n not in FREE_TEXT)
