"""The acoustic stress (2.11) and the flow it drives, as a component of a problem.

Two roles, by what else the problem has:

* without a membrane: the fixed-capsule streaming, solved once
  (:func:`pcaps.physics.streaming.solve_streaming` on
  :func:`~pcaps.physics.streaming.fixed_capsule_stokes`, ``pb.stokes``): its fields,
  ``streaming_speed*.png`` (figure 6b), ``traction_jump.png`` (figure 17) and the
  ``streaming`` group;
* with a membrane: the acoustic load on it (:class:`~pcaps.physics.coupling.AcousticLoad`,
  ``pb.load``, with the flow of the membrane held in place, ``pb.held``), coupled to the
  step by the strategy of ``time.coupling`` (:mod:`pcaps.couplings`, ``pb.couple``).  It
  adds the acoustic moment ``M^a``, the power of the acoustic stress, the viscous
  dissipation and the power balance to the rows, solves the field at t = 0 (wall
  pressure, ``M^a``, figures 6a/7a) and, at the end, the traction jump on the final
  shape with its balance (figure 17, ``traction_jump.csv``) and the streamlines; the
  run's group is then ``capsule`` (the membrane's ``shear`` group and these).
"""

from __future__ import annotations

import time

import numpy as np

from pcaps import io, plot
from pcaps.components.base import Component
from pcaps.couplings import coupling_for
from pcaps.monitors import energy_balance
from pcaps.physics.coupling import AcousticLoad
from pcaps.physics.stokes import StokesProblem
from pcaps.physics.streaming import fixed_capsule_stokes, nodal_flow, solve_streaming
from pcaps.run_outputs import p1_plots, streaming_outputs


class Streaming(Component):
    """The acoustic stress (2.11): the fixed-capsule streaming, or the load on a membrane."""

    name = "streaming"
    needs = ("acoustic field",)
    provides = ("acoustic stress",)
    stage = 30

    def check(self, scene) -> list[str]:
        """Refuse a scene without a capsule: the fixed-capsule streaming needs a capsule."""
        if scene["capsule.kind"] == "none":
            return ["scene.physics has 'streaming': the fixed-capsule streaming needs a "
                    "capsule (capsule.kind = \"elastic\" or \"rigid\")"]
        return []

    def configure(self, pb) -> None:
        """With a membrane: the coupling strategy of ``time.coupling``, chosen once."""
        if pb.has("membrane"):
            pb.couple = coupling_for(True, pb.coupling)

    def attach(self, pb) -> None:
        """Build the fixed-capsule flow, or the held flow and the acoustic load (collective)."""
        scene, pre = pb.scene, pb.prefix
        if not pb.has("membrane"):
            pb.stokes = fixed_capsule_stokes(pb.acoustics, scene["capsule.center_m"],
                                             solver=scene["solver.stokes"],
                                             prefix=pre + "stokes_")
            return
        fl = pb.fluids
        pb.held = StokesProblem(pb.mesh, pb.length, fl.outer.viscosity, fl.inner.viscosity,
                                interface="fixed", stress_scale_Pa=pb.scales.stress_Pa,
                                solver="lu", reuse_factorization=True,
                                prefix=pre + "stokes_held_",
                                center_m=scene["capsule.center_m"],
                                moving_cells=pb.moving_cells)
        pb.load = AcousticLoad(pb.acoustics, pb.stokes, pb.held, pb.timings)

    def detach(self, pb) -> None:
        """Free the flows this component built (collective)."""
        names = ("load", "held") if pb.has("membrane") else ("stokes",)
        for name in names:
            pb.__dict__.pop(name).destroy()

    def factorizations(self, pb) -> list:
        """Return the held flow's (or the fixed-capsule flow's) factorizations (not collective)."""
        return (pb.held if pb.has("membrane") else pb.stokes).factorizations()

    # -- the load on a membrane ---------------------------------------------------
    def observables(self, pb, out: dict) -> None:
        """``moment_acoustic``, ``power_acoustic``, ``dissipation`` of the last step."""
        if pb.time_dependent:
            fm, nan = pb.flow_measures, float("nan")
            for key in ("moment_acoustic", "power_acoustic", "dissipation"):
                out[key] = fm.get(key, nan)

    def row(self, pb, ob, info, row: dict, previous) -> None:
        """``M^a``, the powers, the power balance ``energy_balance_rel``, the field's residual."""
        watts = pb.scales.energy_J_m / pb.scales.time_s         # W per unit length
        row.update({"moment_acoustic_N": ob["moment_acoustic"],
                    "power_acoustic_W_m": ob["power_acoustic"] * watts,
                    "dissipation_W_m": ob["dissipation"] * watts})
        row["energy_balance_rel"] = (energy_balance([*previous[-2:], row])
                                     if len(previous) >= 2 else float("nan"))
        row["residual_acoustics"] = info.get("residuals", {}).get("acoustics", 0.0)

    def start(self, pb, ctx) -> dict:
        """Solve the field at t = 0: wall ``p1``, ``M^a``, figures 6a/7a (collective)."""
        scene, ac = pb.scene, pb.acoustics
        pb.load.update()
        pb.flow_measures = {"moment_acoustic": pb.load.moment()}
        _, p1 = ac.point_values([[0.0, scene.derived["Ly_m"] / 2]])
        if scene["output.plots"]:
            nodes, fields = ac.nodal_fields()
            p1_plots(scene, ctx.outdir, ctx.comm, ac.degree, nodes, fields["p1_rms"],
                     list(scene["capsule.center_m"]))
        out = {"p1_wall_mid_left_Pa": float(abs(p1[0])),
               "p1_max_start_Pa": ac.pressure_max(exclude_wall_strip=True),
               "frequency_Hz": ac.omega / (2 * np.pi),
               "frequency_mode": scene.requested("drive.frequency_Hz") or "resonance",
               "moment_acoustic_start_N": pb.flow_measures["moment_acoustic"]}
        if pb.frequency_search is not None:
            out["frequency_search"] = pb.frequency_search
        return out

    def finish(self, pb, ctx, summary: dict) -> None:
        """Make the ``capsule`` group: steady state, start, final load and the run (collective)."""
        scene, run = pb.scene, ctx.run
        shear = summary.pop("shear")
        steady_at = run.steady_at
        capsule = {
            "steady": bool(np.isfinite(steady_at)),
            "t_steady_s": steady_at if np.isfinite(steady_at) else None,
            "steady_criterion": {"tolerance": scene["time.steady_tolerance"],
                                 "window_s": scene["time.steady_window_s"]},
            # the start's values (a resumed run's are the checkpoint's): not its steady
            # time, which this run has followed since
            **{k: v for k, v in run.start.items() if k != "t_steady_s"},
            **final_load(pb, ctx, run.rows[-1]),
            **shear}
        capsule.pop("t_steady_s_start", None)
        summary["capsule"] = capsule

    # -- the fixed-capsule streaming ------------------------------------------------
    def solve_once(self, pb, ctx) -> dict:
        """Acoustic stress and the fixed-capsule streaming; fields, plots, groups."""
        t0 = time.perf_counter()
        res = solve_streaming(pb.acoustics, pb.stokes)
        ctx.phases["streaming_s"] = time.perf_counter() - t0
        groups = streaming_outputs(pb.scene, ctx.outdir, pb, res)
        groups["solver"] = {**{f"streaming_{k}": v for k, v in pb.stokes.timings.items()},
                            "streaming_preset": pb.scene["solver.stokes"]}
        res.fixed.destroy()
        if res.rotation is not None:
            res.rotation.destroy()
        return groups


def final_load(pb, ctx, final: dict) -> dict:
    """``Delta f^a`` on the final shape (figure 17), its balance, streamlines (collective).

    ``Delta f^a`` and the membrane's balance with it are those of the final shape with the
    field solved on it (:meth:`CapsuleProblem.load_balance`): ``balance_rel`` -> 0 and
    the membrane speed -> 0 at a steady state.
    """
    scene, comm = pb.scene, ctx.comm
    if pb.last_flow is None:
        # the last step remeshed, and its flow went with the old mesh: the flow of the
        # final shape on the new one (for the streamlines and flow_speed_max_m_s)
        pb.solve_flow()
    tr = pb.load_balance()
    # the paper's convention: alpha from the long axis, tangent pointing clockwise
    alpha = np.mod(tr["angle_rad"] - final["theta_rad"], 2 * np.pi)
    order = np.argsort(alpha)
    curve = {"alpha_rad": alpha[order], "normal_Pa": tr["normal_Pa"][order],
             "tangential_clockwise_Pa": -tr["tangential_Pa"][order],
             "balance_normal_Pa": tr["balance_normal_Pa"][order],
             "balance_tangential_clockwise_Pa": -tr["balance_tangential_Pa"][order]}
    if scene["output.plots"]:
        _final_plots(pb, ctx, final, curve)
    if comm.rank == 0:
        io.write_timeseries(ctx.outdir, None, [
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
            "membrane_tangents": pb.step.tangents,
            "timings": timings}


def _final_plots(pb, ctx, final: dict, curve: dict) -> None:
    """Plot the final streamlines with the shape, and ``Delta f^a`` on it (collective)."""
    from pcaps.components.membrane import membrane_outline

    scene, comm, st = pb.scene, ctx.comm, pb.stokes
    nodes = st.integrator.node_coordinates("v") * pb.length
    v2, _ = nodal_flow(st, st.layout.global_to_local(pb.last_flow))
    centre = [final["centroid_x_m"], final["centroid_y_m"]]
    phi = plot.phase_text(scene["drive.phase_rad"])
    when = f"t = {final['t_s'] * 1e3:.3g} ms, $\\phi$ = {phi}"
    plot.plot_streamlines(ctx.outdir / "plots" / "streaming_speed.png", comm, nodes, v2,
                          centre, 3.0 * scene["capsule.radius_m"], membrane_outline(pb),
                          f"Mean flow and shape, {when}")
    if comm.rank == 0:
        plot.plot_traction_jump(
            ctx.outdir / "plots" / "traction_jump.png",
            {"angle_rad": curve["alpha_rad"], "normal_Pa": curve["normal_Pa"],
             "tangential_Pa": curve["tangential_clockwise_Pa"],
             "tangential_label": r"tangential, $\Delta f^a_t$ (clockwise positive)",
             "angle_label": r"position angle from the long axis, $\alpha / \pi$"},
            f"Acoustic stress jump on the shape, {when}")
    comm.Barrier()
