"""One scene under two BLAS libraries: wall time, per-part timings and the answer.

.venv/bin/python bench/blas.py scenes/capsule.toml --json bench/results/blas-capsule.json
.venv/bin/python bench/blas.py scenes/demo.toml --sequential --set time.end_s=0.05
.venv/bin/python bench/blas.py --table DIR [--json FILE]

Runs ``pcaps run SCENE`` (serial) once with the reference BLAS and LAPACK of Debian's
``libblas3``/``liblapack3`` (put first on ``LD_LIBRARY_PATH``) and once with the BLAS
the dynamic linker picks by default (OpenBLAS once ``libopenblas0-serial`` is
installed), at the same time, each on a core (``--sequential``: one after the other, on
an idle machine), and prints the table: wall time, the parts of a run's time
(``summary.json`` timings), the steady observables and their relative differences.  The
BLAS each process loaded is read back from its ``scene.resolved.toml``; ``--keep DIR``
keeps the run folders (``DIR/reference``, ``DIR/default``) and ``--table DIR`` reads them
again.  Not MPI.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import tomllib
from pathlib import Path

from pcaps.sweep_process import Job, outcome

#: Debian's reference BLAS and LAPACK (libblas3, liblapack3: dependencies of PETSc)
REFERENCE_DIRS = ("/usr/lib/x86_64-linux-gnu/blas", "/usr/lib/x86_64-linux-gnu/lapack")
#: the timings of summary.json compared, in seconds
PARTS = ("acoustics_s", "stokes_factorization_s", "stokes_solve_s", "moment_s", "stress_s",
         "membrane_tangent_s", "mesh_s")
#: the steady observables compared
OBSERVABLES = ("D", "theta_rad", "omega_tt_rad_s", "p1_max_Pa")


def _environment(case: str) -> dict:
    """Return the environment of ``case`` (``reference`` or ``default``)."""
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    if case == "reference":
        missing = [d for d in REFERENCE_DIRS if not Path(d).is_dir()]
        if missing:
            raise SystemExit(f"bench/blas.py: no reference BLAS/LAPACK in {missing} "
                             "(apt-get install libblas3 liblapack3)")
        env["LD_LIBRARY_PATH"] = ":".join([*REFERENCE_DIRS, env.get("LD_LIBRARY_PATH", "")])
    return env


def _start(case: str, scene: str, sets: list[str], folder: Path) -> Job:
    """Start ``pcaps run`` of ``scene`` under the BLAS of ``case`` into ``folder/case``."""
    cmd = [sys.executable, "-m", "pcaps", "run", scene, "-o", str(folder / case)]
    for item in sets:
        cmd += ["--set", item]
    return Job.launch(case, cmd, folder / f"{case}.log", _environment(case))


def _record(case: str, folder: Path) -> dict:
    """Read the record of the finished run of ``case``."""
    summary = json.loads((folder / case / "summary.json").read_text())
    resolved = tomllib.loads((folder / case / "scene.resolved.toml").read_text())
    capsule = summary.get("capsule", {})
    prov = resolved.get("provenance", {})
    return {"blas": prov.get("blas", "unknown"), "command_line": prov.get("command_line"),
            "commit": prov.get("git_commit"), "scene": resolved.get("scene", {}).get("name"),
            "run_wall_s": summary["wall_time_s"], "steps": summary["steps"],
            "rejected_steps": capsule.get("rejected_steps"),
            "timings": {k: capsule.get("timings", {}).get(k) for k in PARTS},
            "acoustic_refactorizations":
                capsule.get("timings", {}).get("acoustic_refactorizations"),
            "observables": {k: summary["observables"].get(k) for k in OBSERVABLES}}


def _run_both(scene: str, sets: list[str], folder: Path, sequential: bool) -> None:
    """Run ``scene`` under both BLAS libraries into ``folder`` (at once or in turn)."""
    jobs = {}
    for case in ("reference", "default"):
        jobs[case] = _start(case, scene, sets, folder)
        if sequential:
            jobs[case].proc.wait()
    for case, job in jobs.items():
        job.proc.wait()
        job.end()
        status, _, error = outcome(job, folder / case / "summary.json",
                                   folder / f"{case}.log", None)
        if status != "done":
            raise SystemExit(f"bench/blas.py: the {case} run failed: {error}")


def _fmt(value) -> str:
    """Format a number of the table (``-`` where there is none)."""
    return "-" if value is None else f"{value:.4g}"


def table(records: dict) -> str:
    """Return the markdown table of the two cases and the reference/default ratio."""
    ref, opt = records["reference"], records["default"]
    lines = ["| quantity | reference BLAS | default BLAS | ratio or rel. difference |",
             "|---|---|---|---|",
             f"| BLAS | {ref['blas'].split(' (')[0]} | {opt['blas'].split(' (')[0]} | |"]
    for key in ("run_wall_s", "steps", "acoustic_refactorizations"):
        lines.append(f"| {key} | {_fmt(ref[key])} | {_fmt(opt[key])} | "
                     f"{_fmt(ref[key] / opt[key]) if opt[key] else '-'} |")
    for key in PARTS:
        a, b = ref["timings"][key], opt["timings"][key]
        ratio = _fmt(a / b) if a and b else "-"
        lines.append(f"| {key} | {_fmt(a)} | {_fmt(b)} | {ratio} |")
    for key in OBSERVABLES:
        a, b = ref["observables"][key], opt["observables"][key]
        diff = f"{abs(b / a - 1):.1e}" if a and b is not None else "-"
        lines.append(f"| {key} | {_fmt(a)} | {_fmt(b)} | {diff} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    """Run the scene under both BLAS libraries and print (and write) the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("scene", nargs="?")
    parser.add_argument("--table", type=Path, metavar="DIR",
                        help="tabulate the finished runs DIR/reference and DIR/default")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--sequential", action="store_true",
                        help="one run after the other instead of one per core")
    parser.add_argument("--json", type=Path, help="write the records and the table here")
    parser.add_argument("--keep", type=Path, help="keep the run folders here")
    args = parser.parse_args(argv)
    if args.table is not None:
        folder = args.table
    elif args.scene is None or not Path(args.scene).is_file():
        parser.error(f"scene file {args.scene} does not exist (or give --table DIR)")
    else:
        folder = args.keep or Path(tempfile.mkdtemp(prefix="pcaps-blas-"))
        folder.mkdir(parents=True, exist_ok=True)
        _run_both(args.scene, args.set, folder, args.sequential)
    records = {case: _record(case, folder) for case in ("reference", "default")}
    text = table(records)
    print(text)
    if args.json:
        args.json.write_text(json.dumps({"scene": records["default"]["scene"],
                                         "sets": args.set,
                                         "sequential": args.sequential,
                                         "tabulated_from": str(args.table or ""),
                                         "cores": os.cpu_count(), "records": records,
                                         "table": text}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
