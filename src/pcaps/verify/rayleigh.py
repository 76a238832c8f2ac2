r"""Rayleigh streaming between parallel plates with B' = B (issue 4), ``pcaps verify rayleigh``.

A channel ``[0, L] x [0, h]`` of a low-viscosity fluid is driven at ``f = c0 / (2 L)`` by
its end walls ``x = 0, L`` (``xi = u0 e_x``, in phase: a half-wavelength standing wave
along x); the plates ``y = 0, h`` are at rest (``xi = 0``, no-slip, no drive:
:class:`ChannelAcoustics`).  The mean flow (3.4)-(3.5) is solved on the *whole* channel,
Stokes layers included (``domain.wall_layer_m = 0``, B' = B), with ``<v2> = 0`` on all
walls (3.10).  Its core is the classical Rayleigh streaming: two counter-rotating
cells per quarter wavelength, slip ``u_s`` along the plates, back-flow in the middle.

The study: the channel and its measurements are :mod:`pcaps.verify.rayleigh_channel`
(parameters, meshes, :func:`channel_row`), the theory and its derivation
:mod:`pcaps.verify.rayleigh_theory` (layer solution, Stokes drift, flux condition, outer
solution); this module re-exports both and builds the cases.

Compared, at the sections ``x = L/4`` and ``3L/4`` (``sin(K X) = -+1``), each with the
local ``c`` of the FE first-order field on the centreline (so the Stokes-layer
attenuation and the resonance detuning of the FE wave are in the reference):

* Lagrangian, outer: ``u_L = (u_s + Im c / (2 omega)) g'_slip + Q g'_flux``; Eulerian
  outer: that minus ``Im c / (2 omega)``; composite (valid everywhere): plus the layer
  deficits of both plates (``a^, b^`` for Eulerian, also ``s_a, s_b - 1/2`` for
  Lagrangian);
* the FE Eulerian velocity ``u_L - u_SD`` (``u_SD`` from the FE ``xi`` and ``grad xi``)
  and the FE ``u_L``; errors are ``max |u_FE - u_theory| / |u_s|`` over the core
  (``5 delta`` to ``h - 5 delta``) or over the whole height (layers included);
* the classical (leading-order) profiles, for the record: exact Stokes with zero
  outer flux, and the lubrication parabola (zero flux, ``kh -> 0``), both with the
  layer deficits; their error is the ``O(delta / h)`` flux term (about ``6 delta / h``
  at the centre), shown by a ``delta / h`` study (0.01, 0.005, 0.0025);
* along x (``2h <= x <= L - 2h``): at each section the FE core Lagrangian profile
  (``10 delta`` from the plates) is fitted by ``alpha g'_slip + beta g'_flux``; the
  Eulerian slip ``alpha - u_SD(core)`` against :func:`slip_velocity` of the FE wave,
  error normalized by the largest slip, and ``beta`` against ``Q``.

Meshes: gmsh's structured anisotropic wall layers (first cell ``delta/2, delta/4,
delta/8``, growth 1.5, 1.3, 1.2; the spacing along the walls is what lets the layers of
both plates fit into ``h``, 1.2-0.7 um).  Measured (2 busy cores, serial): 4.0k, 8.9k
and 19.9k cells; Lagrangian core error 3.7 %, 0.70 %, 0.32 %; Eulerian core error 5.1 %,
0.86 %, 0.89 % (the Eulerian one carries the pointwise error of ``grad xi`` in
``u_SD``); slip along x 2.8 %, 0.44 %, 0.34 %; zero-flux classical profile 3.0 %
(lubrication 3.5 %) on the two finer meshes.
"""

from __future__ import annotations

import numpy as np

from pcaps.verify import comparison_case, convergence_case
from pcaps.verify.rayleigh_channel import (
    CORE_EDGE,
    DELTA_OVER_H,
    FIT_EDGE,
    U0,
    ChannelAcoustics,
    ChannelCase,
    ChannelRun,
    H,
    L,
    _comm,
    channel_fluid,
    channel_row,
    fields_at,
    section_errors,
    slip_along_x,
    solve_channel,
)
from pcaps.verify.rayleigh_theory import (
    LAYER_INTEGRALS,
    SectionTheory,
    derive_layer_solution,
    layer_deficits,
    layer_solution_numeric,
    lubrication_shape,
    slip_velocity,
    stokes_shapes,
)

__all__ = ["CORE_EDGE", "DELTA_OVER_H", "DELTA_STUDY", "FIT_EDGE", "H", "L", "LAYER_INTEGRALS",
           "MESHES", "TOLERANCE", "U0", "ChannelAcoustics", "ChannelCase", "ChannelRun",
           "SectionTheory", "cases_from_rows", "channel_fluid", "channel_row",
           "derive_layer_solution", "fields_at", "layer_deficits", "layer_solution_numeric",
           "lubrication_shape", "run", "section_errors", "slip_along_x", "slip_velocity",
           "solve_channel", "stokes_shapes"]

TOLERANCE = 0.02       #: the issue's 2 %

#: the three meshes of the study (first cell delta/2 .. delta/8)
MESHES = (ChannelCase(first_cell_over_delta=0.5, growth=1.5, bulk_size_m=4e-6),
          ChannelCase(first_cell_over_delta=0.25, growth=1.3, bulk_size_m=2e-6),
          ChannelCase(first_cell_over_delta=0.125, growth=1.2, bulk_size_m=1e-6))
#: delta / h of the scaling study of the classical (leading-order) theory
DELTA_STUDY = (0.01, 0.005, 0.0025)


def _strip(row: dict) -> dict:
    """Return a row without its long arrays (for the JSON cases)."""
    out = {k: v for k, v in row.items()
           if k not in ("sections", "along_x", "profile_L_m_s", "profile_y_m")}
    out["slip_m_s"] = [s["slip_m_s"] for s in row["sections"]]
    out["centre_over_slip"] = [s["centre_over_slip"] for s in row["sections"]]
    out["centre_over_slip_theory"] = [s["centre_over_slip_theory"] for s in row["sections"]]
    return out


def _mesh_convergence_case(rows: list[dict]) -> dict:
    """Compare the sampled u_L profile at x = L/4 of each mesh with the finest (last) one."""
    fine = rows[-1]
    p = [np.asarray(r["profile_L_m_s"]) for r in rows]
    y = np.asarray(fine["profile_y_m"])
    d, h = fine["case"]["delta_m"], fine["case"]["h_m"]
    core = (y >= CORE_EDGE * d) & (y <= h - CORE_EDGE * d)
    scale = abs(fine["sections"][0]["slip_m_s"])
    full = [float(np.max(np.abs(q - p[-1])) / scale) for q in p[:-1]]
    diffs = [float(np.max(np.abs(q - p[-1])[core]) / scale) for q in p[:-1]]
    case = comparison_case(
        "rayleigh_mesh_convergence", diffs[-1], 0.0, 0.5 * TOLERANCE, absolute=True,
        differences_to_finest=diffs, differences_to_finest_with_layers=full,
        first_cell_m=[r["case"]["first_cell_m"] for r in rows],
        growth=[r["case"]["growth"] for r in rows], cells=[r["cells"] for r in rows],
        note="max |u_L(mesh) - u_L(finest)| / |u_s| on the x = L/4 core profile "
             "(1 %); with the layers (2 %)")
    case["passed"] = bool(case["passed"] and full[-1] <= TOLERANCE)
    return case


def _delta_scaling_case(delta_rows: list[dict]) -> dict:
    """Fit the leading-order (zero-flux) profile's error against ``delta / h`` (rate 1)."""
    dh = [r["case"]["delta_over_h"] for r in delta_rows]
    return convergence_case(
        "rayleigh_classical_delta_scaling", dh,
        [r["core_classical_stokes"] for r in delta_rows], 1.0,
        corrected_errors=[r["core_eulerian"] for r in delta_rows],
        lubrication_errors=[r["core_classical_lubrication"] for r in delta_rows],
        note="error of the leading-order (zero-flux) profile against delta/h: "
             "O(delta/h), the Lagrangian flux condition")


def cases_from_rows(rows: list[dict], delta_rows: list[dict] | None = None) -> list[dict]:
    """Build the study's cases from mesh rows (coarse to fine) and a delta/h study."""
    fine = rows[-1]
    per = {k: [r[k] for r in rows] for k in ("core_eulerian", "core_lagrangian",
                                            "full_eulerian", "full_lagrangian", "full_drift",
                                            "core_classical_stokes",
                                            "core_classical_lubrication", "slip_error")
           if k in fine}
    meshes = [_strip(r) for r in rows]
    cases = []
    ax = fine["along_x"]
    sec = fine["sections"]
    fit_l4 = float(np.interp(sec[0]["x_m"], ax["x_m"], ax["slip_fe_m_s"]))
    cases.append(comparison_case(
        "rayleigh_slip_amplitude", fit_l4, sec[0]["slip_m_s"], TOLERANCE,
        classical_amplitude_m_s=ax["slip_amplitude_classical_m_s"], v_a_m_s=ax["v_a_m_s"],
        per_mesh=[float(np.interp(sec[0]["x_m"], r["along_x"]["x_m"],
                                  r["along_x"]["slip_fe_m_s"])) for r in rows],
        note="Eulerian slip fitted from the FE core profile at x = L/4 vs "
             "(-3/4 Re c + 1/4 Im c)/omega of the FE wave"))
    cases.append(comparison_case(
        "rayleigh_slip_along_x", fine["slip_error"], 0.0, TOLERANCE, absolute=True,
        per_mesh=per["slip_error"], x_m=ax["x_m"], slip_fe_m_s=ax["slip_fe_m_s"],
        slip_theory_m_s=ax["slip_theory_m_s"], flux_error=ax["flux_error"],
        flux_fe_m2_s=ax["flux_fe_m2_s"], flux_theory_m2_s=ax["flux_theory_m2_s"],
        note="max_x |slip_FE - u_s| / max|u_s|, 2h <= x <= L - 2h"))
    for key, name, note in (
            ("core_eulerian", "rayleigh_profile_eulerian",
             "u_L - u_SD (FE) vs the Eulerian theory, core 5 delta .. h - 5 delta, "
             "x = L/4 and 3L/4, / |u_s|"),
            ("core_lagrangian", "rayleigh_profile_lagrangian",
             "u_L (FE) vs the Lagrangian theory, core, / |u_s|"),
            ("full_eulerian", "rayleigh_profile_eulerian_layers",
             "u_L - u_SD vs the composite Eulerian theory, 0 <= y <= h (Stokes layers "
             "included), / |u_s|"),
            ("full_lagrangian", "rayleigh_profile_lagrangian_layers",
             "u_L vs the composite Lagrangian theory, 0 <= y <= h, / |u_s|"),
            ("full_drift", "rayleigh_stokes_drift",
             "u_SD from the FE first-order field vs the layer theory, 0 <= y <= h")):
        cases.append(comparison_case(name, fine[key], 0.0, TOLERANCE, absolute=True,
                                     per_mesh=per[key], note=note,
                                     classical_stokes=fine["core_classical_stokes"],
                                     classical_lubrication=fine["core_classical_lubrication"]))
        if key == "core_eulerian":
            cases[-1]["classical_stokes_per_mesh"] = per["core_classical_stokes"]
            cases[-1]["classical_lubrication_per_mesh"] = per["core_classical_lubrication"]
            cases[-1]["meshes"] = meshes
    cases.append(comparison_case(
        "rayleigh_outer_flux", ax["flux_error"], 0.0, 0.1, absolute=True,
        per_mesh=[r["along_x"]["flux_error"] for r in rows],
        note="outer Lagrangian flux fitted from the FE core profile vs Q = -2 D_L (the "
             "O(delta/h) flux that makes the total Lagrangian flux vanish), "
             "max_x error / max_x |Q|"))
    if len(rows) > 1:
        cases.append(_mesh_convergence_case(rows))
    if delta_rows:
        cases.append(_delta_scaling_case(delta_rows))
    return cases


def run(comm=None, quick: bool = False) -> list[dict]:
    """All Rayleigh-streaming cases (collective).

    Default: the three :data:`MESHES` at ``delta / h = 0.005`` and the ``delta / h``
    study on the middle mesh (about 2 minutes serial on 2 busy cores); ``quick``: the
    middle mesh alone (no refinement rows).
    """
    comm = _comm(comm)
    meshes = MESHES[1:2] if quick else MESHES
    rows = [channel_row(m, comm) for m in meshes]
    delta_rows = None
    if not quick:
        mid = MESHES[1]
        delta_rows = []
        for dh in DELTA_STUDY:
            if dh == mid.delta_over_h:
                delta_rows.append(rows[1])
            else:
                delta_rows.append(channel_row(ChannelCase(
                    delta_over_h=dh, first_cell_over_delta=mid.first_cell_over_delta,
                    growth=mid.growth, bulk_size_m=mid.bulk_size_m), comm, along_x=False))
    return cases_from_rows(rows, delta_rows)
