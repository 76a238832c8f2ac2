"""Verification of the curve ALE (issue 5): a profile carried around the membrane.

The hard case of the issue: a material profile advected around a circle of radius 1 for
10 revolutions must stay within 1 % of the exact one.  The run uses the code path of the
ALE membrane (:func:`pcaps.physics.curve_ale.equal_arclength_remap`): each step is a
Lagrangian move (the material, rotating rigidly at ``Omega = 1``, carries the nodes
forward by ``Omega dt`` along the circle) followed by the remap
(:meth:`pcaps.physics.curve_ale.CurveTransport.remap`) that slides the nodes to their
mesh positions for the end of the step and transports the nodal values.  The mesh is

* ``fixed``: the nodes return to their initial angles every step (the relative motion
  is the full rotation, 10 revolutions of the profile through the mesh);
* ``sliding``: the mesh nodes themselves oscillate along the curve, angle
  ``a_j + 0.3 sin(a_j) sin(0.7 t)`` -- a non-uniform, time-dependent node spacing
  (the spacing varies by a factor (1 + 0.3) / (1 - 0.3) ~ 1.9).

The profile is ``exp(2 (cos(theta) - 1))`` (a smooth bump, half width ~ 0.6 rad); the
error is the max over the nodes after the run, relative to the profile's maximum.
Also: the spatial rate of the transport over one revolution on 12, 24, 48 elements
(expected ``p + 1 = 4`` for P3 with the Gauss-4 time step fine enough; SUPG lowers the
asymptotic bound to ``p + 1/2``, the fit asks for >= 3), and the winding label
``Theta`` (the reference map, transported as ``Theta - alpha`` with the lift
``alpha``) after one sliding revolution.
"""

from __future__ import annotations

import numpy as np

from pcaps.physics.curve_ale import CurveTransport
from pcaps.verify import comparison_case, convergence_case

SLIDING = 0.3           #: amplitude of the node oscillation of the ``sliding`` mesh


def profile(theta: np.ndarray) -> np.ndarray:
    """Return the transported bump ``exp(2 (cos(theta) - 1))``."""
    return np.exp(2.0 * (np.cos(theta) - 1.0))


def circle_curve(elements: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return connectivity (ne, 4), node angles and positions around a P3 circle (nn,).

    Counter-clockwise.  Vertex ``k`` is node ``k``; the interior nodes of element ``k``
    (at xi = 1/3, 2/3) are ``ne + 2k`` and ``ne + 2k + 1``.  The position of a node is
    its index ``0 .. N-1`` along the curve from node 0 (the traversal of
    :class:`~pcaps.physics.membrane_state.MembraneState`).
    """
    ne = elements
    k = np.arange(ne)
    edges = np.stack([k, (k + 1) % ne, ne + 2 * k, ne + 2 * k + 1], axis=1)
    angles = np.zeros(3 * ne)
    angles[k] = 2 * np.pi * k / ne
    angles[ne + 2 * k] = 2 * np.pi * (k + 1 / 3) / ne
    angles[ne + 2 * k + 1] = 2 * np.pi * (k + 2 / 3) / ne
    return edges, angles, np.round(angles * 3 * ne / (2 * np.pi))


def _points(angles: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(angles), np.sin(angles)], axis=1)


def advection_run(elements: int, steps_per_revolution: int, revolutions: float,
                  sliding: float = 0.0, label: bool = False) -> float:
    """Max nodal error (relative to the profile maximum) after the run (module doc).

    With ``label`` the transported field is the winding material angle ``Theta``
    (lift ``alpha`` = 2 pi x node position / N) and the error is in radians.
    """
    edges, base, order = circle_curve(elements)
    transport = CurveTransport(edges)
    omega = 1.0
    steps = int(round(steps_per_revolution * revolutions))
    dt = 2 * np.pi * revolutions / steps

    def mesh_angles(t: float) -> np.ndarray:
        return base + sliding * np.sin(base) * np.sin(0.7 * t)

    ne = elements
    alpha = 2 * np.pi * order / len(base)
    slope = np.full((ne, 1), 2 * np.pi / ne) if label else None
    if label:
        values = np.unwrap((mesh_angles(0.0) - alpha)[np.argsort(order)])
        values = values[np.argsort(np.argsort(order))][:, None]
    else:
        values = profile(mesh_angles(0.0))[:, None]
    for n in range(steps):
        carried = mesh_angles(n * dt) + omega * dt           # after the Lagrangian move
        target = mesh_angles((n + 1) * dt)
        shift = target - carried                             # arc length on radius 1
        values = transport.remap(values, lambda f, a=carried, d=shift: _points(a + f * d),
                                 shift, slope=slope)
    final = mesh_angles(steps * dt)
    if label:
        exact = final - omega * steps * dt
        diff = np.mod(values[:, 0] + alpha - exact + np.pi, 2 * np.pi) - np.pi
        return float(np.abs(diff).max())
    exact = profile(final - omega * steps * dt)
    return float(np.abs(values[:, 0] - exact).max() / np.abs(exact).max())


def cases(quick: bool = False) -> list[dict]:
    """Return the ALE advection cases (serial, not collective; a few seconds)."""
    out = []
    sizes = (12, 24, 48)
    errors = [advection_run(ne, 200, 1.0) for ne in sizes]
    h = [2 * np.pi / ne for ne in sizes]
    out.append(convergence_case("ale_transport_rate_one_revolution", h, errors, 4.0,
                                slack=1.0, quantity="max nodal error / max profile"))
    revolutions = 2.0 if quick else 10.0
    for name, amp in (("fixed", 0.0), ("sliding", SLIDING)):
        err = advection_run(48, 100, revolutions, sliding=amp)
        out.append(comparison_case(f"ale_profile_{revolutions:g}_revolutions_{name}",
                                   err, 0.0, 1e-2, absolute=True, elements=48,
                                   steps_per_revolution=100))
    err = advection_run(48, 100, 1.0, sliding=SLIDING, label=True)
    out.append(comparison_case("ale_material_angle_one_revolution_sliding", err, 0.0,
                               1e-4, absolute=True, elements=48))
    return out
