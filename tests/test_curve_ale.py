"""Curve ALE (issue 5): transport operators, slide, 10 revolutions, ALE shear run."""

import numpy as np
import pytest
from petsc4py import PETSc

from pcaps.physics.curve_ale import (
    CurveTransport,
    enclosed_area,
    equidistribute,
    node_arclength,
    slide,
)
from pcaps.problem import CapsuleProblem
from pcaps.verify import ale
from pcaps.verify.shear import shear_records, shear_scene


def _circle(ne: int):
    edges, angles, traversal = ale.circle_curve(ne)
    pos = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return edges, angles, pos, np.arange(ne), traversal


def test_transport_operators_on_a_circle():
    """Mass integrates to the perimeter, C kills constants and is skew for constant c."""
    edges, _, pos, order, _ = _circle(24)
    tr = CurveTransport(edges)
    mass = tr.mass(pos[edges]).toarray()
    ones = np.ones(tr.nn)
    length = node_arclength(pos[edges], order, edges, tr.nn)[1]
    assert abs(ones @ mass @ ones - length) < 1e-12        # the P3 curve's length
    assert abs(length - 2 * np.pi) < 1e-5                   # O(h^4) of the circle
    speed = np.full((len(edges), len(tr.weights)), 0.7)
    conv = tr.convection(speed).toarray()
    assert np.abs(conv @ ones).max() < 1e-13
    assert np.abs(conv + conv.T).max() < 1e-13               # closed curve, constant c
    bmat, dmat, _ = tr.stabilization(pos[edges], speed)
    assert np.abs(dmat @ ones).max() < 1e-13                 # SUPG diffusion of constants
    assert abs(enclosed_area(pos[edges]) - np.pi) < 1e-5


def test_slide_and_arclength():
    """Nodes slid by an arc length land on the circle at the right angle."""
    edges, angles, pos, order, traversal = _circle(32)
    s, length = node_arclength(pos[edges], order, edges, len(angles))
    assert abs(length - 2 * np.pi) < 3e-6                    # the P3 circle, O(h^4)
    assert np.allclose(s, angles, atol=3e-6)                 # radius 1: s = angle
    assert np.allclose(slide(pos[edges], order, s), pos, atol=1e-12)
    moved = slide(pos[edges], order, s + 0.123)
    assert np.allclose(np.arctan2(moved[:, 1], moved[:, 0]),
                       np.mod(angles + 0.123 + np.pi, 2 * np.pi) - np.pi, atol=3e-6)
    # equidistribute: perturbed nodes get the shift back to equal spacing; the anchor
    # (a uniform tangential displacement of 0.05) is undone too
    wobble = 0.02 * np.sin(3 * angles)
    shifted = slide(pos[edges], order, s + wobble + 0.05)
    s_shifted, length = node_arclength(shifted[edges], order, edges, len(angles))
    shift = equidistribute(s_shifted, length, traversal, np.full(len(angles), 0.05))
    assert np.abs(shift + wobble + 0.05).max() < 1e-5


@pytest.mark.slow
def test_profile_survives_ten_revolutions():
    """The issue's hard case: 10 revolutions within 1 % (measured 3e-6 and 7e-6).

    Slow (30 s): ``pcaps verify membrane`` runs these cases (:func:`pcaps.verify.ale.cases`).
    """
    cases = {c["name"]: c for c in ale.cases()}
    assert all(c["passed"] for c in cases.values()), cases
    assert cases["ale_profile_10_revolutions_fixed"]["value"] < 2e-5
    assert cases["ale_profile_10_revolutions_sliding"]["value"] < 4e-5
    assert cases["ale_transport_rate_one_revolution"]["rate"] > 3.5
    assert cases["ale_material_angle_one_revolution_sliding"]["value"] < 5e-5


@pytest.mark.slow
def test_ale_shear_matches_lagrangian_without_remeshing():
    """Ca = 0.05, W = 8 to k t = 3: ALE and Lagrangian agree; ALE nodes stay equidistant.

    Slow (45 s on each rank): ``pcaps verify shear`` compares the two to steady state
    (``shear_ale_*`` cases, W = 16).
    """
    out = {}
    for motion in ("lagrangian", "ale"):
        pb = CapsuleProblem(shear_scene(0.05, 8.0, interface_cells=32,
                                        interface_nodes=motion), PETSc.COMM_SELF)
        recs = shear_records(pb, 0.05, 3.0)
        ob = recs[-1]
        out[motion] = dict(ob, remeshes=pb.remeshes, drift=ob["area"] / recs[0]["area"] - 1,
                           pb=pb)
    lag, al = out["lagrangian"], out["ale"]
    assert abs(al["D"] / lag["D"] - 1) < 3e-4
    assert abs(al["theta"] - lag["theta"]) < 3e-4
    assert abs(al["omega_tt"] / lag["omega_tt"] - 1) < 1e-3
    assert lag["remeshes"] >= 3 and al["remeshes"] == 0
    assert abs(al["drift"]) < 2 * abs(lag["drift"]) + 1e-5
    st = al["pb"].state
    s, length = node_arclength(st.positions()[st.edge_nodes], st.order, st.edge_nodes, st.nn)
    gaps = np.diff(np.sort(s))
    assert np.ptp(gaps) < 1e-3 * length / len(s)
    for r in out.values():
        r["pb"].destroy()
