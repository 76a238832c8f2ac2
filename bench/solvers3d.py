#!/usr/bin/env python3
"""The 3-D solver table: ``pcaps bench solvers3d`` on 1 and 2 ranks (4 oversubscribed, quick).

Runs the benchmark of :mod:`pcaps.benchmarks.solvers3d` once per rank count, one after
the other (each uses the whole machine), merges the cases into
``bench/results/solvers3d.json`` and prints the table that ``bench/harness.py`` puts into
``bench/RESULTS.md`` (``--report-only`` rewrites it from the committed records).

    /usr/bin/python3 bench/solvers3d.py            # 1 and 2 ranks, full sizes
    /usr/bin/python3 bench/solvers3d.py --quick    # tiny sizes (a smoke check)
    /usr/bin/python3 bench/solvers3d.py --systems stokes   # rerun one system, keep the rest
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = str(ROOT / ".venv" / "bin" / "python")
ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
       "OMPI_MCA_btl": "self,vader,tcp", "OMPI_MCA_btl_vader_single_copy_mechanism": "none"}


def bench(ranks: int, quick: bool, systems: list[str]) -> dict:
    """Run the benchmark module on ``ranks`` ranks for ``systems``; return its record."""
    cmd = [PY, "-m", "pcaps.benchmarks.solvers3d", "--systems", *systems] + \
        (["--quick"] if quick else [])
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), "--oversubscribe"] + cmd
    out = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, **ENV},
                         cwd=ROOT, check=False)
    if out.returncode != 0:
        sys.stderr.write(out.stderr[-4000:])
        raise SystemExit(f"solvers3d: {' '.join(cmd)} failed with status {out.returncode}")
    return json.loads(out.stdout[out.stdout.index("{"):])


def main(argv=None) -> int:
    """Run the rank counts, write the record, print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--out", default=str(ROOT / "bench/results/solvers3d.json"))
    p.add_argument("--systems", nargs="+", choices=("stokes", "acoustics"),
                   default=["stokes", "acoustics"],
                   help="run these only; the other systems' cases are kept from --out")
    args = p.parse_args(argv)
    records = {n: bench(n, args.quick, args.systems) for n in args.ranks}
    if not args.quick:
        # correctness on 4 (oversubscribed) ranks
        records[4] = bench(4, True, args.systems)
    cases = [c for rec in records.values() for c in rec["cases"]]
    kept = []
    if set(args.systems) != {"stokes", "acoustics"} and Path(args.out).exists():
        kept = [c for c in json.loads(Path(args.out).read_text())["cases"]
                if c["system"].split()[0] not in args.systems]
    cases = kept + cases
    out = {"study": "solvers3d", "quick": args.quick,
           "machine": records[args.ranks[0]]["machine"],
           "command": "bench/solvers3d.py" + (" --quick" if args.quick else ""),
           "cases": cases}
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    from pcaps.benchmarks.solvers3d import table

    print("\n".join(table(out)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
