"""``python -m pcaps.benchmarks NAME``: run the pcaps side of a benchmark (collective).

Used by the harness (``bench/harness.py``) serially and under ``mpirun -n 2``.  PETSc
options follow ``--``.
"""

from __future__ import annotations

import argparse
import json
import sys


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments, run the benchmark, print or write its JSON (rank 0)."""
    argv = sys.argv[1:] if argv is None else argv
    petsc_args: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, petsc_args = argv[:i], argv[i + 1:]
    import petsc4py

    petsc4py.init([sys.argv[0], *petsc_args])
    from petsc4py import PETSc

    from pcaps.benchmarks import STUDIES, run

    p = argparse.ArgumentParser(prog="python -m pcaps.benchmarks", description=__doc__)
    p.add_argument("name", choices=STUDIES)
    p.add_argument("--sizes", type=float, nargs="+", help="mesh sizes h")
    p.add_argument("--repeat", type=int, help="timed repetitions (assembly)")
    p.add_argument("--mesh-dir", help="folder of the gmsh files (default: temporary)")
    p.add_argument("--operators", nargs="+", help="assembly operators (default all)")
    p.add_argument("--geometry", type=int, nargs="+", help="geometry degrees (assembly)")
    p.add_argument("--quick", action="store_true", help="tiny sizes (smoke check)")
    p.add_argument("--json", help="write the JSON here (default: stdout)")
    args = p.parse_args(argv)
    opts = {}
    if args.sizes:
        opts["sizes"] = tuple(args.sizes)
    if args.mesh_dir:
        opts["mesh_dir"] = args.mesh_dir
    if args.name == "assembly":
        if args.repeat:
            opts["repeat"] = args.repeat
        if args.operators:
            opts["operators"] = args.operators
        if args.geometry:
            opts["geometry_degrees"] = tuple(args.geometry)
    out = run(args.name, PETSc.COMM_WORLD, quick=args.quick, **opts)
    if PETSc.COMM_WORLD.getRank() == 0:
        text = json.dumps(out, indent=1)
        if args.json:
            with open(args.json, "w") as fh:
                fh.write(text + "\n")
        else:
            print(text)
    return 0 if all(c["passed"] for c in out["cases"]) else 1


if __name__ == "__main__":
    raise SystemExit(main())
