"""Rayleigh streaming between parallel plates with B' = B (issue 4).

The layer theory is checked against an independent numerical integration and a sympy
derivation; the channel runs once on the middle mesh of the study (about 15-30 s),
on ``COMM_WORLD`` (so that ``mpirun -n 2`` runs it distributed).  The three-mesh study
with the ``delta / h`` scaling is ``slow`` (``pcaps verify rayleigh``).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from petsc4py import PETSc

from pcaps.verify import rayleigh as vr

ROOT = Path(__file__).resolve().parents[1]


def _trapz(f, x):
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(x)))


# ----------------------------------------------------------------------- theory
def test_layer_closed_forms_match_numerical_integration():
    eta, ur, ui = vr.layer_solution_numeric()
    a, b, sa, sb = vr.layer_deficits(eta)
    # Rayleigh's -3/4 (standing wave) and the +1/4 of the travelling part
    assert ur[-1] == pytest.approx(-0.75, abs=1e-6)
    assert ui[-1] == pytest.approx(0.25, abs=1e-6)
    np.testing.assert_allclose(ur, -0.75 + a, atol=1e-6)
    np.testing.assert_allclose(ui, 0.25 + b, atol=1e-6)
    # no-slip of the Eulerian and of the Lagrangian (drift) profile at the plate
    a0, b0, sa0, sb0 = vr.layer_deficits(0.0)
    assert (a0, b0, sa0, sb0) == pytest.approx((0.75, -0.25, 0.0, 0.0), abs=1e-15)
    ints = [_trapz(f, eta) for f in (a, b, sa, sb - 0.5)]
    np.testing.assert_allclose(ints, vr.LAYER_INTEGRALS, atol=1e-6)


def test_layer_closed_forms_match_sympy_derivation():
    import sympy as sp

    d = vr.derive_layer_solution()
    eta, cr, ci = d["symbols"]
    assert sp.simplify(d["u_s"] - (-sp.Rational(3, 4) * cr + sp.Rational(1, 4) * ci)) == 0
    fu = sp.lambdify((eta, cr, ci), d["u"], "numpy")
    fd = sp.lambdify((eta, cr, ci), d["drift"], "numpy")
    x = np.linspace(0.0, 15.0, 151)
    a, b, sa, sb = vr.layer_deficits(x)
    np.testing.assert_allclose(fu(x, 1.0, 0.0), -0.75 + a, atol=1e-13)
    np.testing.assert_allclose(fu(x, 0.0, 1.0), 0.25 + b, atol=1e-13)
    np.testing.assert_allclose(fd(x, 1.0, 0.0), sa, atol=1e-13)
    np.testing.assert_allclose(fd(x, 0.0, 1.0), sb, atol=1e-13)


def test_slip_of_a_standing_wave_points_to_the_velocity_nodes():
    c0, L = 1495.0, 100e-6
    k = np.pi / L
    omega = k * c0
    X = np.linspace(-L / 2, L / 2, 9)
    V = 0.3 * np.exp(0.7j)
    U, dU = V * np.cos(k * X), -k * V * np.sin(k * X)
    us = vr.slip_velocity(U, dU, omega)
    np.testing.assert_allclose(us, 0.375 * abs(V) ** 2 / c0 * np.sin(2 * k * X), atol=1e-15)
    # centre X = 0 is the velocity antinode; the slip runs from it to the end walls
    assert us[2] < 0 < us[6]


def test_outer_channel_profiles():
    h, K = 10e-6, 2 * np.pi / 100e-6
    y = np.linspace(-h / 2, h / 2, 2001)
    slip, flux = vr.stokes_shapes(y, h, K)
    assert (slip[0], slip[-1]) == pytest.approx((1.0, 1.0), rel=1e-12)
    assert (flux[0], flux[-1]) == pytest.approx((0.0, 0.0), abs=1e-9 / h)
    assert abs(_trapz(slip, y)) < 1e-6 * h
    assert _trapz(flux, y) == pytest.approx(1.0, rel=1e-6)
    # finite kh = 0.31: centre -0.4951 instead of the lubrication -1/2
    assert slip[1000] == pytest.approx(-0.495087, abs=1e-6)
    s2, f2 = vr.stokes_shapes(y, h, 1e-3 / h)
    np.testing.assert_allclose(s2, vr.lubrication_shape(y, h), atol=1e-6)
    np.testing.assert_allclose(f2 * h, 1.5 * (1 - (2 * y / h) ** 2), atol=1e-6)
    # u = g' of psi = sin(K x) g solves the biharmonic: u_yyyy - 2 K^2 u_yy + K^4 u = 0
    yc = np.linspace(-h / 2, h / 2, 81)
    dy = yc[1] - yc[0]
    for u in vr.stokes_shapes(yc, h, K):
        d2 = np.gradient(np.gradient(u, dy), dy)
        d4 = np.gradient(np.gradient(d2, dy), dy)
        res = (d4 - 2 * K**2 * d2 + K**4 * u)[4:-4]
        assert np.max(np.abs(res)) < 1e-3 * 2 * K**2 * np.max(np.abs(d2))


def test_section_theory_has_no_slip_and_no_lagrangian_flux():
    h, delta, omega = 10e-6, 50e-9, 4.7e7
    th = vr.SectionTheory(112.8 + 0.73j, omega, delta, h, 2 * np.pi / 100e-6)
    y = np.concatenate([np.linspace(0, 30 * delta, 3001),
                        np.linspace(30 * delta, h - 30 * delta, 2001)[1:-1],
                        h - np.linspace(0, 30 * delta, 3001)[::-1]])
    p = th.profiles(y)
    for key in ("eulerian", "lagrangian", "drift"):
        assert abs(p[key][0]) < 1e-12 * abs(th.slip)
        assert abs(p[key][-1]) < 1e-12 * abs(th.slip)
    # pcaps's mean velocity is Lagrangian and divergence-free: zero net flux
    assert abs(_trapz(p["lagrangian"], y)) < 1e-6 * abs(th.slip) * h
    # the Eulerian flux is not zero: it is minus the drift's
    assert _trapz(p["eulerian"], y) == pytest.approx(-_trapz(p["drift"], y), rel=1e-4)
    # standing wave: Q = 3 delta u_s
    assert vr.SectionTheory(112.8, omega, delta, h, 1.0).flux == pytest.approx(
        3 * delta * vr.SectionTheory(112.8, omega, delta, h, 1.0).slip, rel=1e-12)


# ------------------------------------------------------------------------ channel
@pytest.fixture(scope="module")
def row():
    return vr.channel_row(vr.MESHES[1], PETSc.COMM_WORLD)


def test_channel_profile_within_two_percent(row):
    # the Eulerian (u_L - u_SD) and the Lagrangian core profiles, delta/h corrections in
    assert row["core_eulerian"] < 0.02
    assert row["core_lagrangian"] < 0.01
    # the composite theory holds inside the Stokes layers too
    assert row["full_lagrangian"] < 0.01
    assert row["full_eulerian"] < 0.02
    assert row["full_drift"] < 0.025
    # the zero-flux classical profiles miss the O(delta/h) flux: ~6 delta/h
    assert 0.02 < row["core_classical_stokes"] < 0.045
    assert row["core_classical_lubrication"] > row["core_classical_stokes"]


def test_channel_slip_along_x(row):
    ax = row["along_x"]
    assert ax["slip_error"] < 0.01
    assert ax["flux_error"] < 0.15
    # sign: towards the end walls (velocity nodes), negative at x = L/4
    assert row["sections"][0]["slip_m_s"] < 0 < row["sections"][1]["slip_m_s"]
    # FE wave amplitude: the slip equals the classical (3/8) v_a^2 / c0 within 1 %
    assert ax["slip_amplitude_theory_m_s"] == pytest.approx(
        ax["slip_amplitude_classical_m_s"], rel=0.01)
    for s in row["sections"]:
        assert s["centre_over_slip"] == pytest.approx(s["centre_over_slip_theory"], rel=0.01)


def test_channel_cases_shape(row):
    cases = vr.cases_from_rows([row])
    names = {c["name"] for c in cases}
    assert {"rayleigh_slip_amplitude", "rayleigh_slip_along_x", "rayleigh_profile_eulerian",
            "rayleigh_profile_lagrangian", "rayleigh_outer_flux"} <= names
    for c in cases:
        assert {"name", "passed", "value", "reference", "rel_error", "tolerance"} <= set(c)
        assert c["passed"], c["name"]
    json.dumps(cases)


@pytest.mark.slow
def test_full_study_passes():
    cases = {c["name"]: c for c in vr.run(comm=PETSc.COMM_WORLD)}
    failed = [n for n, c in cases.items() if not c["passed"]]
    assert not failed, failed
    assert cases["rayleigh_classical_delta_scaling"]["rate"] > 0.8


@pytest.mark.slow
def test_cli_quick_json():
    if PETSc.COMM_WORLD.getSize() > 1:
        pytest.skip("spawns a serial child process")
    # a child must not inherit this process's MPI job (see tests/test_cli.py)
    drop = ("OMPI_", "PMIX_", "PMI_", "ORTE_", "OPAL_", "HYDRA_")
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(drop) or k.startswith("OMPI_ALLOW_RUN_AS_ROOT")}
    res = subprocess.run([sys.executable, "-m", "pcaps.cli", "verify", "rayleigh", "--quick",
                          "--json"], capture_output=True, text=True, cwd=ROOT, timeout=600,
                         env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    data = json.loads(res.stdout)
    assert data["study"] == "rayleigh" and data["passed"]
