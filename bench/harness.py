"""Benchmark harness (``make bench``): pcaps next to DOLFINx and scikit-fem, in one run.

Writes the gmsh files once (``build/bench/meshes``), measures the memory bandwidth, runs
(sequentially, each in its own interpreter, on the same files and machine)

1. the pcaps assembly benchmark on 1 rank and on ``--ranks`` ranks (``mpirun``),
2. the DOLFINx 0.5.2 peer (Debian's python3) and the scikit-fem peer (its own venv),
3. the pcaps solver benchmark on 1 and ``--ranks`` ranks,
4. the acoustic direct-solver benchmark (bench/acoustics.py) on 1 and ``--ranks`` ranks,
5. a cProfile of the pcaps P3 vector assembly,

and writes ``bench/results/{assembly,solvers,scaling}.json`` and ``bench/RESULTS.md``.
Ratios are computed from numbers of this run only.  Timings are never asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from pcaps.benchmarks import assembly as pa
from pcaps.benchmarks import solvers as ps
from pcaps.benchmarks.common import (
    COEF_IN,
    COEF_OUT,
    copy_bandwidth,
    machine_info,
    traffic_bytes,
    write_disk_msh,
)
from pcaps.mesh import labels

ROOT = Path(__file__).resolve().parent.parent
HEADLINE = "P3 vector symgrad+mass"


def log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def run_json(cmd: list[str], out: Path | None = None, timeout: float = 3600) -> dict | None:
    """Run a command; return the JSON it wrote to ``out`` (or printed), None on failure."""
    log(" ".join(cmd[:4]) + (" ..." if len(cmd) > 4 else ""))
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_btl="self,vader,tcp", OMPI_MCA_btl_vader_single_copy_mechanism="none",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env,
                             cwd=ROOT)
    except (OSError, subprocess.TimeoutExpired) as exc:
        log(f"failed: {exc}")
        return None
    text = out.read_text() if out is not None and out.exists() else res.stdout
    try:
        return json.loads(text.strip().splitlines()[-1] if out is None else text)
    except (json.JSONDecodeError, IndexError):
        log(f"failed (rc {res.returncode}): {res.stderr[-2000:]}")
        return None


def pcaps_cmd(py: str, ranks: int, args: list[str]) -> list[str]:
    cmd = [py, "-m", "pcaps.benchmarks", *args]
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), "--oversubscribe", *cmd]
    return cmd


def ratio(a, b):
    return a / b if a and b else None


def assembly_study(cfg, meshes: Path, bw: dict, tmp: Path) -> tuple[dict, list[dict]]:
    sizes = [str(h) for h in cfg.sizes]
    ops = list(cfg.operators or pa.OPERATORS)
    common = ["--sizes", *sizes, "--repeat", str(cfg.repeat), "--mesh-dir", str(meshes),
              "--operators", *ops]
    runs = {}
    for ranks in sorted({1, cfg.ranks}):
        out = tmp / f"assembly-{ranks}.json"
        runs[ranks] = run_json(pcaps_cmd(cfg.python, ranks, ["assembly", *common,
                                                             "--json", str(out)]), out)
    p1 = [str(meshes / f"disk-{h:g}.msh") for h in cfg.sizes]
    p3 = [str(meshes / f"disk-{h:g}-p3.msh") for h in cfg.sizes]
    peer_args = ["--operators", *ops, "--repeat", str(cfg.repeat),
                 "--inner-tag", str(labels.INNER), "--coef-in", str(COEF_IN),
                 "--coef-out", str(COEF_OUT)]
    peers = {}
    if not cfg.skip_peers and Path(cfg.dolfinx_python).exists():
        peers["dolfinx"] = run_json([cfg.dolfinx_python, "bench/peers/dolfinx_assembly.py",
                                     *p1, *p3, *peer_args])
    if not cfg.skip_peers and Path(cfg.skfem_python).exists():
        peers["scikit-fem"] = run_json([cfg.skfem_python, "bench/peers/skfem_assembly.py",
                                        *p1, *peer_args, "--budget", str(cfg.peer_budget)])
    cases = []
    for res in runs.values():
        for c in (res or {}).get("cases", []):
            c["code"] = "pcaps"
            cases.append(c)
    for code, res in peers.items():
        for c in (res or {}).get("cases", []):
            g = c["geometry_degree"]
            h = float(c["mesh"].split("-")[1].removesuffix(".msh"))
            c.update(code=code, version=res.get("version"), h=h, passed=True,
                     name=f"{code} {c['operator']} h={h:g} geometry=P{g}")
            cases.append(c)
    for c in cases:
        if c.get("passed") and "assembly_s" in c:
            c["traffic_bytes"] = traffic_bytes(c["cells"], c["element_entries"],
                                               c["geometry_nodes"], c["nonzeros"])
            c["bytes_per_s"] = c["traffic_bytes"] / c["assembly_s"]
            c["fraction_of_copy_bandwidth"] = c["bytes_per_s"] / bw["bytes_per_s"]

    def find(code, op, h, g, ranks=1):
        for c in cases:
            if (c["code"], c.get("operator"), c.get("h"), c.get("geometry_degree"),
                    c.get("ranks", 1)) == (code, op, h, g, ranks) and c.get("passed"):
                return c
        return None

    comparisons = []
    for op in ops:
        for h in cfg.sizes:
            for g in (3, 1):
                me = find("pcaps", op, h, g)
                if me is None:
                    continue
                dx = find("dolfinx", op, h, g)
                sk = find("scikit-fem", op, h, 1)
                comparisons.append({
                    "name": f"ratio {op} h={h:g} geometry=P{g}", "passed": True,
                    "operator": op, "h": h, "geometry_degree": g, "cells": me["cells"],
                    "dofs": me["dofs"], "pcaps_cells_per_s": me["cells_per_s"],
                    "dolfinx_cells_per_s": dx and dx["cells_per_s"],
                    "skfem_cells_per_s": sk and sk["cells_per_s"],
                    "pcaps_over_dolfinx": ratio(me["cells_per_s"], dx and dx["cells_per_s"]),
                    "pcaps_over_skfem": ratio(me["cells_per_s"], sk and sk["cells_per_s"])})
    scaling = []
    if cfg.ranks > 1:
        for op in ops:
            for h in cfg.sizes:
                for g in (3, 1):
                    one, many = find("pcaps", op, h, g, 1), find("pcaps", op, h, g, cfg.ranks)
                    if one and many:
                        scaling.append({
                            "name": f"assembly {op} h={h:g} geometry=P{g}", "passed": True,
                            "kind": "assembly", "operator": op, "h": h,
                            "geometry_degree": g, "dofs": one["dofs"], "ranks": cfg.ranks,
                            "time_1_s": one["assembly_s"], "time_n_s": many["assembly_s"],
                            "speedup": one["assembly_s"] / many["assembly_s"],
                            "kernel_speedup": one["kernel_s"] / many["kernel_s"],
                            "insert_speedup": one["insert_s"] / many["insert_s"],
                            "cpu_fraction_1": one.get("kernel_cpu_fraction"),
                            "cpu_fraction_n": many.get("kernel_cpu_fraction")})
    study = {"study": "assembly", "machine": cfg.machine, "bandwidth": bw,
             "peers": {k: (v or {}).get("version") for k, v in peers.items()},
             "cases": cases + comparisons}
    return study, scaling


def solver_study(cfg, meshes: Path, tmp: Path) -> tuple[dict, list[dict]]:
    sizes = [str(h) for h in cfg.solver_sizes]
    runs = {}
    for ranks in sorted({1, cfg.ranks}):
        out = tmp / f"solvers-{ranks}.json"
        runs[ranks] = run_json(pcaps_cmd(cfg.python, ranks, [
            "solvers", "--sizes", *sizes, "--mesh-dir", str(meshes), "--json", str(out)]),
            out)
    cases = [c for res in runs.values() for c in (res or {}).get("cases", [])]
    scaling = []
    if cfg.ranks > 1:
        for c in cases:
            if c["ranks"] != 1 or not c.get("passed") or c.get("skipped"):
                continue
            other = [d for d in cases if d["ranks"] == cfg.ranks and d["solver"] == c["solver"]
                     and d["h"] == c["h"] and d.get("passed") and not d.get("skipped")]
            if other:
                key = "factor_s" if c["kind"] == "direct" else "total_s"
                t1 = c[key] + (c["solve_s"] if c["kind"] == "direct" else 0.0)
                d = other[0]
                tn = d[key] + (d["solve_s"] if d["kind"] == "direct" else 0.0)
                scaling.append({"name": f"{c['kind']} {c['solver']} h={c['h']:g}",
                                "passed": True, "kind": c["kind"], "solver": c["solver"],
                                "h": c["h"], "dofs": c["dofs"], "ranks": cfg.ranks,
                                "time_1_s": t1, "time_n_s": tn, "speedup": t1 / tn,
                                "cpu_fraction_1": c.get("cpu_fraction"),
                                "cpu_fraction_n": d.get("cpu_fraction")})
    return {"study": "solvers", "machine": cfg.machine, "cases": cases}, scaling


def acoustics_study(cfg, tmp: Path) -> tuple[dict, list[dict]]:
    """Run the acoustic direct solvers (bench/acoustics.py, issue 3) on 1 and n ranks."""
    runs = {}
    for ranks in sorted({1, cfg.ranks}):
        out = tmp / f"acoustics-{ranks}.json"
        cmd = [cfg.python, "bench/acoustics.py", "--json", str(out)]
        if cfg.acoustics_quick:
            cmd.append("--quick")
        if ranks > 1:
            cmd = ["mpirun", "-n", str(ranks), "--oversubscribe", *cmd]
        runs[ranks] = run_json(cmd, out)
    cases = [c for res in runs.values() for c in (res or {}).get("cases", [])]
    scaling = []
    for c in cases:
        if c["ranks"] != 1:
            continue
        for d in cases:
            if d["ranks"] == cfg.ranks > 1 and d["solver"] == c["solver"] and \
                    d["dofs"] == c["dofs"]:
                t1 = c["factorization_s"] + c["solve_s"]
                tn = d["factorization_s"] + d["solve_s"]
                scaling.append({"name": f"acoustics {c['solver']} {c['dofs']} DOFs",
                                "passed": True, "kind": "acoustics", "solver": c["solver"],
                                "h": 0.0, "dofs": c["dofs"], "ranks": cfg.ranks,
                                "time_1_s": t1, "time_n_s": tn, "speedup": t1 / tn})
    return {"study": "acoustics", "machine": cfg.machine, "cases": cases}, scaling


def profile_study(cfg, meshes: Path) -> list[dict]:
    h = cfg.sizes[len(cfg.sizes) // 2]
    code = ("import json; from pcaps.benchmarks.assembly import profile; "
            f"print(json.dumps(profile({HEADLINE!r}, {h!r}, {str(meshes)!r}, 3)))")
    res = run_json([cfg.python, "-c", code])
    return res or []


# -- report ---------------------------------------------------------------------------
def _g(x, fmt=".3g"):
    return "-" if x is None else format(x, fmt)


#: the coupled-capsule records (``pcaps bench capsule --json`` / bench/capsule.py) shown in
#: RESULTS.md, newest measurement of each scene
CAPSULE_RECORDS = ("capsule-default.json", "capsule-disc.json", "capsule-sweep-quick.json",
                   "capsule-sweep-16.json")


def capsule_section(results: Path) -> list[str]:
    """Markdown lines of the coupled-capsule records in ``results`` against issue 13's targets."""
    rows = []
    for name in CAPSULE_RECORDS:
        path = results / name
        if not path.exists():
            continue
        rec = json.loads(path.read_text())
        cases = {c["name"]: c for c in rec.get("cases", [])}
        # a sweep-only record has no floor: its cells and machine are the sweep's
        floor = cases.get("floor", cases.get("sweep", {}))
        where = (f"{rec.get('scene', '?')}, {floor.get('cells', '?')} cells, "
                 f"{floor.get('machine', rec.get('machine', {}).get('cpu', '?'))}")
        def row(measure: str, value: float, fmt: str, target: str, met: bool,
                name: str = name, where: str = where) -> None:
            rows.append(f"| {name} | {measure} | {value:{fmt}} | {target} | "
                        f"{'met' if met else 'not met'} | {where} |")

        if "step" in cases:
            c = cases["step"]
            row(f"step / floor (accepted, dt = {c['dt_s']:g} s)", c["ratio_to_floor"], ".1f",
                "<= 3", c["ratio_to_floor"] <= 3)
        if "run" in cases:
            c = cases["run"]
            row(f"run / floor ({c['wall_s']:.0f} s, serial)", c["floors"], ".0f", "<= 300",
                c["floors"] <= 300)
        for key, c in cases.items():
            if key.startswith("run-") and "speedup" in c:
                row(f"{c['ranks']} ranks / 1 ({c['wall_s']:.0f} s)", c["speedup"], ".2f",
                    ">= 1.6", c["speedup"] >= 1.6)
        if "sweep" in cases:
            c = cases["sweep"]
            row(f"sweep of {c['phases']} phases, -j 2 ({c['wall_s']:.0f} s against "
                f"{c['single_runs_s']:.0f} s one at a time)", c["speedup"], ".2f", ">= 1.8",
                c["speedup"] >= 1.8)
    if not rows:
        return []
    return ["", "## Coupled capsule (issue 13: pcaps bench capsule, bench/capsule.py)", "",
            "Floor = one acoustic + one Stokes substitution + one residual assembly of the "
            "scene (median); step = mean wall time of the accepted full steps; run = the "
            "scene from rest to steady state as `pcaps run` runs it; sweep = `pcaps sweep "
            "-j 2` against the same cases one at a time (separate processes: no "
            "factorization is shared between phases). Records as committed in "
            "bench/results/.", "",
            "| record | measure | value | target | | scene, machine |",
            "|---|---|---|---|---|---|", *rows]


def pareto_section(results: Path) -> list[str]:
    """Markdown lines of ``capsule-pareto.json`` (speed against error, issue 13)."""
    path = results / "capsule-pareto.json"
    if not path.exists():
        return []
    from pcaps.benchmarks.pareto import table

    rec = json.loads(path.read_text())
    ref = rec["reference"]
    machine = rec["cases"][0]["machine"] if rec["cases"] else "?"
    return ["", "## Coupled capsule: speed against error (issue 13: "
            "`python -m pcaps.benchmarks.pareto`)", "",
            f"phi = 15 pi/64 from rest to steady state, serial, {machine}; relative errors "
            f"of the steady D, theta, omega_tt against {ref['source']} ({ref['cells']} "
            f"cells, {ref['wall_s']:.0f} s); front = no other case both faster and more "
            "accurate in max(error D, error theta). Plot: bench/results/capsule-pareto.png.",
            "", rec.get("note", ""), "", table(rec)]


def solvers3d_section(results: Path) -> list[str]:
    """Markdown lines of ``solvers3d.json`` (bench/solvers3d.py: the 3-D solver path)."""
    path = results / "solvers3d.json"
    if not path.exists():
        return []
    from pcaps.benchmarks.solvers3d import table

    rec = json.loads(path.read_text())
    return ["", "## 3-D solvers (issue 30: bench/solvers3d.py)", "",
            f"{rec['machine'].get('cpu', '?')}; `{rec['command']}` (4 ranks: the quick "
            "sizes, oversubscribed, for correctness). Stokes P2/P1 on the unit cube (the "
            "manufactured flow), acoustics P2/P1 on the 100 um slip cube; iterations to "
            "1e-10 (Stokes) and 1e-8 (acoustics, at most 300); wall = assembly, set-up and "
            "solve; MUMPS memory = INFOG(21)/INFOG(22), the effective MB of the largest "
            "rank and of all. Reading: docs/three-d.md section 4.", "", *table(rec)]


def write_markdown(path: Path, cfg, asm: dict, sol: dict, scaling: dict, prof: list,
                   wall: float, acoustics: dict | None = None) -> None:
    m = cfg.machine
    bw = asm["bandwidth"]
    L = ["# Benchmark results", "",
         f"Regenerated by `make bench` (bench/harness.py) on {m['date']}, in {wall:.0f} s.",
         "",
         f"* Machine: {m['cpu']}, {m['cores']} cores ({m['machine']}), load average "
         f"{m['load_average_1min']:.2f} at the start (the machine may be shared: compare "
         "numbers of the same run only; the ratios below are).",
         f"* PETSc {m['petsc']}, Python {m['python']}, numpy {m['numpy']}; ranks: 1 and "
         f"{cfg.ranks} (`mpirun -n {cfg.ranks}`).",
         "* Peers: " + ", ".join(f"{k} {v}" for k, v in asm["peers"].items()) + ".",
         f"* Memory bandwidth (numpy copy of {bw['array_bytes'] / 1e6:.0f} MB, best of 5, "
         f"read + write counted): **{bw['bytes_per_s'] / 1e9:.2f} GB/s**.",
         "", "## Assembly", "",
         "Same gmsh files for every code; coefficient 10 inside the disk, 1 outside. "
         "Best of 5 after a warm-up; cells/s over the whole assembly into the code's "
         "matrix (pcaps: Cython kernels + `MatSetValuesCOO` + assembly; DOLFINx: "
         "`zeroEntries` + `assemble_matrix` + `assemble`; scikit-fem: `asm` into scipy "
         "sparse, + `bmat` for Stokes). Geometry P3: pcaps' isoparametric curved mesh, "
         "DOLFINx reads the gmsh order-3 file of the same mesh (cubic coordinate "
         "element); P1: straight cells for all. scikit-fem always uses straight P1 "
         "geometry (`MeshTri(points, cells)`), so its column is repeated against both. "
         "Quadrature: degree 2 k_max for every code; pcaps and DOLFINx the same collapsed "
         "Gauss-Jacobi rule (16 points at degree 6; DOLFINx's default would be 12 "
         "Xiao-Gimbutas points), scikit-fem its own rule of that order (12 points at "
         "degree 6).", "",
         "| operator | geom | h | cells | DOFs | pcaps cells/s | DOLFINx cells/s | "
         "skfem cells/s | pcaps/DOLFINx | pcaps/skfem |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for c in asm["cases"]:
        if c["name"].startswith("ratio"):
            L.append(f"| {c['operator']} | P{c['geometry_degree']} | {c['h']:g} | "
                     f"{c['cells']} | {c['dofs']} | {_g(c['pcaps_cells_per_s'])} | "
                     f"{_g(c['dolfinx_cells_per_s'])} | {_g(c['skfem_cells_per_s'])} | "
                     f"**{_g(c['pcaps_over_dolfinx'], '.2f')}** | "
                     f"{_g(c['pcaps_over_skfem'], '.2f')} |")
    L += ["", "### Rates and bytes moved", "",
          "Byte model (the same for every code, a lower bound): each element-matrix "
          "entry written once and read once (16 B), each cell's geometry nodes read once "
          "(16 B per node), each stored nonzero of the global matrix read and written once "
          "(16 B); index arrays and temporaries not counted. `GB/s` is that traffic over "
          "the assembly time; `% bw` its fraction of the copy bandwidth above. pcaps' "
          "assembly time is split into the element kernels and the insertion "
          "(`MatSetValuesCOO` + `MatAssembly`, timed apart, best of 5 each); the one-time "
          "COO preallocation (pcaps) / sparsity pattern (DOLFINx) / basis set-up "
          "(scikit-fem) is not in the assembly time.", "",
          "| code | operator | geom | ranks | h | DOFs | nonzeros | s | cells/s | DOFs/s | "
          "nnz/s | GB/s | % bw | kernel s | insert s | prealloc/setup s |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in asm["cases"]:
        if c["name"].startswith("ratio") or not c.get("passed") or "assembly_s" not in c:
            continue
        setup = c.get("prealloc_s", c.get("setup_s"))
        L.append(f"| {c['code']} | {c['operator']} | P{c['geometry_degree']} | "
                 f"{c.get('ranks', 1)} | {c['h']:g} | {c['dofs']} | {c['nonzeros']} | "
                 f"{c['assembly_s']:.4f} | {_g(c['cells_per_s'])} | {_g(c['dofs_per_s'])} | "
                 f"{_g(c['nonzeros_per_s'])} | {c['bytes_per_s'] / 1e9:.2f} | "
                 f"{100 * c['fraction_of_copy_bandwidth']:.1f} | {_g(c.get('kernel_s'), '.4f')} | "
                 f"{_g(c.get('insert_s'), '.4f')} | {_g(setup, '.3f')} |")
    failed = [c for c in asm["cases"] if not c.get("passed")]
    if failed:
        L += ["", "Failed cases: " + "; ".join(f"{c['name']}: {c.get('error')}"
                                              for c in failed)]
    L += ["", f"### Where pcaps' time goes ({HEADLINE}, geometry P3, serial, cProfile)", "",
          "Own time per assembly of the top functions (the Cython kernels are not profiled "
          "inside: `matrix` is the element kernel call, `CooMatrix.assemble` holds the "
          "`np.concatenate` of the blocks' values and `MatSetValuesCOO`/`MatAssembly`). "
          "cProfile adds its own overhead to Python-level calls.", "",
          "| function | calls | own s | cumulative s |", "|---|---|---|---|"]
    for r in prof:
        L.append(f"| `{r['function']}` | {r['ncalls']} | {r['tottime_s']:.4f} | "
                 f"{r['cumtime_s']:.4f} |")
    L += ["", "## Direct solvers (Stokes P3/P2, viscosity jump 10)", "",
          "`preonly` + LU. Factor = `KSPSetUp` (symbolic + numeric). RSS = resident memory "
          "held after the factorization minus before (per rank, max over ranks); peak = "
          "growth of `getrusage` max RSS. MUMPS: INFOG(16)/(21) estimated/effective MB on "
          "the largest rank, INFOG(29) entries in factors.", "",
          "| solver | ranks | h | DOFs | factor s | solve s | residual | RSS MB | peak MB | "
          "MUMPS est/eff MB | factor entries |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in sol["cases"]:
        if c["kind"] != "direct":
            continue
        if c.get("skipped") or not c.get("passed"):
            L.append(f"| {c['solver']} | {c['ranks']} | {c['h']:g} | {c['dofs']} | "
                     f"{c.get('skipped') or c.get('error')} ||||||| ")
            continue
        inf = c.get("mumps_infog", {})
        L.append(f"| {c['solver']} | {c['ranks']} | {c['h']:g} | {c['dofs']} | "
                 f"{c['factor_s']:.3f} | {c['solve_s']:.4f} | {c['residual']:.1e} | "
                 f"{c['rss_delta_MB']:.0f} | {c['maxrss_delta_MB']:.0f} | "
                 f"{inf.get('est_max_MB', '-')}/{inf.get('eff_max_MB', '-')} | "
                 f"{inf.get('factor_entries', '-')} |")
    L += ["", "## Stokes field splits (P3/P2, viscosity jump 10)", "",
          "FGMRES (rtol 1e-8) + `PCFIELDSPLIT` Schur, preconditioner `a11` = "
          "-(1/mu) M_p (pressure mass, 1/mu per phase), applied by LU; velocity block by "
          "LU (MUMPS) or by CG (rtol 1e-4) with BoomerAMG / GAMG. Time = set-up + solve "
          "(the sub-solvers are set up inside the first apply).", "",
          "| variant | ranks | h | DOFs | outer its | last inner its | converged | "
          "time s | residual |", "|---|---|---|---|---|---|---|---|---|"]
    for c in sol["cases"]:
        if c["kind"] != "fieldsplit":
            continue
        if not c.get("passed"):
            L.append(f"| {c['solver']} | {c['ranks']} | {c['h']:g} | {c['dofs']} | "
                     f"{c.get('error')} ||||| ")
            continue
        L.append(f"| {c['solver']} | {c['ranks']} | {c['h']:g} | {c['dofs']} | "
                 f"{c['iterations']} | {c['velocity_ksp_last_iterations']} | "
                 f"{c['converged']} | {c['total_s']:.3f} | {c['residual']:.1e} |")
    if acoustics and acoustics.get("cases"):
        L += ["", "## Acoustic direct solvers (bench/acoustics.py, capsule cavity)", "",
              "The first-order acoustic system (issue 3) on the default cavity scene: "
              "factorization and solve of the complex mixed P3/P2 operator; peak RSS summed "
              "over ranks.", "",
              "| solver | ranks | DOFs | nonzeros | assembly s | factor s | solve s | "
              "peak RSS MB (sum) | RSS increase MB |", "|---|---|---|---|---|---|---|---|---|"]
        for c in acoustics["cases"]:
            L.append(f"| {c['solver']} | {c['ranks']} | {c['dofs']} | {c['nnz']} | "
                     f"{c['assembly_s']:.3f} | {c['factorization_s']:.3f} | "
                     f"{c['solve_s']:.4f} | {c['peak_rss_MB_sum']:.0f} | "
                     f"{c['rss_increase_MB_sum']:.0f} |")
    L += ["", f"## Scaling: {cfg.ranks} ranks against 1", "",
          "Speedup = time on 1 rank / time on the other (assembly: best of 5; direct: "
          "factor + solve; field split: set-up + solve). Same machine, same run.", "",
          "Assembly also: the speedups of the kernel and insertion stages, and the CPU "
          "fraction of the kernel stage on the n-rank run (process CPU time / wall time, "
          "minimum over ranks: about 1 when each rank had a core to itself, about 0.5 "
          "when it shared one; below 1 the speedup measures the machine's load, not "
          "pcaps).", "",
          "Solvers: the CPU fractions of the 1-rank and the n-rank run (same meaning).", "",
          "| kind | case | h | DOFs | 1 rank s | n ranks s | speedup | kernel | insert | "
          "CPU fraction (1 / n ranks) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for c in scaling["cases"]:
        what = c.get("operator", c.get("solver"))
        h = f"{c['h']:g}" if c["h"] else "-"
        if c["kind"] == "assembly":
            what += f" (P{c['geometry_degree']} geometry)"
        L.append(f"| {c['kind']} | {what} | {h} | {c['dofs']} | "
                 f"{c['time_1_s']:.4f} | {c['time_n_s']:.4f} | **{c['speedup']:.2f}** | "
                 f"{_g(c.get('kernel_speedup'), '.2f')} | {_g(c.get('insert_speedup'), '.2f')} "
                 f"| {_g(c.get('cpu_fraction_1'), '.2f')} / {_g(c.get('cpu_fraction_n'), '.2f')} "
                 "|")
    L += capsule_section(path.parent / "results")
    L += pareto_section(path.parent / "results")
    L += solvers3d_section(path.parent / "results")
    L += ["", "## Targets", "",
          f"Load average at the end of the run: {asm.get('load_average_end', 0.0):.2f} "
          f"({m['cores']} cores).", ""]
    head = [c for c in asm["cases"] if c["name"].startswith("ratio")
            and c["operator"] == HEADLINE]
    for c in head:
        r = c["pcaps_over_dolfinx"]
        L.append(f"* pcaps/DOLFINx cells/s, {HEADLINE}, geometry P{c['geometry_degree']}, "
                 f"{c['dofs']} DOFs: {_g(r, '.2f')} (target >= 1.5: "
                 f"{'met' if r and r >= 1.5 else 'not met'})")
    for c in scaling["cases"]:
        if c["kind"] == "assembly" and c["operator"] == HEADLINE:
            L.append(f"* {cfg.ranks}-rank assembly speedup, {HEADLINE}, geometry "
                     f"P{c['geometry_degree']}, {c['dofs']} DOFs: {c['speedup']:.2f} "
                     f"(target >= 1.8: {'met' if c['speedup'] >= 1.8 else 'not met'})")
    if cfg.notes and Path(cfg.notes).exists():
        L += ["", Path(cfg.notes).read_text().rstrip()]
    path.write_text("\n".join(L) + "\n")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=float, nargs="+", default=list(pa.SIZES))
    p.add_argument("--solver-sizes", type=float, nargs="+", default=list(ps.SIZES))
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--operators", nargs="+", choices=list(pa.OPERATORS),
                   help="assembly operators (default all)")
    p.add_argument("--ranks", type=int, default=2)
    p.add_argument("--python", default=sys.executable, help="pcaps' interpreter")
    p.add_argument("--dolfinx-python", default="/usr/bin/python3")
    p.add_argument("--skfem-python", default=str(ROOT / "build/bench-venv/bin/python"))
    p.add_argument("--peer-budget", type=float, default=30.0,
                   help="seconds of timed repeats per scikit-fem case (fewer repeats "
                        "beyond it, reported)")
    p.add_argument("--skip-peers", action="store_true")
    p.add_argument("--skip-solvers", action="store_true")
    p.add_argument("--skip-acoustics", action="store_true",
                   help="do not run bench/acoustics.py")
    p.add_argument("--acoustics-quick", action="store_true",
                   help="bench/acoustics.py --quick (the two coarser meshes)")
    p.add_argument("--mesh-dir", default=str(ROOT / "build/bench/meshes"))
    p.add_argument("--results", default=str(ROOT / "bench/results"))
    p.add_argument("--markdown", default=str(ROOT / "bench/RESULTS.md"))
    p.add_argument("--notes", default=str(ROOT / "bench/NOTES.md"),
                   help="hand-written analysis appended to the markdown")
    p.add_argument("--report-only", action="store_true",
                   help="rewrite the markdown from the JSON results (no benchmark run)")
    cfg = p.parse_args(argv)
    res = Path(cfg.results)
    if cfg.report_only:
        data = {n: json.loads((res / f"{n}.json").read_text())
                for n in ("assembly", "solvers", "scaling", "acoustics")
                if (res / f"{n}.json").exists()}
        cfg.machine = data["assembly"]["machine"]
        cfg.ranks = max([c["ranks"] for c in data["scaling"]["cases"]] or [1])
        write_markdown(Path(cfg.markdown), cfg, data["assembly"], data["solvers"],
                       data["scaling"], data["assembly"].get("profile", []),
                       data["assembly"].get("wall_s", 0.0), data.get("acoustics"))
        return 0
    t_start = time.perf_counter()
    if shutil.which("mpirun") is None:
        cfg.ranks = 1
    cfg.machine = machine_info()
    meshes = Path(cfg.mesh_dir)
    meshes.mkdir(parents=True, exist_ok=True)
    tmp = Path(cfg.results) / ".raw"
    tmp.mkdir(parents=True, exist_ok=True)
    log("meshes")
    for h in sorted(set(cfg.sizes) | set(cfg.solver_sizes)):
        write_disk_msh(h, meshes)
    for h in cfg.sizes:
        write_disk_msh(h, meshes, order=3)
    log("memory bandwidth")
    bw = copy_bandwidth()
    asm, scal_a = assembly_study(cfg, meshes, bw, tmp)
    if cfg.skip_solvers:
        sol, scal_s = {"study": "solvers", "machine": cfg.machine, "cases": []}, []
    else:
        sol, scal_s = solver_study(cfg, meshes, tmp)
    acou, scal_c = None, []
    if not cfg.skip_acoustics and (ROOT / "bench/acoustics.py").exists():
        acou, scal_c = acoustics_study(cfg, tmp)
    prof = profile_study(cfg, meshes)
    asm["profile"] = prof
    scaling = {"study": "scaling", "machine": cfg.machine,
               "cases": scal_a + scal_s + scal_c}
    asm["wall_s"] = time.perf_counter() - t_start
    asm["load_average_end"] = os.getloadavg()[0]
    outputs = [("assembly", asm), ("solvers", sol), ("scaling", scaling)]
    if acou is not None:
        outputs.append(("acoustics", acou))
    for name, data in outputs:
        (res / f"{name}.json").write_text(json.dumps(data, indent=1) + "\n")
    shutil.rmtree(tmp, ignore_errors=True)
    write_markdown(Path(cfg.markdown), cfg, asm, sol, scaling, prof,
                   time.perf_counter() - t_start, acou)
    log(f"wrote {cfg.markdown} and {res}/*.json")
    ok = all(c.get("passed") for d in (asm, sol, acou or {"cases": []}) for c in d["cases"])
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
