"""Capsule in shear against the boundary-integral reference; confinement study.

``pcaps verify shear`` runs :class:`~pcaps.problem.ShearProblem` (Lagrangian membrane,
BDF2, remeshing; Hooke's law, equal viscosities, no bending) for Ca = 0.0125, 0.025,
0.05, 0.1 in square boxes of side W = 8, 16, 32 a0 to ``k t = 8`` and compares the
final D and theta with the steady state of the spectral boundary-integral solver
:func:`pcaps.reference.bim.simulate_shear` (unbounded shear, a second, independent
method).  The box walls carry the imposed shear velocity, so W is a confinement
parameter: the difference must shrink as W grows.  Cases:

* ``shear_D_W{W}_Ca{Ca}`` / ``shear_theta_W{W}_Ca{Ca}``: comparison with the reference
  (tolerances: D 12 % at W = 8, 4 % at 16, 1 % at 32; theta 0.02 rad);
* ``shear_omega_tt_W{W}_Ca{Ca}``: the tank-treading rate (marker average of the angular
  velocity, as in the reference; tolerances 10 / 3 / 1 %);
* ``shear_confinement_Ca{Ca}``: the D difference decreases monotonically with W, and its
  fitted power of W (measured: -2.1, a 1/W^2 confinement law);
* ``shear_D_unconfined_Ca{Ca}``: the Richardson extrapolation ``W -> inf`` of D from the
  two largest boxes under that 1/W^2 law, against the reference (tolerance 0.5 %).

* ``shear_ale_*_W16_Ca0.05``: the ALE membrane (``interface_motion = "ale"``, nodes
  at equal arc length, :mod:`pcaps.physics.curve_ale`) against the Lagrangian run of
  the same box: D to 1e-3 relative, theta to 1e-3 rad, omega_tt to 2e-3, and fewer
  remeshings (the ALE nodes stand still in steady tank-treading).

* ``shear_ellipse_*``: a stress-free elliptical rest shape (alpha0 = 0.8, major axis
  at pi/4, Ca = 0.1, ALE nodes) at W = 16, 32 against the boundary-integral run of the
  same material (:func:`pcaps.reference.bim.ellipse`), same tolerances.  Measured:
  D 0.48483 / 0.47633 against 0.47346 (2.4 %, 0.61 %), theta within 1.3e-3 rad,
  omega_tt within 2.1 % / 0.5 %; extrapolated D 0.47350 (1e-4).  Without bending a
  line membrane only remembers lengths, so this rest shape behaves as a circle of the
  ellipse's perimeter (a deflated capsule): it tank-treads to a steady shape and does
  not swing.

Every row records its wall time and cost per step (the 2-core dev VM numbers are in the
closing note of issue 5).  ``quick`` runs Ca = 0.05 at W = 8, 16 only.
"""

from __future__ import annotations

import time

import numpy as np

from pcaps.problem import ShearProblem, ShearSetup
from pcaps.reference.bim import simulate_shear
from pcaps.solvers import integrate
from pcaps.verify import comparison_case

CAPILLARY = (0.0125, 0.025, 0.05, 0.1)
BOXES = (8.0, 16.0, 32.0)
D_TOL = {8.0: 0.12, 16.0: 0.04, 32.0: 0.01}
OMEGA_TOL = {8.0: 0.10, 16.0: 0.03, 32.0: 0.01}
ALE_CAPILLARY, ALE_BOX = 0.05, 16.0       #: the case rerun with ALE membrane nodes


def shear_row(ca: float, box: float, dt: float = 0.05, t_end: float = 8.0,
              interface_cells: int = 48, interface_motion: str = "lagrangian",
              aspect_ratio: float = 1.0, orientation: float = 0.0) -> dict:
    """Run one capsule in shear (serial) and return its final state and cost."""
    t0 = time.perf_counter()
    pb = ShearProblem(ShearSetup(capillary=ca, box=box, bulk_size=box / 8,
                                 interface_cells=interface_cells,
                                 interface_motion=interface_motion,
                                 aspect_ratio=aspect_ratio, orientation=orientation))
    recs = integrate(pb, dt, t_end, every=max(1, int(round(0.5 / dt))))
    wall = time.perf_counter() - t0
    last = recs[-1]
    return {"Ca": ca, "W_over_a0": box, "dt_kt": dt, "t_end_kt": t_end,
            "interface_cells": interface_cells, "interface_motion": interface_motion,
            "aspect_ratio": aspect_ratio,
            "D": last["D"], "theta_rad": last["theta"],
            "omega_tt": last["omega_tt"], "area_drift": last["area"] / recs[0]["area"] - 1,
            "max_abs_J_minus_1": last["max_abs_J_minus_1"], "remeshes": pb.remeshes,
            "wall_s": wall, "step_s": wall / max(pb.steps, 1),
            "cells": int(pb.mesh.global_num_cells())}


def run(comm=None, quick: bool = False) -> list[dict]:
    """All cases (serial; ``comm`` is ignored: the shear problem runs on one rank)."""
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
