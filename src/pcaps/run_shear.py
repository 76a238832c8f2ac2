"""``pcaps run SCENE`` for scenes whose physics is ``["membrane", "mesh_motion"]``.

A capsule in simple shear without acoustics (paper, section 4.1): the scene is mapped to
the scaled :class:`~pcaps.problem.ShearSetup` (lengths in ``a0``, time in ``1/k``,
stresses in ``mu k``, so ``Es = 1 / Ca`` with ``Ca = mu k a0 / Es``), integrated by PETSc
TS (:class:`~pcaps.timestepper.MembraneTS`: BDF2 by default, ``-membrane_ts_type beuler``
for implicit Euler, Newton with the exact Jacobian, failed steps retried smaller and
logged; the Lagrangian membrane of :class:`~pcaps.problem.ShearProblem`, remeshing when
the mesh quality drops), and written as ``timeseries.csv`` (one row per step, SI units; 2-D
quantities per unit length; ``dt_s`` is the step that ended at the row), ``summary.json``
(group ``observables``: the final values; group ``shear``: the run, with its accepted
and rejected steps and smallest and largest ``k dt``) and ``scene.resolved.toml``; with
plots on, ``plots/shape.png`` (D and theta against ``k t``).

Fixed steps (default): the first steps are ``dt/16, dt/8, dt/4, dt/2`` (the BDF
start), so the first rows are not on the ``dt`` grid.  With ``time.adaptive = true``
the steps are error-controlled (TSAdapt basic on the BDF error estimate, local error
``time.tolerance`` on the node positions in units of ``a0``; ``time.dt_s`` is the first
step, ``k dt`` stays within [1e-6, max(0.5, k dt_s)]); steps whose error estimate is
above tolerance are rejected, retried smaller and logged like failed Newton solves.
``checkpoint/state.npz`` (the membrane state and the rows so far) is written every tenth
of the run and at its end; ``pcaps run SCENE -o OUTDIR --resume`` continues from it (a
new mesh around the saved membrane, see :meth:`ShearProblem.restore`; the BDF start
again, from ``time.dt_s``), also to a later ``time.end_s``.

The inner and outer viscosities may differ (``lambda = mu_in / mu_out``), and a bending
modulus ``Eb > 0`` adds the Helfrich moment (2.16) with ``h0`` the initial curvature
(Newton-Krylov, see :mod:`pcaps.timestepper`).  ``capsule.aspect_ratio < 1`` is a
stress-free elliptical rest shape (:class:`~pcaps.problem.ShearSetup`), its major axis
at ``capsule.orientation_rad``.  ``mesh_motion.interface_nodes = "ale"`` keeps the
membrane nodes at equal arc length (:mod:`pcaps.physics.curve_ale`) and steps with the
linearly implicit BDF2 of :meth:`ShearProblem.step` (:class:`LinearlyImplicitSteps`:
fixed steps, bending refused since that step treats it explicitly).  With
``mesh_motion.remesh = false`` a step that would degrade a cell stops the run: the last
good state goes to the checkpoint and the rows so far to ``timeseries.csv``, and
``pcaps run`` exits with status 3 (:class:`pcaps.RunStopped`); ``--resume --set
mesh_motion.remesh=true`` continues.  What this runner refuses (a clear SceneError
before any work): an off-centre capsule, a rectangular box, a shear rate of zero, ALE
nodes with bending or adaptive steps.  Under ``mpirun`` the bulk (Stokes, mesh motion)
is distributed and the membrane state is replicated on every rank
(:class:`~pcaps.problem.ShearProblem`); rank 0 writes the files.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from petsc4py import PETSc

import pcaps
from pcaps import RunStopped, io
from pcaps.physics.meshmotion import MeshQualityError
from pcaps.problem import ShearProblem, ShearSetup
from pcaps.provenance import write_resolved_scene
from pcaps.timestepper import MembraneTS


class _TS:
    """PETSc TS steps (:class:`~pcaps.timestepper.MembraneTS`) for the runner."""

    def __init__(self, mts: MembraneTS):
        self.mts = mts
        self.kind = mts.ts.getType()

    def solve(self, t_end: float) -> list[dict]:
        return self.mts.solve(t_end)

    def rejections(self) -> tuple[int, int]:
        """Return the rejected steps so far and, among them, the Newton failures."""
        return self.mts.ts.getStepRejections(), self.mts.ts.getSNESFailures()


class LinearlyImplicitSteps:
    """Fixed linearly implicit BDF2 steps of :meth:`ShearProblem.step` (ALE nodes).

    One Stokes solve per step, implicit in the membrane tension (the ALE remap follows
    each step); the first step contains the ``dt/16`` BDF start, the last one is
    shortened to end at ``t_end``.  ``callback(problem, info)`` as for MembraneTS.
    """

    kind = "linearly-implicit-bdf2"

    def __init__(self, problem: ShearProblem, dt: float, callback=None):
        self.pb, self.dt, self.callback = problem, float(dt), callback

    def solve(self, t_end: float) -> list[dict]:
        """Step to ``t_end``; return the step information of every step."""
        records = []
        while self.pb.time < t_end - 1e-9 * self.dt:
            h = min(self.dt, t_end - self.pb.time)
            start = time.perf_counter()
            info = self.pb.step(h)
            info.update(dt=h, step_s=time.perf_counter() - start, newton_iterations=0,
                        linear_iterations=1)
            records.append(info)
            if self.callback is not None:
                self.callback(self.pb, info)
        return records

    def rejections(self) -> tuple[int, int]:
        """Return (0, 0): fixed steps, nothing is rejected."""
        return 0, 0


def check_shear_scene(scene) -> None:
    """Raise SceneError when the shear runner cannot run ``scene`` as asked (not collective)."""
    from pcaps.scene import SceneError

    errors = []
    if scene["mesh_motion.interface_nodes"] == "ale":
        if scene["membrane.bending_modulus_J"] > 0.0:
            errors.append("mesh_motion.interface_nodes = 'ale' steps with the linearly "
                          "implicit BDF2, which treats bending explicitly: set "
                          "membrane.bending_modulus_J = 0, or use 'lagrangian' (PETSc TS, "
                          "Newton-Krylov) for bending")
        if scene["time.adaptive"]:
            errors.append("time.adaptive needs mesh_motion.interface_nodes = 'lagrangian' "
                          "(the adaptive steps are PETSc TS's)")
    lx, ly = scene.derived["Lx_m"], scene.derived["Ly_m"]
    if lx != ly:
        errors.append(f"domain.size_m must be a square for the shear runner, got "
                      f"[{lx}, {ly}]")
    c = scene["capsule.center_m"]
    if c is not None and not np.allclose(c, [lx / 2, ly / 2], rtol=1e-12):
        errors.append("capsule.center_m must be the box centre for the shear runner")
    if scene["flow.shear_rate_1_s"] <= 0.0:
        errors.append("flow.shear_rate_1_s must be > 0 for the shear runner")
    if scene["drive.amplitude_m"] != 0.0:
        errors.append("drive.amplitude_m must be 0: the physics [membrane, mesh_motion] "
                      "has no acoustic field")
    if errors:
        raise SceneError(errors)


def setup_from_scene(scene) -> tuple[ShearSetup, dict]:
    """Scaled setup of a shear scene and the scales (``a0_m``, ``k_1_s``, ``mu_Pa_s``)."""
    a0 = scene["capsule.radius_m"]
    k = scene["flow.shear_rate_1_s"]
    mu = scene["fluid.outer.viscosity_Pa_s"]
    es = scene["membrane.shear_modulus_N_m"]
    law = "hooke" if scene["membrane.law"] == "hooke" else "neo-hookean"
    setup = ShearSetup(capillary=mu * k * a0 / es, box=scene.derived["Lx_m"] / a0,
                       law=law, viscosity_ratio=scene["fluid.inner.viscosity_Pa_s"] / mu,
                       bending_modulus=scene["membrane.bending_modulus_J"]
                       / (mu * k * a0**3),
                       interface_cells=int(round(2 * np.pi * a0
                                                 / scene["mesh.interface_size_m"])),
                       layer=scene["mesh.interface_layer_m"] / a0,
                       bulk_size=scene["mesh.bulk_size_m"] / a0,
                       growth=scene["mesh.growth"],
                       aspect_ratio=scene["capsule.aspect_ratio"],
                       orientation=scene["capsule.orientation_rad"]
                       if scene["capsule.aspect_ratio"] != 1.0 else 0.0,
                       interface_motion=scene["mesh_motion.interface_nodes"],
                       remesh=scene["mesh_motion.remesh"])
    return setup, {"a0_m": a0, "k_1_s": k, "mu_Pa_s": mu}


CHECKPOINT = Path("checkpoint") / "state.npz"
#: setup fields a resumed run may change (they do not change the physics)
RESUMABLE = ("remesh",)


def write_checkpoint(outdir: Path, pb: ShearProblem, rows: list[dict]) -> Path:
    """Write ``outdir/checkpoint/state.npz`` atomically (state and rows so far; rank 0).

    Collective: the membrane state is replicated on every rank, rank 0 writes it.
    """
    path = Path(outdir) / CHECKPOINT
    comm = pb.mesh.comm.tompi4py()
    state = pb.state()                                   # collective
    if comm.rank == 0:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name("state.tmp.npz")
        np.savez(tmp, setup=json.dumps(asdict(pb.setup)), rows=json.dumps(rows),
                 **{k: np.asarray(v) for k, v in state.items()})
        os.replace(tmp, path)
    comm.Barrier()
    return path


def read_checkpoint(outdir: Path, setup: ShearSetup) -> tuple[dict, list[dict]]:
    """Read a checkpoint; raise SceneError if missing or made with another setup."""
    from pcaps.scene import SceneError

    path = Path(outdir) / CHECKPOINT
    if not path.is_file():
        raise SceneError([f"--resume: no checkpoint {path} (run without --resume first)"])
    with np.load(path) as data:
        saved = json.loads(str(data["setup"]))
        state = {k: data[k] for k in data.files if k not in ("setup", "rows")}
        rows = json.loads(str(data["rows"]))
    defaults = asdict(ShearSetup())              # keys older checkpoints do not have
    diff = [f"{k}: checkpoint {saved.get(k, defaults[k])!r}, scene {v!r}"
            for k, v in asdict(setup).items()
            if k not in RESUMABLE and saved.get(k, defaults[k]) != v]
    if diff:
        raise SceneError([f"--resume: the scene differs from the checkpoint {path} "
                          f"(only time.end_s and mesh_motion.remesh may change): "
                          + "; ".join(diff)])
    return state, rows


def run_shear(scene, outdir: Path, comm, command_line=(), resume: bool = False) -> dict:
    """Integrate the capsule in shear of ``scene`` and write the outputs (collective).

    Parameters
    ----------
    scene : pcaps.scene.Scene
        Resolved scene with ``scene.physics == ["membrane", "mesh_motion"]``.
    outdir : Path
        Output folder.
    comm : mpi4py.MPI.Comm
        Communicator of the run (the bulk is distributed over it; rank 0 writes).
    command_line : sequence of str
        The command line, recorded in ``scene.resolved.toml``.
    resume : bool
        Continue from ``outdir/checkpoint/state.npz`` (written every tenth of the run
        and at its end) up to the scene's ``time.end_s``; the scene must be the one
        the checkpoint was made with, except for ``time.end_s``.

    Returns
    -------
    dict
        The summary (also written to ``summary.json``).
    """
    t_start = time.perf_counter()
    outdir = Path(outdir)
    check_shear_scene(scene)
    setup, sc = setup_from_scene(scene)
    a0, k, mu = sc["a0_m"], sc["k_1_s"], sc["mu_Pa_s"]
    energy_scale = mu * k * a0**2                # tension mu k a0 times length a0 (J/m)
    dt = scene["time.dt_s"] * k
    pcomm = PETSc.COMM_WORLD if comm.size > 1 else PETSc.COMM_SELF
    if resume:
        state, rows = read_checkpoint(outdir, setup)
        pb = ShearProblem.restore(setup, state, pcomm)
    else:
        pb = ShearProblem(setup, comm=pcomm)
        rows = [_row(pb.observables(), {}, a0, k, energy_scale, 0.0)]
    t_end = scene["time.end_s"] * k
    t_first, wall0 = pb.time, time.perf_counter()
    marks = {"save": pb.time + 0.1 * t_end, "show": 0.0, "rejected": 0, "failed": 0}

    def log(text: str) -> None:
        if comm.rank == 0:
            sys.stderr.write(text)
            sys.stderr.flush()

    def record(problem, info):
        rows.append(_row(problem.observables(), info, a0, k, energy_scale, info["step_s"]))
        now = time.perf_counter()
        if problem.time >= marks["save"] - 1e-12 * t_end:
            write_checkpoint(outdir, problem, rows)
            marks["save"] += 0.1 * t_end
        rejected, failed = stepper.rejections()
        if rejected > marks["rejected"]:
            newton = failed - marks["failed"]          # the others failed the error test
            why = ", ".join(f"{n} {text}" for n, text in (
                (newton, "Newton failed"),
                (rejected - marks["rejected"] - newton, "local error above tolerance")) if n)
            log(f"\n  step rejected at k t = {problem.time - info['dt']:.4f} "
                             f"({why}), retried with k dt = {info['dt']:.3g}\n")
            marks["rejected"], marks["failed"] = rejected, failed
        if now - marks["show"] > 0.5 or problem.time >= t_end - 1e-12 * t_end:
            done = (problem.time - t_first) / max(t_end - t_first, 1e-300)
            eta = (now - wall0) * (1 - done) / max(done, 1e-12)
            log(f"\r  k t = {problem.time:.3f} / {t_end:.3f}  "
                             f"D = {rows[-1]['D']:.4f}  Newton {info['newton_iterations']}  "
                             f"ETA {eta:6.1f} s ")
            marks["show"] = now

    adaptive, tolerance = scene["time.adaptive"], scene["time.tolerance"]
    if setup.interface_motion == "ale":
        stepper = LinearlyImplicitSteps(pb, dt, callback=record)
    else:
        stepper = _TS(MembraneTS(pb, dt, scheme="bdf2", callback=record,
                                 adaptive=adaptive, tolerance=tolerance))
    try:
        records = stepper.solve(t_end)
    except MeshQualityError as err:
        # remesh = false: stop before the cell degenerates, keep what was computed
        log("\n")
        path = write_checkpoint(outdir, pb, rows)
        io.write_timeseries(outdir, comm, rows)
        raise RunStopped(f"stopped at k t = {pb.time:.4f}: {err}. The state of the last "
                         f"step is in {path} and the rows so far in "
                         f"{outdir / 'timeseries.csv'}; continue with --resume and "
                         f"--set mesh_motion.remesh=true") from err
    log("\n")
    write_checkpoint(outdir, pb, rows)
    io.write_timeseries(outdir, comm, rows)
    final = rows[-1]
    steps_kt = np.array([r["dt"] for r in records])       # this run's accepted steps
    if scene["output.plots"] and comm.rank == 0:
        _plot(outdir, rows, k)
    summary = {
        "pcaps_version": pcaps.__version__, "scene": scene.name, "ranks": comm.size,
        "wall_time_s": time.perf_counter() - t_start, "steps": pb.steps, "resumed": resume,
        "observables": {key: final[key] for key in (
            "t_s", "D", "theta_rad", "omega_tt_rad_s", "area_m2", "perimeter_m",
            "energy_elastic_J", "energy_bending_J", "max_abs_J_minus_1")},
        "shear": {"capillary_number": setup.capillary, "box_over_a0": setup.box,
                  "viscosity_ratio": setup.viscosity_ratio,
                  "interface_cells": setup.interface_cells, "dt_kt": dt,
                  "adaptive": adaptive, "tolerance": tolerance,
                  "ts_type": stepper.kind, "remeshes": pb.remeshes,
                  "accepted_steps": len(steps_kt),
                  "interface_nodes": setup.interface_motion,
                  "rejected_steps": stepper.rejections()[0],
                  "newton_failures": stepper.rejections()[1],
                  "min_dt_kt": float(steps_kt.min()) if len(steps_kt) else None,
                  "max_dt_kt": float(steps_kt.max()) if len(steps_kt) else None,
                  "area_drift": final["area_m2"] / rows[0]["area_m2"] - 1.0,
                  "mean_step_s": float(np.mean([r["step_s"] for r in rows[1:]]))},
    }
    io.write_summary(outdir, comm, summary)
    write_resolved_scene(outdir, comm, scene, command_line)
    return summary


def _row(ob: dict, info: dict, a0: float, k: float, energy_scale: float,
         step_s: float) -> dict:
    """One ``timeseries.csv`` row in SI units (per unit length in 2-D)."""
    return {"t_s": ob["t"] / k, "D": ob["D"], "theta_rad": ob["theta"],
            "omega_tt_rad_s": ob["omega_tt"] * k, "area_m2": ob["area"] * a0**2,
            "perimeter_m": ob["perimeter"] * a0,
            "energy_elastic_J": ob["energy_elastic"] * energy_scale,
            "energy_bending_J": ob["energy_bending"] * energy_scale,
            "max_abs_J_minus_1": ob["max_abs_J_minus_1"],
            "newton_iterations": info.get("newton_iterations", 0),
            "linear_iterations": info.get("linear_iterations", 0),
            "remeshed": int(info.get("remeshed", 0)),
            "min_scaled_jacobian": info.get("min_scaled_jacobian", 1.0),
            "dt_s": info.get("dt", 0.0) / k, "step_s": step_s}


def _plot(outdir: Path, rows: list[dict], k: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([r["t_s"] for r in rows]) * k
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    ax[0].plot(t, [r["D"] for r in rows])
    ax[0].set_xlabel("k t")
    ax[0].set_ylabel("D")
    ax[1].plot(t, [r["theta_rad"] / np.pi for r in rows])
    ax[1].set_xlabel("k t")
    ax[1].set_ylabel("theta / pi")
    fig.tight_layout()
    (outdir / "plots").mkdir(parents=True, exist_ok=True)
    fig.savefig(outdir / "plots" / "shape.png", dpi=120)
    plt.close(fig)
