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
    assert abs(m45) > 0
    assert abs(m0) < 0.02 * abs(m45)


def test_rigid_torque_scales_with_sin_phi(rigid):
    t45, t90 = rigid[0]["torque_N"], rigid[1]["torque_N"]
    assert t90 < 0                      # clockwise for 0 < phi < pi (Im(Ux conj Uy) < 0)
    assert t45 / t90 == pytest.approx(np.sin(np.pi / 4), rel=0.03)
    # the free rotation rate follows the same law
    assert rigid[0]["omega_rad_s"] / rigid[1]["omega_rad_s"] == pytest.approx(
        np.sin(np.pi / 4), rel=0.03)


def test_rotation_resistance_is_the_rotlet(rigid):
    r = rigid[1]
    assert r["rotlet_ratio"] == pytest.approx(1.0, rel=0.02)


def test_rigid_torque_against_thin_layer_theory(rigid):
    r = rigid[1]
    assert 0.8 < r["torque_ratio"] < 1.3, r
    assert 0.8 < r["omega_ratio"] < 1.3, r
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


@pytest.mark.slow
def test_torque_ratio_sweep():
    out = []
    for a in (1e-6, 5e-6, 10e-6):
        r = ss.rigid_rows(SELF, a, (np.pi / 2,))[0]
        out.append(r)
        assert r["rotlet_ratio"] == pytest.approx(1.0, rel=0.1)
    # the thin-layer theory improves with a / delta
    assert abs(out[-1]["torque_ratio"] - 1) < 0.15
    if MPI.COMM_WORLD.rank == 0:
        print(json.dumps([{k: r[k] for k in ("a_over_delta", "torque_ratio", "omega_ratio")}
                          for r in out]))


@pytest.mark.slow
def test_moment_curve_of_the_ellipse():
    """Figure 18: M^a(theta) cosine-like; two equilibria (one stable) below phi = 30 pi/64.

    About 2 minutes (8 orientations); the numbers of one run are kept in
    docs/results/moment_curve_ellipse.json.
    """
    from pcaps.verify.streaming_scene import moment_curve

    phases = [0.0, 15 * np.pi / 64, 25 * np.pi / 64, 30 * np.pi / 64]
    out = moment_curve(PETSc.COMM_SELF, phases=phases, bulk_size_m=8e-6, wall_cells=2)
    m0 = np.asarray(out["moment_N"][0])
    assert np.argmax(m0) == 4 and np.argmin(m0) == 0          # max at pi/2, min at 0
    eq0 = out["equilibria"][0]
    assert len(eq0) == 2
    stable = [e["theta_rad"] for e in eq0 if e["stable"]]
    assert len(stable) == 1 and abs(stable[0] - 3 * np.pi / 4) < 0.02   # nodal line y = -x
    assert all(len(out["equilibria"][i]) == 2 for i in (1, 2))
    assert out["equilibria"][3] == []
