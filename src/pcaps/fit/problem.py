"""A fit's definition: scene, observations, free parameters, folder -- checked up front.

:meth:`FitProblem.define` reads and checks everything before any run or file: the
scene with ``--set``, the observations (:mod:`pcaps.fit.observations`), the free
parameters (:mod:`pcaps.fit.parameters`), every row's scene at the start point, that
there are at least as many observed values as free parameters (more, when the data
carry no standard deviations and the noise level must be estimated from the residuals),
and the output folder (a new one, or the folder of the same fit: a resume).
:meth:`FitProblem.residuals` turns the forward runs' predictions into the scaled,
wrapped residual vector of :mod:`pcaps.fit.estimate`.  Not collective.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcaps.fit.forward import Request
from pcaps.fit.observations import OBSERVABLES, PERIODIC, Observations, read_observations
from pcaps.fit.parameters import Parameter, parse_free
from pcaps.scene import SceneError

DEFINITION_JSON = "fit-definition.json"


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _series_files(obs: Observations) -> dict[str, str]:
    return {r.series_file: _sha(obs.path.parent / r.series_file)
            for r in obs.rows if r.series_file}


@dataclass
class FitProblem:
    """A checked fit (module notes)."""

    scene_path: Path
    sets: list[str]
    observations: Observations
    parameters: list[Parameter]
    outdir: Path
    known_sigma: bool
    scales: dict[str, float]

    @classmethod
    def define(cls, scene_path, observed_path, free: list[str], sets: list[str],
               outdir) -> FitProblem:
        """Check a fit; SceneError naming every problem (nothing written)."""
        from pcaps.runner import check_scene
        from pcaps.scene import load_scene

        scene = load_scene(scene_path, sets)
        obs = read_observations(observed_path)
        params = parse_free(free, scene)
        errors = []
        if "membrane" not in scene.physics:
            errors.append(f"{scene_path}: scene.physics = {list(scene.physics)} has no "
                          f"capsule motion to compare with {', '.join(OBSERVABLES)}")
        clash = sorted({p.key for p in params} & set(obs.setting_keys))
        if clash:
            errors.append(f"{obs.path}: the columns {clash} are settings of the rows and "
                          f"free parameters at once")
        for row in obs.rows:
            try:
                check_scene(load_scene(scene_path, [*sets, *row.overrides]))
            except SceneError as err:
                errors.append(f"{obs.path}, row {row.index + 1} ({row.label}): {err}")
        known = _check_sigma(obs, errors)
        m, n = obs.count(), len(params)
        if m < n or (m == n and not known):
            errors.append(
                f"{obs.path}: {m} observed values for {n} free parameters: "
                + ("a fit needs at least as many" if m < n else
                   "without sigma_<name> columns the noise level is estimated from the "
                   "residuals, which needs more observed values than free parameters"))
        if errors:
            raise SceneError(errors)
        scales = {n: _scale(obs, n) for n in obs.observed_names()}
        problem = cls(Path(scene_path), list(sets), obs, params, Path(outdir), known, scales)
        problem.check_outdir()
        return problem

    # -- the folder ------------------------------------------------------------------
    def definition(self) -> dict:
        """Return what identifies the fit (compared on resume)."""
        return {"scene_file": str(self.scene_path), "scene_sha256": _sha(self.scene_path),
                "observed_file": str(self.observations.path),
                "observed_sha256": _sha(self.observations.path),
                "series_sha256": _series_files(self.observations), "set": self.sets,
                "free": [[p.key, p.lower, p.upper] for p in self.parameters]}

    def check_outdir(self) -> bool:
        """Whether ``outdir`` holds this fit (a resume); SceneError if it holds another."""
        path = self.outdir / DEFINITION_JSON
        if self.outdir.exists() and not self.outdir.is_dir():
            raise SceneError([f"-o {self.outdir}: exists and is not a directory"])
        if not path.is_file():
            if self.outdir.is_dir() and any(self.outdir.iterdir()):
                raise SceneError([f"-o {self.outdir}: the folder exists, is not empty and "
                                  f"holds no {DEFINITION_JSON}: choose another folder"])
            return False
        try:
            saved = json.loads(path.read_text())
        except ValueError as err:
            raise SceneError([f"{path}: not a pcaps fit file ({err})"]) from None
        mine = json.loads(json.dumps(self.definition()))
        diff = [f"{k}: folder {saved.get(k)!r}, now {v!r}" for k, v in mine.items()
                if not k.endswith("_file") and saved.get(k) != v]
        if diff:
            raise SceneError([f"-o {self.outdir} holds another fit (resume needs the same "
                              f"scene and observation files, --free and --set; or choose "
                              f"another folder): " + "; ".join(diff)])
        return True

    def write_definition(self) -> None:
        """Create the folder and write the definition (the first thing a fit writes)."""
        self.outdir.mkdir(parents=True, exist_ok=True)
        (self.outdir / DEFINITION_JSON).write_text(json.dumps(self.definition(), indent=1))

    # -- residuals -------------------------------------------------------------------
    def start(self) -> np.ndarray:
        """Return the start point ``z0 = ln(start values)``."""
        return np.log([p.start for p in self.parameters])

    def bounds(self) -> list[tuple[float, float]]:
        """Return the bounds of ``z``."""
        return [p.log_bounds for p in self.parameters]

    def requests(self, z: np.ndarray) -> list[Request]:
        """Return the forward runs of the point ``z``: one per row."""
        # exp(ln(start)) is not always start: the start point runs at the exact values
        values = {p.key: p.start if v == math.log(p.start) else float(math.exp(v))
                  for p, v in zip(self.parameters, z, strict=True)}
        return [Request(row, values) for row in self.observations.rows]

    def residuals(self, predictions: list[dict[str, list[float]] | None]) -> np.ndarray | None:
        """Return the scaled residual vector of one point's predictions (None if a run failed)."""
        if any(p is None for p in predictions):
            return None
        out = []
        for row, pred in zip(self.observations.rows, predictions, strict=True):
            assert pred is not None
            for name, values in row.observed.items():
                for k, obs in enumerate(values):
                    out.append(difference(name, pred[name][k], obs) / self.sigma(row, name, k))
        return np.array(out)

    def sigma(self, row, name: str, k: int) -> float:
        """Return the standard deviation (or, without one, the scale) of an observed value."""
        s = row.sigma[name][k]
        return s if s is not None else self.scales[name]

    def labels(self) -> list[tuple[int, str, int]]:
        """(row, observable, sample) of each residual, in order."""
        return [(row.index, name, k) for row in self.observations.rows
                for name, values in row.observed.items() for k in range(len(values))]


def difference(name: str, predicted: float, observed: float) -> float:
    """``predicted - observed``; for an orientation the nearest one modulo pi."""
    d = predicted - observed
    period = PERIODIC.get(name)
    if period:
        d = (d + period / 2) % period - period / 2
    return d


def _check_sigma(obs: Observations, errors: list[str]) -> bool:
    """Whether every value has a sigma; an error where an observable has some, not all."""
    some = [n for n in obs.observed_names()
            if any(s is not None for r in obs.rows for s in r.sigma.get(n, []))]
    partial = [n for n in some
               if any(s is None for r in obs.rows for s in r.sigma.get(n, []))]
    if partial or (some and len(some) < len(obs.observed_names())):
        names = partial or [n for n in obs.observed_names() if n not in some]
        errors.append(f"{obs.path}: give sigma_<name> for every observed value or for none "
                      f"(missing for {', '.join(names)})")
    return bool(some) and not partial and len(some) == len(obs.observed_names())


def _scale(obs: Observations, name: str) -> float:
    """Return the scale of an observable without sigma: the RMS of its observed values."""
    values = [v for r in obs.rows for v in r.observed.get(name, [])]
    rms = math.sqrt(sum(v * v for v in values) / len(values)) if values else 1.0
    return rms if rms > 0 else 1.0
