"""``pcaps run SCENE`` for scenes whose physics is exactly ``["acoustics"]``.

Meshes the scene, solves the first-order problem (3.1)-(3.3) once on the initial
geometry (it is quasi-static), and writes ``fields.h5``/``fields.xdmf`` (``xi``, ``v1``,
``p1``, RMS pressure, energy density on the P3 nodes), ``summary.json`` with the group
``acoustics``, ``scene.resolved.toml`` and ``plots/p1_rms*.png`` (figures 6a/7a of the
paper).  Lengths are scaled by the capsule radius a0 inside (1 um for an empty cavity).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

import pcaps
from pcaps import io, plot
from pcaps.demo import scene_curve
from pcaps.mesh.generate import MeshSpec, generate_msh
from pcaps.mesh.plex import Mesh
from pcaps.physics.acoustics import problem_from_scene
from pcaps.provenance import write_resolved_scene


def run_acoustics(scene, outdir: Path, comm, command_line=()) -> dict:
    """Solve the acoustic field of ``scene`` and write all outputs (collective).

    Parameters
    ----------
    scene : pcaps.scene.Scene
        Resolved scene with ``scene.physics == ["acoustics"]``.
    outdir : Path
        Output folder.
    comm : mpi4py.MPI.Comm
        Communicator of the run.
    command_line : sequence of str
        The command line, recorded in ``scene.resolved.toml``.

    Returns
    -------
    dict
        The summary (also written to ``summary.json``).
    """
    t_start = time.perf_counter()
    outdir = Path(outdir)
    kind = scene["capsule.kind"]
    scale = scene["capsule.radius_m"] if kind != "none" else 1e-6
    mspec = MeshSpec.from_scene(scene)
    msh = outdir / "mesh.msh"
    stats = generate_msh(mspec, msh, order=1, comm=comm)
    pcomm = PETSc.COMM_WORLD if comm.size > 1 else PETSc.COMM_SELF
    mesh = Mesh.from_file(msh, comm=pcomm, order=int(scene["mesh.order"]),
                          curve=scene_curve(scene), scale=scale)
    pb = problem_from_scene(scene, mesh, scale)
    t0 = time.perf_counter()
    pb.solve()
    solve_time = time.perf_counter() - t0
    lx, ly = scene.derived["Lx_m"], scene.derived["Ly_m"]
    centre = scene["capsule.center_m"] or [lx / 2, ly / 2]
    xi, p1 = pb.point_values([[0.0, ly / 2], list(centre)])
    v1c = 1j * pb.omega * xi[1]
    nodes, fields = pb.nodal_fields()
    io.write_fields(outdir, comm, pb.degree, nodes,
                    {"xi_re": fields["xi_re"], "xi_im": fields["xi_im"],
                     "v1_re": fields["v1_re"], "v1_im": fields["v1_im"],
                     "p1_re": fields["p1_re"], "p1_im": fields["p1_im"],
                     "p1_rms": fields["p1_rms"], "energy_density": fields["energy_density"]},
                    cell_region=mesh.cell_region)
    if scene["output.plots"]:
        _plots(scene, outdir, comm, pb.degree, nodes, fields["p1_rms"], scale, centre)
    acoustics = {
        "p1_max_Pa": pb.pressure_max(exclude_wall_strip=True),
        "p1_wall_mid_left_Pa": float(abs(p1[0])),
        "p1_center_Pa": float(abs(p1[1])),
        "v1_center_m_s": [[float(v1c[0].real), float(v1c[0].imag)],
                          [float(v1c[1].real), float(v1c[1].imag)]],
        "energy_density_mean_J_m3": pb.mean_energy_density(),
        "dofs": pb.dofs,
        "solve_time_s": solve_time,
    }
    summary = {
        "pcaps_version": pcaps.__version__, "scene": scene.name, "ranks": comm.size,
        "wall_time_s": time.perf_counter() - t_start, "steps": 0,
        "acoustics": acoustics,
        # p1_max_Pa is the max over B' (the wall strip, where the corners carry a local
        # spike of the conflicting wall conditions (3.2)/(3.3), excluded)
        "acoustics_details": {"p1_max_with_corners_Pa": pb.pressure_max(),
                              "frequency_Hz": pb.omega / (2 * np.pi),
                              "amplitude_m": pb.amplitude, "phase_rad": pb.phase,
                              "xi_center_m": [[float(xi[1][0].real), float(xi[1][0].imag)],
                                              [float(xi[1][1].real), float(xi[1][1].imag)]]},
        "mesh": {"cells": stats.ncells, "min_edge_m": stats.min_edge,
                 "max_edge_m": stats.max_edge, "worst_quality": stats.worst_quality},
        "solver": {"acoustics_ksp": "preonly+lu(mumps)", **{f"acoustics_{k}": v for k, v in
                                                           pb.timings.items()},
                   "frequency_Hz": pb.omega / (2 * np.pi), "length_scale_m": scale},
    }
    io.write_summary(outdir, comm, summary)
    write_resolved_scene(outdir, comm, scene, command_line)
    comm.Barrier()
    return summary


def _plots(scene, outdir: Path, comm, k: int, nodes, p_rms, scale: float, centre) -> None:
    """RMS pressure around the capsule (figures 6a/7a) and in the whole cavity."""
    plots = outdir / "plots"
    curve = scene_curve(scene)
    curves = [curve.point(np.linspace(0, 2 * np.pi, 400))] if curve is not None else None
    c = np.asarray(centre, float)
    win = 6.0 * scene["capsule.radius_m"]
    centroid = nodes[:, :3].mean(axis=1)
    shown = (np.abs(centroid - c) < win).all(axis=1)
    lo = p_rms[shown].min() if shown.any() else np.inf
    hi = p_rms[shown].max() if shown.any() else -np.inf
    lo, hi = comm.allreduce(lo, op=MPI.MIN), comm.allreduce(hi, op=MPI.MAX)
    phi = scene["drive.phase_rad"]
    plot.plot_field(plots / "p1_rms.png", k, nodes, p_rms,
                    f"RMS acoustic pressure around the capsule, phi = {phi:.3g} rad",
                    "p1 RMS (Pa)", curves=curves, comm=comm,
                    xlim=(c[0] - win, c[0] + win), ylim=(c[1] - win, c[1] + win),
                    vmin=lo, vmax=hi)
    plot.plot_field(plots / "p1_rms_cavity.png", k, nodes, p_rms,
                    f"RMS acoustic pressure in the cavity, phi = {phi:.3g} rad",
                    "p1 RMS (Pa)", curves=curves, comm=comm)
