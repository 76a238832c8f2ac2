"""Quadrature rules on the reference triangle and the reference segment [0, 1].

Triangle rules are collapsed (Duffy) Gauss-Jacobi products: with ``n`` points per
direction a rule integrates every polynomial of total degree ``2n - 1`` exactly, so a rule
of any requested degree exists.  Weights sum to the reference area 1/2.
"""

from __future__ import annotations

from functools import cache

import numpy as np
from scipy.special import roots_jacobi


@cache
def line_rule(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre rule on [0, 1] exact for polynomials of ``degree``.

    Returns
    -------
    points : ndarray, shape (nq,)
    weights : ndarray, shape (nq,)
    """
    n = max(1, (degree + 2) // 2)
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


@cache
def triangle_rule(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Collapsed Gauss-Jacobi rule on the reference triangle exact for ``degree``.

    Returns
    -------
    points : ndarray, shape (nq, 2)
    weights : ndarray, shape (nq,)
    """
    n = max(1, (degree + 2) // 2)
    # x-direction: Gauss-Jacobi with weight (1 - s) absorbs the Duffy Jacobian
    s, ws = roots_jacobi(n, 1.0, 0.0)
    t, wt = np.polynomial.legendre.leggauss(n)
    s = 0.5 * (s + 1.0)
    ws = ws / 4.0
    t = 0.5 * (t + 1.0)
    wt = wt / 2.0
    xi = np.repeat(s, n)
    eta = np.tile(t, n)
    pts = np.stack([xi, (1.0 - xi) * eta], axis=1)
    wts = np.repeat(ws, n) * np.tile(wt, n)
    return pts, wts
