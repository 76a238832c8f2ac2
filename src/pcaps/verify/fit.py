"""``pcaps verify fit``: the fit recovers known parameters from pcaps's own synthetic data.

Synthetic observations are pcaps forward runs (the same ``pcaps run`` processes a fit
starts, :class:`pcaps.fit.forward.ForwardRuns`) at true parameters away from the
scene's, with Gaussian noise of a given relative size (fixed seed) as their standard
deviations; the fit (:func:`pcaps.fit.driver.run_fit`, the path of ``pcaps fit``) starts
from the scene's values.  Cases:

* ``fit_three_moduli``: the shear and bending moduli and the inner viscosity from the
  steady D, theta and omega_tt at three phases (5, 10 and 15 pi/64) on the coarse mesh
  of ``scenes/demo.toml``, 1 % noise; passes when every identifiable estimate's 95 %
  interval holds the true value, the fit converged in at most :data:`BUDGET_RUNS`
  forward runs, and no interval is wider than a factor :data:`USEFUL_FACTOR` either way.
  A parameter the data cannot determine must be reported as such (the case then says
  which), never given a number.
* ``fit_design``: ``pcaps fit --design`` at the true parameters with five candidates,
  the fit's three phases and two of them at a weaker drive (0.7e-11 m): the set of the
  fit's three must expect the standard errors the fit reported (within
  :data:`DESIGN_AGREEMENT`); the ranking of the triples and pairs is reported.
* ``fit_not_identifiable``: the shear modulus and the drive amplitude from the steady D
  and theta at one phase: the steady shape depends on them only through the capillary
  number ``~ u0^2 / Es``, so both must be reported not identifiable.
* ``fit_amplitude_series`` (also ``--quick``): the drive amplitude from D and omega_tt
  at three times of the first 3 ms (fixed 1 ms steps, the coarse scene), 1 % noise.

Not collective: a serial driver whose forward runs are processes of their own.
"""

from __future__ import annotations

import csv
import math
import shutil
import sys
from pathlib import Path

import numpy as np

from pcaps.fit.driver import run_fit
from pcaps.fit.forward import ForwardRuns, Request
from pcaps.fit.observations import Row
from pcaps.fit.problem import FitProblem

#: where the study writes its fits (emptied first)
FOLDER = "runs/verify-fit"
#: the designer's standard errors at the truth against the fit's at its optimum
DESIGN_AGREEMENT = 0.3
#: the most forward runs the three-parameter fit may take
BUDGET_RUNS = 30
#: a useful 95 % interval is narrower than this factor either way
USEFUL_FACTOR = 1.5
#: the true parameters of the three-parameter case (the scene's: 6e-6, 6e-19, 6e-3)
TRUTH = {"membrane.shear_modulus_N_m": 8e-6, "membrane.bending_modulus_J": 1.2e-18,
         "fluid.inner.viscosity_Pa_s": 4.5e-3}
PHASES = ("5*pi/64", "10*pi/64", "15*pi/64")
#: the coarse coupled scene at fixed 1 ms steps (tests/capsule_scenes.py's)
COARSE = ["mesh.bulk_size_m=2e-5", "mesh.wall_layer_cells=2", "mesh.growth=1.6",
          "mesh.interface_layer_cells=1", "mesh.interface_size_m=6e-7", "time.dt_s=1e-3",
          "time.adaptive=false"]


def synthetic(scene: str, sets: list[str], rows: list[dict[str, str]],
              truth: dict[str, float], names: list[str], noise: float, seed: int,
              folder: Path, jobs: int, times: list[float] | None = None) -> Path:
    """Write ``folder/obs.csv`` from forward runs at ``truth`` with relative ``noise``."""
    folder.mkdir(parents=True, exist_ok=True)
    forward = ForwardRuns(Path(scene), sets, folder / "truth", jobs)
    (folder / "truth").mkdir(exist_ok=True)
    obs_rows = [Row(i, r, {n: [0.0] * len(times or [0]) for n in names}, {}, times=times)
                for i, r in enumerate(rows)]
    outs = forward.evaluate([Request(r, truth) for r in obs_rows])
    rng = np.random.default_rng(seed)
    keys = list(rows[0])
    path = folder / "obs.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*keys, *(["series"] if times else
                             [c for n in names for c in (n, f"sigma_{n}")])])
        for i, (row, out) in enumerate(zip(rows, outs, strict=True)):
            if out.predicted is None:
                raise RuntimeError(f"synthetic data: the run at the truth failed: {out.error}")
            values = []
            for n in names:
                for v in out.predicted[n]:
                    s = noise * abs(v)
                    values.append((v + s * rng.standard_normal(), s))
            if times:
                name = f"series{i}.csv"
                with open(folder / name, "w", newline="") as sf:
                    sw = csv.writer(sf)
                    sw.writerow(["t_s", *[c for n in names for c in (n, f"sigma_{n}")]])
                    k = len(times)
                    for j, t in enumerate(times):
                        sw.writerow([t, *[x for m in range(len(names))
                                          for x in values[m * k + j]]])
                w.writerow([*row.values(), name])
            else:
                w.writerow([*row.values(), *[x for pair in values for x in pair]])
    return path


def fit_case(name: str, scene: str, sets: list[str], obs: Path, free: list[str],
             truth: dict[str, float], folder: Path, jobs: int, *, expect_identifiable: bool,
             budget: int | None = None) -> dict:
    """Fit and judge: a case dictionary."""
    problem = FitProblem.define(scene, obs, [",".join(free)], sets, folder / "fit")
    out = run_fit(problem, jobs, log=lambda text: print(f"{name}: {text}", file=sys.stderr,
                                                        flush=True))
    params = out["parameters"]
    inside, width, flagged = {}, {}, []
    for key, p in params.items():
        if not p["identifiable"]:
            flagged.append(key)
            continue
        inside[key] = bool(p["ci95"][0] <= truth[key] <= p["ci95"][1])
        width[key] = p["ci95"][1] / p["estimate"]
    if expect_identifiable:
        passed = (all(inside.values()) and all(w <= USEFUL_FACTOR for w in width.values())
                  and out["converged"] and (budget is None or out["forward_runs"] <= budget))
    else:
        passed = sorted(flagged) == sorted(free)
    return {"name": name, "passed": bool(passed), "forward_runs": out["forward_runs"],
            "wall_s": out["wall_s"], "converged": out["converged"],
            "estimates": {k: p["estimate"] for k, p in params.items()},
            "ci95": {k: p["ci95"] for k, p in params.items()},
            "truth": truth, "truth_inside_ci95": inside, "ci95_factor": width,
            "not_identifiable": flagged, "statements": [u["statement"]
                                                        for u in out["undetermined"]],
            "chi2": out["chi2"], "dof": out["dof"], "fd_step": out["fd_step"],
            "noise_relative": out["noise_relative"]}


def amplitude_series_case(folder: Path, jobs: int) -> dict:
    """Return the drive amplitude from a 3 ms series (the quick case)."""
    sets = [*COARSE, "drive.phase_rad=15*pi/64"]
    truth = {"drive.amplitude_m": 1.2e-11}
    obs = synthetic("scenes/capsule.toml", sets, [{}], truth,
                    ["D", "omega_tt_rad_s"], 0.01, 3, folder, jobs,
                    times=[1e-3, 2e-3, 3e-3])
    case = fit_case("fit_amplitude_series", "scenes/capsule.toml", sets, obs,
                    ["drive.amplitude_m"], truth, folder, jobs, expect_identifiable=True)
    return case


def run(comm=None, quick: bool = False, jobs: int = 2,
        folder: str | None = None) -> list[dict]:
    """Return the cases (module notes).

    The fits are written into ``folder`` (default :data:`FOLDER`, emptied first; each
    case's ``fit/fit.md`` and plots are there afterwards), two forward runs at a time.
    """
    cases = []
    root = Path(folder or FOLDER)
    shutil.rmtree(root, ignore_errors=True)
    cases.append(amplitude_series_case(root / "series", jobs))
    if quick:
        return cases
    demo = "scenes/demo.toml"
    rows = [{"drive.phase_rad": p} for p in PHASES]
    obs = synthetic(demo, [], rows, TRUTH, ["D", "theta_rad", "omega_tt_rad_s"], 0.01, 1,
                    root / "three", jobs)
    cases.append(fit_case("fit_three_moduli", demo, [], obs, list(TRUTH), TRUTH,
                          root / "three", jobs, expect_identifiable=True,
                          budget=BUDGET_RUNS))
    cases.append(design_case(demo, root / "design", jobs, cases[-1]))
    truth = {"membrane.shear_modulus_N_m": 8e-6, "drive.amplitude_m": 1.2e-11}
    obs = synthetic(demo, [], [{"drive.phase_rad": "15*pi/64"}], truth,
                    ["D", "theta_rad"], 0.01, 2, root / "degenerate", jobs)
    cases.append(fit_case("fit_not_identifiable", demo, [], obs, list(truth), truth,
                          root / "degenerate", jobs, expect_identifiable=False))
    for c in cases:
        if "ci95_factor" in c:
            c["ci95_half_width_log"] = {k: math.log(v) for k, v in c["ci95_factor"].items()}
    return cases


def design_case(scene: str, folder: Path, jobs: int, fitted: dict) -> dict:
    """Return the designer's expected standard errors at the truth against the fit's.

    The candidates are the three phases of the fit with its 1 % sigmas; the set of all
    three must expect the standard errors the fit reported (within
    :data:`DESIGN_AGREEMENT`: the fit's are at its optimum, the design's at the truth),
    and the best pair is reported.
    """
    from pcaps.fit.design import DesignProblem, run_design

    folder.mkdir(parents=True, exist_ok=True)
    cands = folder / "candidates.csv"
    # the fit's three phases at the scene's drive, and two at a weaker drive
    cands.write_text("drive.phase_rad,drive.amplitude_m,sigma_D,sigma_theta_rad,"
                     "sigma_omega_tt_rad_s\n"
                     + "".join(f"{p},1e-11,1%,1%,1%\n" for p in PHASES)
                     + "".join(f"{p},0.7e-11,1%,1%,1%\n" for p in PHASES[::2]))
    sets = [f"{k}={v!r}" for k, v in TRUTH.items()]
    out = {}
    for k in (3, 2):
        design = DesignProblem.define(scene, cands, [",".join(TRUTH)], sets,
                                      folder / "runs", k)
        out[k] = run_design(design, jobs, log=lambda text: print(f"fit_design: {text}",
                                                                 file=sys.stderr, flush=True))
    expected = next(s for s in out[3]["sets"] if s["rows"] == [1, 2, 3])["stderr_relative"]
    reported = {k: math.log(v[1]) - math.log(fitted["estimates"][k]) if v else None
                for k, v in fitted["ci95"].items()}
    ratio = {k: (expected[k] * 1.959963984540054 / reported[k]
                 if expected[k] and reported[k] else None) for k in TRUTH}
    passed = all(r is not None and abs(r - 1) <= DESIGN_AGREEMENT for r in ratio.values())
    return {"name": "fit_design", "passed": bool(passed), "expected_stderr_relative": expected,
            "fit_stderr_relative": {k: (v / 1.959963984540054 if v else None)
                                    for k, v in reported.items()},
            "ratio": ratio, "best_triple": out[3]["sets"][0], "triples": out[3]["sets"],
            "best_pair": out[2]["sets"][0], "forward_runs": out[2]["forward_runs"]}
