"""The elastic membrane (3.6) in its Stokes flow: the state of a time-dependent problem.

Owns the stepper's state -- the membrane node positions (``pb.state``,
:class:`~pcaps.physics.membrane_state.MembraneState`), their mechanics (``pb.membrane``,
:class:`~pcaps.physics.membrane.MembraneModel`), the free-interface Stokes flow the
membrane load drives (``pb.stokes``, with the imposed shear on the walls), the ALE
transport of the node fields (``pb.transport``) and the step operator (``pb.step``,
:class:`~pcaps.membrane_step.MembraneStep`).  It gives a run the shape observables and
their columns (D, theta, omega_tt, area, perimeter, centroid, markers, energies), the
flow ``v2``, ``p2`` of the field series, the checkpoint of the membrane, the
``observables`` and ``shear`` groups and ``plots/shape.png``.
"""

from __future__ import annotations

import numpy as np

from pcaps import observables, plot
from pcaps.components.base import Component
from pcaps.membrane_step import TANGENT_BAND, MembraneStep
from pcaps.monitors import StateCriterion, state_group
from pcaps.physics import membrane as mb
from pcaps.physics import membrane_fields
from pcaps.physics.curve_ale import CurveTransport
from pcaps.physics.membrane_state import MembraneState
from pcaps.physics.stokes import StokesProblem
from pcaps.physics.streaming import nodal_flow

#: D above which the orientation theta is followed continuously in time
ORIENTED = 1e-3

#: material labels (reference angle Theta) of the two markers of figure 12c-e
MARKER_LABELS = (0.0, 0.5 * np.pi)

#: the ``observables`` group: the final values of these time-series columns
OBSERVABLE_COLUMNS = ("t_s", "D", "theta_rad", "omega_tt_rad_s", "area_m2", "perimeter_m",
                      "centroid_x_m", "centroid_y_m", "marker1_x_m", "marker1_y_m",
                      "marker2_x_m", "marker2_y_m", "moment_acoustic_N", "energy_elastic_J",
                      "energy_bending_J", "power_acoustic_W_m", "dissipation_W_m",
                      "p1_max_Pa", "max_abs_J_minus_1")


class Membrane(Component):
    """The capsule's membrane, moved by its Stokes flow (eqs. 3.5-3.6)."""

    name = "membrane"
    needs = ("mesh motion",)
    provides = ("membrane",)
    # an acoustic field that did not load the membrane would be solved for nothing
    needs_with = {"acoustic field": "acoustic stress"}
    stage = 20
    owns_state = True

    def configure(self, pb) -> None:
        """Make the membrane law, the step operator and the area bookkeeping."""
        scene = pb.scene
        pb.membrane = mb.MembraneModel(scene["membrane.law"], 1.0,
                                       scene["membrane.bending_modulus_J"]
                                       / pb.scales.bending_J)
        #: the step operator and the stepper's callbacks
        pb.step = MembraneStep(pb)
        pb.conserve_area = bool(scene["time.conserve_area"])
        pb._theta = None

    def attach(self, pb) -> None:
        """Build the node state, the free-interface flow, the membrane load's curve (collective)."""
        scene, fl = pb.scene, pb.fluids
        if "state" not in pb.__dict__:
            pb.state = MembraneState(pb.mesh, pb.attach_positions)
        else:
            pb.state.attach(pb.mesh, pb.attach_positions)
        pb.stokes = StokesProblem(pb.mesh, pb.length, fl.outer.viscosity, fl.inner.viscosity,
                                  interface="free", stress_scale_Pa=pb.scales.stress_Pa,
                                  membrane_nodes=pb.state.own_nodes,
                                  membrane_pairs=tangent_pairs(pb.state),
                                  solver=scene["solver.stokes"], prefix=pb.prefix + "stokes_",
                                  center_m=scene["capsule.center_m"],
                                  moving_cells=pb.moving_cells)
        pb.membrane.attach(pb.mesh, pb.stokes.curve, pb.prefix + "membrane_")
        if pb.ale:
            pb.transport = CurveTransport(pb.state.edge_nodes)

    def begin(self, pb, fresh: bool) -> None:
        """Record the mesh's membrane positions, the start area and (new) the rest shape."""
        pb._mesh_positions = pb.state.positions()
        pb.area_start = pb.state.enclosed_area(pb.state.positions())[0]
        if fresh:
            pb.membrane.rest_shape(pb.state, pb.curve, pb.scene["membrane.prestretch"])

    def detach(self, pb) -> None:
        """Free the flow and the membrane load's operators (collective)."""
        if pb.last_flow is not None:
            pb.last_flow.destroy()
            pb.last_flow = None
        pb.__dict__.pop("stokes").destroy()
        pb.membrane.detach()

    def factorizations(self, pb) -> list:
        """Return the flow's factorizations (not collective)."""
        return pb.stokes.factorizations()

    # -- observables and columns --------------------------------------------------
    def observables(self, pb, out: dict) -> None:
        """D, theta, area, centroid, perimeter, energies, max ``|J_c - 1|``, omega_tt."""
        state, model = pb.state, pb.membrane
        out.update(observables.shape(pb.mesh, pb._geometry))
        jc = model.stretch(state)
        out["perimeter"] = observables.perimeter(pb._geometry_curve)
        out["energy_elastic"] = observables.elastic_energy(pb._geometry_curve, jc, model.es,
                                                           model.law)
        out["energy_bending"] = model.bending_energy(state)
        out["max_abs_J_minus_1"] = state.allmax(np.abs(jc - 1))
        out["omega_tt"] = observables.tank_treading_rate(
            state, state.nodal.get("velocity"), out["centroid"],
            pb.transport if pb.ale else None)
        out["theta"] = unwrapped_theta(pb, out["theta"], out["D"])
        out["markers"] = observables.material_points(state, state.positions(), MARKER_LABELS)

    def row(self, pb, ob, info, row: dict, previous) -> None:
        """Add the shape, its energies and the flow's residual (SI units, per unit length)."""
        sc = pb.scales
        a0, ts_, ej = sc.length_m, sc.time_s, sc.energy_J_m
        (m1x, m1y), (m2x, m2y) = ob["markers"] * a0
        row.update({"D": ob["D"], "theta_rad": ob["theta"],
                    "omega_tt_rad_s": ob["omega_tt"] / ts_, "area_m2": ob["area"] * a0**2,
                    "perimeter_m": ob["perimeter"] * a0,
                    "centroid_x_m": ob["centroid"][0] * a0,
                    "centroid_y_m": ob["centroid"][1] * a0,
                    "marker1_x_m": m1x, "marker1_y_m": m1y,
                    "marker2_x_m": m2x, "marker2_y_m": m2y,
                    "energy_elastic_J": ob["energy_elastic"] * ej,
                    "energy_bending_J": ob["energy_bending"] * ej,
                    "max_abs_J_minus_1": ob["max_abs_J_minus_1"],
                    "residual_membrane": info.get("residual_norm", 0.0),
                    "residual_stokes": info.get("residuals", {}).get("stokes", 0.0),
                    "area_correction": info.get("area_correction", 0.0)})

    def field_space(self, pb) -> tuple[int, np.ndarray]:
        """Return the flow's velocity space."""
        return pb.stokes.degree, pb.stokes.integrator.node_coordinates("v") * pb.length

    def fields(self, pb) -> dict:
        """Return the flow ``v2``, ``p2`` of the last step (zero before the first)."""
        st = pb.stokes
        if pb.last_flow is None:            # before the first step: no flow solved yet
            nodes = st.integrator.node_coordinates("v")
            return {"v2": np.zeros(nodes.shape), "p2": np.zeros(nodes.shape[:2])}
        v2, p2 = nodal_flow(st, st.layout.global_to_local(pb.last_flow))
        return {"v2": v2, "p2": p2}

    def curve(self, pb) -> tuple[str, np.ndarray, np.ndarray, dict, dict]:
        """Return the membrane grid ``membrane.h5``: its nodes and fields (SI; collective).

        :mod:`pcaps.physics.membrane_fields`: the material angle ``Theta`` (the markers
        of ``timeseries.csv`` are ``Theta`` = 0 and pi/2), stretch, tension, curvature,
        bending moment, the normal and tangential load of the tension on the fluid, and
        the node velocity of the last step.
        """
        state, model, sc = pb.state, pb.membrane, pb.scales
        x = state.positions()
        scaled = membrane_fields.nodal_fields(x, state.edge_nodes, state.nodal["labels"],
                                              model.a_ref, model.law, model.es, model.eb,
                                              state.nodal.get("h0"))
        si = {"tension_N_m": sc.modulus_N_m, "curvature_1_m": 1.0 / sc.length_m,
              "moment_N": sc.modulus_N_m * sc.length_m, "tension_load_normal_Pa": sc.stress_Pa,
              "tension_load_tangential_Pa": sc.stress_Pa, "stretch": 1.0}
        values = {name: v * si[name] for name, v in scaled.items()}
        values["material_angle_rad"] = np.angle(np.exp(1j * state.nodal["labels"]))
        velocity = state.nodal.get("velocity")
        values["velocity_m_s"] = (np.zeros_like(x) if velocity is None
                                  else velocity * pb.stokes.velocity_scale)
        return ("membrane", x * sc.length_m, membrane_fields.segments(state.edge_nodes),
                values, membrane_fields.UNITS)

    # -- checkpoint ---------------------------------------------------------------
    def checkpoint(self, pb) -> dict:
        """Return the nodes and their fields, the reference area, theta's branch, the tangent."""
        step = pb.step
        out = dict(pb.state.state())
        out.update(elements=pb.state.elements(out["positions"]), a_ref=pb.membrane.a_ref,
                   area_start=pb.area_start, area_correction_total=pb.area_correction_total,
                   theta=pb._theta if pb._theta is not None else np.nan,
                   tangent=step.tangent if step.tangent is not None else np.zeros((0, 0)),
                   tangent_age=step.tangent_age, tangents=step.tangents,
                   evaluations_at_freeze=step.evaluations_at_freeze)
        return out

    def restore(self, pb, saved) -> None:
        """Take the checkpoint's node fields, tangent and bookkeeping back."""
        if saved.get("tangent") is not None and np.size(saved["tangent"]):
            pb.step.tangent = np.asarray(saved["tangent"], float)
            pb.step.tangent_age = int(saved["tangent_age"])
        pb.step.evaluations_at_freeze = int(saved.get("evaluations_at_freeze", 0))
        pb.step.tangents = int(saved.get("tangents", 0))
        theta = float(saved.get("theta", np.nan))
        pb._theta = theta if np.isfinite(theta) else None
        pb.state.restore_fields(saved)
        pb.membrane.a_ref = float(saved["a_ref"])
        if "area_start" in saved:
            pb.area_start = float(saved["area_start"])
            pb.area_correction_total = float(saved["area_correction_total"])

    # -- the end of a run -----------------------------------------------------------
    def finish(self, pb, ctx, summary: dict) -> None:
        """``plots/shape.png``, the ``observables`` and ``shear`` groups (rank 0 plots)."""
        rows = ctx.run.rows
        if pb.scene["output.plots"] and ctx.comm.rank == 0:
            shape_plot(ctx.outdir, rows, pb.shear_rate)
        final = rows[-1]
        summary["observables"] = {key: final[key] for key in OBSERVABLE_COLUMNS
                                  if key in final}
        steps = np.array([r["dt"] for r in ctx.records]) * ctx.run.time_unit_s
        state = StateCriterion.from_scene(pb.scene, pb.scales).state(rows)
        summary["shear"] = {**run_group(pb, ctx.stepper, rows, steps), **state_group(state)}


def tangent_pairs(state: MembraneState) -> np.ndarray:
    """Node pairs within :data:`TANGENT_BAND` along the membrane (the tangent's pattern)."""
    where = state.traversal.astype(np.int64)
    nn = state.nn
    gap = np.abs(where[:, None] - where[None, :])
    i, j = np.nonzero(np.minimum(gap, nn - gap) <= TANGENT_BAND)
    return np.stack([i, j], axis=1)


def unwrapped_theta(pb, theta: float, deformation: float) -> float:
    """``theta`` continuous in time while the shape has an orientation (not collective).

    While ``D`` < :data:`ORIENTED` (a circle: ``theta`` is ill-defined) it is taken in
    ``(theta0 - pi/2, theta0 + pi/2]``, ``theta0`` the scene's
    ``capsule.orientation_rad``; afterwards the branch nearest to the previous value
    (``pb._theta``, updated).
    """
    if pb._theta is None or deformation < ORIENTED:
        ref = pb.scene["capsule.orientation_rad"]
        theta = theta + np.pi * np.ceil((ref - np.pi / 2 - theta) / np.pi)
        if theta <= ref - np.pi / 2:
            theta += np.pi
    else:
        theta = theta + np.pi * np.round((pb._theta - theta) / np.pi)
    if deformation >= ORIENTED:
        pb._theta = float(theta)
    return float(theta)


def run_group(pb, stepper, rows: list, steps: np.ndarray) -> dict:
    """Return the ``shear`` group: the membrane problem's parameters and its time stepping."""
    scene, sc = pb.scene, pb.scales
    return {"box_over_a0": scene.derived["Lx_m"] / sc.length_m,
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
            **energy_balance_summary(rows),
            "mean_step_s": float(np.mean([r["step_s"] for r in rows[1:]])) if len(rows) > 1
            else 0.0}


def energy_balance_summary(rows: list[dict]) -> dict:
    """Largest and last ``energy_balance_rel`` of the rows (empty without one)."""
    values = np.array([r.get("energy_balance_rel", np.nan) for r in rows], float)
    values = values[np.isfinite(values)]
    if not len(values):
        return {}
    return {"energy_balance_max_rel": float(np.abs(values).max()),
            "energy_balance_end_rel": float(values[-1])}


def shape_plot(outdir, rows: list[dict], shear_rate: float) -> None:
    """``plots/shape.png``: D and theta against ``k t`` (or t without a shear; rank 0)."""
    t = np.array([r["t_s"] for r in rows])
    k = shear_rate
    plot.plot_time_series(outdir / "plots" / "shape.png", t * k if k else t * 1e3,
                          [("deformation $D$", [r["D"] for r in rows]),
                           # the orientation of a (nearly) circular shape means nothing
                           (r"orientation $\theta / \pi$",
                            [r["theta_rad"] / np.pi if r["D"] >= ORIENTED else np.nan
                             for r in rows])],
                          "$k t$" if k else "$t$ (ms)",
                          title="Shape of the capsule" + (" in shear flow" if k else ""))


def membrane_outline(pb, samples: int = 8) -> np.ndarray:
    """Return the membrane as a closed polyline (m), from its P3 elements (collective)."""
    from pcaps.fem.element import LagrangeLine

    elements = pb.state.elements()                        # (ne, 4, 2), in order
    phi = LagrangeLine(3).tabulate(np.linspace(0.0, 1.0, samples, endpoint=False))
    pts = np.einsum("sa,ead->esd", phi, elements).reshape(-1, 2)
    return np.vstack([pts, pts[:1]]) * pb.length
