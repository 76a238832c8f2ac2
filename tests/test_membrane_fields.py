"""The membrane grid's fields: exact on a circle, converging at their rates elsewhere.

A circle of radius ``R`` in ``N`` P3 elements, material labels ``Theta = phi + eps sin
2 phi`` (``phi`` the polar angle) on a reference circle ``a_ref``: the stretch is
``J = R / (a_ref (1 + 2 eps cos 2 phi))``, the tension ``tau(J)``, the curvature ``1/R``;
the load of the tension on the fluid is ``f . n = -tau / R`` and ``f . t = dtau / dl``;
a reference curvature ``h0 = -1/R + delta cos 2 phi`` gives the moment
``m = -Eb delta cos 2 phi`` and the bending load ``m'' n + (m' / R) t``, which the
module does not give pointwise: the last test shows why.
"""

import numpy as np
import pytest

from pcaps.physics.membrane import tension
from pcaps.physics.membrane_fields import (
    _Curve,
    nodal_fields,
    node_mean,
    segments,
    weak_derivative,
)

R, A_REF, EPS, EB, DELTA = 1.3, 1.0, 0.1, 0.4, 0.3


def _circle(n: int):
    """Node positions (3n, 2), labels, angles and the elements' nodes of a P3 circle."""
    phi = 2 * np.pi * np.arange(3 * n) / (3 * n)         # vertex 3k, interior 3k+1, 3k+2
    x = R * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    labels = phi + EPS * np.sin(2 * phi)
    nodes = np.zeros((n, 4), int)
    nodes[:, 0] = 3 * np.arange(n)
    nodes[:, 1] = (3 * np.arange(n) + 3) % (3 * n)
    nodes[:, 2], nodes[:, 3] = nodes[:, 0] + 1, nodes[:, 0] + 2
    return x, labels, phi, nodes


def _exact(phi, eb: float):
    jc = R / (A_REF * (1 + 2 * EPS * np.cos(2 * phi)))
    tau = tension("neo-hookean", jc, 1.0)
    dtau_dj = 1.5 * (jc**0.5 + jc**-2.5)
    dj_dphi = R * 4 * EPS * np.sin(2 * phi) / (A_REF * (1 + 2 * EPS * np.cos(2 * phi))**2)
    return {"stretch": jc, "tension_N_m": tau, "curvature_1_m": np.full_like(phi, 1 / R),
            "moment_N": -eb * DELTA * np.cos(2 * phi),
            "tension_load_normal_Pa": -tau / R,
            "tension_load_tangential_Pa": dtau_dj * dj_dphi / R}


def _fields(n: int, eb: float):
    x, labels, phi, nodes = _circle(n)
    got = nodal_fields(x, nodes, labels, A_REF, "neo-hookean", 1.0, eb,
                       -1 / R + DELTA * np.cos(2 * phi))
    return got, _exact(phi, eb), _Curve(x, nodes).mass, phi


def _errors(n: int, eb: float = 0.0) -> dict:
    """Largest nodal errors relative to the largest exact value (not the moment at 0)."""
    got, exact, _, _ = _fields(n, eb)
    return {k: float(np.abs(got[k] - exact[k]).max() / np.abs(exact[k]).max())
            for k in exact if eb or k != "moment_N"}


def test_uniform_tension_on_a_circle_pulls_inward():
    x, _, phi, nodes = _circle(16)
    got = nodal_fields(x, nodes, phi, R / 1.1, "hooke", 2.0)        # J = 1.1 everywhere
    assert np.allclose(got["stretch"], 1.1, rtol=1e-4)
    assert np.allclose(got["tension_N_m"], 0.2, rtol=2e-3)
    assert np.allclose(got["curvature_1_m"], 1 / R, rtol=3e-3)
    assert np.allclose(got["tension_load_normal_Pa"], -0.2 / R, rtol=1e-2)
    assert np.abs(got["tension_load_tangential_Pa"]).max() < 5e-3 * 0.2 / R
    assert np.all(got["moment_N"] == 0.0)


def _rate(ns, errors) -> float:
    return float(-np.polyfit(np.log(ns), np.log(errors), 1)[0])


def test_nodal_rates_without_bending_on_three_meshes():
    """Stretch and tension converge at rate 3, curvature and the tension load at 2.

    Measured (16, 32, 64 elements): stretch 4.3e-4, 3.3e-5, 4.1e-6 (rate 3.4);
    curvature 1.6e-3, 3.7e-4, 9.0e-5 (2.1); normal load 5.5e-3, 6.5e-4, 1.1e-4 (2.8);
    tangential load 9.3e-3, 1.6e-3, 3.7e-4 (2.3).
    """
    ns = [16, 32, 64]
    errors = [_errors(n) for n in ns]
    print({k: [f"{e[k]:.2e}" for e in errors] for k in errors[0]})
    expected = {"stretch": 2.9, "tension_N_m": 2.9, "curvature_1_m": 1.9,
                "tension_load_normal_Pa": 1.9, "tension_load_tangential_Pa": 1.9}
    for key, rate in expected.items():
        assert _rate(ns, [e[key] for e in errors]) > rate, key
    assert max(errors[-1].values()) < 5e-4


def test_moment_converges_and_the_tension_load_ignores_it():
    ns = [16, 32, 64]
    errors = [_errors(n, EB) for n in ns]
    assert _rate(ns, [e["moment_N"] for e in errors]) > 1.9
    for n in ns:
        with_bending, _, _, _ = _fields(n, EB)
        without, _, _, _ = _fields(n, 0.0)
        for key in ("tension_load_normal_Pa", "curvature_1_m", "stretch"):
            np.testing.assert_array_equal(with_bending[key], without[key])


def test_the_bending_load_is_resolved_only_weakly():
    """Why the grid has no pointwise bending load: the P3 curve does not resolve it.

    The L2 projection of the weak bending load ``-int (m' n) . d_l v dl`` (as the flow
    receives it): its moments against cos 2 phi converge at rate 4 (measured 3.8e-4,
    2.5e-5, 1.6e-6 on 16, 32, 64 elements), while its nodal values keep an element-scale
    pattern (vertex -0.36, interior +0.12 of the load's amplitude) that does not shrink:
    the moment's O(h^2) error differentiated twice.
    """
    ns, weak, nodal = [16, 32, 64], [], []
    for n in ns:
        x, _, phi, nodes = _circle(n)
        got = nodal_fields(x, nodes, phi, R, "hooke", 1.0, EB,
                           -1 / R + DELTA * np.cos(2 * phi))
        cu = _Curve(x, nodes)
        dm_dl = np.einsum("qa,ea->eq", cu.dphi, got["moment_N"][nodes]) / cu.speed_q
        normal_q = np.stack([cu.dx_q[..., 1], -cu.dx_q[..., 0]], axis=2) / cu.speed_q[
            ..., None]
        load = cu.solve(weak_derivative(cu, dm_dl[..., None] * normal_q))
        load_n = np.sum(load * x / R, axis=1)                 # the outward normal x / R
        exact = 4 * EB * DELTA * np.cos(2 * phi) / R**2
        psi = np.cos(2 * phi)
        weak.append(abs((load_n - exact) @ cu.mass @ psi / (exact @ cu.mass @ psi)))
        nodal.append(np.abs(load_n - exact).max() / np.abs(exact).max())
    print(weak, nodal)
    assert _rate(ns, weak) > 3.5
    assert min(nodal) > 0.2


def test_the_tension_load_has_no_net_force_on_any_curve():
    """``int d/dl (tau t) dl = 0`` on a closed curve: exact for the projected load."""
    x, _, phi, nodes = _circle(10)
    x = x * [1.4, 0.8] + 0.05 * np.sin(3 * phi)[:, None]        # an irregular closed curve
    labels = phi + 0.2 * np.sin(phi) + 0.05 * np.cos(5 * phi)
    got = nodal_fields(x, nodes, labels, 1.0, "neo-hookean", 1.0)
    cu = _Curve(x, nodes)
    # f from its parts, in the module's nodal frame
    dx = np.einsum("ma,ead->emd", cu.d, x[nodes])
    t = node_mean(nodes, dx / np.linalg.norm(dx, axis=2)[..., None], len(x))
    t /= np.linalg.norm(t, axis=1)[:, None]
    n = np.stack([t[:, 1], -t[:, 0]], axis=1)
    f = got["tension_load_normal_Pa"][:, None] * n + got["tension_load_tangential_Pa"][
        :, None] * t
    net = np.ones(len(x)) @ cu.mass @ f
    assert np.abs(net).max() < 1e-12 * np.abs(cu.mass @ np.linalg.norm(f, axis=1)).sum()


def test_node_mean_and_segments():
    x, labels, phi, nodes = _circle(4)
    mean = node_mean(nodes, np.arange(4.0)[:, None].repeat(4, 1), 12)
    # a vertex takes the mean of its two elements' values, interior nodes their own
    assert np.allclose(mean[0::3], [1.5, 0.5, 1.5, 2.5])
    assert np.allclose(mean[1::3], np.arange(4.0)) and np.allclose(mean[2::3], np.arange(4.0))
    seg = segments(nodes)
    assert seg.shape == (12, 2)
    # a closed chain through every node once, in order round the circle
    assert np.array_equal(seg[:, 0], np.arange(12)) and seg[-1, 1] == 0
    with pytest.raises(ValueError, match="h0"):
        nodal_fields(x, nodes, labels, 1.0, "hooke", 1.0, 0.5)
