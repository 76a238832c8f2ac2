"""The first-order acoustic field (3.1)-(3.3) as a component of a problem.

Builds :class:`~pcaps.physics.acoustics.AcousticProblem` on the mesh (``pb.acoustics``),
tunes the drive to the cavity's peak when the scene asks for it
(``drive.frequency_Hz = "peak"``, :meth:`CapsuleProblem.tune_to_peak`), and gives:

* a quasi-static run the solve, the fields ``xi``, ``v1``, ``p1``, the RMS pressure and
  energy density (unless a later component writes the fields of its own space), the
  plots ``p1_rms*.png`` (figures 6a/7a) and the ``acoustics`` group;
* a time-dependent run the column ``p1_max_Pa`` (the maximum over the cavity without its
  wall strip) and the RMS pressure ``p1_rms`` of the field series.
"""

from __future__ import annotations

import numpy as np

from pcaps.components.base import Component
from pcaps.physics.acoustics import problem_from_scene
from pcaps.run_outputs import acoustics_outputs


class Acoustics(Component):
    """The first-order field of the two standing waves (eqs. 3.1-3.3)."""

    name = "acoustics"
    provides = ("acoustic field",)
    stage = 10

    def attach(self, pb) -> None:
        """Assemble the first-order problem on ``pb.mesh`` (collective)."""
        pb.acoustics = problem_from_scene(pb.scene, pb.mesh, pb.length,
                                          prefix=pb.prefix + "acoustics_",
                                          moving_cells=pb.moving_cells)
        if pb.frequency_Hz is not None:
            pb.acoustics.set_frequency(2 * np.pi * pb.frequency_Hz)

    def begin(self, pb, fresh: bool) -> None:
        """Find the peak frequency when the scene asks for it and none is known (collective)."""
        if pb.frequency_Hz is None and pb.scene.requested("drive.frequency_Hz") == "peak":
            pb.tune_to_peak()

    def detach(self, pb) -> None:
        """Free the first-order problem (collective)."""
        pb.__dict__.pop("acoustics").destroy()

    def factorizations(self, pb) -> list:
        """Return the first-order problem's factorization (not collective)."""
        return pb.acoustics.factorizations()

    def observables(self, pb, out: dict) -> None:
        """``p1_max``: the largest first-order pressure amplitude (Pa), once solved."""
        if pb.time_dependent:
            ac = pb.acoustics
            out["p1_max"] = (ac.pressure_max(exclude_wall_strip=True)
                             if ac.solution is not None else float("nan"))

    def row(self, pb, ob, info, row: dict, previous) -> None:
        """``p1_max_Pa``."""
        row["p1_max_Pa"] = ob["p1_max"]

    def fields(self, pb) -> dict:
        """Return the last solved first-order field (none before the first solve).

        The complex pressure and displacement amplitudes (real and imaginary parts,
        ``e^{+i omega t}``) and the RMS pressure, on the series' (the flow's) P3 nodes.
        """
        if pb.acoustics.solution is None:
            return {}
        _, fields = pb.acoustics.nodal_fields()
        return {n: fields[n] for n in ("p1_rms", "p1_re", "p1_im", "xi_re", "xi_im")}

    def solve_once(self, pb, ctx) -> dict:
        """Solve the field once; its fields, plots, ``acoustics`` and ``solver`` groups."""
        ac = pb.acoustics
        pb.solve_acoustics()
        if pb.has("acoustic stress"):
            # the flow solve comes next: free the acoustic factors first (the memory
            # peak is then one factorization, not two)
            ac.release_factorization()
        ctx.phases["acoustics_s"] = ac.timings["assembly_s"] + ac.timings["factorization_s"] \
            + ac.timings["solve_s"]
        groups = acoustics_outputs(pb.scene, ctx.outdir, pb,
                                   write_fields=not pb.has("acoustic stress"))
        groups["solver"] = {"acoustics_ksp": "preonly+lu(mumps)",
                            **{f"acoustics_{k}": v for k, v in ac.timings.items()},
                            "frequency_Hz": ac.omega / (2 * np.pi),
                            "length_scale_m": pb.length}
        return groups
