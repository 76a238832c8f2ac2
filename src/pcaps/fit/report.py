"""The report of ``pcaps fit``: ``fit.json`` (the contract for scripts), ``fit.md``, plots.

``fit.json``::

    {"parameters": {KEY: {"estimate", "stderr", "ci95": [lo, hi], "identifiable",
                          "start", "unit", "at_bound", "stderr_log"}},
     "correlation": {"keys": [...], "matrix": [[...]]},
     "singular_values": [...], "undetermined": [{"direction": {KEY: v}, "statement"}],
     "rows": [{"row", "settings", "observable", "t_s", "observed", "sigma", "fitted",
               "residual"}],
     "forward_runs", "forward_runs_started", "forward_runs_warm", "wall_s",
     "forward_wall_s", "noise_relative",
     "fd_step", "chi2", "dof", "s2", "known_sigma", "converged", "message", "history"}

A parameter that the data do not determine has ``"identifiable": false`` and null
``estimate``, ``stderr`` and ``ci95``: a number there would only repeat the start.  The
plots (``OUT/plots``): observed against fitted per row and observable, and the misfit
profile of each parameter.  Not collective.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from pcaps.fit.estimate import Estimate
from pcaps.fit.problem import FitProblem, difference

FIT_JSON = "fit.json"
FIT_MD = "fit.md"


def _statement(problem: FitProblem, est: Estimate, j: int) -> tuple[dict, str]:
    v = est.directions[j]
    keys = [p.key for p in problem.parameters]
    parts = {k: float(c) for k, c in zip(keys, v, strict=True) if abs(c) > 0.05}
    product = " * ".join(f"{k}^{c:+.2f}" for k, c in parts.items())
    log_width = (math.inf if est.singular_values[j] <= 0 else
                 est.quantile * math.sqrt(est.s2) / est.singular_values[j])
    width = math.exp(log_width) if log_width < 700 else math.inf
    names = ", ".join(k for k, c in parts.items() if c * c > 0.1)
    text = (f"{names} {'is' if names.count(',') == 0 else 'are'} not identifiable from "
            f"these data: the product {product} is not determined (its 95 % interval "
            + ("is unbounded" if not math.isfinite(width) else f"spans a factor {width:.3g}"
               f" either way") + "); measure at more settings or fix one of them")
    return parts, text


def _parameters(problem: FitProblem, est: Estimate) -> dict:
    out = {}
    se = est.stderr_log
    for i, p in enumerate(problem.parameters):
        ok = bool(est.identifiable[i])
        value = math.exp(est.z[i])
        out[p.key] = {
            "estimate": value if ok else None,
            "stderr": value * se[i] if ok else None,
            "stderr_log": float(se[i]) if ok else None,
            "ci95": ([value * math.exp(-est.quantile * se[i]),
                      value * math.exp(est.quantile * se[i])] if ok else None),
            "identifiable": ok, "start": p.start, "unit": p.unit,
            "bounds": [p.lower, p.upper if math.isfinite(p.upper) else None],
            "at_bound": bool(est.at_bound[i])}
    return out


def _rows(problem: FitProblem, est: Estimate) -> list[dict]:
    out = []
    for (row_index, name, k), r in zip(problem.labels(), est.residual, strict=True):
        row = problem.observations.rows[[x.index for x in problem.observations.rows]
                                        .index(row_index)]
        observed = row.observed[name][k]
        sigma = problem.sigma(row, name, k)
        fitted = observed + r * sigma
        out.append({"row": row_index + 1, "settings": row.settings, "observable": name,
                    "t_s": None if row.times is None else row.times[k],
                    "observed": observed, "sigma": row.sigma[name][k],
                    "scale": sigma, "fitted": fitted,
                    "residual": difference(name, fitted, observed)})
    return out


def write_report(problem: FitProblem, est: Estimate, forward, profiles: list[dict], *,
                 noise: float, wall_s: float) -> dict:
    """Write ``fit.json``, ``fit.md`` and the plots; return ``fit.json``'s contents."""
    keys = [p.key for p in problem.parameters]
    undetermined = []
    for j in est.undetermined:
        direction, text = _statement(problem, est, j)
        undetermined.append({"direction": direction, "statement": text})
    corr = est.correlation()
    data = {
        "parameters": _parameters(problem, est),
        "correlation": {"keys": keys, "matrix": [[None if not np.isfinite(c) else float(c)
                                                  for c in line] for line in corr]},
        "singular_values": [float(s) for s in est.singular_values],
        "undetermined": undetermined,
        "rows": _rows(problem, est),
        "forward_runs": forward.count, "forward_runs_started": forward.started,
        "forward_runs_warm": forward.warm_count,
        "wall_s": wall_s, "forward_wall_s": forward.wall_total(),
        "noise_relative": noise, "fd_step": est.fd_step, "chi2": est.chi2, "dof": est.dof,
        "s2": est.s2, "known_sigma": problem.known_sigma, "converged": est.converged,
        "iterations": est.iterations, "message": est.message, "history": est.history,
        "profiles": profiles,
    }
    outdir = problem.outdir
    tmp = outdir / (FIT_JSON + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, default=float))
    os.replace(tmp, outdir / FIT_JSON)
    (outdir / FIT_MD).write_text(markdown(problem, data))
    from pcaps.fit.plots import plot_fit

    data["plots"] = [str(p) for p in plot_fit(problem, data)]
    return data


def _g(value) -> str:
    return "-" if value is None else f"{value:.4g}"


def markdown(problem: FitProblem, data: dict) -> str:
    """Return the human-readable report ``fit.md``."""
    lines = [f"# pcaps fit: {problem.scene_path.name} against {problem.observations.path.name}",
             "", f"{data['message']}.", "",
             f"{data['forward_runs']} forward runs ({data['forward_runs_started']} run by "
             f"this command, {data['forward_runs_warm']} started from an earlier run's "
             f"state), {data['wall_s']:.0f} s wall, {data['forward_wall_s']:.0f} s of "
             f"run time; chi2 {data['chi2']:.4g} with {data['dof']} degrees of freedom; "
             + ("standard deviations from the data (s^2 = 1)" if data["known_sigma"] else
                f"no standard deviations in the data: the noise level (a common relative "
                f"error, s^2 = {data['s2']:.3g}) is estimated from the residuals")
             + f"; forward-run noise {data['noise_relative']:.2g} relative, finite-difference "
             f"step {data['fd_step']:.3g}.", "",
             "| parameter | estimate | std. error | 95 % interval | start |",
             "|---|---|---|---|---|"]
    for key, p in data["parameters"].items():
        ci = "-" if p["ci95"] is None else f"[{p['ci95'][0]:.4g}, {p['ci95'][1]:.4g}]"
        est = _g(p["estimate"]) if p["identifiable"] else "not identifiable"
        lines.append(f"| {key} ({p['unit']}) | {est}{' (at a bound)' if p['at_bound'] else ''}"
                     f" | {_g(p['stderr'])} | {ci} | {p['start']:.4g} |")
    for u in data["undetermined"]:
        lines += ["", f"**{u['statement']}.**"]
    keys = data["correlation"]["keys"]
    lines += ["", "Correlation:", "", "| | " + " | ".join(keys) + " |",
              "|---" * (len(keys) + 1) + "|"]
    for key, line in zip(keys, data["correlation"]["matrix"], strict=True):
        lines.append(f"| {key} | " + " | ".join(_g(c) for c in line) + " |")
    lines += ["", "Singular values of the scaled Jacobian: "
              + ", ".join(f"{s:.3g}" for s in data["singular_values"]), "",
              "| row | settings | observable | t (s) | observed | fitted | residual |",
              "|---|---|---|---|---|---|---|"]
    for r in data["rows"]:
        settings = ", ".join(f"{k}={v}" for k, v in r["settings"].items())
        lines.append(f"| {r['row']} | {settings} | {r['observable']} | {_g(r['t_s'])} | "
                     f"{r['observed']:.4g} | {r['fitted']:.4g} | {r['residual']:.3g} |")
    return "\n".join(lines) + "\n"


def read_fit(outdir: str | os.PathLike[str]) -> dict:
    """Read a fit folder's ``fit.json`` (not collective)."""
    return json.loads((Path(outdir) / FIT_JSON).read_text())
