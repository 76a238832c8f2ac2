"""The largest stable fixed step of each coupling mode: the circle at 15 pi/64 from rest.

    python scripts/step_limits.py OUT.json [DT_MS,...] [COUPLING,...]

Runs ``scenes/demo.toml`` (coarse mesh, circle, phi = 15 pi/64) from rest to
t = 0.2 s (steady tank-treading from about 0.17 s) with fixed steps (``time.adaptive =
false``; the BDF2 start-up dt/16, dt/8, ... as every run) for each step and coupling,
and compares the final D, theta and omega_tt with the adaptive run of the scene
(``time.tolerance = 1e-5``, the reference).  A step is *stable* when the run ends, omega_tt
changes sign at most once over the last ten rows and the final omega_tt is within 10 %
of the reference; the JSON lists every run (wall time, steps, Newton iterations, the
errors) and the note says which machine.  Serial, one run after another.
"""

import csv
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import pcaps

ROOT = Path(__file__).resolve().parents[1]
END_S = 0.2
BASE = ["time.until_steady=false", f"time.end_s={END_S}", "output.plots=false",
        "output.fields=false"]


def _run(overrides: list[str]) -> dict:
    """Run the demo scene with ``overrides``; return its final values and costs."""
    scene = pcaps.Scene.load(ROOT / "scenes" / "demo.toml").with_overrides(BASE + overrides)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        try:
            summary = pcaps.run(scene, Path(out) / "run")
        except Exception as err:               # a run that fails is a result here
            return {"overrides": overrides, "failed": f"{type(err).__name__}: {err}",
                    "wall_s": time.perf_counter() - t0}
        with open(Path(out) / "run" / "timeseries.csv") as f:
            rows = list(csv.DictReader(f))
    omega = np.array([float(r["omega_tt_rad_s"]) for r in rows])
    last = np.sign(omega[-10:])
    ob, cap = summary["observables"], summary["capsule"]
    return {"overrides": overrides, "wall_s": summary["wall_time_s"],
            "accepted_steps": cap["accepted_steps"], "rejected_steps": cap["rejected_steps"],
            "newton_iterations_mean": cap["newton_iterations_mean"],
            "residual_evaluations": cap["residual_evaluations"],
            "D": ob["D"], "theta_rad": ob["theta_rad"], "omega_tt_rad_s": ob["omega_tt_rad_s"],
            "omega_sign_changes_last10": int(np.count_nonzero(np.diff(last))),
            "area_drift": cap["area_drift"]}


def main(argv: list[str]) -> None:
    """Run the study and write ``argv[0]`` (JSON)."""
    out = Path(argv[0])
    steps_ms = [float(s) for s in argv[1].split(",")] if len(argv) > 1 else [5, 10, 20, 40]
    couplings = argv[2].split(",") if len(argv) > 2 else ["extrapolated", "implicit"]
    ref = _run(["time.tolerance=1e-5"])
    print(f"reference: D {ref['D']:.6g} theta {ref['theta_rad']:.6g} omega_tt "
          f"{ref['omega_tt_rad_s']:.6g} rad/s, {ref['accepted_steps']} steps, "
          f"{ref['wall_s']:.0f} s", flush=True)
    runs = []
    for coupling in couplings:
        for dt in steps_ms:
            r = _run([f"time.coupling={coupling}", "time.adaptive=false",
                      f"time.dt_s={dt * 1e-3}"])
            r.update(coupling=coupling, dt_ms=dt)
            if "failed" not in r:
                for key in ("D", "theta_rad", "omega_tt_rad_s"):
                    r[f"error_{key}"] = abs(r[key] / ref[key] - 1)
                r["stable"] = bool(r["omega_sign_changes_last10"] <= 1
                                   and r["error_omega_tt_rad_s"] < 0.1)
            else:
                r["stable"] = False
            runs.append(r)
            print(json.dumps({k: r.get(k) for k in ("coupling", "dt_ms", "stable", "wall_s",
                                                    "accepted_steps", "error_D",
                                                    "error_omega_tt_rad_s", "failed")}),
                  flush=True)
    largest = {c: max([r["dt_ms"] for r in runs if r["coupling"] == c and r["stable"]],
                      default=None) for c in couplings}
    out.write_text(json.dumps({
        "note": "scenes/demo.toml (coarse mesh, 2104 cells, circle, phi = 15 pi/64) from "
                f"rest to t = {END_S} s with fixed steps; reference: the scene's adaptive run "
                "at time.tolerance = 1e-5. Stable: omega_tt changes sign at most once over "
                "the last ten rows and is within 10 % of the reference. Serial, 2-core VM.",
        "reference": ref, "runs": runs, "largest_stable_dt_ms": largest}, indent=1) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
