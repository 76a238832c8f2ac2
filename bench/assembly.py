"""Assembly benchmark of the pcaps kernels: element loops and COO insertion into PETSc.

Runs serially or under ``mpirun -n N``.  For each mesh (unit square with a circular
interface, curved P3 geometry) and each operator it times, after a warm-up, the best of
``--repeat`` runs of (a) the Cython element kernel, (b) ``MatSetValuesCOO`` + assembly,
and reports cells/s and DOFs/s for the whole (a)+(b) cycle; the one-time COO
preallocation is reported apart.  Prints a table and, with ``--json FILE``, writes the
results.  Timings are never asserted in tests.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

from mpi4py import MPI
from petsc4py import PETSc

from pcaps.fem import assemble as fa
from pcaps.fem.space import FieldSpec, Layout
from pcaps.mesh import labels
from pcaps.verify.fem import disk_mesh

OPERATORS = {
    "P1 mass+laplace": ([FieldSpec("u", 1)], [("u", "u", fa.MASS), ("u", "u", fa.LAPLACE)]),
    "P2 mass+laplace": ([FieldSpec("u", 2)], [("u", "u", fa.MASS), ("u", "u", fa.LAPLACE)]),
    "P3 mass+laplace": ([FieldSpec("u", 3)], [("u", "u", fa.MASS), ("u", "u", fa.LAPLACE)]),
    "P3 vector symgrad+mass": ([FieldSpec("u", 3, 2)],
                               [("u", "u", fa.SYMGRAD), ("u", "u", fa.MASS)]),
    "Stokes P3/P2": ([FieldSpec("u", 3, 2), FieldSpec("p", 2)],
                     [("u", "u", fa.SYMGRAD), ("u", "p", fa.GRAD), ("p", "u", fa.DIV)]),
    "Stokes P2/P1": ([FieldSpec("u", 2, 2), FieldSpec("p", 1)],
                     [("u", "u", fa.SYMGRAD), ("u", "p", fa.GRAD), ("p", "u", fa.DIV)]),
}


def bench_operator(mesh, specs, forms, repeat: int) -> dict:
    """Time one operator on one mesh (collective)."""
    comm = mesh.comm.tompi4py()
    lay = Layout(mesh, specs)
    kmax = max(s.degree for s in specs)
    ci = fa.CellIntegrator(lay, 2 * kmax)
    coef = fa.region_coefficient(mesh, {labels.INNER: 10.0, labels.OUTER: 1.0,
                                        labels.WALL_STRIP: 1.0})
    # blocks: one per distinct (row, col) pair, forms on the same pair summed
    pairs = []
    for r, c, _ in forms:
        if (r, c) not in pairs:
            pairs.append((r, c))
    blocks = [(lay.fields[r].cell_global, lay.fields[c].cell_global) for r, c in pairs]
    comm.Barrier()
    t0 = time.perf_counter()
    coo = fa.CooMatrix(lay, blocks)
    comm.Barrier()
    t_prealloc = time.perf_counter() - t0

    def kernels():
        vals = []
        for r, c in pairs:
            v = None
            for rr, cc, form in forms:
                if (rr, cc) == (r, c):
                    m = ci.matrix(form, r, c, coef)
                    v = m if v is None else v + m
            vals.append(v)
        return vals

    vals = kernels()
    coo.assemble(vals)  # warm-up
    t_kernel, t_insert = [], []
    for _ in range(repeat):
        comm.Barrier()
        t0 = time.perf_counter()
        vals = kernels()
        t1 = time.perf_counter()
        coo.assemble(vals)
        comm.Barrier()
        t2 = time.perf_counter()
        t_kernel.append(comm.allreduce(t1 - t0, op=MPI.MAX))
        t_insert.append(t2 - t1)
    k, i = min(t_kernel), min(t_insert)
    ncells = mesh.global_num_cells()
    info = coo.mat.getInfo()
    nnz = comm.allreduce(info["nz_used"])
    return {"cells": ncells, "dofs": lay.global_size, "nonzeros": int(nnz),
            "kernel_s": k, "insert_s": i, "assembly_s": k + i, "prealloc_s": t_prealloc,
            "cells_per_s": ncells / (k + i), "dofs_per_s": lay.global_size / (k + i),
            "nonzeros_per_s": nnz / (k + i)}


def main(argv=None) -> int:
    """Run the benchmark and print a table (collective)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=float, nargs="+", default=[0.02, 0.01, 0.005])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--json", help="write results to this file")
    args = p.parse_args(argv)
    comm = PETSc.COMM_WORLD
    rows = []
    for h in args.sizes:
        mesh = disk_mesh(h, order=3, comm=comm)
        for name, (specs, forms) in OPERATORS.items():
            r = bench_operator(mesh, specs, forms, args.repeat)
            r.update({"operator": name, "h": h})
            rows.append(r)
    if comm.getRank() == 0:
        hdr = (f"{'operator':<24s} {'cells':>8s} {'DOFs':>9s} {'kernel s':>9s} "
               f"{'insert s':>9s} {'cells/s':>10s} {'DOFs/s':>10s} {'prealloc s':>10s}")
        print(f"pcaps assembly, {comm.getSize()} rank(s), {platform.processor() or 'cpu'}")
        print(hdr)
        for r in rows:
            print(f"{r['operator']:<24s} {r['cells']:>8d} {r['dofs']:>9d} {r['kernel_s']:>9.4f} "
                  f"{r['insert_s']:>9.4f} {r['cells_per_s']:>10.3g} {r['dofs_per_s']:>10.3g} "
                  f"{r['prealloc_s']:>10.3f}")
        if args.json:
            out = {"study": "assembly", "ranks": comm.getSize(),
                   "petsc": "{}.{}.{}".format(*PETSc.Sys.getVersion()),
                   "machine": platform.machine(), "date": time.strftime("%Y-%m-%d %H:%M"),
                   "cases": [dict(name=f"{r['operator']} h={r['h']}", passed=True, **r)
                             for r in rows]}
            with open(args.json, "w") as fh:
                json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
