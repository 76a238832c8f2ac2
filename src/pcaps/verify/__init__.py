"""Verification studies run by ``pcaps verify NAME`` (and, at small sizes, by the tests).

Each study returns a list of case dictionaries in the shape of docs/design.md section 5:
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


#: Verification studies by name, and the module whose ``run(comm, quick)`` runs each.
STUDIES = {"fem": "pcaps.verify.fem", "acoustics": "pcaps.verify.acoustics",
           "streaming": "pcaps.verify.streaming", "rigid": "pcaps.verify.streaming_scene",
           "rayleigh": "pcaps.verify.rayleigh", "membrane": "pcaps.verify.membrane",
           "shear": "pcaps.verify.shear", "capsule": "pcaps.verify.capsule",
           "reliability": "pcaps.verify.reliability", "fit": "pcaps.verify.fit",
           "fem3d": "pcaps.verify.fem3d", "cavity3d": "pcaps.verify.cavity3d"}


def run_study(name: str, comm=None, quick: bool = False) -> list[dict]:
    """Run the verification study ``name`` (collective) and return its cases."""
    import importlib

    if name not in STUDIES:
        raise KeyError(f"unknown verification study '{name}'; available: "
                       f"{', '.join(STUDIES)}")
    return importlib.import_module(STUDIES[name]).run(comm=comm, quick=quick)
