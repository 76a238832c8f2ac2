"""Benchmark of the first-order acoustic solve: DOFs, assembly, factorization, solve, memory.

Three mesh sizes of the default cavity with the Table 1 capsule (bulk cells 8, 5.66 and
4 um, the wall layer of the default scene), each with MUMPS, SuperLU_dist and (serial
runs only) UMFPACK LU.  Peak memory is the process's maximum resident set size
(``getrusage``, summed over ranks) after each solve, and the increase it reached.

    pcaps bench acoustics [--json] [--quick]
    mpirun -n 2 .venv/bin/python bench/acoustics.py --json bench/results/acoustics-2ranks.json
"""

from __future__ import annotations

import gc
import resource
import time

from petsc4py import PETSc

from pcaps.problem import CapsuleProblem
from pcaps.solvers import OptionsManager
from pcaps.verify import acoustics as va

BULK_SIZES = (8e-6, 5.66e-6, 4e-6)
#: the two coarser meshes (``--quick``)
QUICK_SIZES = BULK_SIZES[:2]


def _rss_mb() -> float:
    """Maximum resident set size of this process so far (MB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench_case(comm, bulk: float, solver: str) -> dict:
    """Time one assembly + factorization + solve on the capsule cavity (collective)."""
    mcomm = comm.tompi4py()
    rss0 = _rss_mb()
    t0 = time.perf_counter()
    sc = va.scene([f"mesh.bulk_size_m={bulk}"], capsule="elastic")
    mesh = va.scene_mesh(sc, comm)
    t_mesh = time.perf_counter() - t0
    t0 = time.perf_counter()
    with OptionsManager("bench_acoustics_", {"pc_factor_mat_solver_type": solver}).inserted():
        pb = CapsuleProblem(sc, comm, prefix="bench_", mesh=mesh).acoustics
        t_setup = time.perf_counter() - t0
        pb.solve()
    t0 = time.perf_counter()
    pb.set_phase(1.0)
    pb.solve()
    t_resolve = time.perf_counter() - t0
    obs = va.cavity_observables(pb)
    rss = mcomm.allreduce(_rss_mb())
    row = {"name": f"acoustics_{solver}_bulk{bulk * 1e6:.2f}um", "solver": solver,
           "ranks": mcomm.size, "cells": mesh.global_num_cells(), "dofs": pb.dofs,
           "nnz": int(pb.matrix.getInfo()["nz_used"]),
           "mesh_load_s": t_mesh, "setup_s": t_setup,
           "assembly_s": pb.timings["assembly_s"],
           "factorization_s": pb.timings["factorization_s"],
           "solve_s": pb.timings["solve_s"] - t_resolve, "resolve_new_phase_s": t_resolve,
           "peak_rss_MB_sum": rss, "rss_increase_MB_sum": rss - mcomm.allreduce(rss0),
           "p1_wall_mid_left_Pa": obs["p1_wall_mid_left_Pa"], "passed": True}
    pb.destroy()
    mesh.destroy()
    gc.collect()
    return row


def run(comm=None, sizes=BULK_SIZES, solvers=None) -> dict:
    """Run the acoustic solver benchmark (collective).

    Parameters
    ----------
    comm : petsc4py.PETSc.Comm, optional
        Communicator (default ``PETSc.COMM_WORLD``).
    sizes : sequence of float
        Bulk cell sizes (m) of the capsule cavity.
    solvers : sequence of str, optional
        LU packages (default MUMPS, SuperLU_dist, and UMFPACK on one rank).

    Returns
    -------
    dict
        ``{"study": "acoustics", "cases": [...]}``, one case per (size, solver).
    """
    comm = PETSc.COMM_WORLD if comm is None else comm
    if solvers is None:
        solvers = ["mumps", "superlu_dist"] + (["umfpack"] if comm.getSize() == 1 else [])
    rows = [bench_case(comm, bulk, solver) for bulk in sizes for solver in solvers]
    return {"study": "acoustics", "cases": rows}


def table(rows: list[dict]) -> str:
    """Format benchmark rows as a text table."""
    lines = [f"{'solver':13s} {'ranks':>5s} {'cells':>7s} {'dofs':>8s} {'assem s':>8s} "
             f"{'factor s':>9s} {'solve s':>8s} {'phase s':>8s} {'peakMB':>8s} "
             f"{'|p| wall Pa':>12s}"]
    for r in rows:
        lines.append(f"{r['solver']:13s} {r['ranks']:5d} {r['cells']:7d} {r['dofs']:8d} "
                     f"{r['assembly_s']:8.2f} {r['factorization_s']:9.2f} {r['solve_s']:8.3f} "
                     f"{r['resolve_new_phase_s']:8.3f} {r['peak_rss_MB_sum']:8.0f} "
                     f"{r['p1_wall_mid_left_Pa']:12.6g}")
    return "\n".join(lines)
