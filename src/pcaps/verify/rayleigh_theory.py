r"""Theory of Rayleigh streaming between parallel plates (issue 4) for ``pcaps verify rayleigh``.

The layer (inner) solution, its Stokes drift and flux deficit, and the exact-Stokes outer
solution of the channel; :class:`SectionTheory` gives the theory profiles at one section
from the local ``c = U conj(U')`` of the first-order core wave.

Theory (time dependence ``e^{+i omega t}``, ``<a b> = Re(a conj(b)) / 2``)
---------------------------------------------------------------------------
*Layer (inner) solution.*  Near a plate (``y`` from the plate, ``eta = y / delta``) the
first-order velocity is ``u1 = U(x) F(eta)``, ``F = 1 - exp(-(1+i) eta)``, ``U`` the
tangential core velocity amplitude; continuity with a compressible core (whose own
normal velocity vanishes at the plate, ``div v1 = dU/dx`` across the thin layer) gives
``v1 = -U' delta G``, ``G = int_0^eta (F - 1) = -(1 - exp(-(1+i) eta)) / (1 + i)``.
The Eulerian mean flow obeys ``mu d_yy u_E = d_x <p2> + rho0 R``,
``R = d_x<u1 u1> + d_y<u1 v1>`` (momentum flux ``rho0 <v1 v1>``), with the pressure
gradient set by the core, ``d_x <p2> = -rho0 R(inf)``.  With ``c = U conj(U')`` and
``u_E(0) = 0``, ``d_y u_E(inf) = 0`` (closed form; derived by
:func:`derive_layer_solution` with sympy)

``omega u_E(eta) = omega u_s + c_r a^(eta) + c_i b^(eta)`` with the deficits
``a^ = e^-eta (3/2 sin eta + 1/2 cos eta) + e^-2eta / 4`` and
``b^ = -e^-eta (cos eta - sin eta) / 2 + e^-2eta / 4`` (:func:`layer_deficits`), and the
limiting (slip) velocity

``u_s = (-3/4 Re c + 1/4 Im c) / omega``  (:func:`slip_velocity`),

Rayleigh's ``u_s = -(3 / (4 omega)) U dU/dx`` for a standing wave (``Im c = 0``).  For
``U = V cos(k X)``, ``X = x - L/2``: ``u_s = (3/8) (|V|^2 / c0) sin(2 k X)``, directed
from the velocity antinode (centre) to the velocity nodes (the end walls); with
``docs/references.md``'s ``U = v_a sin(kx)`` this is ``-(3/8)(v_a^2/c0) sin(2kx)``.

*Lagrangian versus Eulerian.*  pcaps solves the Lagrangian mean velocity ``u_L`` (the
velocity of the mean configuration, Nama, Huang & Costanzo 2017).  To second order
``u_L = u_E + u_SD`` with the Stokes drift ``u_SD = <(xi . grad) v1>``, i.e.
``u_SD_i = (omega / 2) Im(xi_j d_j conj(xi_i))``; in the layer
``omega u_SD = c_r s_a(eta) + c_i s_b(eta)``, ``s_a = (e^-2eta - e^-eta cos eta) / 2``,
``s_b = (1 + e^-2eta - e^-eta (sin eta + 2 cos eta)) / 2``.  In the core of a standing
wave ``u_SD = Im c / (2 omega)`` is nearly zero (here ~0.4 % of ``u_s``: the damped wave
carries a small travelling part), but inside the layer the drift is of order ``u_s``.
pcaps's ``u_L`` satisfies ``div u_L = 0`` and no-slip on all walls, so the **Lagrangian**
flux through every section vanishes; the Eulerian one does not, because the Eulerian
layer profile has a flux deficit.  The layer integrals (``int_0^inf``) are
``a^: 9/8``, ``b^: 1/8``, ``s_a: 0``, ``s_b - 1/2: -1/2``; so each plate's layer lacks
``D_L = (delta / omega) (9/8 c_r - 3/8 c_i)`` of Lagrangian flux against the outer
solution continued to the wall, and the outer (core) Lagrangian flow carries the flux
``Q = -2 D_L`` (``= 3 delta u_s`` for a standing wave).  The classical zero-net-flux
profile holds to leading order in ``delta / h`` only: ``Q`` adds
``(9/2) (delta / h) u_s`` (2.25 % of ``u_s`` at ``delta / h = 0.005``) at the centre.

*Outer solution.*  Slip ``u_s sin(K X)`` (``K = 2k``) on both plates and flux
``Q sin(K X)``: the Stokes streamfunction ``psi = sin(K X) g(y')``,
``y' = y - h/2``, ``g = A sinh(K y') + B y' cosh(K y')`` (odd: the same slip on both
plates), ``g'(+-h/2) = u_s`` and ``g(+-h/2) = +-Q/2``; ``u = sin(KX) g'(y')``
(:func:`stokes_shapes`, exact in ``kh``).  Its lubrication limit
``Q = 0, kh -> 0`` is ``u = -(u_s / 2) [1 - 3 (2y'/h)^2]``, i.e. docs/references.md's
``(3/16) (v_a^2/c0) sin(2kx) [1 - 3 (2y/h)^2]``.

Sources: Lord Rayleigh 1884 (Phil. Trans. 175:1); Schlichting, *Boundary-layer theory*
(limiting velocity ``-(3/(4 omega)) U U'``); Nyborg 1958 (J. Acoust. Soc. Am. 30:329,
streaming near a boundary, complex amplitudes); Hamilton, Ilinskii & Zabolotskaya 2003
(J. Acoust. Soc. Am. 113:153, standing-wave streaming in channels of arbitrary width;
not used numerically here); Nama, Huang & Costanzo 2017 (J. Fluid Mech. 825:600,
the Lagrangian mean formulation of the paper); Buhler 2009 (*Waves and mean flows*,
Stokes drift ``u_L - u_E``).  The layer solution, its integrals, the flux condition and
the outer solution were re-derived here (:func:`derive_layer_solution` checks the
closed forms; ``tests/test_rayleigh.py`` checks them against an independent numerical
integration).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: layer integrals int_0^inf of a^, b^, s_a, s_b - 1/2 (module docstring)
LAYER_INTEGRALS = (9.0 / 8.0, 1.0 / 8.0, 0.0, -0.5)


# ------------------------------------------------------------------------ theory
def slip_velocity(U, dU, omega: float):
    """Eulerian limiting velocity at the edge of a plate's Stokes layer (m/s).

    Parameters
    ----------
    U, dU : complex or ndarray
        Tangential core velocity amplitude ``U`` (m/s) and ``dU/dx`` (1/s).
    omega : float
        Angular frequency (rad/s).

    Returns
    -------
    float or ndarray
        ``u_s = (-3/4 Re c + 1/4 Im c) / omega``, ``c = U conj(dU/dx)``.
    """
    c = np.asarray(U) * np.conj(np.asarray(dU))
    return (-0.75 * c.real + 0.25 * c.imag) / omega


def layer_deficits(eta) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inner deficit shapes of one plate's layer (module docstring).

    Parameters
    ----------
    eta : array_like
        Distance from the plate over ``delta``.

    Returns
    -------
    a, b, sa, sb : ndarray
        ``omega u_E = omega u_s + c_r a + c_i b`` and ``omega u_SD = c_r sa + c_i sb``.
    """
    eta = np.asarray(eta, float)
    e1, e2 = np.exp(-eta), np.exp(-2.0 * eta)
    cs, sn = np.cos(eta), np.sin(eta)
    a = e1 * (1.5 * sn + 0.5 * cs) + 0.25 * e2
    b = -0.5 * e1 * (cs - sn) + 0.25 * e2
    sa = 0.5 * (e2 - e1 * cs)
    sb = 0.5 * (1.0 + e2 - e1 * (sn + 2.0 * cs))
    return a, b, sa, sb


def layer_solution_numeric(eta_max: float = 40.0, n: int = 40001
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Independent numerical solution of the layer problem (a check of the closed forms).

    Builds ``R(eta)`` from ``F`` and ``G`` (module docstring) for ``c = 1`` and ``c = i``
    and integrates ``u'' = 2 (R - R_inf)`` (``omega = 1``, ``u(0) = 0``,
    ``u'(inf) = 0``) with cumulative trapezoidal sums.

    Returns
    -------
    eta : ndarray
        The grid.
    u_real, u_imag : ndarray
        ``omega u_E`` for ``c = 1`` and ``c = i``.
    """
    eta = np.linspace(0.0, eta_max, n)
    lam = 1.0 + 1.0j
    E = np.exp(-lam * eta)
    F, dF = 1.0 - E, lam * E
    G = -(1.0 - E) / lam
    out = []
    for c in (1.0, 1.0j):
        # U = 1, U' = conj(c): c = U conj(U')
        U, dU = 1.0, np.conj(c)
        u1, ux = U * F, dU * F
        uy, v1, vy = U * dF, -dU * G, -dU * (F - 1.0)     # d/d eta, delta = 1
        R = 0.5 * np.real(2 * u1 * np.conj(ux) + uy * np.conj(v1) + u1 * np.conj(vy))
        d = R - R[-1]
        # u'(eta) = -2 int_eta^inf d ; u(eta) = int_0^eta u'
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (d[1:] + d[:-1]) * np.diff(eta))])
        up = -2.0 * (cum[-1] - cum)
        u = np.concatenate([[0.0], np.cumsum(0.5 * (up[1:] + up[:-1]) * np.diff(eta))])
        out.append(u)
    return eta, out[0], out[1]


def derive_layer_solution() -> dict:
    """Derive the layer solution with sympy (slow-ish: a few seconds).

    Returns
    -------
    dict
        sympy expressions ``u`` (``omega u_E(eta)``), ``u_s`` (its limit) and ``drift``
        (``omega u_SD(eta)``) in the symbols ``eta, c_r, c_i``.
    """
    import sympy as sp

    eta = sp.symbols("eta", positive=True)
    cr, ci = sp.symbols("c_r c_i", real=True)
    p, q = sp.symbols("p q")                  # exp(-(1+i) eta) and its conjugate
    c, cb = cr + sp.I * ci, cr - sp.I * ci
    lam, lamb = 1 + sp.I, 1 - sp.I
    F, Fb = 1 - p, 1 - q
    G, Gb = -(1 - p) / lam, -(1 - q) / lamb
    dF, dFb = lam * p, lamb * q

    def re(z, zb):
        return (z + zb) / 2

    def im(z, zb):
        return (z - zb) / (2 * sp.I)

    # U = 1 and U' = conj(c) (c = U conj U'), delta = omega = 1
    R = sp.Rational(1, 2) * (2 * cr * F * Fb - re(c * dF * Gb, cb * dFb * G)
                             - re(c * F * (Fb - 1), cb * Fb * (F - 1)))
    u, us = 0, 0
    for (m, n), coef in sp.Poly(sp.expand(R), p, q).terms():
        if (m, n) == (0, 0):
            continue
        alpha = m * lam + n * lamb             # the term decays like exp(-alpha eta)
        u += -2 * coef * (1 - sp.exp(-alpha * eta)) / alpha**2
        us += -2 * coef / alpha**2
    drift = sp.Rational(1, 2) * im(c * F * Fb - cb * G * dFb, cb * Fb * F - c * Gb * dF)
    sub = {p: sp.exp(-lam * eta), q: sp.exp(-lamb * eta)}
    return {"u": sp.simplify(sp.expand_complex(sp.expand(u))),
            "u_s": sp.simplify(sp.expand(us)),
            "drift": sp.simplify(sp.expand_complex(sp.expand(drift.subs(sub)))),
            "symbols": (eta, cr, ci)}


def stokes_shapes(yp, h: float, K: float) -> tuple[np.ndarray, np.ndarray]:
    """Outer profiles ``g'(y')`` of the channel mode ``psi = sin(K X) g(y')`` (exact Stokes).

    Parameters
    ----------
    yp : array_like
        ``y' = y - h/2`` (m).
    h : float
        Plate spacing (m).
    K : float
        Wavenumber of the mean flow (1/m), ``2 k``.

    Returns
    -------
    slip, flux : ndarray
        ``g'`` for unit slip and zero flux, and for zero slip and unit flux (1/m).
    """
    a = 0.5 * h
    # basis phi1 = sinh(K y') / K, phi2 = (y' cosh(K y') - sinh(K y') / K) / K^2 (the
    # cubic y'^3 / 3 as K -> 0): well conditioned for small K h
    ch, sh = np.cosh(K * a), np.sinh(K * a)
    m = np.array([[sh / K, (a * ch - sh / K) / K**2], [ch, a * sh / K]])
    yp = np.asarray(yp, float)
    out = []
    for rhs in ([0.0, 1.0], [0.5, 0.0]):
        A, B = np.linalg.solve(m, rhs)
        out.append(A * np.cosh(K * yp) + B * yp * np.sinh(K * yp) / K)
    return out[0], out[1]


def lubrication_shape(yp, h: float) -> np.ndarray:
    """Lubrication limit ``-(1/2) [1 - 3 (2y'/h)^2]`` of the unit-slip profile."""
    return -0.5 * (1.0 - 3.0 * (2.0 * np.asarray(yp, float) / h) ** 2)


@dataclass(frozen=True)
class SectionTheory:
    """Theory at one section from the local ``c = U conj(U')`` (module docstring).

    Parameters
    ----------
    c : complex
        ``U conj(dU/dx)`` of the core wave at the section (m^2/s^3).
    omega, delta, h, K : float
        Angular frequency, Stokes depth, plate spacing and ``2k``.
    """

    c: complex
    omega: float
    delta: float
    h: float
    K: float

    @property
    def slip(self) -> float:
        """Eulerian slip ``u_s`` (m/s)."""
        return float((-0.75 * self.c.real + 0.25 * self.c.imag) / self.omega)

    @property
    def core_drift(self) -> float:
        """Core Stokes drift ``Im c / (2 omega)`` (m/s)."""
        return float(0.5 * self.c.imag / self.omega)

    @property
    def flux(self) -> float:
        """Outer Lagrangian flux ``Q = -2 D_L`` (m^2/s)."""
        ia, ib, isa, isb = LAYER_INTEGRALS
        d = self.delta / self.omega * (ia * self.c.real + ib * self.c.imag
                                       + isa * self.c.real + isb * self.c.imag)
        return -2.0 * d

    def profiles(self, y) -> dict[str, np.ndarray]:
        """Theory profiles at heights ``y`` (m) from the bottom plate.

        Returns
        -------
        dict
            ``eulerian`` / ``lagrangian`` (composite, everywhere), ``outer_eulerian`` /
            ``outer_lagrangian`` (no layer terms), ``drift`` (composite ``u_SD``), and the
            leading-order Eulerian profiles ``classical_stokes`` (exact Stokes, zero
            outer flux, no core drift) and ``classical_lubrication`` (the same with
            ``kh -> 0``), both with the layer deficits of the two plates; all in m/s.
        """
        y = np.asarray(y, float)
        yp = y - 0.5 * self.h
        slip_g, flux_g = stokes_shapes(yp, self.h, self.K)
        us, sd = self.slip, self.core_drift
        outer_l = (us + sd) * slip_g + self.flux * flux_g
        outer_e = outer_l - sd
        cr, ci = self.c.real, self.c.imag
        inner_e = np.zeros_like(y)
        inner_sd = np.zeros_like(y)
        for eta in (y / self.delta, (self.h - y) / self.delta):
            a, b, sa, sb = layer_deficits(eta)
            inner_e += (cr * a + ci * b) / self.omega
            inner_sd += (cr * sa + ci * (sb - 0.5)) / self.omega
        return {"eulerian": outer_e + inner_e, "lagrangian": outer_l + inner_e + inner_sd,
                "outer_eulerian": outer_e, "outer_lagrangian": outer_l,
                "drift": sd + inner_sd, "classical_stokes": us * slip_g + inner_e,
                "classical_lubrication": us * lubrication_shape(yp, self.h) + inner_e}

