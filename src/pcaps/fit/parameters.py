"""The free parameters of ``pcaps fit``: ``--free KEY[=LO:HI],...``, estimated in logs.

A free parameter is a positive scene key of type float (a modulus, a viscosity, the
drive amplitude).  It is estimated as ``z = ln(value)``: the moduli of a cell span
decades, a relative error is what is known about them, and a step in ``z`` can never make
one negative.  Its start is the scene's value (with ``--set``), its bounds optional
(``membrane.shear_modulus_N_m=1e-6:1e-4``).  Not collective.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pcaps.scene import KEYS, SceneError, arithmetic


@dataclass(frozen=True)
class Parameter:
    """One free parameter: its scene key, start value, bounds and unit."""

    key: str
    start: float
    lower: float = 0.0
    upper: float = math.inf
    unit: str = ""

    @property
    def log_bounds(self) -> tuple[float, float]:
        """The bounds of ``z = ln(value)``."""
        return (math.log(self.lower) if self.lower > 0 else -math.inf,
                math.log(self.upper) if math.isfinite(self.upper) else math.inf)

    def setting(self, value: float) -> str:
        """Return the ``--set`` text that gives this parameter ``value``."""
        return f"{self.key}={value!r}"


def _bound(text: str, what: str, errors: list[str]) -> float | None:
    text = text.strip()
    if text == "":
        return None
    value = arithmetic(text)
    try:
        value = float(text) if value is None else value
    except ValueError:
        errors.append(f"{what}: {text!r} is not a number")
        return None
    return value


def parse_free(texts: list[str], scene) -> list[Parameter]:
    """Parse the ``--free`` options against ``scene``; SceneError naming every problem.

    Parameters
    ----------
    texts : list of str
        The ``--free`` values; each a comma-separated list of ``KEY`` or ``KEY=LO:HI``.
    scene : pcaps.scene.Scene
        The scene (with ``--set``): the start values.
    """
    errors: list[str] = []
    items = [t.strip() for text in texts for t in text.split(",") if t.strip()]
    if not items:
        errors.append("pcaps fit needs --free KEY[=LO:HI],..., e.g. --free "
                      "membrane.shear_modulus_N_m,fluid.inner.viscosity_Pa_s")
    out: list[Parameter] = []
    for item in items:
        key, sep, bounds = item.partition("=")
        key = key.strip()
        what = f"--free {item!r}"
        if key not in KEYS:
            errors.append(f"{what}: unknown key '{key}'")
            continue
        if KEYS[key].kind != "float":
            errors.append(f"{what}: '{key}' is a {KEYS[key].kind}; a free parameter is a "
                          f"positive number (a modulus, a viscosity, an amplitude)")
            continue
        if any(p.key == key for p in out):
            errors.append(f"{what}: '{key}' is free twice")
            continue
        start = scene[key]
        if not isinstance(start, (int, float)) or not start > 0:
            errors.append(f"{what}: its start value (the scene's {key} = {start!r}) must be "
                          f"> 0: parameters are estimated in logarithms; set a start with "
                          f"--set {key}=VALUE")
            continue
        lo, hi = 0.0, math.inf
        if sep:
            low_text, colon, high_text = bounds.partition(":")
            if not colon:
                errors.append(f"{what}: bounds are written LO:HI (either may be empty)")
                continue
            lo_v = _bound(low_text, f"{what}, lower bound", errors)
            hi_v = _bound(high_text, f"{what}, upper bound", errors)
            lo = lo if lo_v is None else lo_v
            hi = hi if hi_v is None else hi_v
            if lo < 0 or not lo < hi:
                errors.append(f"{what}: the bounds must satisfy 0 <= LO < HI")
                continue
            if not lo < start < hi:
                errors.append(f"{what}: the bounds exclude the start value {start:g} (the "
                              f"scene's {key}; change it with --set {key}=VALUE)")
                continue
        out.append(Parameter(key, float(start), float(lo), float(hi), KEYS[key].unit))
    if errors:
        raise SceneError(errors)
    return out
