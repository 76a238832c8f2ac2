"""The 3-D solver path: MUMPS against iterative solvers on the same tetrahedral systems.

``pcaps bench solvers3d`` (one rank count per call; ``bench/solvers3d.py`` runs 1, 2 and
4 ranks and writes ``bench/results/solvers3d.json``).  On Kuhn meshes of the unit cube
(Stokes) and of the 100 um cavity (acoustics), three or more refinements:

* the streaming Stokes operator (:class:`pcaps.physics.stokes3d.Stokes3D`, P2/P1, the
  manufactured flow of :mod:`pcaps.verify.fem3d`): MUMPS LU against the field split
  (GAMG with rigid-body modes on the velocity, pressure mass on the Schur complement);
* the first-order acoustic operator (:class:`pcaps.physics.acoustics3d.Acoustics3D`,
  P2/P1, the slip cube driven at ``c/(2L)`` and off resonance at ``0.8 c/(2L)``):
  MUMPS LU against GMRES(200) with additive Schwarz (overlap 2, subdomain ILU(0) or
  MUMPS LU factors; one subdomain per rank, or 4 per rank).

Each case records the unknowns, set-up and solve seconds, iterations (a Krylov method:
to 1e-8 relative, at most 300), MUMPS' memory (``INFOG`` 21/22: the largest rank and the
sum, MB) and the relative difference to the MUMPS solution.  Collective.
"""

from __future__ import annotations

import time

import numpy as np
from petsc4py import PETSc

from pcaps.benchmarks.common import machine_info
from pcaps.linalg.core import ConvergenceError
from pcaps.mesh.tetra import TetMesh

#: cubes per direction: Stokes, acoustics (full and quick)
SIZES = {"stokes": (4, 8, 12, 16), "acoustics": (4, 6, 8, 11)}
QUICK_SIZES = {"stokes": (2, 3), "acoustics": (2, 3)}

#: the iterative acoustic candidates: name -> PETSc options (under the solver's prefix)
ACOUSTIC_KRYLOV = {
    "gmres+asm(ilu0)": {"ksp_type": "gmres", "ksp_gmres_restart": 200, "pc_type": "asm",
                        "pc_asm_overlap": 2, "sub_pc_type": "ilu"},
    "gmres+asm(lu)": {"ksp_type": "gmres", "ksp_gmres_restart": 200, "pc_type": "asm",
                      "pc_asm_overlap": 2, "sub_pc_type": "lu",
                      "sub_pc_factor_mat_solver_type": "mumps"},
    "gmres+asm(lu,4/rank)": {"ksp_type": "gmres", "ksp_gmres_restart": 200, "pc_type": "asm",
                             "pc_asm_overlap": 2, "pc_asm_local_blocks": 4,
                             "sub_pc_type": "lu", "sub_pc_factor_mat_solver_type": "mumps"},
}
KRYLOV_TOLERANCE = {"ksp_rtol": 1e-8, "ksp_max_it": 300}
#: candidates run only up to a mesh (cubes a side): four subdomains a rank failed in 300
#: iterations already at 8 cubes (77 s serial against MUMPS' 4.2 s)
SMALL_ONLY = {"gmres+asm(lu,4/rank)": 8}


def _mumps_memory(ksp: PETSc.KSP) -> dict[str, int]:
    pc = ksp.getPC()
    if pc.getType() != "lu" or pc.getFactorSolverType() != "mumps":
        return {}
    f = pc.getFactorMatrix()
    return {"mumps_max_rank_MB": int(f.getMumpsInfog(21)),
            "mumps_sum_MB": int(f.getMumpsInfog(22))}


def _with_options(prefix: str, options: dict):
    opts = PETSc.Options()
    for k, v in options.items():
        opts[prefix + k] = str(v)
    return [prefix + k for k in options]


def _clear(names) -> None:
    opts = PETSc.Options()
    for name in names:
        opts.delValue(name)


def _progress(case: dict) -> None:
    """One line per case on rank 0's standard error (the JSON goes to standard output)."""
    if PETSc.COMM_WORLD.getRank() == 0:
        import sys

        print(f"solvers3d: {case['name']} ({case['ranks']} ranks): {case['unknowns']} "
              f"unknowns, {case['iterations']} its, {case['wall_s']:.1f} s", file=sys.stderr,
              flush=True)


def _relative(a: np.ndarray, b: np.ndarray, comm) -> float:
    mc = comm.tompi4py()
    num = mc.allreduce(float(np.sum((a - b) ** 2)))
    den = mc.allreduce(float(np.sum(b**2)))
    return float(np.sqrt(num / den)) if den > 0 else 0.0


def stokes_cases(comm, sizes) -> list[dict]:
    """MUMPS and the field split on the manufactured Stokes flow (collective)."""
    from pcaps.physics.stokes3d import Stokes3D
    from pcaps.verify.fem3d import stokes_solution

    sol = stokes_solution()
    cases = []
    for n in sizes:
        ref = None
        mesh = TetMesh.box(n, comm=comm)          # one partition for both solvers
        for solver in ("lu", "fieldsplit"):
            t0 = time.perf_counter()
            st = Stokes3D(mesh, 1.0, degree=2, solver=solver, prefix=f"bench3d_{solver}_")
            res = st.solve(body_force=sol.source, boundary_velocity=sol.solution,
                           pressure_point=np.zeros(3), pressure_value=0.0)
            wall = time.perf_counter() - t0
            v = res.local[st.layout.fields["v"].owned_local]
            case = {"name": f"stokes-{solver}-{n}", "system": "stokes P2/P1",
                    "solver": "mumps" if solver == "lu" else "fieldsplit(gamg, mass)",
                    "cubes": n, "unknowns": st.layout.global_size,
                    "ranks": comm.getSize(), "assembly_s": st.setup_s,
                    "solve_s": res.solve_s, "wall_s": wall, "iterations": res.iterations,
                    "converged": True, "passed": True, **_mumps_memory(st._solver())}
            if ref is None:
                ref = v
            else:
                case["velocity_difference_to_mumps"] = _relative(v, ref, comm)
            cases.append(case)
            _progress(case)
            st.destroy()
            st.layout.destroy()
        mesh.destroy()
    return cases


def _acoustic_case(mesh, n: int, frequency: float, name: str, options: dict | None):
    from pcaps.physics.acoustics3d import Acoustics3D
    from pcaps.verify.cavity3d import WATER, slip_walls

    comm = mesh.comm
    prefix = "bench3d_acoustics_"
    names = _with_options(prefix, {**options, **KRYLOV_TOLERANCE}) if options else []
    try:
        t0 = time.perf_counter()
        ac = Acoustics3D(mesh, WATER, frequency, slip_walls(), 1e-6, degree=2,
                         prefix=prefix)
        converged = True
        try:
            local = ac.solve()
        except ConvergenceError:
            converged, local = False, None
        wall = time.perf_counter() - t0
        assert ac.ksp is not None
        case = {"name": name, "system": "acoustics P2/P1", "cubes": n,
                "unknowns": ac.layout.global_size, "ranks": comm.getSize(),
                "frequency_Hz": frequency, "assembly_s": ac.assembly_s,
                "setup_s": ac.factorization_s, "wall_s": wall,
                "iterations": int(ac.ksp.getIterationNumber()), "converged": converged,
                "passed": True, **_mumps_memory(ac.ksp)}
        owned = None if local is None else local[ac.layout.owned_local]
        ac.destroy()
    finally:
        _clear(names)
    return case, owned


def acoustic_cases(comm, sizes) -> list[dict]:
    """MUMPS and the Schwarz-preconditioned GMRES on the slip cube (collective)."""
    from pcaps.verify.cavity3d import SIDE_UM, resonance_Hz

    cases = []
    for label, freq in (("resonance", resonance_Hz()), ("off", 0.8 * resonance_Hz())):
        for n in sizes:
            mesh = TetMesh.box(n, comm=comm, upper=(SIDE_UM,) * 3)   # one partition
            ref_case, ref = _acoustic_case(mesh, n, freq, f"acoustics-{label}-mumps-{n}",
                                           None)
            ref_case["solver"] = "mumps"
            cases.append(ref_case)
            _progress(ref_case)
            for solver, options in ACOUSTIC_KRYLOV.items():
                if solver in SMALL_ONLY and n > SMALL_ONLY[solver]:
                    continue
                case, x = _acoustic_case(mesh, n, freq,
                                         f"acoustics-{label}-{solver}-{n}", options)
                case["solver"] = solver
                if x is not None and ref is not None:
                    case["difference_to_mumps"] = _relative(x, ref, comm)
                cases.append(case)
                _progress(case)
            mesh.destroy()
    return cases


def run(comm=None, sizes=None, systems=("stokes", "acoustics")) -> dict:
    """Run the 3-D solver benchmark on ``comm`` (collective); ``systems``: which ones."""
    comm = PETSc.COMM_WORLD if comm is None else comm
    sizes = SIZES if sizes is None else sizes
    cases = []
    if "stokes" in systems:
        cases += stokes_cases(comm, sizes["stokes"])
    if "acoustics" in systems:
        cases += acoustic_cases(comm, sizes["acoustics"])
    return {"study": "solvers3d", "machine": machine_info(comm.tompi4py()), "cases": cases}


def main(argv=None) -> int:
    """``python -m pcaps.benchmarks.solvers3d [--quick] [--systems ...]``: JSON on stdout."""
    import argparse
    import json

    p = argparse.ArgumentParser(description="the 3-D solver benchmark, one rank count")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--systems", nargs="+", choices=("stokes", "acoustics"),
                   default=["stokes", "acoustics"])
    args = p.parse_args(argv)
    out = run(sizes=QUICK_SIZES if args.quick else SIZES, systems=tuple(args.systems))
    if PETSc.COMM_WORLD.getRank() == 0:
        print(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


def table(record: dict) -> list[str]:
    """Markdown lines of a merged ``solvers3d`` record (bench/solvers3d.py), by system."""
    lines = ["| system | drive | solver | ranks | cubes | unknowns | iterations | wall s | "
             "MUMPS MB (max rank / sum) | difference to MUMPS |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for c in sorted(record["cases"], key=lambda c: (c["system"], c["name"].split("-")[1],
                                                     c["solver"], c["ranks"], c["cubes"])):
        drive = "-"
        if "frequency_Hz" in c:
            drive = "c/(2L)" if "resonance" in c["name"] else "0.8 c/(2L)"
        mem = (f"{c['mumps_max_rank_MB']} / {c['mumps_sum_MB']}"
               if "mumps_max_rank_MB" in c else "-")
        diff = c.get("difference_to_mumps", c.get("velocity_difference_to_mumps"))
        its = str(c["iterations"]) if c["converged"] else f"{c['iterations']} (failed)"
        lines.append(f"| {c['system']} | {drive} | {c['solver']} | {c['ranks']} | "
                     f"{c['cubes']} | {c['unknowns']} | {its} | {c['wall_s']:.2f} | {mem} | "
                     f"{'-' if diff is None else f'{diff:.1e}'} |")
    return lines
