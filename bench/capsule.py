"""Coupled capsule: the cost of a step in floors (issue 13); see pcaps.benchmarks.capsule.

.venv/bin/python bench/capsule.py [SCENE] [--set KEY=VALUE ...] [--steps N] [--json FILE]
mpirun -n 2 .venv/bin/python bench/capsule.py ...
"""

from __future__ import annotations

import argparse
import json

from mpi4py import MPI

from pcaps import Scene
from pcaps.benchmarks import capsule


def main(argv=None) -> int:
    """Run the benchmark, print a table and optionally write JSON (rank 0)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default="scenes/capsule.toml")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--steps", type=int, default=3, help="full steps of the timed run")
    ap.add_argument("--json", help="write the results to this file")
    args = ap.parse_args(argv)
    scene = Scene.load(args.scene).with_overrides(args.set)
    out = capsule.run(scene, steps=args.steps)
    out["overrides"] = args.set
    if MPI.COMM_WORLD.rank == 0:
        print(capsule.table(out))
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(out, fh, indent=2, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
