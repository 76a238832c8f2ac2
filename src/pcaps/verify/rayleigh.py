r"""Rayleigh streaming between parallel plates with B' = B (issue 4), ``pcaps verify rayleigh``.

A channel ``[0, L] x [0, h]`` of a low-viscosity fluid is driven at ``f = c0 / (2 L)`` by
its end walls ``x = 0, L`` (``xi = u0 e_x``, in phase: a half-wavelength standing wave
along x); the plates ``y = 0, h`` are at rest (``xi = 0``, no-slip, no drive:
:class:`ChannelAcoustics`).  The mean flow (3.4)-(3.5) is solved on the *whole* channel,
Stokes layers included (``domain.wall_layer_m = 0``, B' = B), with ``<v2> = 0`` on all
walls (3.10).  Its core is the classical Rayleigh streaming: two counter-rotating
cells per quarter wavelength, slip ``u_s`` along the plates, back-flow in the middle.

Parameters: water (``rho0, c0``) with both viscosities scaled by ``(delta / delta_w)^2`` so
that the Stokes depth is ``delta = 0.005 h``; ``L = 100 um``, ``h = 10 um`` (``kh = 0.31``),
``delta = 50 nm``, ``mu = 5.86e-5 Pa s``.  Corrections of relative size ``delta / h`` are
accounted for below; the separable outer solution is exact in ``kh``; the end walls are
``L / 4 = 2.5 h`` from the compared sections, and the end-wall (Papkovich-Fadle) corner
modes decay like ``exp(-4.2 x / h)`` (``< 3e-5`` there).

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

Compared, at the sections ``x = L/4`` and ``3L/4`` (``sin(K X) = -+1``), each with the
local ``c`` of the FE first-order field on the centreline (so the Stokes-layer
attenuation and the resonance detuning of the FE wave are in the reference):

* Lagrangian, outer: ``u_L = (u_s + Im c / (2 omega)) g'_slip + Q g'_flux``; Eulerian
  outer: that minus ``Im c / (2 omega)``; composite (valid everywhere): plus the layer
  deficits of both plates (``a^, b^`` for Eulerian, also ``s_a, s_b - 1/2`` for
  Lagrangian);
* the FE Eulerian velocity ``u_L - u_SD`` (``u_SD`` from the FE ``xi`` and ``grad xi``)
  and the FE ``u_L``; errors are ``max |u_FE - u_theory| / |u_s|`` over the core
  (``5 delta`` to ``h - 5 delta``) or over the whole height (layers included);
* the classical (leading-order) profiles, for the record: exact Stokes with zero
  outer flux, and the lubrication parabola (zero flux, ``kh -> 0``), both with the
  layer deficits; their error is the ``O(delta / h)`` flux term (about ``6 delta / h``
  at the centre), shown by a ``delta / h`` study (0.01, 0.005, 0.0025);
* along x (``2h <= x <= L - 2h``): at each section the FE core Lagrangian profile
  (``10 delta`` from the plates) is fitted by ``alpha g'_slip + beta g'_flux``; the
  Eulerian slip ``alpha - u_SD(core)`` against :func:`slip_velocity` of the FE wave,
  error normalized by the largest slip, and ``beta`` against ``Q``.

Meshes: gmsh's structured anisotropic wall layers (first cell ``delta/2, delta/4,
delta/8``, growth 1.5, 1.3, 1.2; the spacing along the walls is what lets the layers of
both plates fit into ``h``, 1.2-0.7 um).  Measured (2 busy cores, serial): 4.0k, 8.9k
and 19.9k cells; Lagrangian core error 3.7 %, 0.70 %, 0.32 %; Eulerian core error 5.1 %,
0.86 %, 0.89 % (the Eulerian one carries the pointwise error of ``grad xi`` in
``u_SD``); slip along x 2.8 %, 0.44 %, 0.34 %; zero-flux classical profile 3.0 %
(lubrication 3.5 %) on the two finer meshes.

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

import time
from dataclasses import dataclass, field

import numpy as np
from petsc4py import PETSc

from pcaps.fem.points import PointLocator
from pcaps.materials import Fluid
from pcaps.mesh.generate import MeshSpec
from pcaps.physics.acoustics import AcousticProblem
from pcaps.physics.stokes import StokesProblem
from pcaps.physics.stress import acoustic_stress_of
from pcaps.verify import comparison_case, convergence_case
from pcaps.verify.acoustics import MICRON, WATER, spec_mesh

L = 100e-6             #: channel length (m): half a wavelength at the drive frequency
H = 10e-6              #: plate spacing (m)
DELTA_OVER_H = 0.005   #: Stokes depth over plate spacing
U0 = 1e-11             #: end-wall displacement amplitude (m)
CORE_EDGE = 5.0        #: the core starts this many ``delta`` from a plate
FIT_EDGE = 10.0        #: profiles fitted along x start this many ``delta`` from a plate
TOLERANCE = 0.02       #: the issue's 2 %

#: layer integrals int_0^inf of a^, b^, s_a, s_b - 1/2 (module docstring)
LAYER_INTEGRALS = (9.0 / 8.0, 1.0 / 8.0, 0.0, -0.5)


def _comm(comm: PETSc.Comm | None) -> PETSc.Comm:
    return PETSc.COMM_WORLD if comm is None else comm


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


# ------------------------------------------------------------------------ set-up
def channel_fluid(delta_m: float, omega: float, base: Fluid = WATER) -> Fluid:
    """Return ``base`` with both viscosities scaled so that its Stokes depth is ``delta_m``."""
    mu = 0.5 * base.density * omega * delta_m**2
    f = mu / base.viscosity
    return Fluid(base.density, base.sound_speed, mu, base.bulk_viscosity * f)


class ChannelAcoustics(AcousticProblem):
    """First-order problem of a channel: end walls driven along x, plates at rest (collective).

    The left and right walls (``x = 0, L``) move with ``xi = u0 e_x`` (3.2); the bottom
    and top walls (the plates ``y = 0, h``) do not move, ``xi = 0`` (no-slip, no drive).
    Every DOF on the four walls is constrained, as with ``walls="cavity"``; only the
    prescribed values differ from (3.3).  The corners keep the end-wall value
    ``u0 e_x``.

    Parameters
    ----------
    mesh : pcaps.mesh.plex.Mesh
        Mesh of the channel in units of ``length_scale_m``.
    length_scale_m : float
        Mesh unit (m).
    fluid : Fluid
        The fluid.
    omega : float
        Angular frequency (rad/s).
    amplitude_m : float
        End-wall displacement amplitude u0 (m).
    prefix : str
        Options prefix of the solver.
    """

    def __init__(self, mesh, length_scale_m: float, fluid: Fluid, omega: float,
                 amplitude_m: float = U0, prefix: str = "verify_rayleigh_acoustics_"):
        super().__init__(mesh, length_scale_m, fluid, None, omega, amplitude_m,
                         walls="cavity", prefix=prefix)

    def wall_displacement(self, x: np.ndarray) -> np.ndarray:
        """Scaled wall displacement: ``e_x`` on the end walls, zero on the plates."""
        out = super().wall_displacement(x)
        out[..., 1] = 0.0
        return out


@dataclass(frozen=True)
class ChannelCase:
    """Geometry, fluid and mesh of one channel run (SI units).

    Parameters
    ----------
    delta_over_h : float
        Stokes depth over the plate spacing (sets the viscosities).
    first_cell_over_delta : float
        First cell at the walls over ``delta``.
    growth : float
        Cell growth factor away from the walls.
    bulk_size_m : float
        Requested spacing along the walls (reduced by the generator until the graded
        layers of both plates fit into ``h``).
    length_m, height_m : float
        ``L`` and ``h``.
    """

    delta_over_h: float = DELTA_OVER_H
    first_cell_over_delta: float = 0.25
    growth: float = 1.3
    bulk_size_m: float = 2e-6
    length_m: float = L
    height_m: float = H

    @property
    def omega(self) -> float:
        """Drive ``2 pi c0 / (2 L)`` (rad/s)."""
        return float(np.pi * WATER.sound_speed / self.length_m)

    @property
    def delta(self) -> float:
        """Stokes depth (m)."""
        return self.delta_over_h * self.height_m

    @property
    def fluid(self) -> Fluid:
        """Water with viscosities scaled to the Stokes depth."""
        return channel_fluid(self.delta, self.omega)

    def spec(self) -> MeshSpec:
        """Mesh spec: structured anisotropic layers at all walls, no wall strip (B' = B)."""
        h1 = self.first_cell_over_delta * self.delta
        b = self.bulk_size_m
        return MeshSpec(Lx=self.length_m, Ly=self.height_m, interface=None, wall_layer=0.0,
                        interface_size=b, interface_layer=b, interface_layer_cells=1,
                        wall_layer_thickness=h1, wall_layer_cells=1,
                        wall_grading="anisotropic", growth=self.growth, bulk_size=b)

    def describe(self) -> dict:
        """Numbers of the case for the report."""
        fl = self.fluid
        return {"L_m": self.length_m, "h_m": self.height_m, "delta_m": self.delta,
                "delta_over_h": self.delta_over_h, "kh": self.omega / WATER.sound_speed
                * self.height_m, "viscosity_Pa_s": fl.viscosity,
                "bulk_viscosity_Pa_s": fl.bulk_viscosity, "frequency_Hz":
                self.omega / (2 * np.pi), "first_cell_m": self.first_cell_over_delta
                * self.delta, "growth": self.growth, "bulk_size_m": self.bulk_size_m}


#: the three meshes of the study (first cell delta/2 .. delta/8)
MESHES = (ChannelCase(first_cell_over_delta=0.5, growth=1.5, bulk_size_m=4e-6),
          ChannelCase(first_cell_over_delta=0.25, growth=1.3, bulk_size_m=2e-6),
          ChannelCase(first_cell_over_delta=0.125, growth=1.2, bulk_size_m=1e-6))
#: delta / h of the scaling study of the classical (leading-order) theory
DELTA_STUDY = (0.01, 0.005, 0.0025)


@dataclass
class ChannelRun:
    """A solved channel (collective objects; destroy with :meth:`destroy`)."""

    case: ChannelCase
    mesh: object
    acoustics: ChannelAcoustics
    streaming: StokesProblem
    local: np.ndarray
    timings: dict = field(default_factory=dict)

    def destroy(self) -> None:
        """Free the PETSc objects (collective)."""
        self.streaming.destroy()
        self.acoustics.destroy()


def solve_channel(case: ChannelCase, comm=None) -> ChannelRun:
    """Mesh the channel, solve the acoustics and the mean flow on B' = B (collective)."""
    comm = _comm(comm)
    t0 = time.perf_counter()
    mesh = spec_mesh(case.spec(), comm)
    t1 = time.perf_counter()
    fl = case.fluid
    pb = ChannelAcoustics(mesh, MICRON, fl, case.omega)
    pb.solve()
    pb.release_factorization()          # the peak memory: not both factorizations at once
    t2 = time.perf_counter()
    st = StokesProblem(mesh, MICRON, fl.viscosity, include_wall_strip=True,
                       stress_scale_Pa=pb.mean_energy_density(),
                       prefix="verify_rayleigh_streaming_")
    res = st.solve(stress_Pa=acoustic_stress_of(pb, st.integrator))
    t3 = time.perf_counter()
    return ChannelRun(case, mesh, pb, st, res.local,
                      {"mesh_s": t1 - t0, "acoustics_s": t2 - t1, "streaming_s": t3 - t2,
                       "cells": mesh.global_num_cells(), "acoustic_dofs": pb.dofs,
                       "streaming_dofs": st.layout.global_size})


def fields_at(run: ChannelRun, points_m) -> dict[str, np.ndarray]:
    """FE ``xi``, ``grad xi``, ``u_L``, ``u_SD`` at points (m), SI units (collective)."""
    pb, st = run.acoustics, run.streaming
    ev = PointLocator(run.mesh, np.asarray(points_m, float) / MICRON)
    assert pb.solution_local is not None
    f = pb.layout.fields
    xr, gr = ev.evaluate(f["xi_re"], pb.solution_local, gradient=True)
    xi_, gi = ev.evaluate(f["xi_im"], pb.solution_local, gradient=True)
    xi = (xr + 1j * xi_) * pb.amplitude
    gxi = (gr + 1j * gi) * (pb.amplitude / MICRON)
    v, _ = ev.evaluate(st.layout.fields["v"], run.local, gradient=True)
    drift = 0.5 * pb.omega * np.imag(np.einsum("pj,pij->pi", xi, np.conj(gxi)))
    return {"xi": xi, "grad_xi": gxi, "u_L": v * st.velocity_scale, "u_SD": drift}


def _theory(run: ChannelRun, xi_c, gxi_c) -> SectionTheory:
    w = run.case.omega
    U, dU = 1j * w * xi_c[0], 1j * w * gxi_c[0, 0]
    return SectionTheory(complex(U * np.conj(dU)), w, run.case.delta, run.case.height_m,
                         2.0 * w / WATER.sound_speed)


def section_errors(run: ChannelRun, x_m: float, n_layer: int = 41, n_core: int = 81) -> dict:
    """FE profiles at ``x = x_m`` against the theory (collective).

    Errors are ``max |u_FE - u_theory| / |u_s|`` over the core (``core_*``) or the
    whole height (``full_*``).
    """
    d, h = run.case.delta, run.case.height_m
    layer = np.linspace(0.0, FIT_EDGE * d, n_layer)
    y = np.unique(np.concatenate([layer, np.linspace(FIT_EDGE * d, h - FIT_EDGE * d, n_core),
                                  h - layer, [0.5 * h]]))
    fe = fields_at(run, np.stack([np.full_like(y, x_m), y], axis=1))
    ic = int(np.argmin(np.abs(y - 0.5 * h)))
    th = _theory(run, fe["xi"][ic], fe["grad_xi"][ic])
    prof = th.profiles(y)
    uL, sd = fe["u_L"][:, 0], fe["u_SD"][:, 0]
    uE = uL - sd
    us = abs(th.slip)
    core = (y >= CORE_EDGE * d) & (y <= h - CORE_EDGE * d)

    def err(a, b, mask=None):
        diff = np.abs(a - b) if mask is None else np.abs(a - b)[mask]
        return float(np.max(diff) / us)

    return {"x_m": x_m, "slip_m_s": th.slip, "c_m2_s3": [th.c.real, th.c.imag],
            "flux_m2_s": th.flux, "core_drift_m_s": th.core_drift,
            "core_eulerian": err(uE, prof["eulerian"], core),
            "core_lagrangian": err(uL, prof["lagrangian"], core),
            "core_outer_eulerian": err(uE, prof["outer_eulerian"], core),
            "core_classical_stokes": err(uE, prof["classical_stokes"], core),
            "core_classical_lubrication": err(uE, prof["classical_lubrication"], core),
            "core_lagrangian_vs_classical": err(uL, prof["classical_stokes"], core),
            "full_eulerian": err(uE, prof["eulerian"]),
            "full_lagrangian": err(uL, prof["lagrangian"]),
            "full_drift": err(sd, prof["drift"]),
            "centre_over_slip": float(uE[ic] / th.slip),
            "centre_over_slip_theory": float(prof["eulerian"][ic] / th.slip),
            "y_m": y.tolist(), "u_L_m_s": uL.tolist(), "u_E_m_s": uE.tolist(),
            "theory_eulerian_m_s": prof["eulerian"].tolist()}


def slip_along_x(run: ChannelRun, n_x: int = 25, n_y: int = 21) -> dict:
    """Slip and outer flux along the channel from fits of the FE core profile (collective).

    At each section of ``2h <= x <= L - 2h`` the FE Lagrangian velocity at ``n_y``
    heights of the core (``FIT_EDGE delta`` from the plates) is fitted by
    ``alpha g'_slip + beta g'_flux``; the FE Eulerian slip is ``alpha - u_SD(h/2)``.
    """
    c = run.case
    h, d = c.height_m, c.delta
    xs = np.linspace(2 * h, c.length_m - 2 * h, n_x)
    ys = np.linspace(FIT_EDGE * d, h - FIT_EDGE * d, n_y)
    ys = np.concatenate([ys, [0.5 * h]])
    pts = np.array([[x, y] for x in xs for y in ys])
    fe = fields_at(run, pts)
    ny = len(ys)
    K = 2.0 * c.omega / WATER.sound_speed
    slip_g, flux_g = stokes_shapes(ys[:-1] - 0.5 * h, h, K)
    basis = np.stack([slip_g, flux_g], axis=1)
    fe_slip, th_slip, fe_flux, th_flux = [], [], [], []
    for i in range(n_x):
        blk = slice(i * ny, (i + 1) * ny)
        uL = fe["u_L"][blk, 0]
        coef, *_ = np.linalg.lstsq(basis, uL[:-1], rcond=None)
        th = _theory(run, fe["xi"][blk][-1], fe["grad_xi"][blk][-1])
        fe_slip.append(coef[0] - fe["u_SD"][blk][-1, 0])
        fe_flux.append(coef[1])
        th_slip.append(th.slip)
        th_flux.append(th.flux)
    fe_s, th_s = np.array(fe_slip), np.array(th_slip)
    fe_f, th_f = np.array(fe_flux), np.array(th_flux)
    s = np.max(np.abs(th_s))
    # the classical amplitude (3/8) |V|^2 / c0 with |V| the centre velocity amplitude
    xi_c = fields_at(run, [[0.5 * c.length_m, 0.5 * h]])["xi"][0, 0]
    v_a = c.omega * abs(xi_c)
    return {"x_m": xs.tolist(), "slip_fe_m_s": fe_s.tolist(),
            "slip_theory_m_s": th_s.tolist(), "flux_fe_m2_s": fe_f.tolist(),
            "flux_theory_m2_s": th_f.tolist(),
            "slip_error": float(np.max(np.abs(fe_s - th_s)) / s),
            "flux_error": float(np.max(np.abs(fe_f - th_f)) / np.max(np.abs(th_f))),
            "slip_amplitude_fe_m_s": float(np.max(np.abs(fe_s))),
            "slip_amplitude_theory_m_s": float(s),
            "slip_amplitude_classical_m_s": float(0.375 * v_a**2 / WATER.sound_speed),
            "v_a_m_s": float(v_a)}


def channel_row(case: ChannelCase, comm=None, along_x: bool = True) -> dict:
    """Solve one channel and measure every error (collective); the PETSc objects are freed."""
    run = solve_channel(case, comm)
    t0 = time.perf_counter()
    c = case
    sections = [section_errors(run, c.length_m / 4), section_errors(run, 3 * c.length_m / 4)]
    row = {"case": c.describe(), **run.timings, "sections": sections}
    keys = [k for k in sections[0] if k.startswith(("core_", "full_"))]
    for k in keys:
        row[k] = max(s[k] for s in sections)
    if along_x:
        row["along_x"] = slip_along_x(run)
        row["slip_error"] = row["along_x"]["slip_error"]
    row["evaluation_s"] = time.perf_counter() - t0
    row["profile_L_m_s"] = sections[0]["u_L_m_s"]
    row["profile_y_m"] = sections[0]["y_m"]
    run.destroy()
    return row


def _strip(row: dict) -> dict:
    """Return a row without its long arrays (for the JSON cases)."""
    out = {k: v for k, v in row.items()
           if k not in ("sections", "along_x", "profile_L_m_s", "profile_y_m")}
    out["slip_m_s"] = [s["slip_m_s"] for s in row["sections"]]
    out["centre_over_slip"] = [s["centre_over_slip"] for s in row["sections"]]
    out["centre_over_slip_theory"] = [s["centre_over_slip_theory"] for s in row["sections"]]
    return out


def cases_from_rows(rows: list[dict], delta_rows: list[dict] | None = None) -> list[dict]:
    """Build the study's cases from mesh rows (coarse to fine) and a delta/h study."""
    fine = rows[-1]
    per = {k: [r[k] for r in rows] for k in ("core_eulerian", "core_lagrangian",
                                            "full_eulerian", "full_lagrangian", "full_drift",
                                            "core_classical_stokes",
                                            "core_classical_lubrication", "slip_error")
           if k in fine}
    meshes = [_strip(r) for r in rows]
    cases = []
    ax = fine["along_x"]
    sec = fine["sections"]
    fit_l4 = float(np.interp(sec[0]["x_m"], ax["x_m"], ax["slip_fe_m_s"]))
    cases.append(comparison_case(
        "rayleigh_slip_amplitude", fit_l4, sec[0]["slip_m_s"], TOLERANCE,
        classical_amplitude_m_s=ax["slip_amplitude_classical_m_s"], v_a_m_s=ax["v_a_m_s"],
        per_mesh=[float(np.interp(sec[0]["x_m"], r["along_x"]["x_m"],
                                  r["along_x"]["slip_fe_m_s"])) for r in rows],
        note="Eulerian slip fitted from the FE core profile at x = L/4 vs "
             "(-3/4 Re c + 1/4 Im c)/omega of the FE wave"))
    cases.append(comparison_case(
        "rayleigh_slip_along_x", fine["slip_error"], 0.0, TOLERANCE, absolute=True,
        per_mesh=per["slip_error"], x_m=ax["x_m"], slip_fe_m_s=ax["slip_fe_m_s"],
        slip_theory_m_s=ax["slip_theory_m_s"], flux_error=ax["flux_error"],
        flux_fe_m2_s=ax["flux_fe_m2_s"], flux_theory_m2_s=ax["flux_theory_m2_s"],
        note="max_x |slip_FE - u_s| / max|u_s|, 2h <= x <= L - 2h"))
    for key, name, note in (
            ("core_eulerian", "rayleigh_profile_eulerian",
             "u_L - u_SD (FE) vs the Eulerian theory, core 5 delta .. h - 5 delta, "
             "x = L/4 and 3L/4, / |u_s|"),
            ("core_lagrangian", "rayleigh_profile_lagrangian",
             "u_L (FE) vs the Lagrangian theory, core, / |u_s|"),
            ("full_eulerian", "rayleigh_profile_eulerian_layers",
             "u_L - u_SD vs the composite Eulerian theory, 0 <= y <= h (Stokes layers "
             "included), / |u_s|"),
            ("full_lagrangian", "rayleigh_profile_lagrangian_layers",
             "u_L vs the composite Lagrangian theory, 0 <= y <= h, / |u_s|"),
            ("full_drift", "rayleigh_stokes_drift",
             "u_SD from the FE first-order field vs the layer theory, 0 <= y <= h")):
        cases.append(comparison_case(name, fine[key], 0.0, TOLERANCE, absolute=True,
                                     per_mesh=per[key], note=note,
                                     classical_stokes=fine["core_classical_stokes"],
                                     classical_lubrication=fine["core_classical_lubrication"]))
        if key == "core_eulerian":
            cases[-1]["classical_stokes_per_mesh"] = per["core_classical_stokes"]
            cases[-1]["classical_lubrication_per_mesh"] = per["core_classical_lubrication"]
            cases[-1]["meshes"] = meshes
    cases.append(comparison_case(
        "rayleigh_outer_flux", ax["flux_error"], 0.0, 0.1, absolute=True,
        per_mesh=[r["along_x"]["flux_error"] for r in rows],
        note="outer Lagrangian flux fitted from the FE core profile vs Q = -2 D_L (the "
             "O(delta/h) flux that makes the total Lagrangian flux vanish), "
             "max_x error / max_x |Q|"))
    if len(rows) > 1:
        # mesh convergence: the sampled u_L profile of each mesh against the finest
        p = [np.asarray(r["profile_L_m_s"]) for r in rows]
        y = np.asarray(fine["profile_y_m"])
        d, h = fine["case"]["delta_m"], fine["case"]["h_m"]
        core = (y >= CORE_EDGE * d) & (y <= h - CORE_EDGE * d)
        scale = abs(sec[0]["slip_m_s"])
        full = [float(np.max(np.abs(q - p[-1])) / scale) for q in p[:-1]]
        diffs = [float(np.max(np.abs(q - p[-1])[core]) / scale) for q in p[:-1]]
        case = comparison_case(
            "rayleigh_mesh_convergence", diffs[-1], 0.0, 0.5 * TOLERANCE, absolute=True,
            differences_to_finest=diffs, differences_to_finest_with_layers=full,
            first_cell_m=[r["case"]["first_cell_m"] for r in rows],
            growth=[r["case"]["growth"] for r in rows], cells=[r["cells"] for r in rows],
            note="max |u_L(mesh) - u_L(finest)| / |u_s| on the x = L/4 core profile "
                 "(1 %); with the layers (2 %)")
        case["passed"] = bool(case["passed"] and full[-1] <= TOLERANCE)
        cases.append(case)
    if delta_rows:
        dh = [r["case"]["delta_over_h"] for r in delta_rows]
        cases.append(convergence_case(
            "rayleigh_classical_delta_scaling", dh,
            [r["core_classical_stokes"] for r in delta_rows], 1.0,
            corrected_errors=[r["core_eulerian"] for r in delta_rows],
            lubrication_errors=[r["core_classical_lubrication"] for r in delta_rows],
            note="error of the leading-order (zero-flux) profile against delta/h: "
                 "O(delta/h), the Lagrangian flux condition"))
    return cases


def run(comm=None, quick: bool = False) -> list[dict]:
    """All Rayleigh-streaming cases (collective).

    Default: the three :data:`MESHES` at ``delta / h = 0.005`` and the ``delta / h``
    study on the middle mesh (about 2 minutes serial on 2 busy cores); ``quick``: the
    middle mesh alone (no refinement rows).
    """
    comm = _comm(comm)
    meshes = MESHES[1:2] if quick else MESHES
    rows = [channel_row(m, comm) for m in meshes]
    delta_rows = None
    if not quick:
        mid = MESHES[1]
        delta_rows = []
        for dh in DELTA_STUDY:
            if dh == mid.delta_over_h:
                delta_rows.append(rows[1])
            else:
                delta_rows.append(channel_row(ChannelCase(
                    delta_over_h=dh, first_cell_over_delta=mid.first_cell_over_delta,
                    growth=mid.growth, bulk_size_m=mid.bulk_size_m), comm, along_x=False))
    return cases_from_rows(rows, delta_rows)
