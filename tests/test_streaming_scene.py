"""Streaming driven by a real acoustic solve (issue 4): symmetry, sin(phi), torque theory.

Coarse cavity meshes (8 um bulk cells, 2 cells across the wall layer), serial on
``PETSc.COMM_SELF``; the sweep over ``a / delta`` is ``slow``.
"""

import json

import numpy as np
import pytest
from mpi4py import MPI
from petsc4py import PETSc

from pcaps.verify import streaming_scene as ss

SELF = PETSc.COMM_SELF


@pytest.fixture(scope="module")
def rigid():
    return ss.rigid_rows(SELF, 3.1e-6, (np.pi / 4, np.pi / 2))


def test_acoustic_moment_vanishes_at_phi_zero():
    rows = ss.elastic_moments(SELF, (0.0, np.pi / 4))
    m0, m45 = rows[0]["moment_N"], rows[1]["moment_N"]
    # measured M^a(pi/4) = -2.2972e-13 N (clockwise), |M^a(0)| = 2.1e-5 of it (the mesh
    # is not symmetric about the diagonal; the verify case accepts 0.02)
    assert m45 == pytest.approx(-2.297180150185888e-13, rel=1e-6)
    assert abs(m0) < 2e-4 * abs(m45)


def test_rigid_torque_scales_with_sin_phi(rigid):
    t45, t90 = rigid[0]["torque_N"], rigid[1]["torque_N"]
    assert t90 < 0                      # clockwise for 0 < phi < pi (Im(Ux conj Uy) < 0)
    # measured: sin(pi/4) to 4.4e-5 (the torque is bilinear in the two waves)
    assert t45 / t90 == pytest.approx(np.sin(np.pi / 4), rel=3e-4)
    # the free rotation rate follows the same law
    assert rigid[0]["omega_rad_s"] / rigid[1]["omega_rad_s"] == pytest.approx(
        np.sin(np.pi / 4), rel=3e-4)


def test_rotation_resistance_is_the_rotlet(rigid):
    r = rigid[1]
    # measured 1.00355: the unbounded rotlet -4 pi mu a^2, 0.36 % more resistance from the
    # cavity's walls (50 um away) and the discretization
    assert r["rotlet_ratio"] == pytest.approx(1.00355, abs=1e-3)


def test_rigid_torque_against_thin_layer_theory(rigid):
    """The FE torque at a / delta = 15.9: 0.860 of the leading-order thin-layer theory.

    The theory is exact to leading order in delta / a only: its O(delta / a) terms (the
    slip's ``-3 delta / a``, 0.19 here, and the layer-curvature terms of the same order,
    left out) are what the FE torque differs by.  Measured: torque 0.8598 and free rotation
    rate 0.8568 of the leading order (1.060, 1.056 of the ``1 - 3 delta / a`` one), at
    both phases to 6e-5: between the two.  The ratio is converged in the mesh (bulk 4 um
    and 4 wall cells: 0.85970, 1.2e-4 lower), so 0.5 % around it is many times the
    numerical error and far below the theory's (14 %).
    """
    for r in rigid:
        assert r["a_over_delta"] == pytest.approx(15.908, rel=1e-4)
        assert r["torque_ratio"] == pytest.approx(0.8598, rel=0.005), r
        assert r["omega_ratio"] == pytest.approx(0.8568, rel=0.005), r
        assert 1 - 3 / r["a_over_delta"] < r["torque_ratio"] < 1
    r = rigid[1]
    assert r["torque_N"] == pytest.approx(-5.1474544670278235e-12, rel=1e-6)
    assert r["omega_rad_s"] == pytest.approx(-47.72320393270305, rel=1e-6)
    assert np.sign(r["omega_rad_s"]) == np.sign(r["theory"]["omega_rad_s"]) == -1


def test_torque_theory_formula():
    fl = ss.va.WATER
    omega = 4.697e7
    th = ss.torque_theory([1.0, 1.0j], omega, fl, 3.1e-6)
    delta = np.sqrt(2 * fl.viscosity / (fl.density * omega))
    assert th["delta_m"] == pytest.approx(delta, rel=1e-12)
    assert th["im_uxuy_m2_s2"] == pytest.approx(-1.0)
    assert th["torque_N"] == pytest.approx(-2 * np.pi * fl.density * delta * 3.1e-6)
    # torque-free: the leading acoustic torque balances the rotlet -4 pi mu a^2 Omega
    assert th["torque_N"] + th["rotlet_N_s"] * th["omega_rad_s"] == pytest.approx(
        0.0, abs=1e-12 * abs(th["torque_N"]))


#: measured (a, a / delta, torque ratio to the leading-order theory, rotlet ratio): the
#: rotation resistance rises above the unbounded rotlet with a (the walls, 50 um away)
SWEEP = ((1e-6, 5.1316, 0.64437, 1.00037), (5e-6, 25.658, 0.92295, 1.00929),
         (10e-6, 51.316, 1.03486, 1.03823))


@pytest.mark.slow
def test_torque_ratio_sweep():
    out = []
    for a, a_over_delta, torque_ratio, rotlet_ratio in SWEEP:
        r = ss.rigid_rows(SELF, a, (np.pi / 2,))[0]
        out.append(r)
        assert r["a_over_delta"] == pytest.approx(a_over_delta, rel=1e-4)
        assert r["torque_ratio"] == pytest.approx(torque_ratio, rel=0.005)
        assert r["rotlet_ratio"] == pytest.approx(rotlet_ratio, abs=2e-3)
    # the thin-layer theory improves with a / delta: |ratio - 1| = 0.356, 0.077, 0.035
    miss = [abs(r["torque_ratio"] - 1) for r in out]
    assert miss[0] > miss[1] > miss[2] and miss[2] < 0.05
    if MPI.COMM_WORLD.rank == 0:
        print(json.dumps([{k: r[k] for k in ("a_over_delta", "torque_ratio", "omega_ratio")}
                          for r in out]))


def test_trigonometric_equilibria_of_a_known_curve():
    """Zeros and stability of a pi-periodic curve from 8 equispaced samples."""
    from scipy.optimize import brentq

    def f(t):
        return -np.cos(2 * t) + 0.3 * np.sin(4 * t) + 0.2

    th = np.pi * np.arange(8) / 8
    eq = ss.trigonometric_equilibria(th, f(th))
    assert [e["stable"] for e in eq] == [False, True]
    assert eq[0]["theta_rad"] == pytest.approx(brentq(f, 0.0, 1.5), abs=1e-10)
    assert eq[1]["theta_rad"] == pytest.approx(brentq(f, 1.6, 3.1), abs=1e-10)
    assert ss.trigonometric_equilibria(th, f(th) - 2.0) == []


PHASES_64 = (0, 15, 25, 30, 32)         # phi in units of pi/64 (figure 18 of the paper)


def _assert_qualitative(out):
    """Figure 18: two equilibria (one stable) for phi < 30 pi/64, none from 30 pi/64 on."""
    m0 = np.asarray(out["moment_N"][0])
    n = len(m0)
    assert np.argmax(m0) == n // 2 and np.argmin(m0) == 0      # max at pi/2, min at 0
    for phi, eq in zip(np.asarray(out["phases_rad"]) * 64 / np.pi, out["equilibria"],
                       strict=True):
        if phi < 30 - 1e-9:
            assert len(eq) == 2, (phi, eq)
            assert sorted(e["stable"] for e in eq) == [False, True], (phi, eq)
        else:
            assert eq == [], (phi, eq)
    stable0 = [e["theta_rad"] for e in out["equilibria"][0] if e["stable"]]
    # nodal line y = -x; measured 9e-6 (coarse), 1.4e-5 (B), 1.4e-6 (D) from 3 pi / 4
    assert abs(stable0[0] - 3 * np.pi / 4) < 1e-4


def test_stored_moment_curve_is_qualitatively_right():
    """The stored M^a(theta) (docs/results/moment_curve_ellipse.json) is what the code gives.

    One orientation of it is computed (theta = 0, the five phases, on the stored coarse
    mesh, about 20 s): it equals the stored coarse column to 1.5e-10 relative (measured),
    so the stored curves are this code's; then figure 18's claims are checked on every
    stored mesh.  The whole coarse curve is the slow test below.
    """
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs/results/moment_curve_ellipse.json"
    data = json.loads(path.read_text())
    coarse = data["meshes"][0]
    assert coarse["level"] == "A" and coarse["theta_rad"][0] == 0.0
    assert coarse["mesh"] == {"bulk_size_m": 8e-6, "wall_layer_cells": 2, "overrides": [],
                              "cells": 6594}
    rows = ss.elastic_moments(SELF, coarse["phases_rad"], coarse["aspect_ratio"], 0.0,
                              coarse["amplitude_m"], bulk_size_m=8e-6, wall_cells=2)
    assert rows[0]["cells"] == 6582       # the stored 6594 is the last orientation's mesh
    np.testing.assert_allclose([r["moment_N"] for r in rows],
                               np.asarray(coarse["moment_N"])[:, 0], rtol=1e-8)
    for level in data["meshes"]:
        assert [round(p * 64 / np.pi) for p in level["phases_rad"]] == list(PHASES_64)
        _assert_qualitative(level)


@pytest.mark.slow
def test_moment_curve_of_the_ellipse():
    """Figure 18 on the coarse mesh: M^a(theta) cosine-like; equilibria per phase.

    About 2 minutes (8 orientations, 5 phases); the converged-mesh numbers are kept in
    docs/results/moment_curve_ellipse.json.
    """
    from pcaps.verify.streaming_scene import moment_curve

    phases = [k * np.pi / 64 for k in PHASES_64]
    out = moment_curve(PETSc.COMM_SELF, phases=phases, bulk_size_m=8e-6, wall_cells=2)
    _assert_qualitative(out)
