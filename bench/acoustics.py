"""Acoustic solver benchmark (serial or under ``mpirun -n N``): see pcaps.benchmarks.acoustics.

.venv/bin/python bench/acoustics.py [--json FILE] [--quick]
mpirun -n 2 .venv/bin/python bench/acoustics.py --json bench/results/acoustics-2ranks.json
"""

from __future__ import annotations

import argparse
import json

from petsc4py import PETSc

from pcaps.benchmarks import acoustics


def main(argv=None) -> int:
    """Run the benchmark, print a table and optionally write JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results to this file")
    ap.add_argument("--quick", action="store_true", help="the two coarser meshes only")
    args = ap.parse_args(argv)
    out = acoustics.run(PETSc.COMM_WORLD,
                        sizes=acoustics.QUICK_SIZES if args.quick else acoustics.BULK_SIZES)
    if PETSc.COMM_WORLD.getRank() == 0:
        print(acoustics.table(out["cases"]))
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(out, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
