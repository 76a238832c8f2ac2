"""``pcaps fit --design``: which experiments pin down the free parameters.

``CANDIDATES.csv`` lists candidate experiments, one per row: setting columns (scene keys,
as in an observation file) and a ``sigma_<name>`` column for each observable that would
be measured -- an absolute standard deviation, or a percentage of the predicted value
(``1%``).  At the nominal point (the scene's values of the free parameters) each
candidate's sensitivities ``d observable / d ln(parameter)`` are computed by forward
differences (``n + 1`` forward runs per candidate, in parallel); for every set of
``--choose K`` candidates the Fisher information ``sum J^T J`` (``J`` scaled by the
sigmas) gives the expected standard errors of ``ln(parameter)`` -- relative standard
errors -- and which parameters that set cannot determine (the rule of
:mod:`pcaps.fit.estimate`).  The sets are ranked by their largest relative standard
error.  ``OUT/design.json`` and ``OUT/design.md`` hold the ranking.  Not collective.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcaps.fit.estimate import _judge
from pcaps.fit.forward import ForwardRuns, Request
from pcaps.fit.observations import OBSERVABLES, Row, _classify, _number, _read_csv
from pcaps.fit.parameters import Parameter, parse_free
from pcaps.scene import SceneError, arithmetic

#: the most sets ranked (the combinations of K of the candidates)
MAX_SETS = 5000


@dataclass
class Candidate:
    """A candidate experiment: its row and the sigma of each observable.

    A sigma is absolute, or relative to the predicted value when ``relative[name]``.
    """

    row: Row
    sigma: dict[str, float]
    relative: dict[str, bool]


def read_candidates(path: Path) -> list[Candidate]:
    """Read and check a candidates file; SceneError naming every problem."""
    header, raw = _read_csv(path, "--design")
    errors: list[str] = []
    settings = [k for k in _classify([h for h in header if not h.startswith("sigma_")],
                                     path, errors)]
    names = [h[6:] for h in header if h.startswith("sigma_")]
    for n in names:
        if n not in OBSERVABLES:
            errors.append(f"{path}: column 'sigma_{n}': unknown observable "
                          f"({', '.join(OBSERVABLES)})")
    if not names:
        errors.append(f"{path}: no sigma_<name> column: say what would be measured and how "
                      f"well (sigma_D = 0.002 or 1%)")
    out = []
    for i, line in enumerate(raw):
        where = f"{path}, row {i + 1}"
        values = {k: line[k].strip() for k in settings if line.get(k, "").strip()}
        for key, text in values.items():
            if arithmetic(text) is not None:
                values[key] = repr(arithmetic(text))
        sigma, relative = {}, {}
        for n in names:
            text = line.get(f"sigma_{n}", "").strip()
            rel = text.endswith("%")
            value = _number(text.rstrip("%"), f"{where}, column 'sigma_{n}'", errors)
            if value is None:
                continue
            if value <= 0:
                errors.append(f"{where}, column 'sigma_{n}': {text} must be > 0")
            sigma[n], relative[n] = value / 100.0 if rel else value, rel
        if not sigma:
            errors.append(f"{where}: measures nothing (every sigma_ cell is empty)")
        out.append(Candidate(Row(i, values, {n: [0.0] for n in sigma}, {}), sigma, relative))
    if not raw:
        errors.append(f"{path}: no rows")
    if errors:
        raise SceneError(errors)
    return out


@dataclass
class DesignProblem:
    """A checked design (module notes)."""

    scene_path: Path
    sets: list[str]
    candidates: list[Candidate]
    parameters: list[Parameter]
    outdir: Path
    choose: int

    @classmethod
    def define(cls, scene_path, candidates_path, free, sets, outdir,
               choose: int | None) -> DesignProblem:
        """Check a design; SceneError naming every problem (nothing written)."""
        from pcaps.runner import check_scene
        from pcaps.scene import load_scene

        scene = load_scene(scene_path, sets)
        cands = read_candidates(Path(candidates_path))
        params = parse_free(free, scene)
        errors = []
        for c in cands:
            try:
                check_scene(load_scene(scene_path, [*sets, *c.row.overrides]))
            except SceneError as err:
                errors.append(f"{candidates_path}, row {c.row.index + 1}: {err}")
        per = min(len(c.sigma) for c in cands)
        k = choose or max(1, math.ceil(len(params) / per))
        if k > len(cands):
            errors.append(f"--choose {k}: there are {len(cands)} candidates")
        elif math.comb(len(cands), k) > MAX_SETS:
            errors.append(f"--choose {k} of {len(cands)} candidates: "
                          f"{math.comb(len(cands), k)} sets, more than {MAX_SETS}")
        outdir = Path(outdir)
        if outdir.exists() and (not outdir.is_dir() or (any(outdir.iterdir()) and not
                                                          (outdir / "runs.json").is_file())):
            errors.append(f"-o {outdir}: exists and holds no runs.json of a design: choose "
                          f"another folder")
        if errors:
            raise SceneError(errors)
        return cls(Path(scene_path), list(sets), cands, params, outdir, k)


def _sensitivities(design: DesignProblem, forward: ForwardRuns, h: float):
    """Per candidate: the nominal predictions and the scaled sensitivity rows."""
    n = len(design.parameters)
    z0 = np.log([p.start for p in design.parameters])
    points = [z0] + [z0 + h * np.eye(n)[i] for i in range(n)]
    # the nominal point at the exact start values (exp(ln(x)) is not always x)
    requests = [Request(c.row, {p.key: p.start if v == math.log(p.start) else
                                float(math.exp(v))
                                for p, v in zip(design.parameters, z, strict=True)})
                for z in points for c in design.candidates]
    outs = forward.evaluate(requests)
    k = len(design.candidates)
    result: list[tuple] = []
    for j, c in enumerate(design.candidates):
        nominal = outs[j].predicted
        if nominal is None or any(outs[(i + 1) * k + j].predicted is None for i in range(n)):
            result.append((None, None, outs[j].error or "a perturbed run failed"))
            continue
        rows = []
        for name, s in c.sigma.items():
            sigma = s * abs(nominal[name][0]) if c.relative[name] else s
            moved = [outs[(i + 1) * k + j].predicted for i in range(n)]
            rows.append([(m[name][0] - nominal[name][0]) / h / sigma
                         for m in moved if m is not None])
        result.append((nominal, np.array(rows), ""))
    return result


def _rank(design: DesignProblem, sens) -> list[dict]:
    keys = [p.key for p in design.parameters]
    usable = [j for j, (nom, _, _) in enumerate(sens) if nom is not None]
    out = []
    for combo in itertools.combinations(usable, design.choose):
        J = np.vstack([sens[j][1] for j in combo])
        # the estimator's own judgement, with the sigmas known (s^2 = 1)
        *_, cov, ok = _judge(J, 0.0, J.shape[0] - len(keys), True, 10.0)
        se = {k: (float(math.sqrt(cov[i, i])) if ok[i] else None)
              for i, k in enumerate(keys)}
        worst = max(math.inf if v is None else v for v in se.values())
        out.append({"rows": [design.candidates[j].row.index + 1 for j in combo],
                    "settings": [design.candidates[j].row.settings for j in combo],
                    "stderr_relative": se, "identifiable": {k: v is not None
                                                            for k, v in se.items()},
                    "worst": worst})
    return sorted(out, key=lambda s: s["worst"])


def run_design(design: DesignProblem, jobs: int = 1, *, case_timeout: float | None = None,
               fd_step: float | None = None, log=print) -> dict:
    """Compute and write the ranking of ``design``; return ``design.json``'s dict."""
    t0 = time.perf_counter()
    design.outdir.mkdir(parents=True, exist_ok=True)
    forward = ForwardRuns(design.scene_path, design.sets, design.outdir, jobs,
                          case_timeout, log)
    h = fd_step or 0.05
    sens = _sensitivities(design, forward, h)
    ranked = _rank(design, sens)
    data = {"free": [p.key for p in design.parameters],
            "nominal": {p.key: p.start for p in design.parameters}, "fd_step": h,
            "choose": design.choose,
            "candidates": [{"row": c.row.index + 1, "settings": c.row.settings,
                            "predicted": s[0], "error": s[2]}
                           for c, s in zip(design.candidates, sens, strict=True)],
            "sets": ranked, "forward_runs": forward.count,
            "wall_s": time.perf_counter() - t0}
    tmp = design.outdir / "design.json.tmp"
    tmp.write_text(json.dumps(data, indent=1, default=float))
    os.replace(tmp, design.outdir / "design.json")
    (design.outdir / "design.md").write_text(_markdown(data))
    return data


def _markdown(data: dict) -> str:
    keys = data["free"]
    lines = ["# pcaps fit --design", "",
             f"Expected relative standard errors (of ln parameter) at the nominal point, for "
             f"every set of {data['choose']} candidates, best first; "
             f"{data['forward_runs']} forward runs, {data['wall_s']:.0f} s.", "",
             "| rows | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for s in data["sets"][:30]:
        cells = ["not identifiable" if v is None else f"{v:.3g}"
                 for v in s["stderr_relative"].values()]
        lines.append(f"| {', '.join(map(str, s['rows']))} | " + " | ".join(cells) + " |")
    for c in data["candidates"]:
        if c["error"]:
            lines.append(f"\nrow {c['row']}: no sensitivities ({c['error']})")
    return "\n".join(lines) + "\n"
