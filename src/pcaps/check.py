"""``pcaps check``: mesh a scene and solve a verified problem on its geometry.

A check of a scene's mesh and of the flow solver before a long run: Stokes flow with the
scene's viscosity jump (``mu_in / mu_out`` of Table 1) on the scene's mesh (cavity, wall
layers, capsule interface), with P3 velocity and a P2 pressure that is discontinuous
across the membrane and carries a prescribed Laplace-like jump.  The exact solution is manufactured
(:func:`pcaps.verify.manufactured.stokes`, built on the capsule's own level set), so the
printed errors are true errors.  Lengths are scaled by the capsule radius a0 inside
(docs/design.md 1.5); fields are written on coordinates in metres.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

import pcaps
from pcaps import io, plot
from pcaps.fem.element import LagrangeTriangle
from pcaps.mesh import build, labels
from pcaps.mesh.generate import MeshSpec
from pcaps.provenance import write_resolved_scene
from pcaps.verify import manufactured as mms
from pcaps.verify.fem import solve_stokes

#: relative L2 errors the check must reach on the default scene's mesh
VELOCITY_TOLERANCE = 5e-3
PRESSURE_TOLERANCE = 1e-2


def run_check(scene, outdir: Path, comm, command_line=()) -> dict:
    """Mesh ``scene``, solve the manufactured Stokes problem, write outputs (collective).

    Returns the summary dictionary (also written to ``summary.json``).
    """
    t_start = time.perf_counter()
    if scene["capsule.kind"] == "none":
        raise ValueError("pcaps check needs a capsule: capsule.kind must not be 'none'")
    a0 = scene["capsule.radius_m"]
    mesh, stats = build.scene_mesh(scene, comm, path=outdir / "mesh.msh")
    curve = build.scene_curve(scene, a0)
    assert curve is not None                      # the check needs a capsule (checked above)
    ratio = scene["fluid.inner.viscosity_Pa_s"] / scene["fluid.outer.viscosity_Pa_s"]
    p_jump = 2.0
    ku = 3 if scene["mesh.order"] >= 3 else 2
    kp = ku - 1
    res, fields, x_nodes = _solve(mesh, curve, ratio, p_jump, ku, kp)
    cell_nodes_m = x_nodes * a0
    io.write_fields(outdir, comm, ku, cell_nodes_m, fields, cell_region=mesh.cell_region)
    if scene["output.plots"]:
        _plots(scene, outdir, comm, mesh, curve, ku, cell_nodes_m, fields)
    rel_u = res.velocity_L2 / res.velocity_norm
    rel_p = res.pressure_L2 / res.pressure_norm
    passed = bool(rel_u < VELOCITY_TOLERANCE and rel_p < PRESSURE_TOLERANCE)
    wall = time.perf_counter() - t_start
    summary = {
        "pcaps_version": pcaps.__version__,
        "scene": scene.name,
        "ranks": comm.size,
        "wall_time_s": wall,
        "steps": 0,
        "check": {
            "problem": "manufactured Stokes, viscosity jump, discontinuous pressure",
            "cells": mesh.global_num_cells(),
            "dofs": res.stokes.layout.global_size,
            "velocity_degree": ku,
            "pressure_degree": kp,
            "viscosity_ratio": ratio,
            "pressure_jump": p_jump,
            "velocity_L2_rel_error": rel_u,
            "pressure_L2_rel_error": rel_p,
            "velocity_tolerance": VELOCITY_TOLERANCE,
            "pressure_tolerance": PRESSURE_TOLERANCE,
            "passed": passed,
        },
        "mesh": {"cells": stats.ncells, "min_edge_m": stats.min_edge,
                 "max_edge_m": stats.max_edge, "worst_quality": stats.worst_quality},
        "solver": {"stokes_ksp": "preonly+lu(mumps)", "stokes_solve_time_s": res.solve_time_s},
    }
    io.write_summary(outdir, comm, summary)
    write_resolved_scene(outdir, comm, scene, command_line)
    comm.Barrier()
    return summary


def _solve(mesh, curve, ratio: float, p_jump: float, ku: int, kp: int) -> tuple:
    """Solve the manufactured problem; its fields on the P3 nodes (collective).

    Returns ``(result, fields, nodes)``: the solver's result, the velocity, pressure and
    their errors against the exact solution, and the nodes (scaled units).
    """
    psi = mms.level_set(curve.center, curve.a1, curve.a2, curve.theta)
    sol = mms.stokes(curve.center, curve.a1, p_jump=p_jump, psi=psi, length=3.0,
                     origin=curve.center)
    res = solve_stokes(mesh, ku, kp, sol, ratio, 1.0, discontinuous=True, p_jump=p_jump,
                       prefix="check_stokes_")
    lay = res.stokes.layout
    x_nodes = res.integrator.node_coordinates("v")
    u = lay.fields["v"].cell_values(res.solution_local)
    p2 = lay.fields["p"].cell_values(res.solution_local)[..., 0]
    to_k = LagrangeTriangle(kp).tabulate(LagrangeTriangle(ku).nodes)
    p_nodes = np.einsum("mn,cn->cm", to_k, p2)
    mu_cells = np.where(mesh.cell_region == labels.INNER, ratio, 1.0)
    u_exact = sol.solution(x_nodes, mu_cells[:, None])
    p_exact = sol.pressure(x_nodes, (mesh.cell_region == labels.INNER)[:, None])[..., 0]
    fields = {"velocity": u, "pressure": p_nodes, "velocity_error": u - u_exact,
              "pressure_error": p_nodes - p_exact}
    return res, fields, x_nodes


def _plots(scene, outdir: Path, comm, mesh, curve, ku: int, cell_nodes_m, fields) -> None:
    """Speed, pressure and the mesh near the capsule; the mesh at a corner (collective)."""
    a0 = scene["capsule.radius_m"]
    order = scene["mesh.order"]
    plots = outdir / "plots"
    u, p_nodes = fields["velocity"], fields["pressure"]
    iface = curve.point(np.linspace(0, 2 * np.pi, 400)) * a0
    c = np.array(curve.center) * a0
    win = 2.5 * curve.a1 * a0
    xlim, ylim = (c[0] - win, c[0] + win), (c[1] - win, c[1] + win)
    speed = np.linalg.norm(u, axis=-1)
    # colour limits from the cells inside the window (all ranks agree)
    centroid = cell_nodes_m[:, :3].mean(axis=1)
    shown = (np.abs(centroid - c) < win).all(axis=1)

    def limits(values):
        lo = values[shown].min() if shown.any() else np.inf
        hi = values[shown].max() if shown.any() else -np.inf
        return comm.allreduce(lo, op=MPI.MIN), comm.allreduce(hi, op=MPI.MAX)

    vmin, vmax = limits(speed)
    plot.plot_field(plots / "velocity.png", ku, cell_nodes_m, speed,
                    "check: manufactured Stokes flow (P3)", r"$|\mathbf{u}|$ (scaled units)",
                    curves=[iface], comm=comm, xlim=xlim, ylim=ylim, vmin=vmin, vmax=vmax)
    vmin, vmax = limits(p_nodes)
    plot.plot_field(plots / "pressure.png", ku, cell_nodes_m, p_nodes,
                    "check: pressure (P2, discontinuous across the membrane)",
                    r"$p$ (scaled units)", curves=[iface], comm=comm, xlim=xlim, ylim=ylim,
                    cmap="coolwarm", vmin=vmin, vmax=vmax)
    plot.plot_mesh(plots / "mesh.png", mesh.cell_coords * a0, order,
                   title=f"mesh near the capsule (P{order} geometry)", curves=[iface],
                   comm=comm, cell_region=mesh.cell_region, xlim=xlim, ylim=ylim)
    mspec = MeshSpec.from_scene(scene)
    corner = 6 * mspec.wall_layer_thickness + mspec.wall_layer
    plot.plot_mesh(plots / "mesh_wall_corner.png", mesh.cell_coords * a0, order,
                   title="mesh at the corner (0, 0): wall layers", comm=comm,
                   cell_region=mesh.cell_region, xlim=(0, corner), ylim=(0, corner))
