"""The long swinging run: wall time against the error of its period and amplitude.

.venv/bin/python bench/long_swinging.py --end 6 --cases today,reference --json DIR
.venv/bin/python bench/long_swinging.py --table DIR [--json FILE]

Runs the swinging capsule of the long runs (alpha0 = 0.8, phi = 25 pi/64, u0 = 1e-11 m,
coarse mesh; :data:`pcaps.benchmarks.capsule.LONG_SWINGING`) to ``--end`` seconds for
each named case of :data:`CASES` (the step settings under study), one after the other,
and writes ``DIR/<case>.json`` (:func:`pcaps.benchmarks.capsule.long_swinging_cost`:
wall time, steps, floors, state, period, theta amplitude, per-part timings).  Cases may
run in separate processes at the same time (each on a core); ``--table`` then reads the
folder and prints the table: wall time, steps, and the period and theta-amplitude errors
against the ``reference`` case (a tenth of the tolerance).  Serial.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mpi4py import MPI

from pcaps.benchmarks import capsule

#: the step settings compared: the long runs of docs/results/long_runs.json ("today")
#: and the reference at a tenth of their tolerance
CASES = {
    "today": ["time.dt_max_s=0.02", "time.conserve_area=true"],
    "reference": ["time.dt_max_s=0.02", "time.tolerance=1e-5", "time.conserve_area=true"],
    "free-steps": ["time.conserve_area=true"],
    "free-steps-no-area": [],
    "bdf3": ["time.scheme=bdf3", "time.conserve_area=true"],
    "bdf4": ["time.scheme=bdf4", "time.conserve_area=true"],
    "bdf4-no-area": ["time.scheme=bdf4"],
    # fully implicit (docs/results/step_cost_swinging.json: the extrapolated coupling's
    # frozen geometry caps its step; here the error estimate shrinks like dt^5)
    "implicit-bdf4": ["time.coupling=implicit", "time.scheme=bdf4", "time.dt_max_s=0.2"],
}


def _fmt(value) -> str:
    """Format an error of the table (``-`` where there is none)."""
    return f"{value:.2e}" if value is not None else "-"


def _table(folder: Path) -> tuple[str, dict]:
    """Return the table of the cases in ``folder`` and the records with their errors."""
    recs = {p.stem: json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))}
    ref = recs.get("reference")
    lines = ["| case | settings | wall s | steps (+rejected) | state | period s | err | "
             "theta amplitude rad | err | area drift |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in recs.items():
        for key, ref_key in (("period_error", "state_period_s"),
                             ("amplitude_error", "theta_amplitude_rad")):
            ok = ref is not None and r.get(ref_key) and ref.get(ref_key)
            r[key] = abs(r[ref_key] / ref[ref_key] - 1) if ok else None
        lines.append(f"| {name} | {' '.join(r['sets']) or '(defaults)'} | {r['wall_s']:.0f} | "
                     f"{r['accepted_steps']} (+{r['rejected_steps']}) | {r['state']} | "
                     f"{r['state_period_s'] or float('nan'):.4g} | {_fmt(r['period_error'])} | "
                     f"{r['theta_amplitude_rad'] or float('nan'):.4g} | "
                     f"{_fmt(r['amplitude_error'])} | {r['area_drift']:.1e} |")
    return "\n".join(lines), recs


def main(argv=None) -> int:
    """Run the cases or print the table (rank 0 writes)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--end", type=float, default=6.0, help="end time (s)")
    ap.add_argument("--cases", default="today,reference", help="comma-separated CASES")
    ap.add_argument("--json", help="folder for the case records (or, with --table, a file)")
    ap.add_argument("--table", help="print the table of the records in this folder")
    args = ap.parse_args(argv)
    if args.table:
        text, recs = _table(Path(args.table))
        print(text)
        if args.json:
            Path(args.json).write_text(json.dumps(recs, indent=1, default=float) + "\n")
        return 0
    folder = Path(args.json or "long-swinging")
    folder.mkdir(parents=True, exist_ok=True)
    for name in args.cases.split(","):
        rec = capsule.long_swinging_cost(MPI.COMM_WORLD, args.end, CASES[name])
        if MPI.COMM_WORLD.rank == 0:
            (folder / f"{name}.json").write_text(json.dumps(rec, indent=1, default=float))
            print(f"{name}: {rec['wall_s']:.0f} s, {rec['accepted_steps']} steps, "
                  f"{rec['state']}, period {rec['state_period_s']}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
