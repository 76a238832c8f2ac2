"""The empty cubic cavity's first-order field against the exact viscous standing waves.

``pcaps verify cavity3d``.  The cube ``[0, L]^3`` (L = 100 um, water of the paper's
Table 1) with its x walls moving as ``u0 e_x`` and its y walls as ``u0 e^{i phi} e_y``
(phi = 15 pi/64), the z walls at rest, every wall a *slip* wall (the normal displacement
given, no tangential traction).  Then the superposition of the two 1-D viscous standing
waves,

``xi = u0 (f(x), e^{i phi} f(y), 0)``, ``f(s) = cos(k (s - L/2)) / cos(k L / 2)``,
``k^2 = rho omega^2 / (rho c^2 + i omega (mu_b + 4/3 mu))``,

is the exact solution of (2.8)-(2.9) (the viscous stress of a 1-D wave has no shear, so
the slip walls are traction-free exactly), and ``p1 = -rho c^2 div(xi)``.  Checked
(:class:`pcaps.physics.acoustics3d.Acoustics3D`, P2/P1, Kuhn meshes):

* off resonance (``f = 0.8 c/(2L)``): the relative L2 errors of ``xi`` and ``p1``
  converge; ``p1`` at its optimal rate 2, ``xi`` at 2.3-2.4, between the rate 2 of its
  gradient and the rate 3 of its interpolant: where the mesh is much coarser than the
  Stokes layer (here everywhere: ``h >> delta``) the solenoidal part of the discrete
  displacement is controlled only by the inertia term, and it carries an error of the
  same size in every component (``xi_z`` included, zero in the exact solution);
* at the drive of the paper, ``c/(2L)``: without the walls' Stokes layers only the bulk
  damps the resonance, the exact pressure amplitude is 21.6 MPa for ``u0 = 1e-11 m``,
  and the discretization error is amplified by the quality factor: the maximum
  pressure on the finest mesh is compared with the exact one.
"""

from __future__ import annotations

import numpy as np

from pcaps.fem.assemble3d import TetIntegrator
from pcaps.materials import Fluid
from pcaps.mesh.tetra import TetMesh
from pcaps.physics.acoustics3d import Acoustics3D, Wall
from pcaps.verify import comparison_case, convergence_case

#: the cavity (mesh units: um) and its fluid (the outer fluid of the paper's Table 1)
SIDE_UM = 100.0
WATER = Fluid(998.0, 1495.0, 0.89e-3, 2.47e-3)
PHASE = 15 * np.pi / 64
U0_M = 1e-11
SIZES = (2, 4, 6, 8)
QUICK_SIZES = (2, 3, 4)
RESONANCE_SIZE = 8


def resonance_Hz(fluid: Fluid = WATER, side_um: float = SIDE_UM) -> float:
    """Return the half-wavelength drive frequency ``c / (2 L)``."""
    return fluid.sound_speed / (2.0 * side_um * 1e-6)


def slip_walls(phase: float = PHASE) -> dict[int, Wall]:
    """Return the six walls of the driven cube, all slip (``Face Sets`` tags 1-6)."""
    y = complex(np.exp(1j * phase))
    return {1: Wall(0, 1.0, "slip"), 2: Wall(0, 1.0, "slip"), 3: Wall(1, y, "slip"),
            4: Wall(1, y, "slip"), 5: Wall(2, 0.0, "slip"), 6: Wall(2, 0.0, "slip")}


def exact_field(frequency_Hz: float, phase: float = PHASE, fluid: Fluid = WATER,
                side: float = SIDE_UM):
    """Callables ``xi(x) -> (..., 3)`` and ``p(x)`` (units of u0 and p_ref) of the cube."""
    k = fluid.damped_wavenumber(2 * np.pi * frequency_Hz) * 1e-6      # 1/um
    rot = np.exp(1j * phase)

    def xi(x):
        fx = np.cos(k * (x[..., 0] - side / 2)) / np.cos(k * side / 2)
        fy = rot * np.cos(k * (x[..., 1] - side / 2)) / np.cos(k * side / 2)
        return np.stack([fx, fy, 0 * fx], axis=-1)

    def p(x):
        return k * (np.sin(k * (x[..., 0] - side / 2))
                    + rot * np.sin(k * (x[..., 1] - side / 2))) / np.cos(k * side / 2)

    return xi, p


def solve_cavity(n: int, frequency_Hz: float, comm=None, degree: int = 2) -> dict:
    """Solve the slip cube on ``n^3`` cubes; relative errors and the pressure maximum."""
    mesh = TetMesh.box(n, comm=comm, upper=(SIDE_UM,) * 3)
    ac = Acoustics3D(mesh, WATER, frequency_Hz, slip_walls(), 1e-6, degree=degree,
                     prefix="verify_cavity3d_")
    loc = ac.solve()
    ci = TetIntegrator(ac.layout, 2 * degree + 2)
    xq, _, _ = ci.geometry()
    xi = ci.evaluate("xi_re", loc) + 1j * ci.evaluate("xi_im", loc)
    p = (ci.evaluate("p_re", loc) + 1j * ci.evaluate("p_im", loc))[..., 0]
    exi, ep = exact_field(frequency_Hz)
    ex, epq = exi(xq), ep(xq)
    mcomm = mesh.comm.tompi4py()
    pmax = mcomm.allreduce(float(np.abs(p).max()) if p.size else 0.0, op=_max())
    pmax_exact = mcomm.allreduce(float(np.abs(epq).max()) if p.size else 0.0, op=_max())
    out = {
        "xi_error": float(np.sqrt(ci.integrate(np.sum(np.abs(xi - ex) ** 2, -1))
                                  / ci.integrate(np.sum(np.abs(ex) ** 2, -1)))),
        "p_error": float(np.sqrt(ci.integrate(np.abs(p - epq) ** 2)
                                 / ci.integrate(np.abs(epq) ** 2))),
        "xi_z_norm": float(np.sqrt(ci.integrate(np.abs(xi[..., 2]) ** 2)
                                   / ci.integrate(np.sum(np.abs(ex) ** 2, -1)))),
        "p_max_Pa": pmax * ac.pressure_scale_Pa(U0_M),
        "p_max_exact_Pa": pmax_exact * ac.pressure_scale_Pa(U0_M),
        "unknowns": ac.layout.global_size, "h": SIDE_UM / n,
    }
    ac.destroy()
    mesh.destroy()
    return out


def _max():
    from mpi4py import MPI

    return MPI.MAX


def run(comm=None, quick: bool = False) -> list[dict]:
    """Run the slip cube off resonance (rates) and at ``c/(2L)`` (collective)."""
    sizes = QUICK_SIZES if quick else SIZES
    off = 0.8 * resonance_Hz()
    res = [solve_cavity(n, off, comm) for n in sizes]
    h = [r["h"] for r in res]
    extra: dict = {"unknowns": [r["unknowns"] for r in res], "frequency_Hz": off,
             "xi_z_norm": [r["xi_z_norm"] for r in res]}
    cases = [
        convergence_case("cavity3d_off_resonance_xi_L2", h, [r["xi_error"] for r in res],
                         2.0, norm="L2", scale=[1.0] * len(h), **extra),
        convergence_case("cavity3d_off_resonance_p1_L2", h, [r["p_error"] for r in res],
                         2.0, norm="L2", scale=[1.0] * len(h), **extra),
    ]
    if not quick:
        r = solve_cavity(RESONANCE_SIZE, resonance_Hz(), comm)
        cases.append(comparison_case(
            "cavity3d_resonance_p1_max", r["p_max_Pa"], r["p_max_exact_Pa"], 0.02,
            xi_error=r["xi_error"], p_error=r["p_error"], unknowns=r["unknowns"],
            n=RESONANCE_SIZE, frequency_Hz=resonance_Hz()))
    return cases
