"""Command line: ``pcaps info | mesh | run | sweep | fit | verify | bench | check``.

PETSc options follow a ``--`` separator (``pcaps check -- -check_stokes_ksp_view``) and
are handed to ``petsc4py.init`` before PETSc is imported, so the command line wins over
in-code defaults.  Every input is checked on every rank before any collective call.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def _split_petsc_args(argv: list[str]) -> tuple[list[str], list[str]]:
    if "--" in argv:
        i = argv.index("--")
        return argv[:i], argv[i + 1:]
    return argv, []


def _hand_petsc_args(petsc_args: list[str]) -> None:
    """Give the PETSc options to ``petsc4py.init``: before any module imports ``PETSc``.

    ``petsc4py.init`` only records the arguments; PETSc (and MPI) start when
    ``petsc4py.PETSc`` is first imported, and options given later are not read.
    """
    import petsc4py

    petsc4py.init([sys.argv[0], *petsc_args])


def _init_petsc():
    from petsc4py import PETSc

    return PETSc


def _scene_arguments(parser: argparse.ArgumentParser, default_outdir: str,
                     set_help: str) -> None:
    """Add the arguments of a command on one scene: the file, -o, --set, --force."""
    parser.add_argument("scene", type=Path, help="scene TOML file")
    parser.add_argument("-o", "--outdir", type=Path,
                        help=f"output directory (default {default_outdir})")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help=set_help)
    parser.add_argument("--force", action="store_true",
                        help="reuse an existing output directory")


def _sweep_parser(sub) -> None:
    """Add ``sweep`` to the subcommands ``sub``."""
    w = sub.add_parser("sweep", help="run a grid of scenes (--vary KEY=V1,V2,...) N at a "
                       "time, resumable, into sweep.csv/sweep.json; or plot a sweep folder")
    w.add_argument("target", type=Path, help="scene TOML file (or, with --plot, a sweep "
                   "folder)")
    w.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a scene key and its values (TOML values; numbers may be "
                   "expressions of pi, e.g. drive.phase_rad=0,5*pi/64); repeat for a grid")
    w.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key in every case")
    w.add_argument("-o", "--outdir", type=Path, help="sweep folder (default "
                   "runs/<scene>-sweep); the same command again resumes it")
    w.add_argument("-j", "--jobs", type=int, default=1, metavar="N",
                   help="cases run at a time, each a serial run in its own process "
                   "(default 1)")
    w.add_argument("--case-timeout", type=float, metavar="SECONDS",
                   help="stop a case still running after SECONDS (it is recorded as failed, "
                   "reason 'timeout'; the others go on)")
    w.add_argument("--dry-run", action="store_true",
                   help="check every case and list them with their folders; run and "
                   "write nothing")
    w.add_argument("--plot", nargs=2, metavar=("X", "Y"),
                   help="draw Y against X for the sweep folder TARGET (a phase diagram "
                   "by state when both are varied keys)")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pcaps",
        description="Soft capsules in acoustofluidic standing waves (PETSc finite elements).",
        epilog="PETSc options go after '--', e.g. pcaps check -- -check_stokes_ksp_view. "
               "Run in parallel with mpirun -n N pcaps ...",
    )
    from pcaps import __version__

    p.add_argument("--version", action="version", version=f"pcaps {__version__}")
    noise = p.add_mutually_exclusive_group()
    noise.add_argument("-q", "--quiet", action="store_true",
                       help="warnings and errors only (no progress bar)")
    noise.add_argument("-v", "--verbose", action="store_true",
                       help="debug messages too; pcaps run prints its whole summary")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sub.add_parser("info", help="versions, PETSc configuration, MPI size, kernels built")

    m = sub.add_parser("mesh", help="mesh a scene: write mesh.msh and print its statistics")
    _scene_arguments(m, "runs/<scene>-mesh-<timestamp>",
                     "override a scene key, e.g. --set mesh.bulk_size_m=5e-6")
    r = sub.add_parser("run", help="run a scene (physics: acoustics; acoustics + streaming "
                       "around a fixed or rigid capsule; membrane + mesh_motion; all four: "
                       "the capsule in the sound field)",
                       epilog="PETSc options go after '--', e.g. pcaps run scenes/demo.toml "
                       "-- -capsule_snes_monitor -log_view (docs: the README's PETSc "
                       "options section). Run in parallel with mpirun -n N pcaps run ...")
    _scene_arguments(r, "runs/<scene>-<timestamp>", "override a scene key")
    r.add_argument("--resume", action="store_true",
                   help="continue a time-dependent run from OUTDIR/checkpoint (needs -o)")
    r.add_argument("--start-from", type=Path, metavar="RUN_DIR",
                   help="start at t = 0 from the final state of the run in RUN_DIR (its "
                   "checkpoint; same mesh and capsule, other moduli, viscosities or drive)")
    r.add_argument("--dry-run", action="store_true",
                   help="check the scene, print every resolved value with its unit, the "
                   "derived values and the mesh it would build; run and write nothing")

    _sweep_parser(sub)

    from pcaps.fit.cli import add_parser as add_fit

    add_fit(sub)

    from pcaps.verify import STUDIES

    v = sub.add_parser("verify", help="run a verification study and print rates/errors")
    v.add_argument("study", choices=list(STUDIES), help="study name")
    v.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    v.add_argument("--quick", action="store_true", help="coarser meshes (a smoke check)")

    from pcaps.benchmarks import STUDIES as BENCHMARKS

    b = sub.add_parser("bench", help="run a benchmark of pcaps (the peers: make bench)")
    b.add_argument("name", choices=list(BENCHMARKS), help="benchmark name")
    b.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    b.add_argument("--quick", action="store_true", help="small sizes (a smoke check)")

    d = sub.add_parser("check", help="mesh a scene and solve a manufactured Stokes problem on "
                       "it (jumping viscosity): a check of the mesh and the solver (make demo "
                       "runs scenes/demo.toml with pcaps run)")
    d.add_argument("scene", type=Path, nargs="?", default=None,
                   help="scene TOML file (default scenes/capsule.toml)")
    d.add_argument("-o", "--outdir", type=Path, help="output directory "
                   "(default runs/<scene>-<timestamp>)")
    d.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key")
    d.add_argument("--force", action="store_true", help="reuse an existing output directory")
    p.set_defaults(commands=sub.choices)
    return p


def _check_scene_file(path: Path) -> None:
    """SceneError naming ``path`` and the scene files at hand when it is not a file."""
    if path.is_file():
        return
    from pcaps.scene import SceneError

    # the folder named (or the path itself, a folder), ./scenes and the checkout's scenes
    named = [path] if path.is_dir() else [path.parent] if path.parent != Path() else []
    folders = dict.fromkeys(d.resolve() for d in [*named, Path.cwd() / "scenes",
                                                  Path(__file__).resolve().parents[2] / "scenes"]
                            if d.is_dir())
    listed = [f"{d}: {', '.join(sorted(f.name for f in d.glob('*.toml')))}"
              for d in folders if any(d.glob("*.toml"))]
    raise SceneError([f"scene file not found: {path}" + (" (a folder)" if path.is_dir() else "")
                      + (f"; the scene files in {'; in '.join(listed)}" if listed else "")])


def _default_scene() -> Path:
    here = Path(__file__).resolve()
    for cand in (Path.cwd() / "scenes" / "capsule.toml",
                 here.parents[2] / "scenes" / "capsule.toml"):
        if cand.exists():
            return cand
    raise FileNotFoundError("no scene given and scenes/capsule.toml not found")


def _h5py_mpi(h5py) -> str:
    """Say which h5py build this process uses, and whether a parallel one is installed.

    Debian ships both and picks the parallel build only in a process of a multi-process
    MPI job (``OMPI_COMM_WORLD_SIZE`` set, or ``H5PY_ALWAYS_USE_MPI``).
    """
    import importlib.util

    if h5py.get_config().mpi:
        return "parallel HDF5 in this process"
    installed = importlib.util.find_spec("h5py._debian_h5py_mpi") is not None
    return ("serial HDF5 in this process; the parallel build is installed (h5py picks it "
            "under mpirun)" if installed else "serial HDF5; no parallel build installed")


def cmd_info(PETSc) -> int:
    """Print versions and configuration (rank 0)."""
    import mpi4py
    import numpy

    import pcaps
    from pcaps._kernels import assembly, plex
    from pcaps.provenance import blas_library

    comm = PETSc.COMM_WORLD
    lines = [
        f"pcaps {pcaps.__version__}",
        f"python {sys.version.split()[0]}  numpy {numpy.__version__}  mpi4py {mpi4py.__version__}",
        "PETSc {}.{}.{}".format(*PETSc.Sys.getVersion()),
        f"BLAS: {blas_library()}",
        f"PETSc config: {__import__('petsc4py').get_config()}",
        f"MPI size: {comm.getSize()}",
        f"kernels: {Path(plex.__file__).name}, {Path(assembly.__file__).name} "
        f"(PetscInt = {8 * plex.petsc_int_size()} bit)",
    ]
    try:
        import gmsh

        lines.append(f"gmsh {gmsh.__version__}")
    except ImportError:
        lines.append("gmsh: not importable")
    try:
        import h5py

        lines.append(f"h5py {h5py.__version__} ({_h5py_mpi(h5py)})")
    except ImportError:
        lines.append("h5py: not importable")
    solvers = []
    for name in ("mumps", "superlu_dist", "umfpack", "hypre", "ptscotch"):
        solvers.append(f"{name}={'yes' if PETSc.Sys.hasExternalPackage(name) else 'no'}")
    lines.append("external packages: " + " ".join(solvers))
    if comm.getRank() == 0:
        print("\n".join(lines))
    return 0


def _outdir(args, scene, suffix: str = "") -> Path:
    if args.outdir is not None:
        return args.outdir
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{scene.name}{suffix}-{stamp}"


def cmd_mesh(PETSc, args) -> int:
    """Mesh a scene and print its statistics (collective)."""
    from pcaps.io import prepare_outdir
    from pcaps.mesh.generate import MeshSpec, generate_msh
    from pcaps.scene import load_scene

    scene = load_scene(args.scene, args.set)
    comm = PETSc.COMM_WORLD.tompi4py()
    outdir = prepare_outdir(_outdir(args, scene, "-mesh"), args.force, comm)
    spec = MeshSpec.from_scene(scene)
    t0 = time.perf_counter()
    stats = generate_msh(spec, outdir / "mesh.msh", order=1, comm=comm)
    elapsed = time.perf_counter() - t0
    if comm.rank == 0:
        print(f"scene {scene.name}: {outdir / 'mesh.msh'} ({elapsed:.2f} s)")
        print(stats.format_table())
    return 0


def _check_start_from(args) -> None:
    """SceneError when ``--start-from`` cannot be taken (before MPI)."""
    from pcaps.io.run_files import CHECKPOINT
    from pcaps.scene import SceneError

    if args.resume:
        raise SceneError(["--start-from starts a new run and --resume continues one: "
                          "give one of them"])
    if not (args.start_from / CHECKPOINT).is_file():
        raise SceneError([f"--start-from: no checkpoint {args.start_from / CHECKPOINT} "
                          f"(the folder of a finished or stopped time-dependent run)"])


def _resume_outdir(args, scene) -> Path:
    """Return the folder of a run to resume; SceneError if it cannot be (before MPI)."""
    from pcaps.io import CHECKPOINT
    from pcaps.scene import SceneError

    if "membrane" not in scene.physics:
        raise SceneError([f"--resume continues time-dependent runs (with 'membrane'); "
                          f"scene.physics = {list(scene.physics)} is a single quasi-static "
                          f"solve: run it again instead"])
    if args.outdir is None:
        raise SceneError(["--resume needs -o OUTDIR, the folder of the run to continue"])
    if not (args.outdir / CHECKPOINT).is_file():
        raise SceneError([f"--resume: no checkpoint {args.outdir / CHECKPOINT} (run without "
                          f"--resume first)"])
    return args.outdir


def cmd_run(PETSc, args, argv) -> int:
    """Run a scene (collective): :func:`pcaps.runner.run`."""
    from pcaps.io import prepare_outdir
    from pcaps.run_report import dry_run, report
    from pcaps.runner import run
    from pcaps.scene import load_scene

    scene = load_scene(args.scene, args.set)
    comm = PETSc.COMM_WORLD.tompi4py()
    if args.dry_run:
        if comm.rank == 0:
            print(dry_run(scene))
        return 0
    if args.resume:
        outdir = _resume_outdir(args, scene)
    else:
        outdir = prepare_outdir(_outdir(args, scene), args.force, comm)
    summary = run(scene, outdir, comm, resume=args.resume, command_line=argv,
                  start_from=args.start_from)
    if comm.rank == 0:
        print(f"scene '{scene.name}' ({', '.join(scene.physics)}): wrote {outdir}/")
        print(report(summary, everything=args.verbose))
    return 0


def cmd_sweep(args) -> int:
    """Run (or plot) a sweep: :mod:`pcaps.sweep` (not collective; no MPI in this process)."""
    from pcaps import sweep
    from pcaps.scene import SceneError
    from pcaps.sweep_process import check_case_timeout

    _no_mpirun("pcaps sweep runs its cases as separate processes: start it without "
               "mpirun (-j N runs N cases at a time)")
    if args.plot:
        if args.vary or args.set or args.outdir or args.case_timeout is not None:
            raise SceneError(["pcaps sweep DIR --plot X Y takes no --vary, --set, -o or "
                              "--case-timeout"])
        path = sweep.plot(args.target, *args.plot)
        print(f"wrote {path}")
        return 0
    if args.jobs < 1:
        raise SceneError([f"-j {args.jobs}: the number of cases at a time must be >= 1"])
    check_case_timeout(args.case_timeout)
    _check_scene_file(args.target)
    from pcaps.scene import load_scene

    name = load_scene(args.target, args.set).name
    outdir = args.outdir if args.outdir is not None else Path("runs") / f"{name}-sweep"
    sw = sweep.Sweep.define(args.target, args.vary, args.set, outdir)
    if args.dry_run:
        print(f"sweep of {len(sw.cases)} cases into {outdir}:")
        for case in sw.cases:
            print(f"  {case.index:3d}  {', '.join(case.overrides)}  -> {outdir / case.folder}")
        return 0
    try:
        rows = sw.run(args.jobs, case_timeout=args.case_timeout)
    except sweep.SweepInterrupted as err:
        print(f"pcaps: interrupted: {err}: the finished cases are in {outdir / sweep.SWEEP_CSV}"
              f", the running ones stopped with a checkpoint; the same command continues "
              f"the sweep", file=sys.stderr)
        return 128 + err.signum
    failed = [r for r in rows if r["status"] != "done"]
    print(f"sweep of {len(rows)} cases: wrote {outdir / sweep.SWEEP_CSV} and "
          f"{outdir / sweep.SWEEP_JSON}" + (f"; {len(failed)} failed (their errors are in "
                                             f"the tables and {outdir / 'logs'})"
                                             if failed else ""))
    if failed:
        cases = {c.index: c for c in sw.cases}
        print(f"pcaps: error: {len(failed)} of {len(rows)} cases failed:\n" + "\n".join(
            f"  case {r['case']} ({', '.join(cases[r['case']].overrides)}): "
            f"{r['error'] or r['status']}" for r in failed),
            file=sys.stderr)
    return 1 if failed else 0


def cmd_fit(args) -> int:
    """Run ``pcaps fit``: :mod:`pcaps.fit.cli` (not collective; no MPI in this process)."""
    from pcaps.fit.cli import cmd_fit as fit

    _no_mpirun("pcaps fit runs its forward runs as separate processes: start it without "
               "mpirun (-j N runs N at a time)")
    _check_scene_file(args.scene)
    return fit(args)


def _no_mpirun(message: str) -> None:
    from pcaps.scene import SceneError

    for name in ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "MPI_LOCALNRANKS"):
        if int(os.environ.get(name, "1") or 1) > 1:
            raise SceneError([message])


def cmd_verify(PETSc, args) -> int:
    """Run a verification study; JSON on stdout with --json (collective)."""
    from pcaps.verify import run_study

    t0 = time.perf_counter()
    cases = run_study(args.study, comm=PETSc.COMM_WORLD, quick=args.quick)
    elapsed = time.perf_counter() - t0
    ok = all(c["passed"] for c in cases)
    if PETSc.COMM_WORLD.getRank() == 0:
        if args.json:
            print(json.dumps({"study": args.study, "ranks": PETSc.COMM_WORLD.getSize(),
                              "wall_time_s": elapsed, "passed": ok, "cases": cases},
                             indent=1))
        else:
            print(format_cases(args.study, cases))
            print(f"{sum(c['passed'] for c in cases)} passed, "
                  f"{sum(not c['passed'] for c in cases)} failed "
                  f"({elapsed:.1f} s on {PETSc.COMM_WORLD.getSize()} rank(s))")
    return 0 if ok else 1


def cmd_bench(PETSc, args) -> int:
    """Run a benchmark of pcaps; JSON on stdout with --json (collective)."""
    from pcaps.benchmarks import run

    out = run(args.name, PETSc.COMM_WORLD, quick=args.quick)
    if PETSc.COMM_WORLD.getRank() == 0:
        if args.json:
            print(json.dumps(out, indent=1, default=float))
        else:
            print(f"benchmark {args.name} on {PETSc.COMM_WORLD.getSize()} rank(s)")
            for c in out["cases"]:
                timings = {k: v for k, v in c.items()
                           if isinstance(v, float) and (k.endswith("_s") or k.endswith("per_s"))}
                cols = "  ".join(f"{k} {v:.3g}" for k, v in timings.items())
                print(f"  {c['name']}: {cols}")
    return 0 if all(c["passed"] for c in out["cases"]) else 1


def format_cases(study: str, cases: list[dict]) -> str:
    """Human-readable table of verification cases."""
    rows = [f"study {study}"]
    for c in cases:
        flag = "ok  " if c["passed"] else "FAIL"
        if "rate" in c and "errors" in c and ("min_rate" in c or "expected" in c):
            errs = " ".join(f"{e:.3e}" for e in c["errors"])
            bound = (f">= {c['min_rate']:.1f}" if "min_rate" in c
                     else f"expected {c['expected']:.1f}")
            rows.append(f"  {flag} {c['name']:<40s} rate {c['rate']:5.2f} "
                        f"({bound})  errors {errs}")
        elif {"value", "reference", "rel_error", "tolerance"} <= c.keys():
            rows.append(f"  {flag} {c['name']:<40s} value {c['value']:.3e} "
                        f"ref {c['reference']:.3e} err {c['rel_error']:.2e} "
                        f"(tol {c['tolerance']:.0e})")
        else:
            # a study's own row (a table line, a statement): its scalar entries
            fields = "  ".join(
                f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                for k, v in c.items() if k not in ("name", "passed", "note")
                and isinstance(v, (bool, int, float, str)) and not isinstance(v, bool))
            rows.append(f"  {flag} {c['name']:<40s} {fields}")
    return "\n".join(rows)


def cmd_check(PETSc, args, argv) -> int:
    """Mesh a scene and solve the manufactured Stokes problem on it (collective)."""
    from pcaps.check import run_check
    from pcaps.io import prepare_outdir
    from pcaps.scene import load_scene

    scene_path = args.scene if args.scene is not None else _default_scene()
    scene = load_scene(scene_path, args.set)
    comm = PETSc.COMM_WORLD.tompi4py()
    outdir = prepare_outdir(_outdir(args, scene), args.force, comm)
    summary = run_check(scene, outdir, comm, command_line=argv)
    if comm.rank == 0:
        d = summary["check"]
        print(f"check on scene '{scene.name}': {d['cells']} cells, {d['dofs']} DOFs, "
              f"P3/P2 Stokes, viscosity ratio {d['viscosity_ratio']:.3g}")
        print(f"  velocity L2 error {d['velocity_L2_rel_error']:.3e} (relative), pressure "
              f"L2 error {d['pressure_L2_rel_error']:.3e} (relative)")
        print(f"  wrote {outdir}/ (fields.h5, fields.xdmf, summary.json, plots/)")
    return 0 if summary["check"]["passed"] else 1


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pcaps`` command."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["demo"]:                # renamed: say so rather than "invalid choice"
        print("pcaps: error: 'pcaps demo' is now 'pcaps check' (a manufactured Stokes check "
              "of a scene's mesh; its PETSc prefix is -check_stokes_); make demo runs "
              "scenes/demo.toml with pcaps run", file=sys.stderr)
        return 2
    ours, petsc_args = _split_petsc_args(argv)
    parser = _parser()
    args, extra = parser.parse_known_args(ours)
    if extra:       # named by the command's own parser: its usage lists what it takes
        args.commands[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    # first: the scene validation below imports modules that import PETSc
    _hand_petsc_args(petsc_args)
    from pcaps.progress import configure

    configure(-1 if args.quiet else 1 if args.verbose else 0,
              int(os.environ.get("OMPI_COMM_WORLD_RANK", os.environ.get("PMI_RANK", "0"))))
    # validate user input before PETSc/MPI start doing collective work
    from pcaps import RunInterrupted, RunStopped, faults
    from pcaps.io.run_files import OutputDirError
    from pcaps.scene import SceneError

    try:
        faults.spec()                       # a malformed PCAPS_FAULT: before any work
    except faults.FaultSpecError as err:
        print(f"pcaps: error: {err}", file=sys.stderr)
        return 2
    try:
        return _dispatch(args, argv)
    except (SceneError, FileExistsError, FileNotFoundError, OutputDirError) as err:
        print(f"pcaps: error: {err}", file=sys.stderr)
        return 2
    except RunInterrupted as err:
        print(f"pcaps: interrupted: {err}", file=sys.stderr)
        return 128 + err.signum
    except RunStopped as err:
        print(f"pcaps: stopped: {err}", file=sys.stderr)
        return 3
    except Exception:
        _abort_others()
        raise


def _abort_others() -> None:
    """After an unexpected error on this rank: print it and abort every rank (no hang).

    The errors of bad input (before any collective) and of stopped runs are raised on
    every rank alike and end the ranks normally; any other exception may be this rank's
    alone while the others wait in a collective, so under MPI the traceback is printed
    with the rank and ``MPI_Abort`` ends the job (exit status 1).
    """
    mpi = sys.modules.get("mpi4py.MPI")
    if mpi is None or not mpi.Is_initialized() or mpi.Is_finalized() \
            or mpi.COMM_WORLD.size == 1:
        return
    import traceback

    rank = mpi.COMM_WORLD.rank
    text = "".join(traceback.format_exc())
    sys.stderr.write("".join(f"[rank {rank}] {line}\n" for line in text.splitlines()))
    sys.stderr.write(f"pcaps: error on rank {rank} of {mpi.COMM_WORLD.size}: aborting all "
                     f"ranks\n")
    sys.stderr.flush()
    mpi.COMM_WORLD.Abort(1)


def _dispatch(args, argv) -> int:
    """Validate the scene of a command, start PETSc and run the command."""
    if getattr(args, "scene", None) is not None and args.command in ("mesh", "check", "run"):
        from pcaps.scene import load_scene

        _check_scene_file(args.scene)

        scene = load_scene(args.scene, args.set)
        if args.command == "run":
            from pcaps.runner import check_scene, check_start_from, scene_warnings

            check_scene(scene)
            if os.environ.get("OMPI_COMM_WORLD_RANK", "0") == "0":
                for text in scene_warnings(scene):
                    print(f"pcaps: warning: {text}", file=sys.stderr)
            if args.start_from is not None:
                _check_start_from(args)
                check_start_from(scene, args.start_from)
            if args.resume:
                _resume_outdir(args, scene)
    if args.command == "sweep":
        return cmd_sweep(args)
    if args.command == "fit":
        return cmd_fit(args)
    PETSc = _init_petsc()
    if args.command == "info":
        return cmd_info(PETSc)
    if args.command == "mesh":
        return cmd_mesh(PETSc, args)
    if args.command == "run":
        return cmd_run(PETSc, args, argv)
    if args.command == "verify":
        return cmd_verify(PETSc, args)
    if args.command == "bench":
        return cmd_bench(PETSc, args)
    if args.command == "check":
        return cmd_check(PETSc, args, argv)
    return 1


if __name__ == "__main__":
    sys.exit(main())
