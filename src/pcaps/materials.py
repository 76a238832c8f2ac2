"""The fluids of a scene and the one set of scaled units every problem uses.

Fluids
------
:class:`Fluid` is one phase (density, sound speed, shear and bulk viscosity, SI units);
:class:`Fluids` the pair outside / inside the capsule (Table 1 of the paper).  The
acoustic problem uses all four properties of each phase, the Stokes and streaming
problems the viscosities (and, inside the acoustic stress (2.11), the bulk modulus
``rho0 c0^2``).

Scales (docs/design.md 1.5)
---------------------------
Inputs are SI; inside, every problem works in the units of :class:`Scales`:

* length ``a0`` (the capsule's equal-area radius; 1 um for an empty cavity);
* viscosity ``mu`` of the outer fluid;
* slow time ``t_slow = mu a0 / Es`` (the membrane relaxation time; ``Es`` the membrane
  shear modulus), so that the membrane modulus is 1 in scaled units;
* stress ``mu / t_slow = Es / a0``, velocity ``a0 / t_slow = Es / mu``, line tension and
  energy per length ``Es``, bending modulus ``Es a0^2``;
* acoustic time ``1 / omega`` (the first-order problem has its own units: displacement
  ``u0`` and pressure ``rho_out c_out^2 u0 / a0``, see :mod:`pcaps.physics.acoustics`).

A capsule in shear without a membrane modulus of interest still has ``Es``; the capillary
number is ``Ca = mu k a0 / Es = k t_slow``, the shear rate in scaled units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Fluid:
    """Properties of one fluid phase (SI units).

    Parameters
    ----------
    density : float
        rho0 (kg/m^3).
    sound_speed : float
        c0 (m/s).
    viscosity : float
        Shear viscosity mu (Pa s).
    bulk_viscosity : float
        Bulk viscosity mu_b (Pa s).
    """

    density: float
    sound_speed: float
    viscosity: float
    bulk_viscosity: float

    @classmethod
    def from_scene(cls, scene, phase: str) -> Fluid:
        """Read ``fluid.<phase>.*`` of a scene (``phase`` is ``"inner"`` or ``"outer"``)."""
        f = f"fluid.{phase}."
        return cls(float(scene[f + "density_kg_m3"]), float(scene[f + "sound_speed_m_s"]),
                   float(scene[f + "viscosity_Pa_s"]),
                   float(scene[f + "bulk_viscosity_Pa_s"]))

    @property
    def bulk_modulus(self) -> float:
        """Adiabatic bulk modulus ``rho0 c0^2`` (Pa)."""
        return self.density * self.sound_speed**2

    def stokes_layer(self, omega: float) -> float:
        """Viscous penetration depth ``delta = sqrt(2 mu / (rho0 omega))`` (m)."""
        return float(np.sqrt(2.0 * self.viscosity / (self.density * omega)))

    def damped_wavenumber(self, omega: float) -> complex:
        """Complex wavenumber ``k = omega / c~``, ``c~^2 = c0^2 + i omega (mu_b + 4/3 mu)/rho0``."""
        c2 = self.sound_speed**2 + 1j * omega * (self.bulk_viscosity
                                                 + 4.0 / 3.0 * self.viscosity) / self.density
        return complex(omega / np.sqrt(c2))


@dataclass(frozen=True)
class Fluids:
    """The fluid outside (``outer``) and inside (``inner``) the capsule."""

    outer: Fluid
    inner: Fluid

    @classmethod
    def from_scene(cls, scene) -> Fluids:
        """Both phases of a scene (``fluid.outer.*``, ``fluid.inner.*``)."""
        return cls(Fluid.from_scene(scene, "outer"), Fluid.from_scene(scene, "inner"))

    @property
    def viscosity_ratio(self) -> float:
        """``lambda = mu_in / mu_out``."""
        return self.inner.viscosity / self.outer.viscosity


@dataclass(frozen=True)
class Scales:
    """Units of the scaled problems (module docstring); all SI.

    Parameters
    ----------
    length_m : float
        ``a0``.
    viscosity_Pa_s : float
        ``mu`` of the outer fluid.
    modulus_N_m : float
        The membrane shear modulus ``Es``.
    omega_rad_s : float
        The acoustic angular frequency (0 without sound).
    """

    length_m: float
    viscosity_Pa_s: float
    modulus_N_m: float
    omega_rad_s: float = 0.0

    @classmethod
    def from_scene(cls, scene) -> Scales:
        """Scales of a scene: ``a0`` (1 um without a capsule), ``mu_out``, ``Es``, omega."""
        kind = scene["capsule.kind"]
        length = float(scene["capsule.radius_m"]) if kind != "none" else 1e-6
        return cls(length, float(scene["fluid.outer.viscosity_Pa_s"]),
                   float(scene["membrane.shear_modulus_N_m"]),
                   float(scene.derived["omega_rad_s"]))

    @property
    def time_s(self) -> float:
        """Slow time ``mu a0 / Es`` (s)."""
        return self.viscosity_Pa_s * self.length_m / self.modulus_N_m

    @property
    def stress_Pa(self) -> float:
        """Stress ``mu / t_slow = Es / a0`` (Pa)."""
        return self.modulus_N_m / self.length_m

    @property
    def velocity_m_s(self) -> float:
        """Velocity ``a0 / t_slow = Es / mu`` (m/s)."""
        return self.modulus_N_m / self.viscosity_Pa_s

    @property
    def energy_J_m(self) -> float:
        """Energy per unit length in z (2-D membrane energies): ``Es a0`` (J/m)."""
        return self.modulus_N_m * self.length_m

    @property
    def bending_J(self) -> float:
        """Bending modulus unit ``Es a0^2`` (J)."""
        return self.modulus_N_m * self.length_m**2

    @property
    def acoustic_time_s(self) -> float:
        """``1 / omega`` (s)."""
        return 1.0 / self.omega_rad_s if self.omega_rad_s else float("inf")
