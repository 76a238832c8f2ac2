"""Scene files: the TOML schema, defaults, validation and units of a pcaps run.

A scene is a TOML file in SI units whose key names carry their unit
(``capsule.radius_m``, ``drive.frequency_Hz``). :data:`SCHEMA` declares every key
once: its type, its default (a value, or a function of the other keys for derived
defaults such as the viscous boundary-layer thickness), the allowed range or
choices, the unit and a one-line description.

:func:`load_scene` reads a file, applies ``--set section.key=value`` overrides,
validates every value and the rules that tie keys together, and returns a
:class:`Scene`. All problems are reported together, one per line, in a single
:class:`SceneError`. Nothing here touches MPI, PETSc or the file system beyond the
scene file itself, so every rank can validate its input before any collective call.

Examples
--------
>>> scene = scene_from_dict({"capsule": {"aspect_ratio": 0.64}})
>>> round(scene.derived["frequency_Hz"])
7475000
>>> round(scene.derived["a1_m"] / scene["capsule.radius_m"], 6)
1.25
"""

from __future__ import annotations

import ast
import datetime
import difflib
import math
import operator
import os
import re
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pcaps.linalg.presets import STOKES_PRESETS

__all__ = [
    "KEYS",
    "PHYSICS",
    "SCHEMA",
    "Key",
    "Scene",
    "SceneError",
    "load_scene",
    "scene_from_dict",
    "schema_markdown",
]

#: The physics a scene can switch on, in the order they build on each other.
PHYSICS = ("acoustics", "streaming", "membrane", "mesh_motion")


class SceneError(ValueError):
    """A scene that cannot be used, with every problem found in it.

    Parameters
    ----------
    errors : str or sequence of str
        One message per problem; each names the file (or ``--set`` string), the
        dotted key and what is allowed.

    Attributes
    ----------
    errors : list of str
        The messages; ``str(error)`` joins them one per line.
    """

    def __init__(self, errors: str | Sequence[str]) -> None:
        self.errors = [errors] if isinstance(errors, str) else list(errors)
        super().__init__("\n".join(self.errors))


class _Invalid(ValueError):
    """A value that breaks its key's rules; the message says how, without the key."""


class _Unavailable(Exception):
    """A key that has no value because it, or a key it derives from, is invalid."""


# --------------------------------------------------------------------------- keys

_KIND_TEXT = {
    "float": "a number",
    "int": "an integer",
    "bool": "true or false",
    "str": "a string",
    "str_list": "a list of strings",
    "float_pair": "a list of 2 numbers",
    "float_or_pair": "a number or a list of 2 numbers",
}
_LIST_KINDS = ("str_list", "float_pair", "float_or_pair")


@dataclass(frozen=True)
class Key:
    """One key of the scene schema.

    Parameters
    ----------
    name : str
        Dotted name: ``section.key`` or ``section.subsection.key``.
    kind : str
        Value type: ``"float"`` (an int is accepted and converted, a bool is not),
        ``"int"``, ``"bool"``, ``"str"``, ``"str_list"``, ``"float_pair"`` (a list
        of 2 numbers) or ``"float_or_pair"`` (a number or a list of 2 numbers).
    default : object or callable
        The default value, or a function of the partially resolved scene (it is
        called with an object whose ``[dotted_name]`` returns resolved values) for
        derived defaults.
    unit : str
        SI unit of the value, ``""`` for dimensionless values and flags.
    doc : str
        One-line description.
    gt, ge, lt, le : float, optional
        Exclusive and inclusive bounds of the value (of each number, for lists).
    choices : tuple, optional
        Allowed values (of each element, for lists).
    auto : str, optional
        A string that stands for the derived default (``"resonance"``).
    search : str, optional
        A string that stands for a value found at run time, starting from the derived
        default (``"peak"``: the resonance peak of the cavity with the capsule); the
        scene holds the default, :meth:`Scene.requested` says what was asked.
    default_doc : str, optional
        How a derived default is computed, for the documentation.
    """

    name: str
    kind: str
    default: Any
    unit: str
    doc: str
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[Any, ...] | None = None
    auto: str | None = None
    search: str | None = None
    default_doc: str = ""

    @property
    def section(self) -> str:
        """The dotted section that holds the key (``"fluid.outer"``)."""
        return self.name.rpartition(".")[0]

    @property
    def leaf(self) -> str:
        """The key's own name inside its section (``"density_kg_m3"``)."""
        return self.name.rpartition(".")[2]

    def allowed(self) -> str:
        """Describe the allowed values in words.

        Returns
        -------
        str
            For example ``"a number > 0 and <= 1"`` or ``"one of 'a', 'b'"``.
        """
        text = _KIND_TEXT[self.kind]
        if self.choices is not None:
            listed = ", ".join(_show(c) for c in self.choices)
            text = f"{text} from {listed}" if self.kind in _LIST_KINDS else f"one of {listed}"
        bounds = " and ".join(
            f"{op} {bound!r}"
            for op, bound in ((">", self.gt), (">=", self.ge), ("<", self.lt), ("<=", self.le))
            if bound is not None
        )
        if bounds:
            text += f", each {bounds}" if self.kind in _LIST_KINDS else f" {bounds}"
        if self.unit:
            text += f" [{self.unit}]"
        if self.auto is not None:
            text += f' or "{self.auto}"'
        if self.search is not None:
            text += f' or "{self.search}"'
        return text

    def check(self, value: Any) -> Any:
        """Validate a value and return it in canonical form.

        Parameters
        ----------
        value : object
            A value as read from TOML.

        Returns
        -------
        object
            The value, with ints converted to float for number keys and lists
            copied.

        Raises
        ------
        ValueError
            With a message that says what is allowed and what was given (the
            caller adds the key and the file).
        """
        try:
            value = self._coerce(value)
        except _Invalid:
            raise _Invalid(f"must be {self.allowed()}; got {_got(value)}") from None
        for item in value if isinstance(value, list) else [value]:
            self._check_item(item)
        return value

    def _coerce(self, value: Any) -> Any:
        kind = self.kind
        if kind == "float":
            return _number(value)
        if kind == "int" and isinstance(value, int) and not isinstance(value, bool):
            return value
        if kind == "bool" and isinstance(value, bool):
            return value
        if kind == "str" and isinstance(value, str):
            return value
        if kind == "str_list" and isinstance(value, list):
            if all(isinstance(item, str) for item in value):
                return list(value)
        if kind in ("float_pair", "float_or_pair") and isinstance(value, list):
            if len(value) == 2:
                return [_number(item) for item in value]
        if kind == "float_or_pair" and not isinstance(value, list):
            return _number(value)
        raise _Invalid

    def _check_item(self, item: Any) -> None:
        if self.choices is not None and item not in self.choices:
            hint = ""
            if isinstance(item, str):
                names = [c for c in self.choices if isinstance(c, str)]
                close = difflib.get_close_matches(item, names, n=1)
                hint = f" (did you mean {_show(close[0])}?)" if close else ""
            raise _Invalid(f"must be {self.allowed()}; got {_got(item)}{hint}")
        if isinstance(item, (int, float)) and not isinstance(item, bool):
            broken = (
                not math.isfinite(item)
                or (self.gt is not None and not item > self.gt)
                or (self.ge is not None and not item >= self.ge)
                or (self.lt is not None and not item < self.lt)
                or (self.le is not None and not item <= self.le)
            )
            if broken:
                raise _Invalid(f"must be {self.allowed()}; got {item!r}")


def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _Invalid
    return float(value)


def _show(value: Any) -> str:
    return repr(value) if isinstance(value, str) else str(value)


def _got(value: Any) -> str:
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, int):
        return f"the integer {value}"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, list):
        text = repr(value)
        return f"the list {text if len(text) <= 60 else text[:57] + '...'}"
    return f"a {type(value).__name__}"


# ---------------------------------------------------------------- derived defaults


def _lengths(r: Any) -> tuple[float, float]:
    size = r["domain.size_m"]
    return (size, size) if isinstance(size, float) else (size[0], size[1])


def _omega(r: Any) -> float:
    return 2.0 * math.pi * r["drive.frequency_Hz"]


def _delta(r: Any, phase: str) -> float:
    mu = r[f"fluid.{phase}.viscosity_Pa_s"]
    rho = r[f"fluid.{phase}.density_kg_m3"]
    return math.sqrt(2.0 * mu / (rho * _omega(r)))


def _semi_axes(r: Any) -> tuple[float, float]:
    a0, alpha0 = r["capsule.radius_m"], r["capsule.aspect_ratio"]
    return a0 / math.sqrt(alpha0), a0 * math.sqrt(alpha0)


def _file_stem(r: Any) -> str:
    """Return the stem of the scene file."""
    return r.stem


def _three_delta_outer(r: Any) -> float:
    """Return 3 delta_out."""
    return 3.0 * _delta(r, "outer")


def _two_delta_outer(r: Any) -> float:
    """Return 2 delta_out."""
    return 2.0 * _delta(r, "outer")


def _delta_inner(r: Any) -> float:
    """Return delta_in."""
    return _delta(r, "inner")


def _resonance(r: Any) -> float:
    """Return the half-wavelength resonance c_out / (2 Lx)."""
    return r["fluid.outer.sound_speed_m_s"] / (2.0 * _lengths(r)[0])


def _cavity_centre(r: Any) -> list[float]:
    """Return the cavity centre [Lx/2, Ly/2]."""
    lx, ly = _lengths(r)
    return [lx / 2.0, ly / 2.0]


def _stokes_preset(r: Any) -> str:
    """Return "lu" with a membrane (its Newton step needs the factorization), else "schur"."""
    return "lu" if "membrane" in r["scene.physics"] else "schur"


def _dt_max(r: Any) -> float:
    """Return max(dt, 0.5 / k) in shear, else max(dt, end / 20)."""
    k = abs(r["flow.shear_rate_1_s"])
    cap = 0.5 / k if k > 0 else r["time.end_s"] / 20.0
    return max(r["time.dt_s"], cap)


def _steady_window(r: Any) -> float:
    """Return end / 10."""
    return r["time.end_s"] / 10.0


def _interface_size(r: Any) -> float:
    """Return 2 pi a0 / 64, 64 cells around a circle of radius a0."""
    return 2.0 * math.pi * r["capsule.radius_m"] / 64.0


# --------------------------------------------------------------------------- schema

_DELTA = "delta = sqrt(2 mu / (rho omega))"


def _fluid_keys(phase: str, rho: float, c: float, mu: float) -> tuple[Key, ...]:
    where = "outside" if phase == "outer" else "inside"
    return (
        Key(f"fluid.{phase}.density_kg_m3", "float", rho, "kg/m^3",
            f"density rho0 of the fluid {where} the capsule", gt=0),
        Key(f"fluid.{phase}.sound_speed_m_s", "float", c, "m/s",
            f"speed of sound c0 of the fluid {where} the capsule", gt=0),
        Key(f"fluid.{phase}.viscosity_Pa_s", "float", mu, "Pa s",
            f"shear viscosity mu of the fluid {where} the capsule", gt=0),
        Key(f"fluid.{phase}.bulk_viscosity_Pa_s", "float", 2.47e-3, "Pa s",
            f"bulk viscosity mu_b of the fluid {where} the capsule (water; not in Table 1)",
            gt=0),
    )


#: Every key of a scene, in file order. Table 1 of the paper gives the defaults.
SCHEMA: tuple[Key, ...] = (
    Key("scene.name", "str", _file_stem, "", "name of the scene, used for run folders",
        default_doc="file stem"),
    Key("scene.physics", "str_list", [], "",
        "physics switched on: acoustics, streaming, membrane, mesh_motion",
        choices=PHYSICS),
    Key("scene.description", "str", "", "", "free text describing the scene"),
    Key("domain.size_m", "float_or_pair", 100e-6, "m",
        "cavity side L of a square, or [Lx, Ly]", gt=0),
    Key("domain.wall_layer_m", "float", _three_delta_outer, "m",
        f"wall strip excluded from B' ({_DELTA}); 0 means B' = B", ge=0,
        default_doc="3 delta_out"),
    Key("capsule.kind", "str", "elastic", "", "elastic membrane, rigid particle, or none",
        choices=("elastic", "rigid", "none")),
    Key("capsule.radius_m", "float", 3.1e-6, "m",
        "a0, the equal-area radius (of an ellipse)", gt=0),
    Key("capsule.aspect_ratio", "float", 1.0, "", "alpha0 = a2/a1 of the rest shape",
        gt=0, le=1),
    Key("capsule.orientation_rad", "float", math.pi / 2, "rad",
        "theta0, angle of the major axis from +x"),
    Key("capsule.center_m", "float_pair", _cavity_centre, "m", "centre [x, y] of the capsule",
        default_doc="cavity centre"),
    *_fluid_keys("outer", 998.0, 1495.0, 0.89e-3),
    *_fluid_keys("inner", 1139.0, 1680.0, 6e-3),
    Key("membrane.law", "str", "neo-hookean", "",
        "tension law: neo-Hookean (2.14) or Hooke tau = Es (J_c - 1)",
        choices=("neo-hookean", "hooke")),
    Key("membrane.shear_modulus_N_m", "float", 6e-6, "N/m", "Es, membrane shear modulus",
        gt=0),
    Key("membrane.bending_modulus_J", "float", 6e-19, "J", "Eb, membrane bending modulus",
        ge=0),
    Key("membrane.prestretch", "float", 1.0, "",
        "stretch J_c of the membrane in its rest shape (1: stress-free)", gt=0),
    Key("drive.frequency_Hz", "float", _resonance, "Hz",
        "drive frequency f; \"resonance\" = c_out / (2 Lx); \"peak\" = the frequency of "
        "maximum acoustic energy with the capsule at t = 0 (searched from the resonance)",
        gt=0, auto="resonance", search="peak", default_doc='"resonance"'),
    Key("drive.amplitude_m", "float", 1e-11, "m", "u0, wall displacement amplitude", ge=0),
    Key("drive.phase_rad", "float", 0.0, "rad",
        "phi, phase of the top/bottom walls relative to left/right"),
    Key("flow.shear_rate_1_s", "float", 0.0, "1/s",
        "k of an imposed simple shear u = (k (y - y_c), 0) on the outer boundary"),
    Key("time.end_s", "float", 0.2, "s", "end time of the slow (membrane) dynamics", gt=0),
    Key("time.dt_s", "float", 1e-3, "s", "time step (initial step if adaptive)", gt=0),
    Key("time.adaptive", "bool", False, "",
        "error-controlled steps (TSAdapt basic on the BDF error estimate)"),
    Key("time.tolerance", "float", 1e-4, "",
        "local error tolerance of adaptive steps, relative to a0", gt=0),
    Key("time.scheme", "str", "bdf2", "",
        "time scheme of the membrane: variable-step BDF of order 2, 3 or 4, or implicit "
        "Euler", choices=("bdf2", "bdf3", "bdf4", "euler")),
    Key("time.dt_max_s", "float", _dt_max, "s", "largest adaptive step", gt=0,
        default_doc="max(dt, 0.5 / k) in shear, else max(dt, end / 20)"),
    Key("time.coupling", "str", "extrapolated", "",
        "acoustics in the time step: re-solved on every Newton iterate's mesh (implicit), "
        "solved once on the step's extrapolated mesh (extrapolated), or the start-of-step "
        "field carried with the mesh (partitioned: first order, unstable above ~2 ms "
        "steps and far less accurate in omega_tt; a comparison only)",
        choices=("implicit", "extrapolated", "partitioned")),
    Key("time.conserve_area", "bool", False, "",
        "after each step, dilate the membrane about its centroid to the area it enclosed "
        "at the start (the interior is incompressible; BDF2 steps lose area in "
        "proportion to time.tolerance): D, theta and the centroid are unchanged"),
    Key("time.until_steady", "bool", False, "",
        "end the run once D, theta and omega_tt have settled (time.steady_tolerance over "
        "time.steady_window_s), or at time.end_s"),
    Key("time.until_state", "bool", False, "",
        "end the run once its dynamical state (stable, swinging, tumbling, tank-treading, "
        "rotating: pcaps.observables.dynamical_state) is decided, or at time.end_s"),
    Key("time.steady_tolerance", "float", 1e-3, "",
        "steady when D, theta and omega_tt vary by less than this (relative) over the "
        "window", gt=0),
    Key("time.steady_window_s", "float", _steady_window, "s",
        "time window of the steady-state test", gt=0, default_doc="end / 10"),
    Key("mesh.order", "int", 3, "", "geometry and finite-element order of the mesh",
        choices=(1, 2, 3)),
    Key("mesh.interface_size_m", "float", _interface_size, "m",
        "element size along the capsule interface", gt=0, default_doc="2 pi a0 / 64"),
    Key("mesh.interface_layer_m", "float", _delta_inner, "m",
        f"thickness resolved on both sides of the interface ({_DELTA})", gt=0,
        default_doc="delta_in"),
    Key("mesh.interface_layer_cells", "int", 2, "",
        "number of P3 cells across the interface layer", ge=1),
    Key("mesh.wall_layer_thickness_m", "float", _two_delta_outer, "m",
        "thickness of the graded mesh layer along the cavity walls", gt=0,
        default_doc="2 delta_out"),
    Key("mesh.wall_layer_cells", "int", 4, "", "number of cells across the wall layer",
        ge=1),
    Key("mesh.wall_grading", "str", "anisotropic", "",
        "shape of the wall-layer cells: stretched along the wall, or isotropic",
        choices=("anisotropic", "isotropic")),
    Key("mesh.growth", "float", 1.25, "", "size ratio of neighbouring cells away from layers",
        gt=1, le=2),
    Key("mesh.bulk_size_m", "float", 4e-6, "m", "element size in the bulk", gt=0),
    Key("output.fields", "bool", True, "", "write fields.h5 + fields.xdmf"),
    Key("mesh_motion.interface_nodes", "str", "lagrangian", "",
        "membrane nodes: material points, or ALE nodes kept at equal arc length (the "
        "material slides through them)", choices=("lagrangian", "ale")),
    Key("mesh_motion.disc_radius_m", "float", 0.0, "m",
        "confine the mesh motion to the disc of this radius about the capsule centre, so "
        "that the acoustic operator outside is condensed once and a step refactors only "
        "the disc; 0: the whole of B' moves", ge=0),
    Key("mesh_motion.remesh", "bool", True, "",
        "remesh when the mesh quality drops; false: stop with a checkpoint instead"),
    Key("output.plots", "bool", True, "", "write plots/*.png"),
    Key("output.every", "int", 10, "",
        "time-dependent runs: write the fields (XDMF time series) every this many steps",
        ge=1),
    Key("solver.stokes", "str", _stokes_preset, "",
        "linear solver of the Stokes / streaming flow (pcaps.linalg.presets)",
        choices=tuple(STOKES_PRESETS),
        default_doc='"lu" with a membrane, else "schur"'),
    Key("solver.nonlinear", "str", "anderson", "",
        "nonlinear solve of a time step: fixed-point iterations on the frozen operator "
        "with Anderson mixing, plain (picard), or Jacobian-free Newton-Krylov "
        "(pcaps.timestepper)", choices=("anderson", "picard", "newton-krylov")),
)

#: The keys by dotted name.
KEYS: dict[str, Key] = {key.name: key for key in SCHEMA}

#: what a warm start's scene (``pcaps run --start-from``) must share with the run it
#: starts from (key prefixes): the mesh, the cavity, the capsule's rest shape and how
#: the mesh follows it
WARM_START_FIXED = ("scene.physics", "domain.", "capsule.", "mesh.", "mesh_motion.",
                    "membrane.law", "membrane.prestretch")

# Sections that hold keys, in file order, and every section name including parents.
_SECTIONS = tuple(dict.fromkeys(key.section for key in SCHEMA))
_SECTION_NAMES = frozenset(
    ".".join(parts[:i]) for parts in (s.split(".") for s in _SECTIONS) for i in
    range(1, len(parts) + 1)
)
_PROVENANCE = "provenance"


# ----------------------------------------------------------------- reading and sets


def _unknown(what: str, name: str, where: str) -> str:
    """Message for an unknown key or section, with the nearest known name."""
    message = f"unknown {what} '{name}' in {where}"
    if what == "section":
        match = difflib.get_close_matches(name, sorted(_SECTION_NAMES), n=1)
        if match:
            return f"{message}; did you mean '{match[0]}'?"
        return f"{message}; sections are: {', '.join(_SECTIONS)}"
    match = difflib.get_close_matches(name, list(KEYS), n=1)
    if not match:
        leaf = name.rpartition(".")[2]
        leaves = {key.leaf: key.name for key in SCHEMA}
        match = [leaves[m] for m in difflib.get_close_matches(leaf, list(leaves), n=1)]
    if match:
        return f"{message}; did you mean '{match[0]}'?"
    section = name.rpartition(".")[0]
    if section in _SECTION_NAMES:
        return f"{message}; [{section}] has: {', '.join(_children(section))}"
    return message


def _children(section: str) -> list[str]:
    """Names of the keys and subsections directly inside a section, in file order."""
    prefix = f"{section}."
    names = (key.name[len(prefix):].partition(".")[0]
             for key in SCHEMA if key.name.startswith(prefix))
    return list(dict.fromkeys(names))


def _flatten(
    data: Mapping[str, Any], where: str, errors: list[str]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split nested TOML data into dotted values and the provenance table."""
    given: dict[str, Any] = {}
    provenance: dict[str, Any] = {}

    def visit(table: Mapping[str, Any], prefix: str) -> None:
        for leaf, value in table.items():
            name = f"{prefix}.{leaf}" if prefix else str(leaf)
            if name in KEYS:
                given[name] = value
            elif name in _SECTION_NAMES:
                if isinstance(value, Mapping):
                    visit(value, name)
                else:
                    errors.append(f"'{name}' in {where} must be a table [{name}]; "
                                  f"got {_got(value)}")
            elif isinstance(value, Mapping):
                errors.append(_unknown("section", name, where))
            else:
                errors.append(_unknown("key", name, where))

    for name, value in data.items():
        if name == _PROVENANCE:
            if isinstance(value, Mapping):
                provenance = dict(value)
            else:
                errors.append(f"'{_PROVENANCE}' in {where} must be a table; got {_got(value)}")
        else:
            visit({name: value}, "")
    return given, provenance


_OPS: dict[type, Any] = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
        ast.Div: operator.truediv, ast.Pow: operator.pow, ast.USub: operator.neg,
        ast.UAdd: operator.pos}


def arithmetic(text: str) -> float | None:
    """Return the value of an arithmetic expression of numbers and ``pi`` (else None).

    ``5*pi/64``, ``pi/2``, ``-pi``, ``2**-1*pi``: what ``--set`` and ``--vary`` accept for
    a number besides TOML's own numbers.  Not collective.
    """
    if "pi" not in text or not re.fullmatch(r"[0-9.eE+\-*/() pi]+", text):
        return None
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError:
        return None

    def value(node: ast.AST) -> float:
        if isinstance(node, ast.Expression):
            return value(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)):
            return float(node.value)
        if isinstance(node, ast.Name) and node.id == "pi":
            return math.pi
        if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
            return _OPS[type(node.op)](value(node.left), value(node.right))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _OPS:
            return _OPS[type(node.op)](value(node.operand))
        raise ValueError(text)

    try:
        return value(tree)
    except (ValueError, ZeroDivisionError, OverflowError):
        return None


def _parse_value(text: str) -> Any:
    """Parse a ``--set`` value as TOML when it parses, else keep the bare string."""
    if "\n" in text or "\r" in text:
        return text
    try:
        parsed = tomllib.loads(f"value = {text}")
    except tomllib.TOMLDecodeError:
        return text
    return parsed["value"] if list(parsed) == ["value"] else text


def _override_items(overrides: str | Sequence[str] | Mapping[str, Any],
                    errors: list[str]) -> Iterator[tuple[str, str, Any, str]]:
    """Yield (name, where, value, raw text) of ``--set`` strings or a mapping."""
    if isinstance(overrides, Mapping):
        for name, value in overrides.items():
            text = value if isinstance(value, str) else repr(value)
            parsed = _parse_value(value.strip()) if isinstance(value, str) else value
            yield str(name).strip(), f"override {name!r}: {value!r}", parsed, text
        return
    for text in [overrides] if isinstance(overrides, str) else overrides:
        name, sep, raw = str(text).partition("=")
        name = name.strip()
        if not sep or not name:
            errors.append(f"malformed --set {text!r}: expected section.key=value, "
                          "e.g. --set capsule.radius_m=4e-6")
            continue
        yield name, f"--set {text!r}", _parse_value(raw.strip()), raw


def _apply_overrides(
    overrides: str | Sequence[str] | Mapping[str, Any],
    given: dict[str, Any],
    origin: dict[str, str],
    errors: list[str],
) -> None:
    """Parse ``section.key=value`` strings (or a mapping) into ``given``, reporting bad ones."""
    for name, where, value, raw in _override_items(overrides, errors):
        if name in _SECTION_NAMES:
            errors.append(f"{where} names the section [{name}], not a key; it has: "
                          f"{', '.join(_children(name))}")
            continue
        if name not in KEYS:
            errors.append(_unknown("key", name, where))
            continue
        kind = KEYS[name].kind
        if kind == "float" and isinstance(value, str):
            number = arithmetic(value)       # drive.phase_rad=5*pi/64, as --vary takes it
            value = number if number is not None else value
        if kind == "str" and not isinstance(value, str):
            value = raw.strip()  # scene.name=2024 means the name "2024"
        elif kind == "str_list" and isinstance(value, str):
            value = [item.strip() for item in value.split(",") if item.strip()]
        given[name] = value
        origin[name] = f"from {where}"


# ------------------------------------------------------------------- resolution


class _Partial:
    """The scene while it is resolved: explicit values, defaults on demand."""

    def __init__(self, given: Mapping[str, Any], origin: Mapping[str, str], where: str,
                 stem: str, errors: list[str]) -> None:
        self.given, self.origin, self.where = given, origin, where
        self.stem, self.errors = stem, errors
        self.values: dict[str, Any] = {}
        self._bad: set[str] = set()
        self._busy: set[str] = set()

    def __getitem__(self, name: str) -> Any:
        if name in self.values:
            return self.values[name]
        if name in self._bad:
            raise _Unavailable(name)
        if name in self._busy:
            raise RuntimeError(f"the default of scene key {name!r} depends on itself")
        key = KEYS[name]
        value = self.given.get(name, key.default)
        explicit = name in self.given and not (
            isinstance(value, str) and value in (key.auto, key.search))
        if not explicit:
            value = key.default
        self._busy.add(name)
        try:
            if callable(value):
                value = value(self)
            value = key.check(value)
        except _Invalid as exc:
            self._bad.add(name)
            place = self.origin.get(name, f"in {self.where}") if explicit else (
                f"in {self.where} (default)")
            self.errors.append(f"'{name}' {place} {exc}")
            raise _Unavailable(name) from None
        finally:
            self._busy.discard(name)
        self.values[name] = value
        return value


def _check_physics(r: _Partial, where: str) -> list[str]:
    physics = r["scene.physics"]
    key = "'scene.physics' in " + where
    errors = [f"{key} lists {p!r} {physics.count(p)} times; list each physics once"
              for p in dict.fromkeys(physics) if physics.count(p) > 1]
    for needs, needed in (("streaming", "acoustics"), ("mesh_motion", "membrane")):
        if needs in physics and needed not in physics:
            errors.append(f"{key}: {needs!r} requires {needed!r}; add it or remove {needs!r}")
    if "membrane" in physics and r["capsule.kind"] != "elastic":
        errors.append(f"{key}: 'membrane' requires 'capsule.kind' = \"elastic\"; "
                      f"got {r['capsule.kind']!r}")
    return errors


def _check_time(r: _Partial, where: str) -> list[str]:
    dt, end = r["time.dt_s"], r["time.end_s"]
    if dt > end:
        return [f"'time.dt_s' in {where} must be <= 'time.end_s' = {end!r}; got {dt!r}"]
    return []


def _check_walls(r: _Partial, where: str) -> list[str]:
    half = min(_lengths(r)) / 2.0
    layer = r["domain.wall_layer_m"]
    if layer >= half:
        return [f"'domain.wall_layer_m' in {where} must be < half the smaller cavity side "
                f"'domain.size_m' ({half!r} m); got {layer!r}"]
    return []


def _check_capsule(r: _Partial, where: str) -> list[str]:
    if r["capsule.kind"] == "none":
        return []
    a1, a2 = _semi_axes(r)
    errors = []
    layer = r["mesh.interface_layer_m"]
    if not layer < a2 / 2.0:
        errors.append(
            f"'mesh.interface_layer_m' in {where} must be < a2/2 = {a2 / 2.0!r} m, half the "
            "minor semi-axis 'capsule.radius_m' * sqrt('capsule.aspect_ratio'); "
            f"got {layer!r}")
    (lx, ly), (cx, cy) = _lengths(r), r["capsule.center_m"]
    need = r["domain.wall_layer_m"] + 2.0 * layer
    gaps = {"left": cx - a1, "right": lx - cx - a1, "bottom": cy - a1, "top": ly - cy - a1}
    wall, gap = min(gaps.items(), key=lambda item: item[1])
    if not gap > need:
        errors.append(
            f"capsule does not fit in the cavity in {where}: with 'capsule.radius_m' = "
            f"{r['capsule.radius_m']!r} (major semi-axis a1 = {a1:.4g} m) at "
            f"'capsule.center_m' = {[cx, cy]!r} it leaves {gap:.4g} m to the {wall} wall "
            f"of 'domain.size_m' = {r['domain.size_m']!r}; it needs more than "
            f"'domain.wall_layer_m' + 2 'mesh.interface_layer_m' = {need:.4g} m")
    radius = r["mesh_motion.disc_radius_m"]
    if radius > 0 and not radius >= 1.5 * a1:
        errors.append(
            f"'mesh_motion.disc_radius_m' in {where} must be 0 (the whole of B' moves) or at "
            f"least 1.5 a1 = {1.5 * a1:.4g} m, 1.5 times the major semi-axis, so that the "
            f"deformed capsule and its interface layers stay inside the moving disc; got "
            f"{radius!r}")
    return errors


_CROSS_CHECKS: tuple[Callable[[_Partial, str], list[str]], ...] = (
    _check_physics, _check_time, _check_walls, _check_capsule,
)


def _derived(r: _Partial) -> dict[str, float]:
    lx, ly = _lengths(r)
    a1, a2 = _semi_axes(r)
    return {
        "frequency_Hz": r["drive.frequency_Hz"],
        "omega_rad_s": _omega(r),
        "delta_outer_m": _delta(r, "outer"),
        "delta_inner_m": _delta(r, "inner"),
        "Lx_m": lx,
        "Ly_m": ly,
        "a1_m": a1,
        "a2_m": a2,
    }


def _resolve(given: dict[str, Any], origin: dict[str, str], errors: list[str], *,
             where: str, stem: str, source: Path | None, provenance: dict[str, Any],
             overridden: bool) -> Scene:
    """Validate and resolve dotted values into a Scene, or raise every error found."""
    r = _Partial(given, origin, where, stem, errors)
    for name in [*(n for n in KEYS if n in given), *(n for n in KEYS if n not in given)]:
        try:
            r[name]
        except _Unavailable:
            pass
    place = f"{where} (with --set overrides)" if overridden else where
    for check in _CROSS_CHECKS:
        try:
            errors.extend(check(r, place))
        except _Unavailable:
            pass
    if errors:
        raise SceneError(errors)
    return Scene(r.values, _derived(r), source=source, provenance=provenance,
                 given=given, origin=origin, stem=stem)


# ---------------------------------------------------------------------- the scene


class Scene(Mapping[str, Any]):
    """A validated scene with every value resolved.

    A read-only mapping from dotted key names to values: ``scene["capsule.radius_m"]``.
    Number keys hold floats, ``drive.frequency_Hz`` holds the frequency in Hz even
    when the file says ``"resonance"``, and derived defaults hold their values.
    Build scenes with :func:`load_scene` or :func:`scene_from_dict`.

    Parameters
    ----------
    values : mapping
        Every key of :data:`SCHEMA` to its validated value.
    derived : mapping
        Derived quantities (see :attr:`derived`).
    source : pathlib.Path, optional
        The scene file.
    provenance : mapping, optional
        The ``[provenance]`` table of the file, if any.
    given : mapping, optional
        The explicit (file and ``--set``) values, before defaults.
    origin : mapping, optional
        Where each ``--set`` value came from, for error messages.
    stem : str, optional
        Default of ``scene.name``.

    Attributes
    ----------
    derived : dict of str to float
        ``frequency_Hz``, ``omega_rad_s``, ``delta_outer_m`` and ``delta_inner_m``
        (viscous boundary layers ``sqrt(2 mu / (rho omega))``), ``Lx_m``, ``Ly_m``,
        and the semi-axes ``a1_m = a0/sqrt(alpha0)`` (major) and
        ``a2_m = a0 sqrt(alpha0)`` of the equal-area rest ellipse.
    source : pathlib.Path or None
        The scene file, or None for a scene built from a dict without one.
    provenance : dict
        The ``[provenance]`` table of the file (empty if it has none).
    """

    def __init__(self, values: Mapping[str, Any], derived: Mapping[str, float], *,
                 source: Path | None = None, provenance: Mapping[str, Any] | None = None,
                 given: Mapping[str, Any] | None = None,
                 origin: Mapping[str, str] | None = None, stem: str = "scene") -> None:
        self._values = {name: values[name] for name in KEYS}
        self.derived = dict(derived)
        self.source = source
        self.provenance = dict(provenance or {})
        self._given = dict(given if given is not None else self._values)
        self._origin = dict(origin or {})
        self._stem = stem

    def __getitem__(self, name: str) -> Any:
        if name not in self._values:
            raise KeyError(_unknown("key", name, f"scene {self.name!r}"))
        value = self._values[name]
        return list(value) if isinstance(value, list) else value

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        source = str(self.source) if self.source is not None else None
        return f"Scene({self.name!r}, source={source!r})"

    @classmethod
    def load(cls, path: str | os.PathLike[str], overrides: Sequence[str] = ()) -> Scene:
        """Read, override and validate a scene file (:func:`load_scene`)."""
        return load_scene(path, overrides)

    @property
    def name(self) -> str:
        """The scene's name (``scene.name``; the file stem by default)."""
        return self._values["scene.name"]

    @property
    def physics(self) -> tuple[str, ...]:
        """The physics switched on (``scene.physics``)."""
        return tuple(self._values["scene.physics"])

    def requested(self, name: str) -> Any:
        """Return the value the file or ``--set`` gave for ``name`` (None when not given).

        ``scene.requested("drive.frequency_Hz") == "peak"`` asks for a run-time search
        (the scene itself holds the starting value).
        """
        return self._given.get(name)

    @property
    def explicit(self) -> frozenset[str]:
        """The keys set by the file or by ``--set``; the others hold defaults."""
        return frozenset(self._given)

    def as_dict(self) -> dict[str, Any]:
        """Return every resolved value as a nested dict, one table per section.

        Returns
        -------
        dict
            For example ``{"capsule": {"radius_m": 3.1e-06, ...}, "fluid":
            {"outer": {...}, "inner": {...}}, ...}``; a fresh copy.
        """
        nested: dict[str, Any] = {}
        for key in SCHEMA:
            table = nested
            for part in key.section.split("."):
                table = table.setdefault(part, {})
            table[key.leaf] = self[key.name]
        return nested

    def with_overrides(self, overrides: Sequence[str] | Mapping[str, Any]) -> Scene:
        """Return the scene with ``--set`` overrides applied and defaults re-derived.

        Parameters
        ----------
        overrides : sequence of str, or mapping
            ``section.key=value`` strings, as for :func:`load_scene`, or a mapping of
            keys to values (``{"drive.phase_rad": 0.5, "time.end_s": 0.01}``; a string
            value is read as ``--set`` reads it, so ``"5*pi/64"`` is a number).

        Returns
        -------
        Scene
            A new scene; derived defaults (boundary layers, resonance, centre) follow
            the new values unless the original scene set them explicitly.

        Raises
        ------
        SceneError
            If an override is malformed or the result is invalid.
        """
        given, origin = dict(self._given), dict(self._origin)
        errors: list[str] = []
        _apply_overrides(overrides, given, origin, errors)
        where = str(self.source) if self.source is not None else f"scene {self._stem!r}"
        return _resolve(given, origin, errors, where=where, stem=self._stem,
                        source=self.source, provenance=self.provenance,
                        overridden=bool(overrides))

    def to_toml(self, provenance: Mapping[str, Any] | None = None) -> str:
        """Write the resolved scene as TOML text that :func:`load_scene` reads back.

        Parameters
        ----------
        provenance : mapping, optional
            Written first as a ``[provenance]`` table (version, git commit, command
            line, PETSc options, date, ...). Values may be str, bool, int, float,
            dates and times, paths (written as strings), lists and nested mappings;
            None values are left out. Without it there is no such table.

        Returns
        -------
        str
            TOML with one table per section; each key carries a comment with its
            description and unit, marked ``default`` where the scene did not set it.
            Floats are written with ``repr`` and read back exactly.
        """
        lines = [f"# pcaps scene {self.name!r}, resolved: every value the run used."]
        if self.source is not None:
            lines.append(f"# Resolved from {self.source}.")
        if provenance is not None:
            _write_table(lines, [_PROVENANCE], provenance)
        for section in _SECTIONS:
            lines += ["", f"[{section}]"]
            for key in SCHEMA:
                if key.section != section:
                    continue
                note = key.doc + (f" [{key.unit}]" if key.unit else "")
                if key.name not in self._given:
                    note += "; default"
                value = self._values[key.name]
                if key.search is not None and self.requested(key.name) == key.search:
                    value = key.search
                    note += f"; searched from {self._values[key.name]!r} at run time"
                lines.append(f"{key.leaf} = {_toml_value(value)}  # {note}")
        return "\n".join(lines) + "\n"


# -------------------------------------------------------------------- TOML writer

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_TO_ESCAPE = re.compile(r'["\\\x00-\x1f\x7f]')
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f",
            "\r": "\\r"}


def _toml_string(text: str) -> str:
    def escape(match: re.Match[str]) -> str:
        char = match.group()
        return _ESCAPES.get(char, f"\\u{ord(char):04X}")

    return '"' + _TO_ESCAPE.sub(escape, text) + '"'


def _toml_key(key: Any) -> str:
    key = str(key)
    return key if _BARE_KEY.fullmatch(key) else _toml_string(key)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (datetime.date, datetime.time)):
        return value.isoformat()
    if isinstance(value, os.PathLike):
        return _toml_string(os.fspath(value))
    if isinstance(value, Mapping):
        items = ", ".join(f"{_toml_key(k)} = {_toml_value(v)}"
                          for k, v in value.items() if v is not None)
        return "{" + items + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(item) for item in value) + "]"
    raise TypeError(f"cannot write a {type(value).__name__} as a TOML value: {value!r}")


def _write_table(lines: list[str], path: list[str], table: Mapping[str, Any]) -> None:
    lines += ["", "[" + ".".join(_toml_key(part) for part in path) + "]"]
    for key, value in table.items():
        if value is not None and not isinstance(value, Mapping):
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    for key, value in table.items():
        if isinstance(value, Mapping):
            _write_table(lines, [*path, str(key)], value)


# ----------------------------------------------------------------------- public API


def scene_from_dict(
    data: Mapping[str, Any],
    name: str = "scene",
    overrides: Sequence[str] = (),
    source: str | os.PathLike[str] | None = None,
) -> Scene:
    """Validate nested scene data (as read from TOML) and resolve every value.

    Parameters
    ----------
    data : mapping
        Nested tables, ``{"capsule": {"radius_m": 3.1e-6}, ...}``. A ``provenance``
        table is accepted and kept in :attr:`Scene.provenance`, never validated.
    name : str, optional
        Default of ``scene.name``.
    overrides : sequence of str, optional
        ``section.key=value`` strings (``--set``); the value is parsed as a TOML
        value when it parses (``1e-6``, ``"rigid"``, ``[1, 2]``, ``true``), else
        taken as a bare string; a bare string for a list-of-strings key is split on
        commas (``scene.physics=acoustics,streaming``), and a string key takes the
        text as written (``scene.name=2024``). Overrides win over ``data``.
    source : str or path-like, optional
        The file the data came from, named in error messages.

    Returns
    -------
    Scene
        The resolved scene.

    Raises
    ------
    SceneError
        Listing, one per line, every unknown key or section (with the nearest known
        name), wrong type, out-of-range value, bad choice, malformed override and
        broken cross-key rule.
    """
    path = Path(source) if source is not None else None
    where = str(source) if source is not None else f"scene {name!r}"
    errors: list[str] = []
    given, provenance = _flatten(data, where, errors)
    origin: dict[str, str] = {}
    _apply_overrides(overrides, given, origin, errors)
    return _resolve(given, origin, errors, where=where, stem=name, source=path,
                    provenance=provenance, overridden=bool(overrides))


def load_scene(path: str | os.PathLike[str], overrides: Sequence[str] = ()) -> Scene:
    """Read, validate and resolve a TOML scene file.

    Pure Python and local: no MPI, no PETSc, no files other than ``path``.

    Parameters
    ----------
    path : str or path-like
        The scene file; its stem is the default ``scene.name``.
    overrides : sequence of str, optional
        ``section.key=value`` strings from ``--set``; see :func:`scene_from_dict`.

    Returns
    -------
    Scene
        The resolved scene, with :attr:`Scene.source` set to ``path``.

    Raises
    ------
    SceneError
        If the file is missing or unreadable, is not valid TOML (the message gives
        the line), or holds invalid values; see :func:`scene_from_dict`.
    """
    file = Path(path)
    try:
        with file.open("rb") as stream:
            data = tomllib.load(stream)
    except FileNotFoundError:
        raise SceneError(f"scene file not found: {path}") from None
    except OSError as exc:
        raise SceneError(f"cannot read scene file {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"TOML syntax error in {path}: {exc}") from None
    except UnicodeDecodeError as exc:
        raise SceneError(f"scene file {path} is not UTF-8 text: {exc}") from None
    return scene_from_dict(data, name=file.stem, overrides=overrides, source=path)


def schema_markdown() -> str:
    """Describe every scene key as a Markdown table, for the documentation.

    Returns
    -------
    str
        One row per key: name, default, allowed values and description.
    """
    rows = ["| key | default | allowed | meaning |", "|---|---|---|---|"]
    for key in SCHEMA:
        default = key.default_doc or _toml_value(key.default)
        rows.append(f"| `{key.name}` | {default} | {key.allowed()} | {key.doc} |")
    return "\n".join(rows) + "\n"
