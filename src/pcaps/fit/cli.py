"""The ``pcaps fit`` command line (parser and command; not collective: no MPI here).

``pcaps fit SCENE --observed OBS.csv --free KEY[=LO:HI],... [--set K=V] [-j N] -o OUT``
fits the free parameters to the observations; the same command again resumes the fit
from ``OUT`` without repeating a finished forward run.
``pcaps fit SCENE --design CANDIDATES.csv --free ... [--choose K] -o OUT`` ranks sets of
experiments by the standard errors they would give (:mod:`pcaps.fit.design`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``fit`` to the subcommands ``sub``."""
    f = sub.add_parser(
        "fit", help="estimate membrane moduli, viscosities or the drive from observed "
        "motion (weighted least squares over forward runs, with standard errors and "
        "identifiability), or design the experiments (--design)")
    f.add_argument("scene", type=Path, help="scene TOML file (the start values)")
    what = f.add_mutually_exclusive_group(required=True)
    what.add_argument("--observed", type=Path, metavar="OBS.csv",
                      help="one row per experiment: setting columns (scene keys), observed "
                      "D, theta_rad, omega_tt_rad_s with optional sigma_<name>, or a "
                      "'series' file")
    what.add_argument("--design", type=Path, metavar="CANDIDATES.csv",
                      help="candidate experiments: setting columns and the sigma_<name> "
                      "each observable would be measured with")
    f.add_argument("--free", action="append", default=[], metavar="KEY[=LO:HI],...",
                   help="the parameters to estimate (positive scene keys, estimated in "
                   "logarithms), with optional bounds")
    f.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key in every forward run (also the start of a "
                   "free parameter)")
    f.add_argument("-o", "--outdir", type=Path, help="fit folder (default "
                   "runs/<scene>-fit); the same command again resumes it")
    f.add_argument("-j", "--jobs", type=int, default=1, metavar="N",
                   help="forward runs at a time, each a serial run (default 1)")
    f.add_argument("--case-timeout", type=float, metavar="SECONDS",
                   help="stop a forward run still running after SECONDS (a failed run)")
    f.add_argument("--fd-step", type=float, metavar="H", help="finite-difference step in "
                   "log-parameters (default: from the measured noise of the forward runs)")
    f.add_argument("--max-iterations", type=int, default=8, metavar="N",
                   help="the most Jacobians (default 8)")
    f.add_argument("--profile", type=int, default=0, metavar="K",
                   help="forward runs at 1..K standard errors on each side of the optimum "
                   "along each parameter for the misfit profiles (default 0)")
    f.add_argument("--from-rest", action="store_true",
                   help="start every forward run from rest (default: a steady run starts "
                   "from the nearest finished run of its row)")
    f.add_argument("--choose", type=int, metavar="K",
                   help="with --design: the number of experiments in a set (default: the "
                   "fewest that can determine every parameter)")
    return f


def _check_numbers(args) -> None:
    from pcaps.scene import SceneError
    from pcaps.sweep_process import check_case_timeout

    errors = []
    if args.jobs < 1:
        errors.append(f"-j {args.jobs}: the number of forward runs at a time must be >= 1")
    if args.fd_step is not None and not 0 < args.fd_step <= 0.5:
        errors.append(f"--fd-step {args.fd_step}: must be in (0, 0.5]")
    if args.max_iterations < 1:
        errors.append(f"--max-iterations {args.max_iterations}: must be >= 1")
    if args.profile < 0:
        errors.append(f"--profile {args.profile}: must be >= 0")
    if args.choose is not None and (args.design is None or args.choose < 1):
        errors.append("--choose K takes K >= 1 and goes with --design")
    if errors:
        raise SceneError(errors)
    check_case_timeout(args.case_timeout)


def cmd_fit(args) -> int:
    """Run ``pcaps fit`` (module notes); the exit status."""
    from pcaps.fit.estimate import FitFailed
    from pcaps.fit.forward import FitInterrupted
    from pcaps.scene import load_scene

    _check_numbers(args)
    name = load_scene(args.scene, args.set).name
    outdir = args.outdir if args.outdir is not None else Path("runs") / f"{name}-fit"

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    try:
        if args.design is not None:
            from pcaps.fit.design import DesignProblem, run_design

            design = DesignProblem.define(args.scene, args.design, args.free, args.set,
                                          outdir, args.choose)
            out = run_design(design, args.jobs, case_timeout=args.case_timeout,
                             fd_step=args.fd_step, log=log)
            print(f"design of {len(out['sets'])} sets of {out['choose']} experiments: wrote "
                  f"{outdir / 'design.json'} and {outdir / 'design.md'}")
            return 0
        from pcaps.fit.driver import run_fit
        from pcaps.fit.problem import FitProblem

        problem = FitProblem.define(args.scene, args.observed, args.free, args.set, outdir)
        out = run_fit(problem, args.jobs, case_timeout=args.case_timeout,
                      fd_step=args.fd_step, max_iterations=args.max_iterations,
                      profile_points=args.profile, warm=not args.from_rest, log=log)
    except FitFailed as err:
        print(f"pcaps: error: {err}", file=sys.stderr)
        return 1
    except FitInterrupted as err:
        print(f"pcaps: interrupted: {err}: the finished forward runs are in "
              f"{outdir / 'runs.json'}; the same command continues the fit", file=sys.stderr)
        return 128 + err.signum
    print(summary_table(out))
    print(f"wrote {outdir / 'fit.json'}, {outdir / 'fit.md'} and {outdir / 'plots'}/")
    return 0 if out["converged"] else 1


def summary_table(out: dict) -> str:
    """Return the estimates as a short table."""
    lines = [f"{out['message']}; {out['forward_runs']} forward runs, {out['wall_s']:.0f} s"]
    for key, p in out["parameters"].items():
        if p["identifiable"]:
            lines.append(f"  {key:<32s} {p['estimate']:.4g} {p['unit']} +- {p['stderr']:.2g}"
                         f"  (95 %: {p['ci95'][0]:.4g} .. {p['ci95'][1]:.4g})")
        else:
            lines.append(f"  {key:<32s} not identifiable from these data")
    lines += [f"  {u['statement']}" for u in out["undetermined"]]
    return "\n".join(lines)
