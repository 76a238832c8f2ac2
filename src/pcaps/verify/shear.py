"""Capsule in shear against the boundary-integral reference; confinement study.

``pcaps verify shear`` runs the scene of a capsule in simple shear -- the
:class:`~pcaps.problem.CapsuleProblem` of ``scene.physics = [membrane, mesh_motion]``
integrated by :class:`~pcaps.timestepper.Stepper` through :func:`pcaps.runner.run`,
exactly what ``pcaps run`` runs (Lagrangian membrane, BDF2, remeshing; Hooke's law,
equal viscosities, no bending) -- for Ca = 0.0125, 0.025, 0.05, 0.1 in square boxes of
side W = 8, 16, 32 a0 to ``k t = 8``, and compares the final D and theta with the steady
state of the spectral boundary-integral solver
:func:`pcaps.reference.bim.simulate_shear` (unbounded shear, a second, independent
method).  The box walls carry the imposed shear velocity, so W is a confinement
parameter: the difference must shrink as W grows.  Cases:

* ``shear_D_W{W}_Ca{Ca}`` / ``shear_theta_W{W}_Ca{Ca}``: comparison with the reference
  (tolerances: D 12 % at W = 8, 4 % at 16, 1 % at 32; theta 0.02 rad);
* ``shear_omega_tt_W{W}_Ca{Ca}``: the tank-treading rate (marker average of the angular
  velocity, as in the reference; tolerances 10 / 3 / 1 %);
* ``shear_confinement_Ca{Ca}``: the D difference decreases monotonically with W, and its
  fitted power of W (a 1/W^2 confinement law);
* ``shear_D_unconfined_Ca{Ca}``: the Richardson extrapolation ``W -> inf`` of D from the
  two largest boxes under that 1/W^2 law, against the reference (tolerance 0.5 %).
* ``shear_ale_*_W16_Ca0.05``: the ALE membrane (``mesh_motion.interface_nodes = "ale"``,
  nodes at equal arc length, :mod:`pcaps.physics.curve_ale`) against the Lagrangian run
  of the same box: D to 1e-3 relative, theta to 1e-3 rad, omega_tt to 2e-3, and fewer
  remeshings (the ALE nodes stand still in steady tank-treading).
* ``shear_ellipse_*``: a stress-free elliptical rest shape (alpha0 = 0.8, major axis
  at pi/4, Ca = 0.1, ALE nodes) at W = 16, 32 against the boundary-integral run of the
  same material (:func:`pcaps.reference.bim.ellipse`), same tolerances.  Without bending
  a line membrane only remembers lengths, so this rest shape behaves as a circle of the
  ellipse's perimeter (a deflated capsule): it tank-treads to a steady shape.

:func:`shear_scene` builds the scene of a case from the scaled parameters of the
study (lengths in ``a0``, times in ``1/k``, Ca); :func:`shear_records` integrates a
problem with the production stepper and returns the observables in those units (the
tests use both).  ``quick`` runs Ca = 0.05 at W = 8, 16 only.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from petsc4py import PETSc

from pcaps.reference.bim import simulate_shear
from pcaps.scene import scene_from_dict
from pcaps.verify import comparison_case

CAPILLARY = (0.0125, 0.025, 0.05, 0.1)
BOXES = (8.0, 16.0, 32.0)
D_TOL = {8.0: 0.12, 16.0: 0.04, 32.0: 0.01}
OMEGA_TOL = {8.0: 0.10, 16.0: 0.03, 32.0: 0.01}
ALE_CAPILLARY, ALE_BOX = 0.05, 16.0       #: the case rerun with ALE membrane nodes
#: Table 1 values that set the SI units of the scaled study (a0, mu, Es)
A0, MU, ES = 3.1e-6, 0.89e-3, 6e-6


def time_unit(capillary: float) -> float:
    """Return the study's time unit (s): ``1 / k = mu a0 / (Ca Es)`` for ``Ca = mu k a0 / Es``."""
    return MU * A0 / (capillary * ES)


def shear_scene(capillary: float = 0.05, box: float = 8.0, *, shear: bool = True,
                interface_cells: int = 48, layer: float = 0.3, bulk_size: float = 1.0,
                growth: float = 1.4, aspect_ratio: float = 1.0, orientation: float = 0.0,
                law: str = "hooke", viscosity_ratio: float = 1.0, bending: float = 0.0,
                interface_nodes: str = "lagrangian", remesh: bool = True, dt: float = 0.05,
                t_end: float = 8.0, scheme: str = "bdf2", prestretch: float = 1.0,
                adaptive: bool = False, tolerance: float = 1e-4, plots: bool = False,
                conserve_area: bool = False, name: str = "shear-verify"):
    """Return the scene of a capsule in shear from the study's scaled parameters.

    Lengths (``box``, ``layer``, ``bulk_size``) in ``a0``; ``dt``, ``t_end`` in ``1/k``;
    ``bending`` is ``Eb / (mu k a0^3)``.  The membrane has ``interface_cells`` elements;
    the bulk mesh is isotropic with one wall layer as thick as a bulk cell (no wall
    grading) and no wall strip.  ``shear=False``: the fluid at rest (``k = 0``; times
    then in ``Ca mu a0 / Es``).
    """
    k = capillary * ES / (MU * A0) if shear else 0.0
    unit = time_unit(capillary)
    h = 2 * np.pi / interface_cells
    data = {
        "scene": {"name": name, "physics": ["membrane", "mesh_motion"]},
        "domain": {"size_m": box * A0, "wall_layer_m": 0.0},
        "capsule": {"radius_m": A0, "aspect_ratio": aspect_ratio,
                    "orientation_rad": orientation},
        "fluid": {"outer": {"viscosity_Pa_s": MU},
                  "inner": {"viscosity_Pa_s": MU * viscosity_ratio}},
        "membrane": {"law": law, "shear_modulus_N_m": ES,
                     "bending_modulus_J": bending * capillary * ES * A0**2,
                     "prestretch": prestretch},
        "drive": {"amplitude_m": 0.0},
        "flow": {"shear_rate_1_s": k},
        "time": {"end_s": t_end * unit, "dt_s": dt * unit, "scheme": scheme,
                 "adaptive": adaptive, "tolerance": tolerance,
                 "conserve_area": conserve_area},
        "mesh": {"order": 3, "interface_size_m": h * A0, "interface_layer_m": layer * A0,
                 "interface_layer_cells": max(1, int(round(layer / h))),
                 "wall_layer_thickness_m": bulk_size * A0, "wall_layer_cells": 1,
                 "wall_grading": "isotropic", "growth": growth, "bulk_size_m": bulk_size * A0},
        "mesh_motion": {"interface_nodes": interface_nodes, "remesh": remesh},
        "output": {"fields": False, "plots": plots},
    }
    return scene_from_dict(data, name=name)


def shear_records(problem, dt: float, t_end: float, every: int = 1,
                  capillary: float | None = None, **options) -> list[dict]:
    """Integrate ``problem`` with :class:`~pcaps.timestepper.Stepper`; observables per step.

    ``dt``, ``t_end`` in the study's time unit (:func:`time_unit`: ``1/k``, or for a
    capsule at rest ``capillary mu a0 / Es`` with the given ``capillary``); ``options``
    go to the stepper (``scheme``, ``adaptive``, ``tolerance``, ``dt_max``).  Every
    ``every``-th accepted step (and the last) is recorded with the observables in the
    study's units (``t``, ``omega_tt`` in ``1/k``, ``energy_*`` in ``mu k a0^2``) and the
    step information.  Collective.
    """
    from pcaps.timestepper import Stepper

    sc = problem.scales
    ca = (sc.viscosity_Pa_s * problem.shear_rate * sc.length_m / sc.modulus_N_m
          if capillary is None else float(capillary))
    if not ca > 0:
        raise ValueError("shear_records: a capsule at rest needs the capillary number")

    def convert(ob: dict, info: dict) -> dict:
        out = dict(ob, **info)
        out["t"] = ob["t"] * ca                  # t_slow -> 1/k: k t_slow = Ca
        out["omega_tt"] = ob["omega_tt"] / ca
        out["energy_elastic"] = ob["energy_elastic"] / ca
        out["energy_bending"] = ob["energy_bending"] / ca
        return out

    records = [convert(problem.observables(), {"step_s": 0.0})]
    count = [0]

    def callback(pb, info):
        count[0] += 1
        if count[0] % every == 0 or pb.time >= (t_end / ca) * (1 - 1e-12):
            records.append(convert(pb.observables(), info))

    stepper = Stepper(problem, dt / ca, callback=callback, **options)
    stepper.solve(t_end / ca)
    stepper.destroy()
    return records


def shear_row(ca: float, box: float, dt: float = 0.05, t_end: float = 8.0,
              interface_cells: int = 48, interface_motion: str = "lagrangian",
              aspect_ratio: float = 1.0, orientation: float = 0.0) -> dict:
    """Run one capsule in shear with :func:`pcaps.runner.run` (serial); final state, cost."""
    from pcaps.runner import run

    t0 = time.perf_counter()
    scene = shear_scene(ca, box, bulk_size=box / 8, interface_cells=interface_cells,
                        interface_nodes=interface_motion, aspect_ratio=aspect_ratio,
                        orientation=orientation, dt=dt, t_end=t_end)
    with tempfile.TemporaryDirectory(prefix="pcaps-verify-shear-") as folder:
        summary = run(scene, Path(folder), PETSc.COMM_SELF)
    wall = time.perf_counter() - t0
    ob, sh = summary["observables"], summary["shear"]
    k = ca * ES / (MU * A0)
    return {"Ca": ca, "W_over_a0": box, "dt_kt": dt, "t_end_kt": t_end,
            "interface_cells": interface_cells, "interface_motion": interface_motion,
            "aspect_ratio": aspect_ratio, "D": ob["D"], "theta_rad": ob["theta_rad"],
            "omega_tt": ob["omega_tt_rad_s"] / k, "area_drift": sh["area_drift"],
            "max_abs_J_minus_1": ob["max_abs_J_minus_1"], "remeshes": sh["remeshes"],
            "wall_s": wall, "step_s": wall / max(summary["steps"], 1),
            "steps": summary["steps"], "newton_iterations_mean": sh["newton_iterations_mean"],
            "cells": sh["cells"]}


def run(comm=None, quick: bool = False) -> list[dict]:
    """All cases (serial; ``comm`` is ignored: each case runs on ``COMM_SELF``)."""
    cas = (0.05,) if quick else CAPILLARY
    boxes = BOXES[:2] if quick else BOXES
    cases = []
    for ca in cas:
        ref = simulate_shear(ca, N=64)
        diffs, values = [], []
        rows = {}
        for box in boxes:
            rows[box] = row = shear_row(ca, box)
            row.update(reference_D=ref.steady_D, reference_theta_rad=ref.steady_theta,
                       reference_omega_tt=ref.steady_omega_tt)
            diffs.append(row["D"] - ref.steady_D)
            values.append(row["D"])
            cases += _reference_cases("shear", f"W{box:g}_Ca{ca:g}", row, ref)
        shrink = bool(np.all(np.diff(np.abs(diffs)) < 0))
        power = float(np.polyfit(np.log(boxes), np.log(np.abs(diffs)), 1)[0])
        cases.append({"name": f"shear_confinement_Ca{ca:g}", "W_over_a0": list(boxes),
                      "D_minus_reference": diffs, "power_of_W": power, "passed": shrink})
        cases.append(_unconfined_case(f"shear_D_unconfined_Ca{ca:g}", boxes, values, ref))
        if ca == ALE_CAPILLARY:
            cases += ale_cases(ca, rows[ALE_BOX])
    if not quick:
        cases += ellipse_cases()
    return cases


def ellipse_cases(ca: float = 0.1, aspect_ratio: float = 0.8,
                  orientation: float = np.pi / 4, boxes=BOXES[1:]) -> list[dict]:
    """Compare a stress-free elliptical rest shape with the boundary-integral reference.

    ALE membrane nodes (no remeshing); the same tolerances and W -> inf extrapolation
    as the circular capsule.
    """
    ref = simulate_shear(ca, N=64, aspect_ratio=aspect_ratio, orientation=orientation)
    cases, values = [], []
    for box in boxes:
        row = shear_row(ca, box, interface_motion="ale", aspect_ratio=aspect_ratio,
                        orientation=orientation)
        values.append(row["D"])
        cases += _reference_cases("shear_ellipse",
                                  f"W{box:g}_Ca{ca:g}_alpha{aspect_ratio:g}", row, ref)
    cases.append(_unconfined_case(f"shear_ellipse_D_unconfined_Ca{ca:g}", boxes, values,
                                  ref))
    return cases


def _reference_cases(prefix: str, tag: str, row: dict, ref) -> list[dict]:
    """D, theta and omega_tt of a run against the reference, tolerances by box size."""
    box = row["W_over_a0"]
    return [comparison_case(f"{prefix}_D_{tag}", row["D"], ref.steady_D, D_TOL[box],
                            row=row),
            comparison_case(f"{prefix}_theta_{tag}", row["theta_rad"], ref.steady_theta,
                            0.02, absolute=True),
            comparison_case(f"{prefix}_omega_tt_{tag}", row["omega_tt"],
                            ref.steady_omega_tt, OMEGA_TOL[box])]


def _unconfined_case(name: str, boxes, values, ref) -> dict:
    """Richardson extrapolation W -> inf of D under the 1/W^2 law, two largest boxes."""
    (w1, w2), (d1, d2) = boxes[-2:], values[-2:]
    d_inf = (d2 * w2**2 - d1 * w1**2) / (w2**2 - w1**2)
    return comparison_case(name, d_inf, ref.steady_D, 0.005, boxes=[w1, w2])


def ale_cases(ca: float, lagrangian: dict) -> list[dict]:
    """Compare the ALE membrane (equal arc-length nodes) with the Lagrangian one."""
    row = shear_row(ca, lagrangian["W_over_a0"], interface_motion="ale")
    tag = f"W{lagrangian['W_over_a0']:g}_Ca{ca:g}"
    return [comparison_case(f"shear_ale_D_{tag}", row["D"], lagrangian["D"], 1e-3, row=row),
            comparison_case(f"shear_ale_theta_{tag}", row["theta_rad"],
                            lagrangian["theta_rad"], 1e-3, absolute=True),
            comparison_case(f"shear_ale_omega_tt_{tag}", row["omega_tt"],
                            lagrangian["omega_tt"], 2e-3),
            {"name": f"shear_ale_no_remeshing_{tag}", "remeshes": row["remeshes"],
             "lagrangian_remeshes": lagrangian["remeshes"],
             "passed": row["remeshes"] < lagrangian["remeshes"]}]
