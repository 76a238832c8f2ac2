"""Manufactured solutions with a coefficient that jumps across a circular interface.

All fields are built from the level set ``psi = |x - c|^2 - R^2`` so that the jump
conditions hold exactly with any pair of coefficients (inner, outer):

* Poisson ``-div(kappa grad u) = f``: ``u = psi s / kappa`` is continuous (zero on the
  circle) and its flux ``kappa du/dn = s dpsi/dn`` is continuous; ``f`` does not depend on
  ``kappa``.
* Symmetric gradient ``-div(2 mu eps(u)) = f``: ``u = psi s_vec / mu``, same argument.
* Stokes ``-div(2 mu eps(u)) + grad p = f``, ``div u = 0``: ``u = curl(psi^2 s) / mu``
  vanishes on the circle with a mu-independent viscous traction; ``p`` is smooth plus an
  optional constant jump ``p_jump`` inside, balanced by the interface load
  ``-p_jump n`` (the weak form of the traction jump, see :mod:`pcaps.verify.fem`).

The right-hand sides are derived symbolically (sympy) and evaluated with numpy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

X, Y = sp.symbols("x y", real=True)

Array = np.ndarray


def _vectorize(expr) -> Callable[[Array], Array]:
    f = sp.lambdify((X, Y), expr, "numpy")

    def g(x: Array) -> Array:
        x = np.asarray(x, float)
        return np.broadcast_to(np.asarray(f(x[..., 0], x[..., 1]), float), x.shape[:-1]).copy()

    return g


def _vector(exprs) -> Callable[[Array], Array]:
    fs = [_vectorize(e) for e in exprs]

    def g(x: Array) -> Array:
        return np.stack([f(x) for f in fs], axis=-1)

    return g


def _no_pressure(x, inside):
    raise ValueError("this manufactured solution has no pressure")


@dataclass
class Manufactured:
    """Callables of one manufactured solution (``x`` has shape (..., 2)).

    ``solution(x, coef)`` and ``gradient(x, coef)`` take the local coefficient value
    (broadcastable to ``x.shape[:-1]``); ``source(x)`` does not depend on it;
    ``pressure(x, inside)`` takes the region of the cell, not of the point, so that the
    geometry error of curved cells does not move a point across the pressure jump.
    """

    solution: Callable
    gradient: Callable
    source: Callable
    pressure: Callable = field(default=_no_pressure)


def level_set(center=(0.5, 0.5), a1=0.25, a2=None, theta=0.0):
    """Sympy level set ``a1 a2 ((u/a1)^2 + (v/a2)^2 - 1)`` of an ellipse (circle: a2=a1).

    It vanishes on the curve, is negative inside, and equals ``r^2 - R^2`` for a circle.
    """
    a2 = a1 if a2 is None else a2
    c, s = sp.cos(theta), sp.sin(theta)
    u = c * (X - center[0]) + s * (Y - center[1])
    v = -s * (X - center[0]) + c * (Y - center[1])
    return a1 * a2 * ((u / a1) ** 2 + (v / a2) ** 2 - 1)


def poisson(center=(0.5, 0.5), radius=0.25) -> Manufactured:
    """Scalar ``-div(kappa grad u) = f`` with continuous u and flux across the circle."""
    psi = level_set(center, radius)
    s = sp.cos(2 * X) + Y**2 + 1
    w = psi * s
    f = -(sp.diff(w, X, 2) + sp.diff(w, Y, 2))
    wf = _vectorize(w)
    gw = _vector([sp.diff(w, X), sp.diff(w, Y)])
    return Manufactured(
        solution=lambda x, c: (wf(x) / np.asarray(c))[..., None],
        gradient=lambda x, c: (gw(x) / np.asarray(c)[..., None])[..., None, :],
        source=_vectorize(f),
    )


def _div_sym(w):
    """``div(2 eps(w))`` of a sympy 2-vector."""
    g = [[sp.diff(w[i], v) for v in (X, Y)] for i in range(2)]
    e2 = [[g[i][j] + g[j][i] for j in range(2)] for i in range(2)]
    return [sp.diff(e2[i][0], X) + sp.diff(e2[i][1], Y) for i in range(2)]


def elasticity(center=(0.5, 0.5), radius=0.25) -> Manufactured:
    """Vector ``-div(2 mu eps(u)) = f`` with continuous u and traction across the circle."""
    psi = level_set(center, radius)
    w = [psi * (sp.sin(X + 2 * Y) + 1), psi * (sp.cos(3 * X) * Y + X)]
    f = [-d for d in _div_sym(w)]
    wf = _vector(w)
    gw = [_vector([sp.diff(w[i], X), sp.diff(w[i], Y)]) for i in range(2)]
    return Manufactured(
        solution=lambda x, c: wf(x) / np.asarray(c)[..., None],
        gradient=lambda x, c: np.stack([g(x) for g in gw], axis=-2)
        / np.asarray(c)[..., None, None],
        source=_vector(f),
    )


def stokes(center=(0.5, 0.5), radius=0.25, p_jump: float = 0.0, psi=None,
           length: float = 1.0, origin=(0.0, 0.0)) -> Manufactured:
    """Stokes with jumping viscosity; ``p_jump`` is added to the pressure inside.

    ``psi`` overrides the circular level set (e.g. :func:`level_set` of an ellipse);
    ``length`` > 1 stretches the smooth factors and adds a Gaussian envelope of that
    width around ``center``, for domains much larger than the interface; the smooth
    factors are functions of ``(x - origin) / length``.
    """
    psi = level_set(center, radius) if psi is None else psi
    xs, ys = (X - origin[0]) / length, (Y - origin[1]) / length
    phi = psi**2 * (sp.cos(xs) + ys)
    if length != 1.0:
        r2 = (X - center[0]) ** 2 + (Y - center[1]) ** 2
        phi = phi * sp.exp(-r2 / length**2) / length**2
    w = [sp.diff(phi, Y), -sp.diff(phi, X)]  # mu * u, divergence-free
    p = sp.sin(sp.pi * xs) * sp.cos(sp.pi * ys) + xs * ys
    f = [-d for d in _div_sym(w)]
    f = [f[0] + sp.diff(p, X), f[1] + sp.diff(p, Y)]
    wf = _vector(w)
    gw = [_vector([sp.diff(w[i], X), sp.diff(w[i], Y)]) for i in range(2)]
    pf = _vectorize(p)

    def pressure(x: Array, inside: Array) -> Array:
        """Exact pressure; ``inside`` flags points of the inner region (by cell)."""
        return (pf(x) + p_jump * np.asarray(inside, float))[..., None]

    return Manufactured(
        solution=lambda x, c: wf(x) / np.asarray(c)[..., None],
        gradient=lambda x, c: np.stack([g(x) for g in gw], axis=-2)
        / np.asarray(c)[..., None, None],
        source=_vector(f),
        pressure=pressure,
    )
