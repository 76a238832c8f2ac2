"""Verification studies run by ``pcaps verify NAME`` (and, at small sizes, by the tests).

Each study returns a list of case dictionaries in the shape of DESIGN.md section 5:
a convergence case carries ``h``, ``errors``, ``rate`` (least-squares fit) and
``expected``; a comparison case carries ``value``, ``reference``, ``rel_error`` and
``tolerance``; every case has ``name`` and ``passed``.
"""

from __future__ import annotations

import numpy as np


def fitted_rate(h, errors) -> float:
    """Least-squares slope of log(error) against log(h)."""
    h = np.log(np.asarray(h, float))
    e = np.log(np.asarray(errors, float))
    return float(np.polyfit(h, e, 1)[0])


def convergence_case(name: str, h, errors, expected: float, slack: float = 0.2,
                     **extra) -> dict:
    """Build a convergence case; it passes when the fitted rate is >= expected - slack."""
    rate = fitted_rate(h, errors)
    case = {"name": name, "h": [float(v) for v in h], "errors": [float(v) for v in errors],
            "rate": rate, "expected": float(expected), "min_rate": float(expected - slack),
            "passed": bool(rate >= expected - slack)}
    case.update(extra)
    return case


def comparison_case(name: str, value: float, reference: float, tolerance: float,
                    absolute: bool = False, **extra) -> dict:
    """Build a comparison case; relative error (or absolute when ``absolute``) <= tolerance."""
    err = abs(value - reference)
    rel = err if absolute or reference == 0 else err / abs(reference)
    case = {"name": name, "value": float(value), "reference": float(reference),
            "rel_error": float(rel), "tolerance": float(tolerance),
            "passed": bool(rel <= tolerance)}
    if absolute or reference == 0:
        case["error_kind"] = "absolute"
    case.update(extra)
    return case


STUDIES = ("fem", "acoustics", "streaming", "rigid", "shear", "rayleigh", "membrane")


def run_study(name: str, comm=None, quick: bool = False) -> list[dict]:
    """Run the verification study ``name`` (collective) and return its cases."""
    if name == "fem":
        from pcaps.verify.fem import run

        return run(comm=comm, quick=quick)
    if name == "acoustics":
        from pcaps.verify.acoustics import run as run_acoustics

        return run_acoustics(comm=comm, quick=quick)
    if name == "streaming":
        from pcaps.verify.streaming import run as run_streaming

        return run_streaming(comm=comm, quick=quick)
    if name == "rigid":
        from pcaps.verify.streaming_scene import run as run_rigid

        return run_rigid(comm=comm, quick=quick)
    if name == "rayleigh":
        from pcaps.verify.rayleigh import run as run_rayleigh

        return run_rayleigh(comm=comm, quick=quick)
    if name == "membrane":
        from pcaps.verify.membrane import run as run_membrane

        return run_membrane(comm=comm, quick=quick)
    if name == "shear":
        from pcaps.verify.shear import run as run_shear

        return run_shear(comm=comm, quick=quick)
    raise KeyError(f"unknown verification study '{name}'; available: {', '.join(STUDIES)}")
