"""The one runner: ``pcaps run SCENE`` and ``pcaps.run(scene, outdir)``.

:func:`run` builds the :class:`~pcaps.problem.CapsuleProblem` of a scene -- the set of
``scene.physics``, in any order, decides what it solves -- runs it and writes the output
contract of docs/design.md section 5 into ``outdir``:

* ``scene.resolved.toml`` and ``summary.json`` (``pcaps_version``, ``scene``, ``ranks``,
  ``wall_time_s``, ``steps`` and one group per physics) for every run;
* quasi-static scenes (``acoustics``; ``acoustics, streaming``): the fields
  (``fields.h5``/``.xdmf``: ``xi``, ``v1``, ``p1``, RMS pressure and energy density; with
  streaming ``v2``, ``p2`` and for a rigid particle ``v2_free``, ``p2_free``), the groups
  ``acoustics``, ``streaming``, ``mesh``, ``solver``, ``timings`` and the plots
  (``p1_rms*.png``, figures 6a/7a; ``streaming_speed*.png``, figure 6b;
  ``traction_jump.png``, figure 17);
* time-dependent scenes (``membrane, mesh_motion``): ``timeseries.csv`` (one row per step,
  SI units in the column names; ``dt_s`` the step that ended at the row), the groups
  ``observables`` (the final values) and ``shear`` (the run: steps accepted and
  rejected, remeshes, step range, area drift), ``plots/shape.png`` (D and theta against
  ``k t``) and ``checkpoint/state.npz`` every tenth of the run and at its end, from which
  ``resume=True`` (``pcaps run ... --resume``) continues -- also to a later
  ``time.end_s``.

The time-dependent runs use :class:`pcaps.timestepper.Stepper`, the same object that
``pcaps verify`` drives.  With ``mesh_motion.remesh = false`` a step that would degrade
a cell, and a step whose solves keep failing, stop the run with a checkpoint and
:class:`pcaps.RunStopped` (``pcaps run`` exits with status 3).

Scripts use the same call as the command line::

    import pcaps
    scene = pcaps.Scene.load("scenes/shear.toml").with_overrides(["time.end_s=0.01"])
    summary = pcaps.run(scene, "runs/s", comm=None)      # COMM_WORLD; any communicator

Collective on ``comm``; rank 0 writes the files.  (The module is ``pcaps.runner``; the
function is also ``pcaps.run``.)
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

import pcaps
from pcaps import RunInterrupted, RunStopped, io, plot
from pcaps.mesh import build
from pcaps.physics.meshmotion import CannotRemesh, MeshQualityError
from pcaps.physics.streaming import background_velocity, nodal_flow, traction_curve
from pcaps.problem import ORIENTED, SUPPORTED, CapsuleProblem
from pcaps.provenance import write_resolved_scene
from pcaps.solvers import STOKES_PRESETS, ConvergenceError
from pcaps.timestepper import Stepper

#: scene keys a resumed run may change (they do not change the state it continues)
RESUMABLE = ("time.end_s", "mesh_motion.remesh", "output.fields", "output.plots",
             "output.every", "time.until_steady", "time.until_state", "time.steady_tolerance",
             "time.steady_window_s", "scene.name", "scene.description")


def check_scene(scene) -> None:
    """Raise SceneError when the runner cannot run ``scene`` as asked (not collective)."""
    from pcaps.scene import SceneError

    physics = frozenset(scene.physics)
    if physics not in SUPPORTED:
        known = ", ".join("[" + ", ".join(sorted(k)) + "]" for k in SUPPORTED)
        raise SceneError([f"scene.physics = {list(scene.physics)} is not a problem pcaps "
                          f"solves: it runs {known} (in any order)"])
    errors = []
    if "acoustics" not in physics and scene["drive.amplitude_m"] != 0.0:
        errors.append(f"drive.amplitude_m must be 0: the physics {list(scene.physics)} has "
                      f"no acoustic field")
    if "streaming" in physics and scene["capsule.kind"] == "none":
        errors.append("scene.physics has 'streaming': the fixed-capsule streaming needs a "
                      "capsule (capsule.kind = \"elastic\" or \"rigid\")")
    if errors:
        raise SceneError(errors)


def scene_warnings(scene) -> list[str]:
    """Return what is allowed in ``scene`` but likely not what the user wants (not collective).

    Today: a wall mesh that does not resolve the acoustic boundary (Stokes) layer
    ``delta_out`` of the cavity walls, where the first-order field's shear and the
    streaming's slip velocity are made -- a wall cell thicker than ``delta_out``, or a
    graded wall layer thinner than it.
    """
    if "acoustics" not in scene.physics:
        return []
    delta = scene.derived["delta_outer_m"]
    thick, cells = scene["mesh.wall_layer_thickness_m"], scene["mesh.wall_layer_cells"]
    out = []
    if thick / cells > 1.001 * delta:
        out.append(f"mesh.wall_layer_thickness_m / mesh.wall_layer_cells = {thick:.3g} m / "
                   f"{cells} = {thick / cells:.3g} m is thicker than the Stokes layer "
                   f"delta_out = {delta:.3g} m: the acoustic boundary layer at the walls is "
                   f"not resolved; use mesh.wall_layer_cells >= {int(np.ceil(thick / delta))}")
    if thick < 0.999 * delta:
        out.append(f"mesh.wall_layer_thickness_m = {thick:.3g} m is thinner than the Stokes "
                   f"layer delta_out = {delta:.3g} m: the layer's decay is left to the bulk "
                   f"cells; use at least {delta:.3g} m (the default is 2 delta_out)")
    return out


def run(scene, outdir, comm=None, *, resume: bool = False, command_line=()) -> dict:
    """Run ``scene`` and write its outputs into ``outdir`` (collective on ``comm``).

    Parameters
    ----------
    scene : pcaps.scene.Scene
        The resolved scene.
    outdir : path
        Output folder (created; see :func:`pcaps.io.prepare_outdir` for reuse).
    comm : mpi4py or PETSc communicator, optional
        Default ``COMM_WORLD``; a sub-communicator runs the scene on its ranks only.
    resume : bool
        Continue a time-dependent run from ``outdir/checkpoint``.
    command_line : sequence of str
        Recorded in ``scene.resolved.toml``.

    Returns
    -------
    dict
        The summary (also written to ``summary.json``).
    """
    check_scene(scene)
    pcomm = build.petsc_comm(comm)
    mcomm = pcomm.tompi4py()
    outdir = Path(outdir)
    t_start = time.perf_counter()
    if "membrane" in scene.physics:
        summary = _time_dependent(scene, outdir, pcomm, resume)
    else:
        if resume:
            from pcaps.scene import SceneError

            raise SceneError([f"--resume continues time-dependent runs; scene.physics = "
                              f"{list(scene.physics)} is a single quasi-static solve: run "
                              f"it again instead"])
        summary = _quasi_static(scene, outdir, pcomm)
    summary = {"pcaps_version": pcaps.__version__, "scene": scene.name, "ranks": mcomm.size,
               "wall_time_s": time.perf_counter() - t_start, **summary}
    io.write_summary(outdir, mcomm, summary)
    write_resolved_scene(outdir, mcomm, scene, command_line)
    mcomm.Barrier()
    return summary


# -- quasi-static scenes ---------------------------------------------------------------
def _quasi_static(scene, outdir: Path, pcomm) -> dict:
    """Acoustics (and the fixed-capsule streaming) of a scene, solved once."""
    mcomm = pcomm.tompi4py()
    phases: dict[str, float] = {}
    t0 = time.perf_counter()
    mesh, stats = build.scene_mesh(scene, pcomm, path=outdir / "mesh.msh")
    phases["mesh_s"] = time.perf_counter() - t0
    with CapsuleProblem(scene, pcomm, mesh=mesh) as pb:
        ac = pb.acoustics
        t0 = time.perf_counter()
        if "streaming" not in pb.physics:
            pb.solve_acoustics()
            res = None
        else:
            res = pb.solve_streaming(release_acoustics=True)
        phases["acoustics_s"] = ac.timings["assembly_s"] + ac.timings["factorization_s"] \
            + ac.timings["solve_s"]
        phases["streaming_s"] = time.perf_counter() - t0 - phases["acoustics_s"]
        t0 = time.perf_counter()
        summary = {"steps": 0, **_acoustics_outputs(scene, outdir, pb, res is None)}
        if res is not None:
            summary.update(_streaming_outputs(scene, outdir, pb, res))
        summary["mesh"] = {"cells": stats.ncells, "min_edge_m": stats.min_edge,
                           "max_edge_m": stats.max_edge, "worst_quality": stats.worst_quality}
        summary["solver"] = {"acoustics_ksp": "preonly+lu(mumps)",
                             **{f"acoustics_{k}": v for k, v in ac.timings.items()},
                             "frequency_Hz": ac.omega / (2 * np.pi),
                             "length_scale_m": pb.length}
        if res is not None:
            summary["solver"].update({f"streaming_{k}": v for k, v in pb.stokes.timings.items()})
            summary["solver"]["streaming_preset"] = scene["solver.stokes"]
            phases["output_s"] = time.perf_counter() - t0
            summary["timings"] = {k: mcomm.allreduce(v, op=MPI.MAX) for k, v in phases.items()}
        if res is not None:
            res.fixed.destroy()
            if res.rotation is not None:
                res.rotation.destroy()
    return summary


def _acoustics_outputs(scene, outdir: Path, pb: CapsuleProblem, write_fields: bool) -> dict:
    """Fields, plots and the ``acoustics`` group of the first-order field."""
    ac = pb.acoustics
    lx, ly = scene.derived["Lx_m"], scene.derived["Ly_m"]
    centre = list(scene["capsule.center_m"] or [lx / 2, ly / 2])
    xi, p1 = ac.point_values([[0.0, ly / 2], centre])
    nodes, fields = ac.nodal_fields()
    comm = pb.comm.tompi4py()
    if write_fields and scene["output.fields"]:
        names = ("xi_re", "xi_im", "v1_re", "v1_im", "p1_re", "p1_im", "p1_rms",
                 "energy_density")
        io.write_fields(outdir, comm, ac.degree, nodes, {n: fields[n] for n in names},
                        cell_region=pb.mesh.cell_region)
    if scene["output.plots"]:
        _p1_plots(scene, outdir, comm, ac.degree, nodes, fields["p1_rms"], centre)
    v1c = 1j * ac.omega * xi[1]
    group = {"p1_max_Pa": ac.pressure_max(exclude_wall_strip=True),
             "p1_wall_mid_left_Pa": float(abs(p1[0])), "p1_center_Pa": float(abs(p1[1])),
             "v1_center_m_s": [[float(v1c[0].real), float(v1c[0].imag)],
                               [float(v1c[1].real), float(v1c[1].imag)]],
             "energy_density_mean_J_m3": ac.mean_energy_density(), "dofs": ac.dofs,
             "solve_time_s": ac.timings["factorization_s"] + ac.timings["solve_s"]}
    # p1_max_Pa is the max over B' (the wall strip, where the corners carry a local spike
    # of the conflicting wall conditions (3.2)/(3.3), excluded)
    details = {"p1_max_with_corners_Pa": ac.pressure_max(),
               "frequency_Hz": ac.omega / (2 * np.pi), "amplitude_m": ac.amplitude,
               "phase_rad": ac.phase,
               "xi_center_m": [[float(xi[1][0].real), float(xi[1][0].imag)],
                               [float(xi[1][1].real), float(xi[1][1].imag)]]}
    return {"acoustics": group, "acoustics_details": details}


def _p1_plots(scene, outdir: Path, comm, k: int, nodes, p_rms, centre) -> None:
    """RMS pressure around the capsule (figures 6a/7a) and in the whole cavity."""
    curve = build.scene_curve(scene)
    curves = [curve.point(np.linspace(0, 2 * np.pi, 400))] if curve is not None else None
    c = np.asarray(centre, float)
    win = 6.0 * scene["capsule.radius_m"]
    centroid = nodes[:, :3].mean(axis=1)
    shown = (np.abs(centroid - c) < win).all(axis=1)
    lo = p_rms[shown].min() if shown.any() else np.inf
    hi = p_rms[shown].max() if shown.any() else -np.inf
    lo, hi = comm.allreduce(lo, op=MPI.MIN), comm.allreduce(hi, op=MPI.MAX)
    phi = scene["drive.phase_rad"]
    plot.plot_field(outdir / "plots" / "p1_rms.png", k, nodes, p_rms,
                    f"RMS acoustic pressure around the capsule, phi = {phi:.3g} rad",
                    "p1 RMS (Pa)", curves=curves, comm=comm,
                    xlim=(c[0] - win, c[0] + win), ylim=(c[1] - win, c[1] + win),
                    vmin=lo, vmax=hi)
    plot.plot_field(outdir / "plots" / "p1_rms_cavity.png", k, nodes, p_rms,
                    f"RMS acoustic pressure in the cavity, phi = {phi:.3g} rad",
                    "p1 RMS (Pa)", curves=curves, comm=comm)


def _streaming_outputs(scene, outdir: Path, pb: CapsuleProblem, res) -> dict:
    """Fields, plots and the ``streaming`` group of the fixed-capsule streaming."""
    st, comm = pb.stokes, pb.comm.tompi4py()
    rigid = scene["capsule.kind"] == "rigid"
    centre = list(scene["capsule.center_m"])
    curve_data = traction_curve(st, res.fixed)
    v_nodes = st.integrator.node_coordinates("v") * pb.length
    v2, p2 = nodal_flow(st, res.fixed.local)
    fields = {"v2": v2, "p2": p2}
    if res.free_local is not None:
        fields["v2_free"], fields["p2_free"] = nodal_flow(st, res.free_local)
    if scene["output.fields"]:
        io.write_fields(outdir, comm, st.degree, v_nodes, fields,
                        cell_region=pb.mesh.cell_region)
    if scene["output.plots"]:
        _streaming_plots(scene, outdir, comm, st.degree, v_nodes, fields, centre, curve_data)
    preset = STOKES_PRESETS[scene["solver.stokes"]]
    streaming = {"v2_max_m_s": res.fixed.v_max_m_s,
                 "moment_acoustic_N": None if rigid else res.moment_N,
                 "torque_N": res.moment_N if rigid else None,
                 "omega_rigid_rad_s": res.omega_rad_s,
                 "schur_iterations": None if preset.direct else res.fixed.iterations,
                 "velocity_inner_iterations": res.fixed.inner_iterations
                 if preset.velocity_amg else None,
                 "dofs": st.layout.global_size,
                 "solve_time_s": st.timings["solve_s"]}
    details = {"interface": "rigid particle" if rigid else "membrane held fixed",
               "force_N_m": [float(f) for f in res.fixed.force_N_m],
               "acoustic_stress_max_Pa": res.stress_max_Pa,
               "traction_jump_normal_max_Pa": float(np.max(np.abs(curve_data["normal_Pa"]))),
               "traction_jump_tangential_max_Pa":
                   float(np.max(np.abs(curve_data["tangential_Pa"]))),
               "solver_preset": preset}
    if rigid:
        u_bg = background_velocity(pb.acoustics, centre, 3.0 * pb.length)
        details.update({"torque_per_rate_N_s": res.torque_per_rate_N_s,
                        "rotation_rev_s": res.omega_rad_s / (2 * np.pi),
                        "v2_max_free_m_s": st.velocity_max(res.free_local),
                        "background_v1_m_s": [[float(u.real), float(u.imag)] for u in u_bg]})
    return {"streaming": streaming, "streaming_details": details}


def _streaming_plots(scene, outdir: Path, comm, k: int, nodes, fields, centre,
                     curve_data) -> None:
    """Streamlines over the speed around the capsule (fig. 6b) and ``Delta f^a`` (fig. 17)."""
    plots = outdir / "plots"
    curve = build.scene_curve(scene)
    outline = curve.point(np.linspace(0, 2 * np.pi, 400)) if curve is not None else None
    phi = scene["drive.phase_rad"]
    name = "v2_free" if "v2_free" in fields else "v2"
    plot.plot_streamlines(plots / "streaming_speed.png", comm, nodes, fields[name], centre,
                          3.0 * scene["capsule.radius_m"], outline,
                          f"Mean Lagrangian velocity <v2>, phi = {phi:.3g} rad"
                          + (" (free rigid particle)" if name == "v2_free" else ""))
    plot.plot_field(plots / "streaming_speed_cavity.png", k, nodes, fields["v2"],
                    f"|<v2>| in the cavity, phi = {phi:.3g} rad", "|<v2>| (m/s)",
                    curves=[outline] if outline is not None else None, comm=comm)
    if comm.rank == 0:
        plot.plot_traction_jump(plots / "traction_jump.png", curve_data,
                                f"Acoustic stress jump on the fixed interface, "
                                f"phi = {phi:.3g} rad")
    comm.Barrier()


# -- time-dependent scenes -------------------------------------------------------------
def _resumable(scene, saved_scene: dict) -> list[str]:
    """Return the keys in which ``scene`` differs from a checkpoint's, except :data:`RESUMABLE`."""
    now = {k: scene[k] for k in scene}
    return [f"{k}: checkpoint {saved_scene.get(k)!r}, scene {v!r}" for k, v in now.items()
            if k not in RESUMABLE and saved_scene.get(k) != v]


def _keep_derived_defaults(scene, saved_scene: dict):
    """Return ``scene`` with the checkpoint's values of the defaults derived in both.

    A derived default follows the values it is derived from: ``time.dt_max_s = end / 20``
    changes with a longer ``time.end_s`` although the user changed nothing but the end.
    A key the scene does not set, whose checkpoint value is its own derivation from the
    checkpoint's scene (so derived there too), keeps the checkpoint's value: the run it
    continues was set up with it.  A value set explicitly (now, or in the run that wrote
    the checkpoint) is compared as given; a changed input of a derivation is reported
    under its own key.
    """
    from pcaps.scene import KEYS

    keep = []
    for k in scene:
        default = KEYS[k].default
        saved = saved_scene.get(k)
        if (k in scene.explicit or k in RESUMABLE or not callable(default)
                or not isinstance(saved, float) or saved == scene[k]):
            continue
        try:
            derived_there = default(saved_scene) == saved
        except (KeyError, TypeError, ValueError, AttributeError):
            derived_there = False          # derived from more than the scene's values
        if derived_there:
            keep.append(f"{k}={saved!r}")
    return scene.with_overrides(keep) if keep else scene


def _scene_values(scene) -> dict:
    return {k: scene[k] for k in scene}


def _scene_hash(scene) -> str:
    """SHA-256 of the scene's resolved values (recorded in checkpoints)."""
    import hashlib
    import json

    text = json.dumps(_scene_values(scene), sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


def _time_dependent(scene, outdir: Path, pcomm, resume: bool) -> dict:
    """Integrate the membrane of a scene and write the time series (collective)."""
    from pcaps.scene import SceneError

    mcomm = pcomm.tompi4py()
    start_meta: dict = {}
    if resume:
        try:
            saved, meta = io.read_checkpoint(outdir)
        except (FileNotFoundError, ValueError) as err:
            raise SceneError([f"--resume: {err}"]) from None
        scene = _keep_derived_defaults(scene, meta["scene"])
        diff = _resumable(scene, meta["scene"])
        if diff:
            raise SceneError([f"--resume: the scene differs from the checkpoint "
                              f"{outdir / io.CHECKPOINT} (only {', '.join(RESUMABLE)} may "
                              f"change): " + "; ".join(diff)])
        pb = CapsuleProblem.restore(scene, saved, pcomm)
        rows = _rows_from(saved["rows"], meta["row_columns"], meta["row_int_columns"])
        start_meta = meta.get("start", {})
    else:
        pb = CapsuleProblem(scene, pcomm)
        rows = []
    scales = pb.scales
    ts_ = scales.time_s
    interrupt = Interrupt()
    stepper = Stepper(pb, scene["time.dt_s"] / ts_, scheme=scene["time.scheme"],
                      adaptive=scene["time.adaptive"], tolerance=scene["time.tolerance"],
                      dt_max=scene["time.dt_max_s"] / ts_,
                      nonlinear=scene["solver.nonlinear"], time_unit_s=ts_)
    if resume:
        stepper.restore(saved)
    else:
        if pb.coupled:
            start_meta = _coupled_start(scene, outdir, pb)
        rows.append(_row(pb, {}, 0.0))
    t_end = scene["time.end_s"] / ts_
    wall0 = time.perf_counter()
    marks = {"save": pb.time + 0.1 * t_end, "show": 0.0}
    steady_at: list[float] = [start_meta.get("t_steady_s", float("nan"))]
    write_fields = bool(scene["output.fields"])
    if write_fields and not resume:
        _fields_step(outdir, pb)

    def checkpoint() -> None:
        # the union of the columns (a run resumed from an older pcaps's checkpoint has new
        # columns only in its later rows; the earlier ones hold NaN there)
        columns = list(dict.fromkeys(c for r in rows for c in r))
        arrays = {**pb.checkpoint(), **stepper.checkpoint(),
                  "rows": np.array([[r.get(c, np.nan) for c in columns] for r in rows],
                                   float)}
        io.write_checkpoint(outdir, mcomm, arrays, {
            "scene": _scene_values(scene), "row_columns": columns,
            "row_int_columns": [c for c in columns if isinstance(rows[-1].get(c), int)],
            "start": {**start_meta, "t_steady_s": steady_at[0]},
            "scene_sha256": _scene_hash(scene), "pcaps_version": pcaps.__version__})
        pb.refresh_solvers()            # as a run continued from here starts: exact restart

    def log(text: str) -> None:
        if mcomm.rank == 0:
            sys.stderr.write(text)
            sys.stderr.flush()

    def record(problem, info) -> None:
        rows.append(_row(problem, info, info["step_s"]))
        if problem.coupled and len(rows) >= 3:
            rows[-1]["energy_balance_rel"] = _energy_balance(rows[-3:])
        for note in info["rejections"]:
            log(f"\n  step rejected at t = {(problem.time - info['dt']) * ts_:.6g} s: {note}\n")
        if write_fields and problem.steps % scene["output.every"] == 0:
            _fields_step(outdir, problem)
        if _is_steady(scene, rows, scales):
            if not np.isfinite(steady_at[0]):
                steady_at[0] = rows[-1]["t_s"]
            if scene["time.until_steady"]:
                stepper.stop()
        else:
            steady_at[0] = float("nan")
        if scene["time.until_state"] and _state(scene, rows, scales)["state"] != "undecided":
            stepper.stop()
        if interrupt.received(mcomm):
            stepper.stop()
        if problem.time >= marks["save"] - 1e-12 * t_end or stepper.stopped:
            checkpoint()
            marks["save"] += 0.1 * t_end
        now = time.perf_counter()
        if now - marks["show"] > 0.5 or problem.time >= t_end - 1e-12 * t_end:
            # the steps left at the current step size, at the recent wall time per step
            recent = [r["step_s"] for r in rows[-5:] if r["step_s"] > 0] or [now - wall0]
            eta = max(t_end - problem.time, 0.0) / info["dt"] * float(np.mean(recent))
            log(f"\r  t = {problem.time * ts_:.4g} / {t_end * ts_:.4g} s  "
                f"D = {rows[-1]['D']:.4f}  theta = {rows[-1]['theta_rad']:.4f}  "
                f"dt = {info['dt'] * ts_:.3g} s  Newton {info['newton_iterations']}  "
                f"ETA {eta:6.1f} s ")
            marks["show"] = now

    stepper.callback = record
    try:
        with interrupt:
            records = stepper.solve(t_end)
    except (MeshQualityError, ConvergenceError) as err:
        # stop before a cell degenerates / after repeated failures: keep what was computed
        log("\n")
        checkpoint()
        io.write_timeseries(outdir, mcomm, rows)
        if isinstance(err, CannotRemesh):
            what = "a larger domain (the capsule cannot be meshed where it is)"
        elif isinstance(err, MeshQualityError):
            what = "--resume and --set mesh_motion.remesh=true"
        else:
            what = "--resume after changing what the message suggests"
        stepper.destroy()
        pb.destroy()
        raise RunStopped(f"stopped at t = {pb.time * ts_:.6g} s: {err}. The state of the last "
                         f"step is in {outdir / io.CHECKPOINT} and the rows so far in "
                         f"{outdir / 'timeseries.csv'}; continue with {what}") from err
    log("\n")
    checkpoint()
    io.write_timeseries(outdir, mcomm, rows)
    if interrupt.signum is not None:
        stepper.destroy()
        pb.destroy()
        name = signal.Signals(interrupt.signum).name
        raise RunInterrupted(
            f"{name} at t = {pb.time * ts_:.6g} s (step {pb.steps}): the state of that step "
            f"is in {outdir / io.CHECKPOINT} and the rows so far in "
            f"{outdir / 'timeseries.csv'}; continue with pcaps run SCENE -o {outdir} "
            f"--resume", interrupt.signum)
    if write_fields and pb.steps % scene["output.every"] != 0:
        _fields_step(outdir, pb)
    if scene["output.plots"] and mcomm.rank == 0:
        t = np.array([r["t_s"] for r in rows])
        k = pb.shear_rate
        plot.plot_time_series(outdir / "plots" / "shape.png", t * k if k else t,
                              [("D", [r["D"] for r in rows]),
                               # the orientation of a (nearly) circular shape means nothing
                               ("theta / pi", [r["theta_rad"] / np.pi if r["D"] >= ORIENTED
                                               else np.nan for r in rows])],
                              "k t" if k else "t (s)")
    final = rows[-1]
    steps = np.array([r["dt"] for r in records]) * ts_          # this run's accepted steps
    keys = [c for c in OBSERVABLE_COLUMNS if c in final]
    summary = {"steps": pb.steps, "resumed": resume,
               "observables": {key: final[key] for key in keys}}
    run_group = {**_run_group(scene, pb, stepper, rows, steps),
                 **_state_group(_state(scene, rows, scales))}
    if pb.coupled:
        capsule: dict = {
            "steady": bool(np.isfinite(steady_at[0])),
            "t_steady_s": steady_at[0] if np.isfinite(steady_at[0]) else None,
            "steady_criterion": {"tolerance": scene["time.steady_tolerance"],
                                 "window_s": scene["time.steady_window_s"]},
            **start_meta, **_coupled_end(scene, outdir, pb, final),
            **{k: v for k, v in run_group.items() if k not in SHEAR_ONLY}}
        capsule.pop("t_steady_s_start", None)
        summary["capsule"] = capsule
    else:
        summary["shear"] = run_group
    stepper.destroy()
    pb.destroy()
    return summary


#: the ``observables`` group: the final values of these time-series columns
OBSERVABLE_COLUMNS = ("t_s", "D", "theta_rad", "omega_tt_rad_s", "area_m2", "perimeter_m",
                      "centroid_x_m", "centroid_y_m", "marker1_x_m", "marker1_y_m",
                      "marker2_x_m", "marker2_y_m", "moment_acoustic_N", "energy_elastic_J",
                      "energy_bending_J", "power_acoustic_W_m", "dissipation_W_m",
                      "p1_max_Pa", "max_abs_J_minus_1")
#: run-group keys that only describe an imposed shear
SHEAR_ONLY = ("capillary_number",)


class Interrupt:
    """SIGINT and SIGTERM during a run: end it after the current step, with a checkpoint.

    Within ``with interrupt:`` the first SIGINT or SIGTERM is recorded (``signum``) and the
    default handlers come back, so that a second signal ends the process at once.
    :meth:`received` (collective) tells every rank whether any rank got one, so all ranks
    stop after the same step.  Outside the main thread no handler is installed.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict = {}

    def _handle(self, signum, frame) -> None:
        self.signum = signum
        self._restore()

    def _restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def __enter__(self) -> Interrupt:
        if threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._handle) for sig in self.SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        self._restore()

    def received(self, comm) -> bool:
        """Whether any rank of ``comm`` got a signal; then all agree on it (collective)."""
        got = comm.allreduce(self.signum or 0, op=MPI.MAX)
        if got and self.signum is None:
            self.signum = got
            self._restore()
        return bool(got)


def _is_steady(scene, rows: list, scales) -> bool:
    """Apply the ``time.until_steady`` test (:func:`pcaps.observables.steady`) to the rows."""
    from pcaps import observables

    if len(rows) < 3:
        return False
    window = scene["time.steady_window_s"]
    t_last = rows[-1]["t_s"]
    recent = [r for r in rows if r["t_s"] >= t_last - 1.5 * window]
    return observables.steady([r["t_s"] for r in recent], [r["D"] for r in recent],
                              [r["theta_rad"] for r in recent],
                              [r["omega_tt_rad_s"] for r in recent], window,
                              scene["time.steady_tolerance"], 1e-5 / scales.time_s)


def _state(scene, rows: list, scales) -> dict:
    """Return the dynamical state of the rows so far (:func:`pcaps.observables.dynamical_state`)."""
    from pcaps import observables

    def column(*names):
        return np.array([[r[n] for n in names] for r in rows], float)

    return observables.dynamical_state(
        column("t_s")[:, 0], column("D")[:, 0], column("theta_rad")[:, 0],
        column("centroid_x_m", "centroid_y_m"), column("marker1_x_m", "marker1_y_m"),
        circular=scene["capsule.aspect_ratio"] >= 1.0, window=scene["time.steady_window_s"],
        tolerance=scene["time.steady_tolerance"], omega=column("omega_tt_rad_s")[:, 0],
        omega_floor=1e-5 / scales.time_s)


def _state_group(state: dict) -> dict:
    """Return the summary keys of a dynamical state, in SI units."""
    return {"state": state["state"], "state_decided_at_s": state["decided_at"],
            "state_period_s": state["period"],
            "theta_amplitude_rad": state["theta_amplitude_rad"],
            "marker_circulation_rad_s": state["marker_circulation_rate"]}


def _fields_step(outdir: Path, pb: CapsuleProblem) -> None:
    """Append the flow (and the acoustic RMS pressure) at the current time to the series."""
    st = pb.stokes
    comm = pb.comm.tompi4py()
    nodes = st.integrator.node_coordinates("v") * pb.length
    if pb.last_flow is not None:
        v2, p2 = nodal_flow(st, st.layout.global_to_local(pb.last_flow))
    else:                                   # before the first step: no flow solved yet
        v2, p2 = np.zeros(nodes.shape), np.zeros(nodes.shape[:2])
    fields = {"v2": v2, "p2": p2}
    if pb.coupled and pb.acoustics.solution is not None:
        _, ac_fields = pb.acoustics.nodal_fields()
        fields["p1_rms"] = ac_fields["p1_rms"]
    io.write_fields(outdir, comm, st.degree, nodes, fields, cell_region=pb.mesh.cell_region,
                    time=pb.time * pb.scales.time_s)


def _membrane_outline(pb: CapsuleProblem, samples: int = 8) -> np.ndarray:
    """Return the membrane as a closed polyline (m), from its P3 elements (collective)."""
    from pcaps.fem.element import LagrangeLine

    elements = pb.state.elements()                        # (ne, 4, 2), in order
    phi = LagrangeLine(3).tabulate(np.linspace(0.0, 1.0, samples, endpoint=False))
    pts = np.einsum("sa,ead->esd", phi, elements).reshape(-1, 2)
    return np.vstack([pts, pts[:1]]) * pb.length


def _coupled_start(scene, outdir: Path, pb: CapsuleProblem) -> dict:
    """Solve the acoustic field at t = 0: wall ``p1``, ``M^a``, figures 6a/7a (collective)."""
    ac = pb.acoustics
    pb.load.update()
    pb.flow_measures = {"moment_acoustic": pb.load.moment()}
    ly = scene.derived["Ly_m"]
    _, p1 = ac.point_values([[0.0, ly / 2]])
    if scene["output.plots"]:
        nodes, fields = ac.nodal_fields()
        _p1_plots(scene, outdir, pb.comm.tompi4py(), ac.degree, nodes, fields["p1_rms"],
                  list(scene["capsule.center_m"]))
    out = {"p1_wall_mid_left_Pa": float(abs(p1[0])),
           "p1_max_start_Pa": ac.pressure_max(exclude_wall_strip=True),
           "frequency_Hz": ac.omega / (2 * np.pi),
           "frequency_mode": scene.requested("drive.frequency_Hz") or "resonance",
           "moment_acoustic_start_N": pb.flow_measures["moment_acoustic"]}
    if pb.frequency_search is not None:
        out["frequency_search"] = pb.frequency_search
    return out


def _coupled_end(scene, outdir: Path, pb: CapsuleProblem, final: dict) -> dict:
    """``Delta f^a`` on the final shape (figure 17), its balance, streamlines (collective).

    ``Delta f^a`` and the membrane's balance with it are those of the final shape with the
    field solved on it (:meth:`CapsuleProblem.load_balance`): ``balance_rel`` -> 0 and
    the membrane speed -> 0 at a steady state.
    """
    comm = pb.comm.tompi4py()
    if pb.last_flow is None:
        # the last step remeshed, and its flow went with the old mesh: the flow of the
        # final shape on the new one (for the streamlines and flow_speed_max_m_s)
        pb.solve_flow()
    tr = pb.load_balance()
    theta = final["theta_rad"]
    # the paper's convention: alpha from the long axis, tangent pointing clockwise
    alpha = np.mod(tr["angle_rad"] - theta, 2 * np.pi)
    order = np.argsort(alpha)
    curve = {"alpha_rad": alpha[order], "normal_Pa": tr["normal_Pa"][order],
             "tangential_clockwise_Pa": -tr["tangential_Pa"][order],
             "balance_normal_Pa": tr["balance_normal_Pa"][order],
             "balance_tangential_clockwise_Pa": -tr["balance_tangential_Pa"][order]}
    if scene["output.plots"]:
        st = pb.stokes
        nodes = st.integrator.node_coordinates("v") * pb.length
        v2, _ = nodal_flow(st, st.layout.global_to_local(pb.last_flow))
        centre = [final["centroid_x_m"], final["centroid_y_m"]]
        phi = scene["drive.phase_rad"]
        plot.plot_streamlines(outdir / "plots" / "streaming_speed.png", comm, nodes, v2,
                              centre, 3.0 * scene["capsule.radius_m"], _membrane_outline(pb),
                              f"Mean flow <v2> and shape at t = {final['t_s']:.3g} s, "
                              f"phi = {phi:.3g} rad")
        if comm.rank == 0:
            plot.plot_traction_jump(
                outdir / "plots" / "traction_jump.png",
                {"angle_rad": curve["alpha_rad"], "normal_Pa": curve["normal_Pa"],
                 "tangential_Pa": curve["tangential_clockwise_Pa"],
                 "tangential_label": "tangential (clockwise positive)",
                 "angle_label": "position angle from the long axis alpha / pi"},
                f"Acoustic stress jump on the shape at t = {final['t_s']:.3g} s, "
                f"phi = {phi:.3g} rad")
        comm.Barrier()
    if comm.rank == 0:
        io.write_timeseries(outdir, None, [
            {key: float(values[i]) for key, values in curve.items()}
            for i in range(len(curve["alpha_rad"]))], name="traction_jump.csv")
    comm.Barrier()
    timings = {k: (float(v) if isinstance(v, float) else v) for k, v in pb.timings.items()}
    return {"coupling": scene["time.coupling"],
            "traction_jump_normal_max_Pa": float(np.max(np.abs(curve["normal_Pa"]))),
            "traction_jump_tangential_max_Pa":
                float(np.max(np.abs(curve["tangential_clockwise_Pa"]))),
            "moment_acoustic_held_N": tr["moment_N"],
            "load_balance_rel": tr["balance_rel"],
            "membrane_speed_max_m_s": tr["membrane_speed_max_m_s"],
            "flow_speed_max_m_s": tr["flow_speed_max_m_s"],
            "residual_evaluations": pb.residual_evaluations,
            "timings": timings}


def _run_group(scene, pb: CapsuleProblem, stepper: Stepper, rows: list, steps) -> dict:
    """Return the ``shear`` group: the membrane problem's parameters and its time stepping."""
    k = pb.shear_rate
    sc = pb.scales
    return {"capillary_number": sc.viscosity_Pa_s * k * sc.length_m / sc.modulus_N_m,
            "box_over_a0": scene.derived["Lx_m"] / sc.length_m,
            "viscosity_ratio": pb.fluids.viscosity_ratio,
            "interface_cells": int(len(pb.state.edge_nodes)),
            "dt_s": scene["time.dt_s"], "adaptive": scene["time.adaptive"],
            "tolerance": scene["time.tolerance"], "ts_type": f"pcaps-{scene['time.scheme']}",
            "remeshes": pb.remeshes, "accepted_steps": len(steps),
            "cells": pb.mesh.global_num_cells(),
            "newton_iterations_mean": float(np.mean([r["newton_iterations"] for r in rows[1:]]))
            if len(rows) > 1 else 0.0,
            "interface_nodes": scene["mesh_motion.interface_nodes"],
            "rejected_steps": stepper.rejected, "newton_failures": stepper.solve_failures,
            "min_dt_s": float(steps.min()) if len(steps) else None,
            "max_dt_s": float(steps.max()) if len(steps) else None,
            "area_drift": rows[-1]["area_m2"] / rows[0]["area_m2"] - 1.0,
            "conserve_area": pb.conserve_area,
            # what time.conserve_area put back: the drift the steps would have had
            "area_correction_total": pb.area_correction_total,
            **_energy_balance_summary(rows),
            "mean_step_s": float(np.mean([r["step_s"] for r in rows[1:]])) if len(rows) > 1
            else 0.0}


def _rows_from(values: np.ndarray, columns: list[str], ints: list[str]) -> list[dict]:
    """Return the time-series rows of a checkpoint (floats exact; integer columns as int)."""
    return [{c: (int(v) if c in ints else float(v)) for c, v in zip(columns, row, strict=True)}
            for row in np.asarray(values, float)]


def _energy_balance_summary(rows: list[dict]) -> dict:
    """Largest and last ``energy_balance_rel`` of a coupled run (empty otherwise)."""
    values = np.array([r.get("energy_balance_rel", np.nan) for r in rows], float)
    values = values[np.isfinite(values)]
    if not len(values):
        return {}
    return {"energy_balance_max_rel": float(np.abs(values).max()),
            "energy_balance_end_rel": float(values[-1])}


def _energy_balance(rows: list[dict]) -> float:
    """``(P_a - Phi - dE/dt) / P_a`` at the last of three rows (eq. of the power balance)."""
    from pcaps import observables

    col = {c: np.array([r[c] for r in rows]) for c in
           ("t_s", "energy_elastic_J", "energy_bending_J")}
    return observables.energy_balance(col["t_s"], col["energy_elastic_J"]
                                      + col["energy_bending_J"],
                                      rows[-1]["power_acoustic_W_m"],
                                      rows[-1]["dissipation_W_m"])


def _row(pb: CapsuleProblem, info: dict, step_s: float) -> dict:
    """One ``timeseries.csv`` row in SI units (per unit length in 2-D) (collective)."""
    ob = pb.observables()
    sc = pb.scales
    a0, ts_ = sc.length_m, sc.time_s
    (m1x, m1y), (m2x, m2y) = ob["markers"] * a0
    row = {"t_s": ob["t"] * ts_, "D": ob["D"], "theta_rad": ob["theta"],
           "omega_tt_rad_s": ob["omega_tt"] / ts_, "area_m2": ob["area"] * a0**2,
           "perimeter_m": ob["perimeter"] * a0,
           "centroid_x_m": ob["centroid"][0] * a0, "centroid_y_m": ob["centroid"][1] * a0,
           "marker1_x_m": m1x, "marker1_y_m": m1y, "marker2_x_m": m2x, "marker2_y_m": m2y}
    if pb.coupled:
        watts = sc.energy_J_m / ts_                 # W per unit length
        row.update({"moment_acoustic_N": ob["moment_acoustic"],
                    "power_acoustic_W_m": ob["power_acoustic"] * watts,
                    "dissipation_W_m": ob["dissipation"] * watts,
                    "p1_max_Pa": ob["p1_max"],
                    # filled in by the run once three steps are known (_energy_balance)
                    "energy_balance_rel": float("nan")})
    row.update({
        "energy_elastic_J": ob["energy_elastic"] * sc.energy_J_m,
        "energy_bending_J": ob["energy_bending"] * sc.energy_J_m,
        "max_abs_J_minus_1": ob["max_abs_J_minus_1"],
        "newton_iterations": info.get("newton_iterations", 0),
        "linear_iterations": info.get("linear_iterations", 0),
        "residual_membrane": info.get("residual_norm", 0.0)})
    res = info.get("residuals", {})
    row["residual_stokes"] = res.get("stokes", 0.0)
    if pb.coupled:
        row["residual_acoustics"] = res.get("acoustics", 0.0)
    row["area_correction"] = info.get("area_correction", 0.0)
    row.update({"remeshed": int(info.get("remeshed", 0)),
                "min_scaled_jacobian": info.get("min_scaled_jacobian", 1.0),
                "dt_s": info.get("dt", 0.0) * ts_, "local_error": info.get("local_error", 0.0),
                "step_s": step_s})
    return row
