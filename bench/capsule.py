"""Coupled capsule: the cost of a step and of a run in floors (issue 13; pcaps.benchmarks.capsule).

.venv/bin/python bench/capsule.py [SCENE] [--set KEY=VALUE ...] [--steps N] [--run]
                                  [--ranks 1,2] [--json FILE]
mpirun -n 2 .venv/bin/python bench/capsule.py ...

``--run`` adds a whole run of the scene (as ``pcaps run``: adaptive steps to steady
state); ``--ranks 1,2`` makes those runs in fresh processes under ``mpirun -n N`` for
each N, side by side, and adds ``run-<N>-ranks`` cases with the speedup over the first.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from mpi4py import MPI

from pcaps import Scene
from pcaps.benchmarks import capsule

#: OpenMPI as root on a machine without fast networks (as the Makefile)
MPI_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "OMPI_MCA_btl": "self,vader,tcp", "OMPI_MCA_btl_vader_single_copy_mechanism": "none",
           "OMPI_MCA_rmaps_base_oversubscribe": "1"}


def _spawned_run(args, ranks: int) -> dict:
    """Run the scene on ``ranks`` ranks in a fresh process; its ``run`` record."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.json"
        cmd = ["mpirun", "-n", str(ranks), sys.executable, __file__, args.scene,
               "--only-run", "--json", str(out)]
        for s in args.set:
            cmd += ["--set", s]
        env = {**MPI_ENV, **os.environ}
        subprocess.run(cmd, check=True, env=env)
        return json.loads(out.read_text())


def main(argv=None) -> int:
    """Run the benchmark, print a table and optionally write JSON (rank 0)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default="scenes/capsule.toml")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--steps", type=int, default=3, help="full steps of the timed run")
    ap.add_argument("--run", action="store_true", help="also a whole run of the scene")
    ap.add_argument("--ranks", help="comma-separated rank counts of the whole runs")
    ap.add_argument("--only-run", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--json", help="write the results to this file")
    args = ap.parse_args(argv)
    scene = Scene.load(args.scene).with_overrides(args.set)
    comm = MPI.COMM_WORLD
    if args.only_run:
        out = capsule.run_cost(scene, comm)
    else:
        ranks = [int(r) for r in args.ranks.split(",")] if args.ranks else []
        out = capsule.run(comm, scene, steps=args.steps, whole_run=args.run and not ranks)
        out["overrides"] = args.set
        floor = out["floor"]["floor_s"]
        first = None
        for n in ranks:
            rec = _spawned_run(args, n)
            case = {"name": "run" if first is None else f"run-{n}-ranks",
                    "wall_s": rec["wall_s"], "floors": rec["wall_s"] / floor, "ranks": n,
                    "machine": out["cases"][0]["machine"]}
            if first is None:
                first = rec
                out["run"] = rec
            else:
                case["speedup"] = first["wall_s"] / rec["wall_s"]
                out[f"run_{n}_ranks"] = rec
            out["cases"].append(case)
    if comm.rank == 0:
        if not args.only_run:
            print(capsule.table(out))
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(out, fh, indent=2, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
