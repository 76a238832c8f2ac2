r"""Boundary-integral reference: a 2-D Hookean capsule in unbounded simple shear.

Model
-----
A closed membrane ``C`` separates two Newtonian fluids of the *same* viscosity ``mu``;
Stokes flow; far field ``u_inf(x) = A x`` with a constant velocity gradient ``A`` (simple
shear ``u_inf = (k y, 0)``: ``A = [[0, k], [0, 0]]``). The membrane follows Hooke's law
``tau = Es (J_c - 1)`` with no bending, where ``J_c = dl / dS`` is the stretch of the
membrane relative to its reference shape (the circle of radius ``a0`` for
:func:`simulate_shear`).

Sign convention (checked by the tests). The curve is traversed anticlockwise, ``t`` is the
unit tangent and ``n`` the outward normal. The tension pulls on the ends of a membrane
element, so the net elastic force per unit current length on the membrane is
``d(tau t)/dl``; the membrane is massless, so the fluids' traction jump balances it,
``Delta f = (sigma_out - sigma_in) . n = -d(tau t)/dl``, and the membrane pushes on the
fluid with the line force ``F = -Delta f = d(tau t)/dl``. For a pre-tensioned circle
``F = -(tau / a) n`` points inward and ``p_in - p_out = tau / a`` (Laplace). With equal
viscosities the boundary-integral equation is explicit:

.. math::

    u(x) = u_\infty(x) - \frac{1}{4 \pi \mu} \oint_C G(x, y) \cdot \Delta f(y)\, dl(y)
         = u_\infty(x) + \frac{1}{4 \pi \mu} \int_0^{2\pi} G(x, y(s)) \cdot
           \partial_s (\tau t)(s)\, ds,

with the 2-D Stokeslet ``G_ij = -delta_ij ln r + r_i r_j / r^2`` (``r = x - y``); the
line element ``dl = |x_s| ds`` cancels against ``d/dl = |x_s|^{-1} d/ds``, so the density
per unit parameter is simply ``phi = d(tau t)/ds``.

Discretisation
--------------
* ``N`` Lagrangian markers (material points) at the parameter values
  ``s_j = 2 pi j / N`` of the reference configuration; positions move with
  ``dx/dt = u(x)`` (the kinematic condition).
* Tangent, stretch ``J_c = |x_s| / |X_s|`` and ``d(tau t)/ds`` by FFT differentiation
  (the Nyquist mode of a first derivative is set to zero).
* Single layer by the Kress (1991) / Alpert-style spectral product quadrature: the
  kernel is split as ``-ln r = -ln|2 sin((s - s')/2)| - ln(r / |2 sin((s - s')/2)|)``.
  The first, singular, part is integrated exactly for the trigonometric interpolant of
  ``phi`` (``ln|2 sin(t/2)| = -sum_m cos(m t)/m``, i.e. the Fourier multiplier
  ``-pi/|m|``, applied by FFT); the remainder ``ln(r/|2 sin|)`` (diagonal limit
  ``ln|x_s|``) and ``r r / r^2`` (diagonal limit ``t t``) are smooth and periodic, and the
  trapezoidal rule integrates them with spectral accuracy. The error therefore decays
  geometrically in ``N`` for analytic curves and densities (shown by the tests).
* Time integration: classical 4th-order Runge-Kutta with a fixed step. A tension mode
  ``tau = T cos(m s)`` on a circle induces only the tangential velocity ``-T/(4 mu)``
  (derived: see :func:`circle_mode_velocity`), so a tangential marker displacement of
  mode ``m`` relaxes at the rate ``lambda_m = Es m / (4 mu a0)``. With ``m <= N/2`` the
  stiffest rate is ``Es N / (8 mu a0)`` and RK4 (real-axis stability limit 2.785) needs
  ``dt < 22.3 mu a0 / (Es N) = 3.55 mu dx / Es`` (``dx = 2 pi a0 / N``); the
  tank-treading advection adds imaginary eigenvalues up to ``|k| N / 4``.
  :func:`stable_time_step` takes ``safety`` (default 0.6) times the smaller of the two
  limits. Measured: runs at 0.95 of the estimate are stable and at 1.2 blow up (N = 64
  and 128, Ca = 0.0125 and 0.1), so the estimate is sharp (tests).
* Optional de-aliasing: an exponential filter ``exp(-alpha (|m|/(N/2))^p)`` on the
  Fourier coefficients of the marker positions after each step (``filter_order=p``,
  ``alpha = 36``, i.e. machine-precision damping of the Nyquist mode). Off by default:
  the runs reported by the tests are stable without it, and it costs accuracy (Ca = 0.1,
  N = 64, ``k t = 3``: error in D 6.6e-7 with ``p = 36`` against 6.5e-8 without).

Accuracy (measured, Ca = 0.05, ``k t = 20``): the steady ``D`` and ``theta`` of
N = 64, 96, 128, 192, 256 and of ``dt``, ``dt/2``, ``dt/4`` agree to better than 1e-8;
the area drift is 1e-8 (N = 64) to 4e-11 (N = 256). Small-Ca limit: see
:func:`small_deformation_estimate` (``D ~ (4 Ca/3)^(1/3)``, not ``D ~ Ca``).

Observables
-----------
Area, centroid and the second moments of the enclosed area from contour integrals
(spectrally accurate); the equivalent ellipse has the same moments, so with the
eigenvalues ``l1 >= l2`` of the central moment tensor ``L/B = sqrt(l1 / l2)`` and
``D = (L - B)/(L + B)``; ``theta`` is the angle of the major axis from +x, in
``(-pi/2, pi/2]``. The perimeter is ``int |x_s| ds``; the elastic energy is
``Es/2 int (J_c - 1)^2 dS``; the tank-treading angular velocity ``omega_tt`` is the
marker average of the angular velocity about the centroid, which in a steady
tank-treading state equals ``2 pi / T`` for the revolution period ``T`` of a material
point (markers are denser where they move slower); the unwrapped angle of marker 0 is
also recorded.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

RK4_REAL_STABILITY = 2.785
"""Extent of the RK4 stability region along the negative real axis."""

RK4_IMAG_STABILITY = 2.828
"""Extent of the RK4 stability region along the imaginary axis (``2 sqrt 2``)."""

FILTER_ALPHA = 36.0
"""Strength of the optional exponential filter (``exp(-36)`` ~ 2e-16 at Nyquist)."""


# ---------------------------------------------------------------------------------------
# Spectral building blocks
# ---------------------------------------------------------------------------------------


@lru_cache(maxsize=16)
def _wavenumbers(n: int) -> np.ndarray:
    """Integer wavenumbers of ``np.fft.fft`` of length ``n`` (read-only)."""
    m = np.fft.fftfreq(n, d=1.0 / n)
    m.setflags(write=False)
    return m


def spectral_derivative(f: np.ndarray, axis: int = 0) -> np.ndarray:
    """Differentiate with respect to the parameter ``s`` in ``[0, 2 pi)`` by FFT.

    Parameters
    ----------
    f : numpy.ndarray
        Real samples at ``s_j = 2 pi j / N`` along ``axis``.
    axis : int, optional
        Axis of the samples.

    Returns
    -------
    numpy.ndarray
        ``df/ds`` at the same points; the Nyquist mode (even ``N``) is dropped.
    """
    f = np.asarray(f, dtype=float)
    n = f.shape[axis]
    m = _wavenumbers(n).copy()
    if n % 2 == 0:
        m[n // 2] = 0.0
    shape = [1] * f.ndim
    shape[axis] = n
    fh = np.fft.fft(f, axis=axis)
    return np.real(np.fft.ifft(1j * m.reshape(shape) * fh, axis=axis))


@lru_cache(maxsize=16)
def _log_multiplier(n: int) -> np.ndarray:
    """Fourier multiplier ``-pi/|m|`` (``0`` for ``m = 0``) of the log-sine convolution."""
    m = np.abs(_wavenumbers(n))
    mult = np.zeros(n)
    mult[1:] = -np.pi / m[1:]
    mult.setflags(write=False)
    return mult


def log_sine_convolution(phi: np.ndarray) -> np.ndarray:
    r"""Apply ``(L phi)(s) = \int_0^{2 pi} ln|2 sin((s - s')/2)| phi(s') ds'`` spectrally.

    Exact for the trigonometric interpolant of the samples (Kress product quadrature).

    Parameters
    ----------
    phi : numpy.ndarray
        Samples at ``s_j = 2 pi j / N`` along axis 0 (any trailing shape).

    Returns
    -------
    numpy.ndarray
        ``L phi`` at the same points.
    """
    phi = np.asarray(phi, dtype=float)
    n = phi.shape[0]
    mult = _log_multiplier(n).reshape((n,) + (1,) * (phi.ndim - 1))
    return np.real(np.fft.ifft(mult * np.fft.fft(phi, axis=0), axis=0))


@lru_cache(maxsize=8)
def _log_4sin2(n: int) -> np.ndarray:
    """Matrix ``ln(4 sin^2((s_i - s_j)/2))`` with a zero diagonal (read-only)."""
    s = 2.0 * np.pi * np.arange(n) / n
    d = s[:, None] - s[None, :]
    with np.errstate(divide="ignore"):
        out = np.log(4.0 * np.sin(0.5 * d) ** 2)
    np.fill_diagonal(out, 0.0)
    out.setflags(write=False)
    return out


def single_layer(x: np.ndarray, phi: np.ndarray, mu: float,
                 xs: np.ndarray | None = None) -> np.ndarray:
    r"""Stokeslet single layer on the markers, ``(4 pi mu)^{-1} \int G(x_i, x(s)) phi(s) ds``.

    Parameters
    ----------
    x : numpy.ndarray
        Marker positions, shape ``(N, 2)``, at equispaced parameters ``s_j = 2 pi j / N``
        of a smooth closed curve.
    phi : numpy.ndarray
        Force density per unit *parameter* ``s`` (force per unit length times
        ``|x_s|``), shape ``(N, 2)``: the force exerted *on the fluid*.
    mu : float
        Viscosity.
    xs : numpy.ndarray, optional
        ``dx/ds`` if already known (computed spectrally otherwise).

    Returns
    -------
    numpy.ndarray
        Velocity at the markers, shape ``(N, 2)``.
    """
    x = np.asarray(x, dtype=float)
    phi = np.asarray(phi, dtype=float)
    n = x.shape[0]
    if xs is None:
        xs = spectral_derivative(x, axis=0)
    speed2 = np.einsum("ij,ij->i", xs, xs)
    diag = np.diag_indices(n)
    rx = np.subtract.outer(x[:, 0], x[:, 0])
    ry = np.subtract.outer(x[:, 1], x[:, 1])
    r2 = rx * rx
    r2 += ry * ry
    r2[diag] = 1.0
    # Smooth part of -ln r: -(ln r - ln|2 sin|) = -0.5 (ln r^2 - ln 4 sin^2); the -0.5 is
    # applied after the product. Diagonal limit: ln r^2 - ln 4 sin^2 -> ln |x_s|^2.
    smooth_log = np.log(r2)
    smooth_log -= _log_4sin2(n)
    smooth_log[diag] = np.log(speed2)
    # (r r / r^2) phi, with the diagonal limit (t t) phi added separately.
    proj = rx * phi[:, 0]
    proj += ry * phi[:, 1]
    proj /= r2
    proj[diag] = 0.0
    u = -0.5 * (smooth_log @ phi)
    u[:, 0] += np.einsum("ij,ij->i", rx, proj)
    u[:, 1] += np.einsum("ij,ij->i", ry, proj)
    u += (np.einsum("ij,ij->i", xs, phi) / speed2)[:, None] * xs
    u *= 2.0 * np.pi / n
    u -= log_sine_convolution(phi)
    return u / (4.0 * np.pi * mu)


def single_layer_at(points: np.ndarray, x: np.ndarray, phi: np.ndarray,
                    mu: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and pressure of the single layer at points away from the curve.

    Plain trapezoidal rule (spectrally accurate for points a few marker spacings away
    from ``C``). The Stokeslet pressure is ``p = (1/4 pi) int 2 r . phi / r^2 ds``; it
    tends to zero at infinity.

    Parameters
    ----------
    points : numpy.ndarray
        Evaluation points, shape ``(M, 2)``.
    x : numpy.ndarray
        Marker positions, shape ``(N, 2)``.
    phi : numpy.ndarray
        Force density on the fluid per unit parameter, shape ``(N, 2)``.
    mu : float
        Viscosity.

    Returns
    -------
    u : numpy.ndarray
        Velocity, shape ``(M, 2)``.
    p : numpy.ndarray
        Pressure, shape ``(M,)``.
    """
    points = np.asarray(points, dtype=float)
    n = x.shape[0]
    rx = points[:, 0, None] - x[None, :, 0]
    ry = points[:, 1, None] - x[None, :, 1]
    r2 = rx * rx + ry * ry
    proj = (rx * phi[None, :, 0] + ry * phi[None, :, 1]) / r2
    lg = -0.5 * np.log(r2)
    w = 2.0 * np.pi / n
    ux = lg @ phi[:, 0] + np.einsum("ij,ij->i", rx, proj)
    uy = lg @ phi[:, 1] + np.einsum("ij,ij->i", ry, proj)
    u = w * np.stack([ux, uy], axis=1) / (4.0 * np.pi * mu)
    p = w * 2.0 * proj.sum(axis=1) / (4.0 * np.pi)
    return u, p


def circle_mode_velocity(n: int, f_r: float, f_phi: float, a: float,
                         mu: float) -> tuple[float, float]:
    """Exact velocity on a circle loaded by a single Fourier mode (``n >= 2``).

    For the line force on the fluid ``F = f_r cos(n phi) e_r + f_phi sin(n phi) e_phi``
    on the circle of radius ``a`` in unbounded fluid of viscosity ``mu``, the velocity on
    the circle is ``u_r cos(n phi) e_r + u_phi sin(n phi) e_phi`` with

    ``u_r = a (n f_r - f_phi) / (4 mu (n^2 - 1))``,
    ``u_phi = a (n f_phi - f_r) / (4 mu (n^2 - 1))``.

    Derived from the biharmonic stream functions ``r^n, r^(n+2)`` inside and
    ``r^-n, r^(2-n)`` outside with continuous velocity and the traction jump
    ``[sigma . e_r] = -F``; a tension mode ``tau = T cos(n phi)`` (``f_r = -T/a``,
    ``f_phi = -n T/a``) gives ``u_r = 0``: no normal restoring velocity at first order.

    Parameters
    ----------
    n : int
        Mode number, at least 2.
    f_r, f_phi : float
        Amplitudes of the radial (``cos``) and tangential (``sin``) force.
    a : float
        Radius.
    mu : float
        Viscosity.

    Returns
    -------
    tuple of float
        ``(u_r, u_phi)`` amplitudes.
    """
    if n < 2:
        raise ValueError("modes 0 and 1 are not covered (pressure only / Stokes paradox)")
    c = a / (4.0 * mu * (n * n - 1))
    return c * (n * f_r - f_phi), c * (n * f_phi - f_r)


# ---------------------------------------------------------------------------------------
# Membrane mechanics and geometry
# ---------------------------------------------------------------------------------------


def reference_metric(x_ref: np.ndarray) -> np.ndarray:
    """Return the reference line element ``|X_s|`` of ``x_ref``, shape ``(N,)``."""
    xs = spectral_derivative(np.asarray(x_ref, dtype=float), axis=0)
    return np.sqrt(np.einsum("ij,ij->i", xs, xs))


def circle(n: int, radius: float, center: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Markers ``c + radius (cos s_j, sin s_j)`` at ``s_j = 2 pi j / n``, shape ``(n, 2)``."""
    s = 2.0 * np.pi * np.arange(n) / n
    return np.stack([center[0] + radius * np.cos(s), center[1] + radius * np.sin(s)], axis=1)


def ellipse(n: int, a0: float, aspect_ratio: float, orientation: float = 0.0) -> np.ndarray:
    """Markers at equal arc length on the ellipse of equal-area radius ``a0``, (n, 2).

    Semi-axes ``a0 / sqrt(alpha)`` and ``a0 sqrt(alpha)`` (``alpha = aspect_ratio``), the
    major axis at ``orientation`` from +x, centred at the origin, marker 0 at the end of
    the major axis, anticlockwise.  The arc length is inverted by Newton's method on the
    Gauss-Legendre quadrature of the line element (converged to round-off).
    """
    a1, a2 = a0 / np.sqrt(aspect_ratio), a0 * np.sqrt(aspect_ratio)
    gx, gw = np.polynomial.legendre.leggauss(64)

    def speed(t):
        return np.hypot(a1 * np.sin(t), a2 * np.cos(t))

    def arc(t):                                   # int_0^t speed, t of any shape
        tt = 0.5 * t[..., None] * (gx + 1.0)
        return 0.5 * t * (speed(tt) @ gw)

    perimeter = float(arc(np.array([2.0 * np.pi]))[0])
    target = perimeter * np.arange(n) / n
    t = 2.0 * np.pi * np.arange(n) / n
    for _ in range(50):
        step = (arc(t) - target) / speed(t)
        t = t - step
        if np.abs(step).max() < 1e-15:
            break
    c, s = np.cos(orientation), np.sin(orientation)
    u, v = a1 * np.cos(t), a2 * np.sin(t)
    return np.stack([c * u - s * v, s * u + c * v], axis=1)


def membrane_load(x: np.ndarray, metric_ref: np.ndarray,
                  Es: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hooke's-law tension and the force density it exerts on the fluid.

    Parameters
    ----------
    x : numpy.ndarray
        Marker positions, shape ``(N, 2)``.
    metric_ref : numpy.ndarray
        Reference line element ``|X_s|``, shape ``(N,)``.
    Es : float
        Membrane elastic modulus.

    Returns
    -------
    phi : numpy.ndarray
        ``d(tau t)/ds`` (force on the fluid per unit parameter), shape ``(N, 2)``.
    stretch : numpy.ndarray
        ``J_c = |x_s| / |X_s|``, shape ``(N,)``.
    tension : numpy.ndarray
        ``tau = Es (J_c - 1)``, shape ``(N,)``.
    """
    phi, stretch, tension, _ = _membrane_load(x, metric_ref, Es)
    return phi, stretch, tension


def _membrane_load(x: np.ndarray, metric_ref: np.ndarray,
                   Es: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    xs = spectral_derivative(x, axis=0)
    speed = np.sqrt(np.einsum("ij,ij->i", xs, xs))
    stretch = speed / metric_ref
    tension = Es * (stretch - 1.0)
    phi = spectral_derivative((tension / speed)[:, None] * xs, axis=0)
    return phi, stretch, tension, xs


def elastic_energy(x: np.ndarray, metric_ref: np.ndarray, Es: float) -> float:
    """Hookean elastic energy ``Es/2 int (J_c - 1)^2 dS`` (per unit depth)."""
    _, stretch, _ = membrane_load(x, metric_ref, 1.0)
    n = x.shape[0]
    return float(0.5 * Es * np.sum((stretch - 1.0) ** 2 * metric_ref) * 2.0 * np.pi / n)


@dataclass(frozen=True)
class Shape:
    """Geometric observables of a closed marker curve.

    Attributes
    ----------
    area, perimeter : float
        Enclosed area and length.
    centroid : tuple of float
        Centroid of the enclosed area.
    D : float
        Taylor deformation ``(L - B)/(L + B)`` of the equivalent ellipse.
    theta : float
        Major-axis angle from +x in ``(-pi/2, pi/2]``.
    L, B : float
        Semi-axes of the ellipse with the same area and second moments.
    """

    area: float
    perimeter: float
    centroid: tuple[float, float]
    D: float
    theta: float
    L: float
    B: float


def shape_of(x: np.ndarray) -> Shape:
    """Area, perimeter and equivalent ellipse of an anticlockwise marker curve.

    Parameters
    ----------
    x : numpy.ndarray
        Marker positions, shape ``(N, 2)``, equispaced in the parameter.

    Returns
    -------
    Shape
        The observables, from contour integrals with the trapezoidal rule.
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    w = 2.0 * np.pi / n
    xs = spectral_derivative(x, axis=0)
    perimeter = float(w * np.sqrt(np.einsum("ij,ij->i", xs, xs)).sum())
    area = float(0.5 * w * np.sum(x[:, 0] * xs[:, 1] - x[:, 1] * xs[:, 0]))
    cx = float(w * np.sum(0.5 * x[:, 0] ** 2 * xs[:, 1]) / area)
    cy = float(-w * np.sum(0.5 * x[:, 1] ** 2 * xs[:, 0]) / area)
    X = x[:, 0] - cx
    Y = x[:, 1] - cy
    mxx = w * np.sum(X ** 3 / 3.0 * xs[:, 1])
    myy = -w * np.sum(Y ** 3 / 3.0 * xs[:, 0])
    mxy = w * np.sum(0.5 * X ** 2 * Y * xs[:, 1])
    half_tr = 0.5 * (mxx + myy)
    rad = float(np.hypot(0.5 * (mxx - myy), mxy))
    l1, l2 = half_tr + rad, max(half_tr - rad, 0.0)
    ratio = np.sqrt(l2 / l1)  # B / L
    D = float((1.0 - ratio) / (1.0 + ratio))
    theta = float(0.5 * np.arctan2(2.0 * mxy, mxx - myy))
    if theta <= -0.5 * np.pi:
        theta += np.pi
    # Ellipse moments: l1 = pi L^3 B / 4, area = pi L B.
    L = float(np.sqrt(4.0 * l1 / area))
    B = float(area / (np.pi * L))
    return Shape(area=area, perimeter=perimeter, centroid=(cx, cy), D=D, theta=theta,
                 L=L, B=B)


# ---------------------------------------------------------------------------------------
# Dynamics
# ---------------------------------------------------------------------------------------


def simple_shear_gradient(k: float) -> np.ndarray:
    """Velocity gradient ``[[0, k], [0, 0]]`` of ``u_inf = (k y, 0)``."""
    return np.array([[0.0, k], [0.0, 0.0]])


def membrane_velocity(x: np.ndarray, metric_ref: np.ndarray, *, Es: float, mu: float,
                      grad: np.ndarray) -> np.ndarray:
    """Velocity of the markers: far field plus the single layer of the membrane load.

    Parameters
    ----------
    x, metric_ref : numpy.ndarray
        Marker positions ``(N, 2)`` and reference line element ``(N,)``, as for
        :func:`membrane_load`.
    Es : float
        Membrane elastic modulus (``0``: a passive material line).
    mu : float
        Viscosity of both fluids.
    grad : numpy.ndarray
        Far-field velocity gradient ``A`` (``u_inf = A x``), shape ``(2, 2)``.

    Returns
    -------
    numpy.ndarray
        ``dx/dt``, shape ``(N, 2)``.
    """
    u = x @ np.asarray(grad, dtype=float).T
    if Es != 0.0:
        phi, _, _, xs = _membrane_load(x, metric_ref, Es)
        u = u + single_layer(x, phi, mu, xs=xs)
    return u


def stable_time_step(*, Es: float, mu: float, a0: float, N: int, k: float = 0.0,
                     safety: float = 0.6) -> float:
    """Return a fixed RK4 step from the membrane-stiffness and tank-treading limits.

    ``dt = safety * min(2.785 * 8 mu a0 / (Es N), 2.828 * 4 / (|k| N))``: the first
    term is the real-axis limit for the stiffest tangential relaxation rate
    ``Es N / (8 mu a0)``, the second the imaginary-axis limit for the advection of the
    highest mode by a rotation at rate ``|k|/2``.

    Parameters
    ----------
    Es, mu, a0 : float
        Membrane modulus, viscosity and reference radius.
    N : int
        Number of markers.
    k : float, optional
        Shear rate.
    safety : float, optional
        Fraction of the stability limit.

    Returns
    -------
    float
        The time step.
    """
    limits = []
    if Es > 0.0:
        limits.append(RK4_REAL_STABILITY * 8.0 * mu * a0 / (Es * N))
    if k != 0.0:
        limits.append(RK4_IMAG_STABILITY * 4.0 / (abs(k) * N))
    if not limits:
        raise ValueError("no time scale: give Es > 0 or k != 0, or pass dt")
    return safety * min(limits)


def _filter_factors(n: int, order: int | None) -> np.ndarray | None:
    if order is None:
        return None
    m = np.abs(_wavenumbers(n)) / (n // 2)
    return np.exp(-FILTER_ALPHA * m ** order)[:, None]


@dataclass
class ShearResult:
    """Time series and steady values of a boundary-integral capsule run.

    Attributes
    ----------
    t : numpy.ndarray
        Recorded times (s or model units).
    D, theta, area, perimeter, energy, omega_tt, marker_angle : numpy.ndarray
        Taylor deformation, inclination (rad), enclosed area, perimeter, elastic energy,
        marker-averaged tank-treading angular velocity (rad per time unit, negative for
        clockwise), and the unwrapped polar angle of marker 0 about the centroid.
    max_abs_stretch : numpy.ndarray
        ``max |J_c - 1|`` per record.
    steady_D, steady_theta, steady_omega_tt : float
        Averages over the last ``steady_window`` (in units of ``1/|k|``).
    steady_reached : bool
        Whether ``|dD/d(kt)|`` and ``|dtheta/d(kt)|`` (least-squares slopes over the
        last window) are both below ``steady_tol``.
    t_steady : float
        First record time at which the criterion held (``nan`` if never).
    drift_D, drift_theta : float
        The final slopes, per unit ``k t``.
    area_drift : float
        ``max |A(t) - A(0)| / A(0)``.
    Ca, Es, mu, k, a0 : float
        Parameters.
    N : int
        Number of markers.
    dt : float
        Time step.
    n_steps : int
        Steps taken.
    runtime_s : float
        Wall time.
    x : numpy.ndarray
        Final marker positions, shape ``(N, 2)``.
    """

    t: np.ndarray
    D: np.ndarray
    theta: np.ndarray
    area: np.ndarray
    perimeter: np.ndarray
    energy: np.ndarray
    omega_tt: np.ndarray
    marker_angle: np.ndarray
    max_abs_stretch: np.ndarray
    steady_D: float
    steady_theta: float
    steady_omega_tt: float
    steady_reached: bool
    t_steady: float
    drift_D: float
    drift_theta: float
    area_drift: float
    Ca: float
    Es: float
    mu: float
    k: float
    a0: float
    N: int
    dt: float
    n_steps: int
    runtime_s: float
    x: np.ndarray = field(repr=False)


def _slope(t: np.ndarray, y: np.ndarray) -> float:
    if t.size < 2 or np.ptp(t) == 0.0:
        return 0.0
    return float(np.polyfit(t, y, 1)[0])


class _Recorder:
    """The observables of a run, record by record, and the steady-state rule over them.

    ``metric_ref`` (``|X_s|``) and ``Es`` give the elastic energy; ``time_unit``,
    ``steady_window``, ``steady_tol`` and ``callback`` are those of :func:`simulate`.
    """

    KEYS = ("t", "D", "theta", "area", "perimeter", "energy", "omega", "angle", "stretch")

    def __init__(self, metric_ref: np.ndarray, Es: float, time_unit: float,
                 steady_window: float, steady_tol: float,
                 callback: Callable[[float, np.ndarray], None] | None) -> None:
        self.metric_ref, self.Es, self.callback = metric_ref, Es, callback
        self.time_unit, self.steady_window, self.steady_tol = (time_unit, steady_window,
                                                               steady_tol)
        self.rec: dict[str, list[float]] = {key: [] for key in self.KEYS}
        self._last_angle = [0.0, 0.0]  # raw previous angle, accumulated unwrapped angle

    def record(self, tc: float, y: np.ndarray, u: np.ndarray) -> None:
        """Record the observables of the markers ``y`` moving with ``u`` at time ``tc``."""
        rec, last_angle, metric_ref = self.rec, self._last_angle, self.metric_ref
        n = y.shape[0]
        sh = shape_of(y)
        c = np.array(sh.centroid)
        d = y - c
        rr = np.einsum("ij,ij->i", d, d)
        omega = float(np.mean((d[:, 0] * u[:, 1] - d[:, 1] * u[:, 0]) / rr))
        ang = float(np.arctan2(d[0, 1], d[0, 0]))
        if rec["t"]:
            last_angle[1] += (ang - last_angle[0] + np.pi) % (2.0 * np.pi) - np.pi
        else:
            last_angle[1] = ang
        last_angle[0] = ang
        _, stretch, _ = membrane_load(y, metric_ref, 1.0)
        rec["t"].append(tc)
        rec["D"].append(sh.D)
        rec["theta"].append(sh.theta)
        rec["area"].append(sh.area)
        rec["perimeter"].append(sh.perimeter)
        rec["energy"].append(float(0.5 * self.Es * np.sum((stretch - 1.0) ** 2 * metric_ref)
                                   * 2.0 * np.pi / n))
        rec["omega"].append(omega)
        rec["angle"].append(last_angle[1])
        rec["stretch"].append(float(np.max(np.abs(stretch - 1.0))))
        if self.callback is not None:
            self.callback(tc, y)

    def steady_state(self) -> tuple[bool, float, float, np.ndarray]:
        """Return whether the rule holds, the slopes of ``D`` and ``theta``, the window."""
        tt = np.asarray(self.rec["t"]) / self.time_unit
        sel = tt >= tt[-1] - self.steady_window - 1e-12
        sD = _slope(tt[sel], np.asarray(self.rec["D"])[sel])
        sth = _slope(tt[sel], np.asarray(self.rec["theta"])[sel])
        ok = bool(tt[-1] - tt[0] >= self.steady_window and abs(sD) < self.steady_tol
                  and abs(sth) < self.steady_tol)
        return ok, sD, sth, sel


def _rk4_step(rhs: Callable[[np.ndarray], np.ndarray], x: np.ndarray, k1: np.ndarray,
              h: float) -> np.ndarray:
    """Advance ``dx/dt = rhs(x)`` by one classical RK4 step ``h`` (``k1 = rhs(x)``)."""
    k2 = rhs(x + 0.5 * h * k1)
    k3 = rhs(x + 0.5 * h * k2)
    k4 = rhs(x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _shear_result(recorder: _Recorder, x: np.ndarray, t_steady: float, n_steps: int,
                  t0_wall: float, *, Ca: float, Es: float, mu: float, k: float,
                  a0: float, dt: float) -> ShearResult:
    """Build the :class:`ShearResult` from the records (steady values over the last window)."""
    ok, sD, sth, sel = recorder.steady_state()
    arr = {key: np.asarray(val) for key, val in recorder.rec.items()}
    area0 = arr["area"][0]
    return ShearResult(
        t=arr["t"], D=arr["D"], theta=arr["theta"], area=arr["area"],
        perimeter=arr["perimeter"], energy=arr["energy"], omega_tt=arr["omega"],
        marker_angle=arr["angle"], max_abs_stretch=arr["stretch"],
        steady_D=float(arr["D"][sel].mean()), steady_theta=float(arr["theta"][sel].mean()),
        steady_omega_tt=float(arr["omega"][sel].mean()), steady_reached=ok,
        t_steady=t_steady, drift_D=sD, drift_theta=sth,
        area_drift=float(np.max(np.abs(arr["area"] - area0)) / abs(area0)),
        Ca=Ca, Es=Es, mu=mu, k=k, a0=a0, N=x.shape[0], dt=dt, n_steps=n_steps,
        runtime_s=time.perf_counter() - t0_wall, x=x)


def simulate(x0: np.ndarray, x_ref: np.ndarray, *, Es: float, mu: float, grad: np.ndarray,
             t_end: float, dt: float, record_every: int = 1,
             time_unit: float = 1.0, steady_window: float = 2.0, steady_tol: float = 1e-5,
             stop_when_steady: bool = False, filter_order: int | None = None,
             Ca: float = float("nan"), a0: float = float("nan"),
             k: float = float("nan"),
             callback: Callable[[float, np.ndarray], None] | None = None) -> ShearResult:
    """Integrate ``dx/dt = u(x)`` for the markers with fixed-step RK4.

    Parameters
    ----------
    x0 : numpy.ndarray
        Initial marker positions, shape ``(N, 2)``, anticlockwise.
    x_ref : numpy.ndarray
        Stress-free reference configuration of the same material points.
    Es, mu : float
        Membrane modulus and viscosity.
    grad : numpy.ndarray
        Far-field velocity gradient, shape ``(2, 2)``.
    t_end, dt : float
        Final time and step (the last step is shortened to land on ``t_end``).
    record_every : int, optional
        Record the observables every this many steps (and at the end).
    time_unit : float, optional
        Time unit of the steady-state rule (``1/|k|`` for shear).
    steady_window : float, optional
        Length of the averaging window, in ``time_unit``.
    steady_tol : float, optional
        Tolerance on ``|dD/dt|`` and ``|dtheta/dt|`` per ``time_unit``.
    stop_when_steady : bool, optional
        Stop at the first record where the rule holds (after one window).
    filter_order : int or None, optional
        Order ``p`` of the exponential position filter; ``None`` disables it.
    Ca, a0, k : float, optional
        Stored in the result for reference.
    callback : callable, optional
        Called as ``callback(t, x)`` at every record.

    Returns
    -------
    ShearResult
        The recorded time series and steady values.
    """
    t0_wall = time.perf_counter()
    x = np.array(x0, dtype=float)
    metric_ref = reference_metric(x_ref)
    grad = np.asarray(grad, dtype=float)
    filt = _filter_factors(x.shape[0], filter_order)

    def rhs(y: np.ndarray) -> np.ndarray:
        return membrane_velocity(y, metric_ref, Es=Es, mu=mu, grad=grad)

    recorder = _Recorder(metric_ref, Es, time_unit, steady_window, steady_tol, callback)
    t = 0.0
    n_steps_total = int(np.ceil(t_end / dt - 1e-9))
    k1 = rhs(x)
    recorder.record(t, x, k1)
    t_steady = float("nan")
    step = 0
    while step < n_steps_total:
        x = _rk4_step(rhs, x, k1, min(dt, t_end - t))
        if filt is not None:
            x = np.real(np.fft.ifft(filt * np.fft.fft(x, axis=0), axis=0))
        step += 1
        t = t_end if step == n_steps_total else step * dt
        if not np.all(np.isfinite(x)):
            raise FloatingPointError(f"marker positions blew up at t = {t:g} (dt = {dt:g}); "
                                     "reduce dt")
        k1 = rhs(x)
        if step % record_every == 0 or step == n_steps_total:
            recorder.record(t, x, k1)
            ok, _, _, _ = recorder.steady_state()
            if ok and np.isnan(t_steady):
                t_steady = t
                if stop_when_steady:
                    break
    return _shear_result(recorder, x, t_steady, step, t0_wall, Ca=Ca, Es=Es, mu=mu, k=k,
                         a0=a0, dt=dt)


def simulate_shear(Ca: float, a0: float = 1.0, mu: float = 1.0, k: float = 1.0,
                   N: int = 128, t_end: float | None = None, dt: float | None = None,
                   record_every: int | None = None, *, safety: float = 0.6,
                   steady_window: float = 2.0, steady_tol: float = 1e-5,
                   stop_when_steady: bool = False, filter_order: int | None = None,
                   initial_radius: float | None = None, aspect_ratio: float = 1.0,
                   orientation: float = 0.0) -> ShearResult:
    """Simulate a Hookean capsule in the shear ``u_inf = (k y, 0)``.

    The stress-free reference is the circle of radius ``a0`` centred at the origin (or,
    with ``aspect_ratio < 1``, the :func:`ellipse` of equal-area radius ``a0``, which
    is also the initial shape);
    ``Es = mu k a0 / Ca``. Steady-state rule: over the last ``steady_window / k`` of the
    run the least-squares slopes of ``D`` and ``theta`` against ``k t`` must both be below
    ``steady_tol`` (default ``1e-5`` per unit ``k t``); ``steady_D`` and ``steady_theta``
    are the means over that window (reported even when the rule fails, with
    ``steady_reached = False``).

    Parameters
    ----------
    Ca : float
        Capillary number ``mu k a0 / Es`` (``inf``: tension-free material line).
    a0, mu, k : float, optional
        Reference radius, viscosity and shear rate.
    N : int, optional
        Number of markers (even).
    t_end : float, optional
        Final time; default ``20 / k``.
    dt : float, optional
        Time step; default :func:`stable_time_step` with ``safety``.
    record_every : int, optional
        Steps between records; default so that records are ``~0.02 / k`` apart.
    safety : float, optional
        Fraction of the stability limit for the default ``dt``.
    steady_window, steady_tol : float, optional
        Steady-state rule (in units of ``1/k``).
    stop_when_steady : bool, optional
        End the run once the rule holds.
    filter_order : int or None, optional
        Order of the optional exponential de-aliasing filter (off by default).
    initial_radius : float, optional
        Start from a uniformly inflated circle of this radius (default ``a0``).
    aspect_ratio, orientation : float, optional
        Elliptical rest shape (stress-free initial shape): ``alpha0 = a2 / a1`` and the
        angle of its major axis from +x.

    Returns
    -------
    ShearResult
        Time series and steady values.
    """
    if k == 0.0:
        raise ValueError("simple shear needs k != 0; use simulate() for other flows")
    Es = 0.0 if np.isinf(Ca) else mu * k * a0 / Ca
    if t_end is None:
        t_end = 20.0 / abs(k)
    if dt is None:
        dt = stable_time_step(Es=Es, mu=mu, a0=a0, N=N, k=k, safety=safety)
    if record_every is None:
        record_every = max(1, int(round(0.02 / (abs(k) * dt))))
    x_ref = circle(N, a0) if aspect_ratio == 1.0 else ellipse(N, a0, aspect_ratio,
                                                                  orientation)
    x0 = x_ref if initial_radius is None else circle(N, initial_radius)
    return simulate(x0, x_ref, Es=Es, mu=mu, grad=simple_shear_gradient(k), t_end=t_end,
                    dt=dt, record_every=record_every, time_unit=1.0 / abs(k),
                    steady_window=steady_window, steady_tol=steady_tol,
                    stop_when_steady=stop_when_steady, filter_order=filter_order,
                    Ca=Ca, a0=a0, k=k)


def small_deformation_estimate(Ca: float) -> tuple[float, float]:
    """Leading-order weakly nonlinear steady ``D`` and ``theta`` for small ``Ca``.

    Derived here (not from a published source) and confirmed by this solver. For a
    bending-free Hookean circle a tension mode gives no normal velocity at first order
    (:func:`circle_mode_velocity`) and an area-preserving elliptical mode can be
    isometric, so there is no linear restoring force and ``D ~ Ca`` does not hold. At
    leading order the first-order tension ``-2 mu k a0 sin 2 phi`` only cancels the
    tangential straining; the shape is held by the mean tension
    ``tau_0 = Es (P / (2 pi a0) - 1) = (3/4) Es D^2`` (perimeter excess of an
    area-preserving mode-2 shape), whose normal velocity on ``r = a(1 + D cos 2 chi)`` is
    ``-tau_0 D / (2 mu) cos 2 chi`` (tested). Balancing it and the tank-treading term
    (membrane angular velocity ``-k/2``) against the strain ``(k a/2) sin 2 phi``:
    ``D^3 = (4/3) Ca sin 2 theta`` and ``cos 2 theta = 2 D``, so to leading order

    ``D = (4 Ca / 3)^(1/3)``, ``theta = pi/4 - D``.

    Measured against the full solution: ``D / (4 Ca/3)^(1/3)`` = 0.9974, 0.9945, 0.9888,
    0.973, 0.960, 0.941, 0.912 for Ca = 3e-4, 1e-3, 3e-3, 0.0125, 0.025, 0.05, 0.1,
    i.e. ``1 - 0.43 D^2`` approximately.

    Parameters
    ----------
    Ca : float
        Capillary number ``mu k a0 / Es``.

    Returns
    -------
    tuple of float
        ``(D, theta)`` at leading order.
    """
    D = (4.0 * Ca / 3.0) ** (1.0 / 3.0)
    return D, 0.25 * np.pi - D
