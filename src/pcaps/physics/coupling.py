"""The acoustic load of the coupled capsule (paper, sections 2.2 and 4.2-4.4).

The first-order field is solved on the mesh as it is (the capsule's current shape:
the inner and outer fluids have different density and sound speed, so the field
follows the capsule), its acoustic stress ``S^a`` (2.11) is evaluated at the quadrature
points of the mean-flow problem, and ``-int S^a : grad w`` (3.5) is the forcing vector
of the Stokes flow (3.4)-(3.6) that moves the membrane.  :class:`AcousticLoad` owns that
chain and what is measured from it:

* the power of the acoustic stress on the mean flow ``P^a = -int S^a : grad <v2> dA``
  (W per unit length), which the viscous dissipation and the membrane's energy balance;
* the acoustic moment ``M^a = e_z . int_C x x Delta f^a dl`` (N) of figures 12 and 18,
  ``Delta f^a`` the traction jump of the streaming with the membrane held in place.
  By the reciprocal theorem of the discrete Stokes operator (symmetric), the moment of
  the held problem's reaction about the centre ``x_c`` is ``M^a = F^a . u_R`` with
  ``F^a`` the forcing vector and ``u_R`` the held problem's solution for the interface
  velocity ``e_z x (x - x_c)`` and no forcing: the reaction ``r = A v - F`` of the held
  solve ``v`` vanishes off the constrained rows, where ``u_R`` is the rotation, so
  ``-r . u_R = F . u_R - v . A u_R = F . u_R`` (``A u_R`` vanishes where ``v`` does
  not).  ``u_R`` does not depend on the drive; it is one solve of the held operator per
  geometry, with the previous factorization reused as a preconditioner
  (:class:`pcaps.solvers.LaggedLU`).
* ``Delta f^a`` itself on the current shape (figure 17), from one held solve with the
  acoustic forcing (:func:`pcaps.physics.streaming.traction_curve`).

The acoustic solve reuses its factorization as the preconditioner of GMRES while the
mesh moves (:meth:`pcaps.physics.acoustics.AcousticProblem.solve`); :func:`peak_frequency`
tunes the drive to the cavity's resonance peak with the same reuse.
"""

from __future__ import annotations

import time

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from pcaps import solvers
from pcaps.physics.stokes import StokesProblem
from pcaps.physics.streaming import curve_traction, gathered_curve, traction_curve
from pcaps.physics.stress import acoustic_stress_of
from pcaps.stages import stage


class AcousticLoad:
    """The acoustic forcing of the mean flow on the current mesh (collective).

    Parameters
    ----------
    acoustics : pcaps.physics.acoustics.AcousticProblem
        The first-order problem on the mesh.
    stokes : pcaps.physics.stokes.StokesProblem
        The mean flow of the free membrane (its quadrature points and units).
    held : pcaps.physics.stokes.StokesProblem
        The same flow with the interface held fixed (``interface="fixed"``, same mesh,
        units and layout numbering), for ``M^a`` and ``Delta f^a``.

    Attributes
    ----------
    vector : PETSc.Vec or None
        ``-int S^a : grad w`` in the flow's scaled units (after :meth:`update`).
    stress_max_Pa : float
        Max of ``|S^a|`` at the quadrature points of the last update.
    timings : dict
        ``acoustics_s`` (assembly, factorization, solve), ``stress_s`` (``S^a`` and its
        forcing vector), ``moment_s``; counts ``acoustic_updates``,
        ``acoustic_gmres_iterations``, ``acoustic_refactorizations``,
        ``acoustic_skipped_lags`` (:meth:`pcaps.solvers.LaggedLU.jump`; the ``timings``
        dict given, e.g. the problem's, which outlives a remesh).
    """

    def __init__(self, acoustics, stokes: StokesProblem, held: StokesProblem,
                 timings: dict | None = None):
        if held.layout.global_size != stokes.layout.global_size:
            raise ValueError("AcousticLoad: the held and free flow problems differ in size")
        self.acoustics, self.stokes, self.held = acoustics, stokes, held
        self.vector: PETSc.Vec | None = None
        self.stress_max_Pa = 0.0
        self.moment_N = float("nan")
        self._held_current = True       # the held operator is on the mesh's geometry
        self.timings = timings if timings is not None else {}
        for key in ("acoustics_s", "stress_s", "moment_s", "acoustic_updates",
                    "acoustic_gmres_iterations", "acoustic_refactorizations",
                    "acoustic_skipped_lags"):
            self.timings.setdefault(key, 0)

    def geometry_changed(self) -> None:
        """Record that the mesh moved: the next :meth:`moment` reassembles the held flow."""
        self._held_current = False

    def update(self, solve_acoustics: bool = True) -> None:
        """Solve the first-order field on the mesh's geometry and assemble its forcing.

        Collective.  The acoustic matrix is refilled on the current geometry and solved
        with the lagged factorization as preconditioner (refactorized when GMRES needs
        more than 30 iterations).  ``solve_acoustics=False`` only reassembles the
        forcing of the current acoustic solution (a phase already solved).
        """
        t0 = time.perf_counter()
        ac = self.acoustics
        if solve_acoustics:
            with stage("acoustics"):
                ac.update_geometry()
                before = ac.lu.refactorizations if ac.lu is not None else 0
                skipped = ac.lu.skipped_lags if ac.lu is not None else 0
                ac.solve(reuse_factorization=True)
            self.timings["acoustic_gmres_iterations"] += ac.ksp_iterations
            self.timings["acoustic_refactorizations"] += ac.lu.refactorizations - before
            self.timings["acoustic_skipped_lags"] += ac.lu.skipped_lags - skipped
        t1 = time.perf_counter()
        with stage("streaming"):
            stress = acoustic_stress_of(ac, self.stokes.integrator)
            local = float(np.max(np.abs(stress))) if stress.size else 0.0
            self.stress_max_Pa = self.stokes.comm.tompi4py().allreduce(local, op=MPI.MAX)
            if self.vector is not None:
                self.vector.destroy()
            self.vector = self.stokes.forcing(stress_Pa=stress)
        self._stress = stress
        self.geometry_changed()
        self.timings["acoustics_s"] += t1 - t0
        self.timings["stress_s"] += time.perf_counter() - t1
        self.timings["acoustic_updates"] += 1

    def power(self, flow: PETSc.Vec) -> float:
        """``P^a = -int S^a : grad v`` of a flow (scaled units of the flow; collective)."""
        assert self.vector is not None
        return float(self.vector.dot(flow))

    def _held_geometry(self) -> None:
        if not self._held_current:
            self.held.update_geometry()
            self._held_current = True

    def moment(self) -> float:
        """``M^a`` (N, per unit length) about the flow's centre on the current mesh.

        Collective: one held solve for the unit rotation (lagged factorization).
        """
        assert self.vector is not None
        t0 = time.perf_counter()
        held = self.held
        with stage("streaming"):
            self._held_geometry()
            unit = held.velocity_scale / held.length_scale   # Omega of a scaled rotation 1
            rot = held.solve(None, interface_velocity=held.rotation(unit))
            rot.destroy()
            f = self.stokes.layout.global_to_local(self.vector)
            own = held.layout.owned_local
            local = float(np.dot(f[own], rot.local[own]))
            total = held.comm.tompi4py().allreduce(local)
        self.moment_N = total * self.stokes.stress_scale * self.stokes.length_scale**2
        self.timings["moment_s"] += time.perf_counter() - t0
        return self.moment_N

    def traction(self, membrane_load: PETSc.Vec | None = None) -> dict:
        """``Delta f^a`` on the current shape against the position angle (all ranks).

        Collective: one held solve with the acoustic forcing of the last :meth:`update`.
        The centre of the angles is the held problem's centre.  With ``membrane_load``
        (the nodal elastic + bending load of the membrane, a forcing vector of the flow's
        layout, :meth:`pcaps.physics.stokes.StokesProblem.forcing`) the traction of
        ``membrane load + Delta f^a`` is returned too, as ``balance_normal_Pa`` (curve
        mean removed: the pressure level of the enclosed fluid) and
        ``balance_tangential_Pa``, in the same order: at a steady state of the coupled
        problem the membrane is at rest, its flow is the held flow, and the two balance
        pointwise (the discrete statement: the free problem's solution with a zero
        membrane velocity is the held one, so ``L = R`` at the membrane's DOFs).
        """
        held = self.held
        self._held_geometry()
        sol = held.solve(self._stress)
        out = traction_curve(held, sol)
        out["moment_N"] = sol.moment_N
        if membrane_load is not None:
            assert sol.reaction is not None
            total = sol.reaction.copy()
            total.scale(-1.0)                         # the nodal Delta f^a
            total.axpy(1.0, membrane_load)
            balance = gathered_curve(held, curve_traction(held, total))
            total.destroy()
            out["balance_normal_Pa"] = balance["normal_Pa"]
            out["balance_tangential_Pa"] = balance["tangential_Pa"]
        sol.destroy()
        return out

    def destroy(self) -> None:
        """Free the forcing vector (collective; the problems belong to their owner)."""
        solvers.destroy(self.vector)
        self.vector = None


def peak_frequency(acoustics, half_width_Hz: float, rtol: float = 1e-3,
                   max_solves: int = 12) -> dict:
    """Tune ``acoustics`` to the frequency of maximum acoustic energy (collective).

    A 1-D search on the mean energy density ``E(f)`` of the cavity (capsule included):
    near a resonance ``1/E`` is a quadratic in ``f`` (a Lorentzian peak), so three
    solves bracket it and each further solve at the vertex of the parabola through the
    three best points refines it, until the vertex moves by less than ``rtol`` times the
    half-width.  Every solve after the first reuses the factorization as a
    preconditioner (:meth:`~pcaps.physics.acoustics.AcousticProblem.solve`).  Leaves the
    problem at the peak frequency, solved; returns ``frequency_Hz``, the sampled
    ``frequencies_Hz`` and ``energy_J_m3`` and the number of ``solves``.
    """
    f0 = acoustics.omega / (2 * np.pi)
    samples: dict[float, float] = {}

    def energy(f: float) -> float:
        if f not in samples:
            acoustics.set_frequency(2 * np.pi * f)
            acoustics.solve(reuse_factorization=True)
            samples[f] = acoustics.mean_energy_density()
        return samples[f]

    for f in (f0 - half_width_Hz, f0, f0 + half_width_Hz):
        energy(f)
    best = f0
    for _ in range(max_solves - 3):
        pts = sorted(samples, key=lambda f: -samples[f])[:3]
        x = np.array(pts) - f0
        y = 1.0 / np.array([samples[f] for f in pts])
        c2, c1, _ = np.polyfit(x, y, 2)
        if c2 <= 0:            # not around a maximum yet: step on, towards the larger energy
            top = pts[0]
            new = top + 2 * half_width_Hz * (1.0 if top >= np.median(pts) else -1.0)
        else:
            new = f0 - c1 / (2 * c2)
        moved = abs(new - best)
        best = new
        energy(best)
        if moved < rtol * half_width_Hz:
            break
    best = max(samples, key=lambda f: samples[f])
    if acoustics.omega != 2 * np.pi * best:
        acoustics.set_frequency(2 * np.pi * best)
        acoustics.solve(reuse_factorization=True)
    fs = sorted(samples)
    return {"frequency_Hz": float(best), "frequencies_Hz": [float(f) for f in fs],
            "energy_J_m3": [float(samples[f]) for f in fs], "solves": len(samples)}
