r"""The channel of ``pcaps verify rayleigh``: set-up, solve and measurement (collective).

The channel ``[0, L] x [0, h]`` of the study (:mod:`pcaps.verify.rayleigh`):
:class:`ChannelAcoustics` drives its end walls ``x = 0, L`` along x and holds the plates
``y = 0, h`` at rest; :func:`solve_channel` solves the first-order field and then the mean
flow on the whole channel (``domain.wall_layer_m = 0``, B' = B); :func:`section_errors`
and :func:`slip_along_x` compare the FE profiles with
:class:`pcaps.verify.rayleigh_theory.SectionTheory`; :func:`channel_row` does all three.

Parameters: water (``rho0, c0``) with both viscosities scaled by ``(delta / delta_w)^2`` so
that the Stokes depth is ``delta = 0.005 h``; ``L = 100 um``, ``h = 10 um`` (``kh = 0.31``),
``delta = 50 nm``, ``mu = 5.86e-5 Pa s``.  Corrections of relative size ``delta / h`` are
in the theory (:mod:`pcaps.verify.rayleigh_theory`); the separable outer solution is
exact in ``kh``; the end walls are ``L / 4 = 2.5 h`` from the compared sections, and the
end-wall (Papkovich-Fadle) corner modes decay like ``exp(-4.2 x / h)`` (``< 3e-5``
there).

Meshes: gmsh's structured anisotropic wall layers at all four walls (:meth:`ChannelCase.spec`,
no wall strip); the study's three are :data:`pcaps.verify.rayleigh.MESHES`.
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
from pcaps.verify.acoustics import MICRON, WATER, spec_mesh
from pcaps.verify.rayleigh_theory import SectionTheory, stokes_shapes

L = 100e-6             #: channel length (m): half a wavelength at the drive frequency
H = 10e-6              #: plate spacing (m)
DELTA_OVER_H = 0.005   #: Stokes depth over plate spacing
U0 = 1e-11             #: end-wall displacement amplitude (m)
CORE_EDGE = 5.0        #: the core starts this many ``delta`` from a plate
FIT_EDGE = 10.0        #: profiles fitted along x start this many ``delta`` from a plate


def _comm(comm: PETSc.Comm | None) -> PETSc.Comm:
    return PETSc.COMM_WORLD if comm is None else comm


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

