"""Speed against error of the coupled scene: wall time against the error of D, theta, omega.

Every case is ``scenes/capsule.toml`` (phi = 15 pi/64, from rest to steady state,
``time.until_steady``) with some keys changed, run with :func:`pcaps.runner.run` (what
``pcaps run`` runs) one after the other in this process; its steady D, theta and
omega_tt are compared with the reference, the finest converged run of the mesh
convergence study (``docs/results/capsule_mesh_convergence.json``, run ``fine``: 15590
cells, 124 interface elements, tolerance 1e-4, 922 s).  The levers varied:

* the mesh (:data:`MESHES`: that of ``scenes/demo.toml``, one between, the default);
* the local error tolerance of the adaptive steps (1e-3, 1e-4 = default, 1e-5);
* the coupling of the acoustics in a step (``extrapolated`` = default, ``partitioned``);
* the nonlinear solver of a step (``anderson`` = default, ``picard``);
* the mesh-motion disc (3 a0 = default: the outer operators condensed once; 0: the
  whole of B' moves and every operator is refactored).

The element order is not a choice of this scene (the membrane needs P3, section 3), and
the streaming domain is always all of B' (no truncated region is implemented).  A case
is on the *front* when no other case is both faster and more accurate (largest relative
error of D and theta).  Serial; timings are never asserted.

    python -m pcaps.benchmarks.pareto bench/results/capsule-pareto [--quick]

writes ``.json`` and ``.png``; ``pcaps bench pareto`` prints the cases.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from mpi4py import MPI

from pcaps.benchmarks.common import machine_info

#: the meshes: overrides of scenes/capsule.toml (its mesh is the default)
MESHES = {
    "coarse": ["mesh.bulk_size_m=2e-5", "mesh.wall_layer_cells=2", "mesh.growth=1.6",
               "mesh.interface_layer_cells=1", "mesh.interface_size_m=6e-7"],
    "medium": ["mesh.bulk_size_m=8e-6", "mesh.wall_layer_cells=3", "mesh.growth=1.4",
               "mesh.interface_layer_cells=1", "mesh.interface_size_m=4.3e-7"],
    "default": [],
}
#: the cases: (name, mesh, overrides)
CASES = [
    ("coarse tol 1e-3", "coarse", ["time.tolerance=1e-3"]),
    ("coarse", "coarse", []),
    ("coarse tol 1e-5", "coarse", ["time.tolerance=1e-5"]),
    ("coarse partitioned", "coarse", ["time.coupling=partitioned"]),
    ("coarse picard", "coarse", ["solver.nonlinear=picard"]),
    ("coarse whole-B' motion", "coarse", ["mesh_motion.disc_radius_m=0"]),
    ("medium tol 1e-3", "medium", ["time.tolerance=1e-3"]),
    ("medium", "medium", []),
    ("default tol 1e-3", "default", ["time.tolerance=1e-3"]),
    ("default", "default", []),
]
#: ``--quick``: the coarse cases at the two larger tolerances
QUICK_SIZES = ("coarse tol 1e-3", "coarse")
#: where the reference comes from
REFERENCE = ("docs/results/capsule_mesh_convergence.json", "fine")


def reference(root: Path | None = None) -> dict:
    """Return the reference D, theta, omega_tt (the finest run of the convergence study)."""
    root = root or Path(__file__).resolve().parents[3]
    path = root / REFERENCE[0]
    if not path.exists():
        path = Path(REFERENCE[0])
    run = json.loads(path.read_text())["runs"][REFERENCE[1]]
    return {"D": run["D"], "theta_rad": run["theta_rad"],
            "omega_tt_rad_s": run["omega_tt_rad_s"], "cells": run["cells"],
            "wall_s": run["wall_s"], "source": f"{REFERENCE[0]} run '{REFERENCE[1]}'"}


def front(cases: list[dict], key: str = "error_D_theta") -> list[str]:
    """Names of the cases no other case beats in both wall time and ``key``."""
    out = []
    for c in cases:
        if not any(o["wall_s"] < c["wall_s"] and o[key] < c[key] for o in cases
                   if o is not c):
            out.append(c["name"])
    return out


def run(comm=None, sizes=None, **_) -> dict:
    """Run the cases (all, or the names in ``sizes``); serial (``comm`` of one rank)."""
    from pcaps.scene import Scene
    from pcaps.verify.capsule import coupled_run

    comm = comm if comm is not None else MPI.COMM_WORLD
    comm = comm.tompi4py() if hasattr(comm, "tompi4py") else comm
    if comm.size != 1:
        raise ValueError("pcaps bench pareto is serial: run it without mpirun")
    ref = reference()
    root = Path(__file__).resolve().parents[3]
    scene_file = root / "scenes" / "capsule.toml"
    if not scene_file.exists():
        scene_file = Path("scenes/capsule.toml")
    base = Scene.load(scene_file)
    cases = []
    for name, mesh, sets in CASES:
        if sizes is not None and name not in sizes:
            continue
        scene = base.with_overrides(MESHES[mesh] + sets)
        t0 = time.perf_counter()
        summary, _, wall = coupled_run(scene, comm)
        ob, cap = summary["observables"], summary["capsule"]
        errors = {k: abs(ob[k] / ref[k] - 1) for k in ("D", "theta_rad", "omega_tt_rad_s")}
        cases.append({"name": name, "mesh": mesh, "overrides": sets, "wall_s": wall,
                      "cells": cap.get("cells"), "accepted_steps": cap["accepted_steps"],
                      "steady": cap["steady"], "t_s": ob["t_s"], "D": ob["D"],
                      "theta_rad": ob["theta_rad"], "omega_tt_rad_s": ob["omega_tt_rad_s"],
                      "error_D": errors["D"], "error_theta": errors["theta_rad"],
                      "error_omega": errors["omega_tt_rad_s"],
                      "error_D_theta": max(errors["D"], errors["theta_rad"]),
                      "passed": bool(cap["steady"]),
                      "elapsed_s": time.perf_counter() - t0})
    settled = [c for c in cases if c["steady"]]       # a transient is not on the front
    on_front = front(settled)
    on_front_omega = front(settled, "error_omega")
    for c in cases:
        c["on_front"] = c["name"] in on_front
        c["on_front_omega"] = c["name"] in on_front_omega
    machine = machine_info()
    for c in cases:
        c["machine"] = f"{machine['cpu']}, {machine['cores']} cores"
    return {"study": "pareto", "machine": machine, "ranks": 1, "reference": ref,
            "cases": cases, "front": on_front, "front_omega": on_front_omega,
            "note": "relative errors against the reference; error_D_theta = max of the "
                    "D and theta errors; the cases ran one after the other in one process"}


def plot(result: dict, png: str | Path) -> None:
    """Wall time against the errors of D, theta and omega_tt, the front marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    colours = {"coarse": "tab:blue", "medium": "tab:orange", "default": "tab:green"}
    for ax, key, title in ((axes[0], "error_D_theta", "max(error D, error theta)"),
                           (axes[1], "error_omega", "error omega_tt")):
        cases = sorted(result["cases"], key=lambda c: c["wall_s"])
        flag = "on_front" if key == "error_D_theta" else "on_front_omega"
        best = [c for c in cases if c[flag]]
        ax.plot([c["wall_s"] for c in best], [c[key] for c in best], "k--", lw=0.8,
                label="front")
        for c in cases:
            ax.scatter(c["wall_s"], c[key], color=colours.get(c["mesh"], "k"), s=40,
                       marker="o" if c[flag] else "x")
            ax.annotate(c["name"], (c["wall_s"], c[key]), fontsize=7,
                        xytext=(3, 3), textcoords="offset points")
        ax.axhline(0.01, color="grey", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time of the run (s, serial)")
        ax.set_ylabel(f"relative {title}")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=8)
    ref = result["reference"]
    fig.suptitle(f"phi = 15 pi/64 to steady state; reference: {ref['source']} "
                 f"({ref['cells']} cells)", fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


def table(result: dict) -> str:
    """Markdown table of the cases."""
    lines = ["| case | cells | steps | wall s | D | theta | omega_tt | err D | err theta | "
             "err omega | front |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in sorted(result["cases"], key=lambda c: c["wall_s"]):
        lines.append(f"| {c['name']} | {c['cells']} | {c['accepted_steps']} | "
                     f"{c['wall_s']:.1f} | {c['D']:.5f} | {c['theta_rad']:.5f} | "
                     f"{c['omega_tt_rad_s']:.4f} | {c['error_D']:.1e} | "
                     f"{c['error_theta']:.1e} | {c['error_omega']:.1e} | "
                     f"{'yes' if c['on_front'] else ''}"
                     f"{'' if c['steady'] else ' (not steady at the end)'} |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    """``python -m pcaps.benchmarks.pareto PREFIX [--quick]``: write PREFIX.json, .png."""
    quick = "--quick" in argv
    args = [a for a in argv if a != "--quick"]
    if len(args) != 1:
        print(__doc__)
        return 2
    prefix = Path(args[0])
    result = run(sizes=QUICK_SIZES if quick else None)
    prefix.parent.mkdir(parents=True, exist_ok=True)
    Path(f"{prefix}.json").write_text(json.dumps(result, indent=1, default=float) + "\n")
    plot(result, f"{prefix}.png")
    print(table(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
