"""Speed against error of the capsule in shear (issue 5): which mesh and step to pick.

Ca = 0.05 (Hooke, equal viscosities), box W = 16 a0, integrated to ``k t = 6`` (steady
tank-treading) with the production stepper (Lagrangian membrane, BDF2, Newton), for
32, 48 and 96 curve elements
(the bulk mesh follows the interface size) and ``k dt`` = 0.1, 0.05, 0.025.  Each case
reports the steady D and theta, the wall time and the cost per step, and two errors:

* ``D_error_discretization``: against the finest run of the same box (96 elements,
  ``k dt = 0.025``) -- the error a user controls with the mesh and the step;
* ``D_error_unbounded``: against the boundary-integral steady D in unbounded shear
  (:mod:`pcaps.reference.bim`), which adds the box's confinement (about 2.3 % at
  W = 16, falling as 1/W^2: see ``pcaps verify shear``).

Serial (the shear problem runs on one rank).  Timings are never asserted in tests.

    pcaps bench shear [--json] [--quick]
    .venv/bin/python bench/shear.py --json bench/results/shear.json --plot bench/results/shear.png
"""

from __future__ import annotations

import time

from petsc4py import PETSc

from pcaps.benchmarks.common import machine_info
from pcaps.problem import CapsuleProblem
from pcaps.reference.bim import simulate_shear
from pcaps.verify.shear import shear_records, shear_scene

#: (curve elements, k dt) of the full study; the finest is the reference
SIZES = tuple((nc, dt) for nc in (32, 48, 96) for dt in (0.1, 0.05, 0.025))
QUICK_SIZES = ((16, 0.1), (24, 0.1))
CAPILLARY = 0.05
BOX = 16.0


def bench_case(interface_cells: int, dt: float, t_end: float = 6.0) -> dict:
    """Run one setting to ``t_end`` and time it (serial)."""
    t0 = time.perf_counter()
    h = 2 * 3.141592653589793 / interface_cells
    scene = shear_scene(CAPILLARY, BOX, interface_cells=interface_cells,
                        bulk_size=min(BOX / 8, 16 * h), dt=dt, t_end=t_end)
    with CapsuleProblem(scene, PETSc.COMM_SELF) as pb:
        t_setup = time.perf_counter() - t0
        t0 = time.perf_counter()
        recs = shear_records(pb, dt, t_end, every=10**9)
        wall = time.perf_counter() - t0
        ob = recs[-1]
        return {"name": f"shear nc={interface_cells} dt={dt:g}", "passed": True,
                "interface_cells": interface_cells, "dt_kt": dt, "t_end_kt": t_end,
                "cells": int(pb.mesh.global_num_cells()), "steps": pb.steps,
                "remeshes": pb.remeshes, "D": ob["D"], "theta_rad": ob["theta"],
                "area_drift": ob["area"] / recs[0]["area"] - 1.0, "setup_s": t_setup,
                "wall_s": wall, "step_s": wall / max(pb.steps, 1)}


def run(comm=None, sizes=SIZES, t_end: float = 6.0) -> dict:
    """All cases; the errors are taken against the last (finest) case and BIM."""
    cases = [bench_case(nc, dt, t_end) for nc, dt in sizes]
    ref = simulate_shear(CAPILLARY, N=64, t_end=max(t_end, 6.0))
    finest = cases[-1]["D"]
    for c in cases:
        c["D_reference_finest"] = finest
        c["D_error_discretization"] = abs(c["D"] - finest) / finest
        c["D_reference_bim"] = ref.steady_D
        c["D_error_unbounded"] = abs(c["D"] - ref.steady_D) / ref.steady_D
    return {"study": "shear", "machine": machine_info(comm), "cases": cases}


def table(cases: list[dict]) -> str:
    """Markdown table of speed against error."""
    lines = ["| curve elements | k dt | cells | steps | wall (s) | s/step | D | "
             "err vs finest | err vs BIM (unbounded) | area drift |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for c in cases:
        lines.append(f"| {c['interface_cells']} | {c['dt_kt']:g} | {c['cells']} | "
                     f"{c['steps']} | {c['wall_s']:.1f} | {c['step_s']:.3f} | {c['D']:.5f} | "
                     f"{c['D_error_discretization']:.2e} | {c['D_error_unbounded']:.2e} | "
                     f"{c['area_drift']:.1e} |")
    return "\n".join(lines)


def plot(cases: list[dict], path) -> None:
    """Error in the steady D against wall time, one line per mesh."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4))
    for nc in sorted({c["interface_cells"] for c in cases}):
        sel = [c for c in cases if c["interface_cells"] == nc and c["D_error_discretization"] > 0]
        if sel:
            ax.loglog([c["wall_s"] for c in sel], [c["D_error_discretization"] for c in sel],
                      "o-", label=f"{nc} curve elements (k dt = "
                      + ", ".join(f"{c['dt_kt']:g}" for c in sel) + ")")
    ax.set_xlabel("wall time to k t = 6 (s, 1 rank)")
    ax.set_ylabel("relative error of steady D vs finest")
    ax.set_title("capsule in shear, Ca = 0.05, W = 16 a0")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
