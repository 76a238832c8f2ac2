"""Verification of the first-order viscous acoustics (issue 3), ``pcaps verify acoustics``.

Cases (docs/design.md section 5 shapes):

* ``acoustics_1d_xi_L2`` / ``acoustics_1d_p1_L2``: the exact 1-D solution with bulk
  damping of ``docs/references.md`` on a rectangle with symmetry walls at the bottom and top,
  ``xi`` (P3) L2 rate >= 3.8 and ``p1`` (P2) L2 rate >= 2.8 on >= 3 meshes (water at
  ``0.75 c/(2L)``, off resonance, so that the mesh and not the damping sets the error);
* ``acoustics_resonance_*``: the default 100 um cavity, empty and with the Table 1
  capsule, ``phi = 0`` and ``pi/2``, on 3 resolutions of the wall boundary layer (first
  cell ``delta/2, delta/4, delta/8``); the two finest within 0.5%;
* ``acoustics_stokes_layer``: the tangential displacement across the bottom wall's
  Stokes layer against ``1 - exp(-(1+i) y/delta)`` within 1%;
* ``acoustics_sweep_*``: a frequency sweep around ``c_out/(2L)`` of the empty cavity;
  a Lorentzian fitted to ``|p1|^2`` at the left wall gives the resonance frequency,
  the quality factor and the peak amplitude, compared with the estimate
  ``1/Q = omega (mu_b + 4/3 mu)/(rho0 c0^2) + delta/L``, the boundary-layer shift
  ``-f delta/(2L)`` and the peak wall pressure ``(4Q/pi) rho0 c0 omega u0``;
* ``acoustics_phi0_nodal_line``: ``phi = 0``, ``|p1|`` on ``y - L/2 = -(x - L/2)`` is
  ~0 compared with the diagonal; ``acoustics_phi90_center`` and
  ``acoustics_phi90_rotation``: ``phi = pi/2``, ``|p1|`` ~0 at the centre and the
  phase of ``p1`` winds once around it (a rotating pattern);
* ``acoustics_ranks``: the solve on the study's communicator against ``COMM_SELF``
  (1e-10 relative; meaningful under ``mpirun -n 2``).

The cavity cases solve the first-order problem of the
:class:`~pcaps.problem.CapsuleProblem` that ``pcaps run`` builds for the scene (lengths
in units of ``a0`` with a capsule, 1 um without, docs/design.md 1.5); the 1-D problem is the
acoustic block alone, in units of 1 um.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from petsc4py import PETSc

from pcaps.materials import Fluid
from pcaps.mesh import build
from pcaps.mesh.build import MeshFiles
from pcaps.mesh.curve import EllipseCurve
from pcaps.mesh.generate import MeshSpec
from pcaps.mesh.plex import Mesh
from pcaps.physics.acoustics import AcousticProblem
from pcaps.problem import CapsuleProblem
from pcaps.scene import scene_from_dict
from pcaps.verify import comparison_case, convergence_case

MICRON = 1e-6
WATER = Fluid(998.0, 1495.0, 0.89e-3, 2.47e-3)  #: Table 1 outer fluid (+ mu_b of water)
_FILES = MeshFiles("pcaps-acoustics-")


def _comm(comm):
    return PETSc.COMM_WORLD if comm is None else comm


def scene(overrides=(), capsule: str = "none"):
    """Return the default acoustics scene (Table 1, L = 100 um, resonance), with overrides."""
    data = {"scene": {"name": "acoustics-verify", "physics": ["acoustics"]},
            "capsule": {"kind": capsule}}
    return scene_from_dict(data, name="acoustics-verify", overrides=list(overrides))


def spec_mesh(spec: MeshSpec, comm, curve: EllipseCurve | None = None, order: int = 3,
              scale: float = MICRON) -> Mesh:
    """Mesh a :class:`MeshSpec` (metres) in units of ``scale`` (collective, cached)."""
    return _FILES.mesh(spec, comm, order=order, curve=curve, scale=scale)


def scene_mesh(sc, comm) -> Mesh:
    """Return the mesh of a scene as the runner builds it (collective; gmsh once per spec)."""
    return _FILES.mesh(MeshSpec.from_scene(sc), comm, order=int(sc["mesh.order"]),
                       curve=build.scene_curve(sc), scale=build.scene_length_scale(sc))


# --------------------------------------------------------------------------- 1-D exact
def exact_1d(x, omega: float, L: float, u0: float, fluid: Fluid = WATER):
    """Exact damped 1-D solution (``docs/references.md``): ``xi_x`` (m) and ``p1`` (Pa) at x (m)."""
    k = fluid.damped_wavenumber(omega)
    xi = u0 * np.cos(k * (x - L / 2)) / np.cos(k * L / 2)
    p1 = fluid.bulk_modulus * k * u0 * np.sin(k * (x - L / 2)) / np.cos(k * L / 2)
    return xi, p1


def one_d_errors(n: int, comm, L: float = 100e-6, ratio: float = 0.75,
                 grad_div: float = 1.0) -> tuple[float, float, float, int]:
    """Relative L2 errors of ``xi`` and ``p1`` on the 1-D problem with ``n`` cells per L.

    Returns ``(h, xi_error, p1_error, dofs)`` with ``h = sqrt(2 area / cells)`` (m).
    """
    h = L / n
    spec = MeshSpec(Lx=L, Ly=L / 4, interface=None, wall_layer=0.0, interface_size=h,
                    interface_layer=h, interface_layer_cells=1, wall_layer_thickness=h,
                    wall_layer_cells=1, wall_grading="isotropic", growth=1.5, bulk_size=h)
    mesh = spec_mesh(spec, comm)
    omega = ratio * np.pi * WATER.sound_speed / L
    pb = AcousticProblem(mesh, MICRON, WATER, None, omega, 1e-11, walls="slip_y",
                         prefix="verify_acoustics_1d_", grad_div=grad_div)
    pb.solve()
    q = pb.quadrature_fields()
    xe, pe = exact_1d(q.points_m[..., 0], omega, L, 1e-11)
    ci = pb.integrator
    exi = ci.integrate(np.abs(q.xi[..., 0] - xe) ** 2 + np.abs(q.xi[..., 1]) ** 2)
    ep = ci.integrate(np.abs(q.p1 - pe) ** 2)
    rel_xi = np.sqrt(exi / ci.integrate(np.abs(xe) ** 2))
    rel_p = np.sqrt(ep / ci.integrate(np.abs(pe) ** 2))
    hh = np.sqrt(2.0 * L * L / 4 / mesh.global_num_cells())
    return float(hh), float(rel_xi), float(rel_p), pb.dofs


def one_d_cases(comm=None, sizes=(4, 8, 16, 32)) -> list[dict]:
    """Convergence of ``xi`` (P3) and ``p1`` (P2) to the exact damped 1-D solution."""
    comm = _comm(comm)
    rows = [one_d_errors(n, comm) for n in sizes]
    h = [r[0] for r in rows]
    plain = one_d_errors(sizes[-1], comm, grad_div=0.0)
    return [
        convergence_case("acoustics_1d_xi_L2", h, [r[1] for r in rows], 4.0,
                         min_rate_required=3.8, slack=0.2, dofs=[r[3] for r in rows],
                         plain_mixed_error_finest=plain[1]),
        convergence_case("acoustics_1d_p1_L2", h, [r[2] for r in rows], 3.0, slack=0.2,
                         dofs=[r[3] for r in rows], plain_mixed_error_finest=plain[2]),
    ]


# --------------------------------------------------------------------------- cavity
def cavity_problem(comm, capsule: str = "none", wall_cells: int = 4, bulk_size_m=4e-6,
                   overrides=()) -> AcousticProblem:
    """Return the acoustics of the default cavity scene (Table 1, L = 100 um, f = c/(2L)).

    Collective: the first-order problem of the :class:`~pcaps.problem.CapsuleProblem`
    that ``pcaps run`` builds for the scene; ``wall_cells`` cells across the wall layer
    ``2 delta``.
    """
    sc = scene([f"mesh.wall_layer_cells={wall_cells}", f"mesh.bulk_size_m={bulk_size_m}",
                *overrides], capsule=capsule)
    return CapsuleProblem(sc, comm, prefix="verify_", mesh=scene_mesh(sc, comm)).acoustics


def cavity_observables(pb: AcousticProblem, L: float = 100e-6) -> dict:
    """``|p1|`` at the left wall middle and the centre, ``|xi|`` at the centre."""
    xi, p1 = pb.point_values([[0.0, L / 2], [L / 2, L / 2]])
    return {"p1_wall_mid_left_Pa": float(abs(p1[0])), "p1_center_Pa": float(abs(p1[1])),
            "xi_center_m": float(np.linalg.norm(np.abs(xi[1])))}


def resonance_cases(comm=None, wall_cells=(2, 4, 8), bulk_size_m=4e-6,
                    capsules=("none", "elastic")) -> tuple[list[dict], dict]:
    """Wall-layer convergence of the resonance amplitude; also returns the finest problems."""
    comm = _comm(comm)
    cases, finest = [], {}
    for capsule in capsules:
        amps: dict[float, list[float]] = {0.0: [], np.pi / 2: []}
        dofs, first_cell = [], []
        for n in wall_cells:
            pb = cavity_problem(comm, capsule, n, bulk_size_m)
            delta = pb.outer.stokes_layer(pb.omega)
            for phi in amps:
                pb.set_phase(phi)
                pb.solve()
                amps[phi].append(cavity_observables(pb)["p1_wall_mid_left_Pa"])
            dofs.append(pb.dofs)
            first_cell.append(2 * delta / n)
            if n != wall_cells[-1]:
                pb.destroy()
            finest[capsule] = pb
        for phi, vals in amps.items():
            tag = "phi0" if phi == 0 else "phi90"
            cases.append(comparison_case(
                f"acoustics_resonance_{capsule}_{tag}_wall_pressure", vals[-1], vals[-2], 5e-3,
                amplitudes_Pa=vals, first_wall_cell_m=first_cell, dofs=dofs,
                u0_m=pb.amplitude, phase_rad=phi))
    return cases, finest


def stokes_layer_case(pb: AcousticProblem, L: float = 100e-6) -> dict:
    """Tangential displacement across the bottom wall's Stokes layer at x = L/2 (phi = 0)."""
    pb.set_phase(0.0)
    pb.solve()
    delta = pb.outer.stokes_layer(pb.omega)
    t = np.linspace(0.0, 6.0, 49)
    pts = np.stack([np.full(len(t) + 1, L / 2), np.append(t, 20.0) * delta], axis=1)
    xi, _ = pb.point_values(pts)
    bulk = xi[-1, 0]
    profile = (bulk - xi[:-1, 0]) / bulk
    theory = np.exp(-(1 + 1j) * t)
    err = float(np.max(np.abs(profile - theory)))
    return comparison_case("acoustics_stokes_layer", err, 0.0, 1e-2, absolute=True,
                           delta_m=delta, y_over_delta=t.tolist(),
                           profile_re=profile.real.tolist(), profile_im=profile.imag.tolist(),
                           note="max |(xi_b - xi_x(y))/xi_b - exp(-(1+i) y/delta)|, "
                                "y in [0, 6 delta], x = L/2, xi_b at y = 20 delta")


def sweep_cases(pb: AcousticProblem, offsets=(-3, -2, -1.5, -1, -0.5, 0, 0.5, 1, 2),
                L: float = 100e-6) -> list[dict]:
    """Frequency sweep of the empty cavity: peak, width, Q and the boundary-layer shift.

    ``offsets`` are in units of the estimated half-width ``f0/(2 Q_est)`` around
    ``f0 = c/(2L)``.  A Lorentzian ``|p|^2 = A / ((f - f_r)^2 + g^2)`` is fitted
    (``1/|p|^2`` is a quadratic in ``f``) to give ``f_r``, ``Q = f_r/(2 g)`` and the peak.
    """
    fl = pb.outer
    w0 = pb.omega
    f0 = w0 / (2 * np.pi)
    delta = fl.stokes_layer(w0)
    inv_q_bulk = w0 * (fl.bulk_viscosity + 4.0 / 3.0 * fl.viscosity) / fl.bulk_modulus
    q_est = 1.0 / (inv_q_bulk + delta / L)
    half = f0 / (2 * q_est)
    pb.set_phase(0.0)
    freqs, amps = [], []
    t0 = time.perf_counter()
    for o in offsets:
        f = f0 + o * half
        pb.set_frequency(2 * np.pi * f)
        pb.solve()
        freqs.append(f)
        amps.append(cavity_observables(pb)["p1_wall_mid_left_Pa"])
    elapsed = time.perf_counter() - t0
    pb.set_frequency(w0)
    fr = np.asarray(freqs)
    y = 1.0 / np.asarray(amps) ** 2
    c2, c1, c0 = np.polyfit(fr - f0, y, 2)
    f_res = f0 - c1 / (2 * c2)
    gamma2 = c0 / c2 - (c1 / (2 * c2)) ** 2
    g = np.sqrt(gamma2)
    q_fit = f_res / (2 * g)
    peak = 1.0 / np.sqrt(c0 - c1**2 / (4 * c2))
    shift = (f_res - f0) / f0
    peak_est = 4 * q_est / np.pi * fl.density * fl.sound_speed * w0 * pb.amplitude
    common: dict[str, Any] = {"frequencies_Hz": freqs, "p1_wall_mid_left_Pa": amps, "f0_Hz": f0,
              "f_resonance_Hz": float(f_res), "Q_fit": float(q_fit), "Q_estimate": q_est,
              "half_width_Hz": float(g), "sweep_time_s": elapsed}
    return [
        comparison_case("acoustics_sweep_Q", q_fit, q_est, 0.05, **common),
        comparison_case("acoustics_sweep_shift", shift, -delta / (2 * L), 0.15,
                        relative_shift=float(shift),
                        note="relative resonance shift (f_r - f0)/f0 vs -delta/(2L)"),
        comparison_case("acoustics_sweep_peak", float(peak), peak_est, 0.05,
                        note="peak |p1| at the left wall vs (4Q/pi) rho0 c0 omega u0"),
    ]


def pattern_cases(pb: AcousticProblem, L: float = 100e-6, label: str = "none") -> list[dict]:
    """Nodal line (phi = 0) and rotating pattern (phi = pi/2) of the RMS pressure."""
    cases = []
    s = np.linspace(-0.4, 0.4, 41) * L
    anti = np.stack([L / 2 + s, L / 2 - s], axis=1)
    diag = np.stack([L / 2 + s, L / 2 + s], axis=1)
    pb.set_phase(0.0)
    pb.solve()
    _, p_anti = pb.point_values(anti)
    _, p_diag = pb.point_values(diag)
    ratio = float(np.max(np.abs(p_anti)) / np.max(np.abs(p_diag)))
    cases.append(comparison_case(f"acoustics_phi0_nodal_line_{label}", ratio, 0.0, 2e-3,
                                 absolute=True, p_diag_max_Pa=float(np.max(np.abs(p_diag))),
                                 note="max|p1| on y - L/2 = -(x - L/2) / max|p1| on y = x"))
    pb.set_phase(np.pi / 2)
    pb.solve()
    obs = cavity_observables(pb, L)
    cases.append(comparison_case(f"acoustics_phi90_center_{label}",
                                 obs["p1_center_Pa"] / obs["p1_wall_mid_left_Pa"], 0.0, 2e-3,
                                 absolute=True, note="|p1(centre)| / |p1(wall mid left)|"))
    theta = np.linspace(0.0, 2 * np.pi, 73)
    r = 0.2 * L
    ring = np.stack([L / 2 + r * np.cos(theta), L / 2 + r * np.sin(theta)], axis=1)
    _, p_ring = pb.point_values(ring)
    winding = float((np.unwrap(np.angle(p_ring))[-1] - np.angle(p_ring[0])) / (2 * np.pi))
    cases.append(comparison_case(f"acoustics_phi90_rotation_{label}", abs(winding), 1.0, 1e-2,
                                 winding_number=winding,
                                 ring_min_over_max=float(np.min(np.abs(p_ring))
                                                         / np.max(np.abs(p_ring))),
                                 note="phase of p1 winds once around the centre"))
    return cases


def ranks_case(comm=None, capsule: str = "elastic", wall_cells: int = 2,
               bulk_size_m: float = 8e-6) -> dict:
    """Solve the same cavity on the study's communicator and on ``COMM_SELF`` (1e-10 relative)."""
    comm = _comm(comm)
    values = []
    for c in (comm, PETSc.COMM_SELF):
        pb = cavity_problem(c, capsule, wall_cells, bulk_size_m)
        pb.set_phase(np.pi / 4)
        pb.solve()
        obs = cavity_observables(pb)
        values.append(np.array([obs["p1_wall_mid_left_Pa"], obs["p1_center_Pa"],
                                pb.mean_energy_density(), pb.pressure_max()]))
        pb.destroy()
    # the centre pressure is a near-zero value (a nodal point): it is compared on the
    # scale of the field (the wall pressure), the others on their own scale
    scale = np.abs(values[1]) * [1.0, 0.0, 1.0, 1.0] + [0.0, abs(values[1][0]), 0.0, 0.0]
    rel = float(np.max(np.abs(values[0] - values[1]) / scale))
    return comparison_case("acoustics_ranks", rel, 0.0, 1e-10, absolute=True,
                           ranks=comm.getSize(), values_world=values[0].tolist(),
                           values_self=values[1].tolist())


def run(comm=None, quick: bool = False) -> list[dict]:
    """All acoustics verification cases (collective).

    Default: 1-D on 4 meshes; resonance on 8 um bulk cells with first wall cells
    ``delta/2, delta/4, delta/8``, empty and with the capsule; a 7-point sweep (about
    5 minutes on 2 busy cores).  ``quick``: 1-D on 3 meshes, the empty cavity only, a
    5-point sweep.  :func:`slow_cases` holds the 4 um bulk / ``delta/16`` study.
    """
    comm = _comm(comm)
    cases = one_d_cases(comm, sizes=(4, 8, 16) if quick else (4, 8, 16, 32))
    capsules = ("none",) if quick else ("none", "elastic")
    res, finest = resonance_cases(comm, bulk_size_m=8e-6, capsules=capsules)
    cases += res
    cases.append(stokes_layer_case(finest["none"]))
    for label, pb in finest.items():
        cases += pattern_cases(pb, label=label)
    offsets = (-2, -1, 0, 1, 2) if quick else (-3, -2, -1, -0.5, 0, 1, 2)
    cases += sweep_cases(finest["none"], offsets=offsets)
    for pb in finest.values():
        pb.destroy()
    cases.append(ranks_case(comm))
    return cases


def slow_cases(comm=None) -> list[dict]:
    """Run the long study (not in ``run``): 4 um bulk cells, first wall cells to ``delta/16``."""
    comm = _comm(comm)
    cases, finest = resonance_cases(comm, wall_cells=(2, 4, 8, 16), bulk_size_m=4e-6)
    cases += sweep_cases(finest["none"])
    for pb in finest.values():
        pb.destroy()
    return cases
