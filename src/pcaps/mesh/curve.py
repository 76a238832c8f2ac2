"""Exact description of the capsule interface curve (circle or ellipse).

The isoparametric geometry places the high-order nodes of interface edges on this curve
(docs/design.md 1.6); the mesh motion of later issues moves them with the membrane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EllipseCurve:
    """Ellipse ``x = c + R(theta) (a1 cos t, a2 sin t)``; a circle when ``a1 == a2``.

    Parameters
    ----------
    center : tuple of float
        Centre of the ellipse.
    a1, a2 : float
        Semi-axes along the rotated x and y directions.
    theta : float
        Angle of the ``a1`` axis from +x (rad).
    """

    center: tuple[float, float]
    a1: float
    a2: float
    theta: float = 0.0

    def scaled(self, factor: float) -> EllipseCurve:
        """Return the curve with all lengths multiplied by ``factor``."""
        return EllipseCurve((self.center[0] * factor, self.center[1] * factor),
                            self.a1 * factor, self.a2 * factor, self.theta)

    def point(self, t: np.ndarray) -> np.ndarray:
        """Points at parameters ``t`` (any shape), shape ``t.shape + (2,)``."""
        t = np.asarray(t, dtype=float)
        c, s = np.cos(self.theta), np.sin(self.theta)
        u = self.a1 * np.cos(t)
        v = self.a2 * np.sin(t)
        return np.stack([self.center[0] + c * u - s * v, self.center[1] + s * u + c * v],
                        axis=-1)

    def _axes_frame(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Coordinates ``(u, v)`` of points along the major and minor axes, from the centre."""
        x = np.asarray(x, dtype=float)
        dx = x[..., 0] - self.center[0]
        dy = x[..., 1] - self.center[1]
        c, s = np.cos(self.theta), np.sin(self.theta)
        return c * dx + s * dy, -s * dx + c * dy

    def parameter(self, x: np.ndarray) -> np.ndarray:
        """Parameter ``t`` in (-pi, pi] of points on (or near) the curve, shape x.shape[:-1]."""
        u, v = self._axes_frame(x)
        return np.arctan2(v / self.a2, u / self.a1)

    def interpolate_between(self, xa: np.ndarray, xb: np.ndarray,
                            fractions: np.ndarray) -> np.ndarray:
        """Points on the curve between ``xa`` and ``xb`` at parameter fractions.

        The parameter interval is the short way from ``xa`` to ``xb``.

        Parameters
        ----------
        xa, xb : ndarray, shape (n, 2)
            End points (on the curve).
        fractions : ndarray, shape (m,)
            Fractions in (0, 1) from ``xa`` to ``xb``.

        Returns
        -------
        ndarray, shape (n, m, 2)
        """
        ta = self.parameter(xa)
        tb = self.parameter(xb)
        dt = np.mod(tb - ta + np.pi, 2.0 * np.pi) - np.pi
        t = ta[:, None] + dt[:, None] * np.asarray(fractions)[None, :]
        return self.point(t)

    def contains(self, x: np.ndarray) -> np.ndarray:
        """Return True for points strictly inside the ellipse."""
        u, v = self._axes_frame(x)
        return (u / self.a1) ** 2 + (v / self.a2) ** 2 < 1.0

    @property
    def area(self) -> float:
        """Enclosed area ``pi a1 a2``."""
        return float(np.pi * self.a1 * self.a2)

    @property
    def perimeter(self) -> float:
        """Perimeter, by adaptive-free Gauss-Legendre quadrature (exact to round-off)."""
        return float(self.arc_length(np.array([2.0 * np.pi]), points=200)[0])

    def arc_length(self, t: np.ndarray, points: int = 32) -> np.ndarray:
        """Arc length from parameter 0 to ``t`` (any shape; negative ``t``: negative).

        Gauss-Legendre quadrature of ``|x'(t)|`` with ``points`` points on ``[0, t]``.
        """
        t = np.asarray(t, dtype=float)
        x, w = np.polynomial.legendre.leggauss(points)
        tt = 0.5 * t[..., None] * (x + 1.0)
        speed = np.hypot(self.a1 * np.sin(tt), self.a2 * np.cos(tt))
        return 0.5 * t * (speed @ w)


class NodalCurve:
    """A closed curve given by its Lagrange elements (the discrete membrane of a mesh).

    Used to remesh around a deformed capsule: the new mesh keeps the element vertices
    (see :class:`~pcaps.mesh.generate.PolygonSpec`), and its curved interface nodes are
    placed on this curve, which reproduces the old nodes exactly.  The parameter runs
    from 0 to ``2 pi`` counter-clockwise, ``t = 2 pi (e + s) / n`` on element ``e`` at
    local coordinate ``s`` in [0, 1].

    Parameters
    ----------
    nodes : array_like, shape (n, k+1, 2)
        Geometry nodes per element, consecutive elements counter-clockwise
        (element ``e`` ends where ``e + 1`` starts); node order per element: start vertex,
        end vertex, interior nodes (:class:`~pcaps.fem.element.LagrangeLine`).
    """

    def __init__(self, nodes):
        from pcaps.fem.element import LagrangeLine

        self.nodes = np.ascontiguousarray(nodes, dtype=float)
        n, m, _ = self.nodes.shape
        if n < 3 or np.abs(self.nodes[:, 1] - np.roll(self.nodes[:, 0], -1, axis=0)).max() \
                > 1e-12 * np.abs(self.nodes).max():
            raise ValueError("NodalCurve needs >= 3 consecutive elements of a closed curve")
        self.element = LagrangeLine(m - 1)
        self.center = tuple(self.nodes[:, 0].mean(axis=0))

    def scaled(self, factor: float) -> NodalCurve:
        """Return the curve with all lengths multiplied by ``factor``."""
        return NodalCurve(self.nodes * factor)

    def point(self, t: np.ndarray) -> np.ndarray:
        """Points at parameters ``t`` (any shape, periodic), shape ``t.shape + (2,)``."""
        t = np.asarray(t, dtype=float)
        n = len(self.nodes)
        u = np.mod(t, 2.0 * np.pi).ravel() * n / (2.0 * np.pi)
        e = np.minimum(np.floor(u).astype(int), n - 1)
        phi = self.element.tabulate(u - e)
        return np.einsum("pa,pad->pd", phi, self.nodes[e]).reshape(t.shape + (2,))

    def parameter(self, x: np.ndarray) -> np.ndarray:
        """Parameter in (-pi, pi] of the nearest element vertex of each point."""
        x = np.asarray(x, dtype=float)
        flat = x.reshape(-1, 2)
        d = np.linalg.norm(flat[:, None, :] - self.nodes[None, :, 0], axis=2)
        t = 2.0 * np.pi * np.argmin(d, axis=1) / len(self.nodes)
        return (np.mod(t + np.pi, 2.0 * np.pi) - np.pi).reshape(x.shape[:-1])

    def interpolate_between(self, xa: np.ndarray, xb: np.ndarray,
                            fractions: np.ndarray) -> np.ndarray:
        """Points on the curve between vertices ``xa`` and ``xb`` (see EllipseCurve)."""
        ta = self.parameter(xa)
        tb = self.parameter(xb)
        dt = np.mod(tb - ta + np.pi, 2.0 * np.pi) - np.pi
        t = ta[:, None] + dt[:, None] * np.asarray(fractions)[None, :]
        return self.point(t)
