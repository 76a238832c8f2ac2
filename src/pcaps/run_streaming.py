"""``pcaps run SCENE`` for scenes whose physics is exactly ``["acoustics", "streaming"]``.

Meshes the scene, solves the first-order problem (3.1)-(3.3) once on the initial
geometry, evaluates the acoustic stress ``S^a`` (2.11) at the streaming integrator's
quadrature points and solves the time-averaged flow (3.4)-(3.5), (3.10)-(3.11) with the
capsule held in place:

* ``capsule.kind = "elastic"``: the membrane is fixed in its rest shape (zero interface
  velocity); reported are the acoustic stress jump ``Delta f^a`` (figure 17 of the
  paper) and the acoustic moment ``M^a = e_z . int_C x x Delta f^a dl`` (figure 18).
* ``capsule.kind = "rigid"``: a rigid no-slip cylinder.  Held fixed, the torque per
  unit length on it is ``T0`` (the moment of the reaction); free to rotate, the flow is
  linear in the rotation rate, so with ``T1`` the torque of the solve with
  ``Omega = 1 rad/s`` and no acoustic forcing, the torque-free rotation rate is
  ``Omega* = -T0 / T1`` and its flow the superposition of the two solves.

Outputs: ``fields.h5``/``fields.xdmf`` (``v2`` and ``p2`` on the P3 nodes; for a rigid
particle also ``v2_free``/``p2_free`` of the freely rotating one), ``summary.json`` with
the groups ``acoustics`` (as :func:`pcaps.run_acoustics.run_acoustics`) and
``streaming``, ``scene.resolved.toml``, ``plots/streaming_speed.png`` (streamlines over
the mean Lagrangian speed around the capsule, figure 6b) and
``plots/traction_jump.png`` (normal and tangential ``Delta f^a`` against the position
angle, figure 17).  Lengths are scaled by the capsule radius ``a0`` inside.

The streaming solver is the ``PCFIELDSPLIT`` Schur preset of
:class:`~pcaps.physics.streaming.StreamingProblem` (options prefix ``streaming_``), so
that ``schur_iterations`` is reported; ``-streaming_preset lu`` selects MUMPS instead,
``-streaming_preset schur-krylov`` the inner CG + AMG velocity solve (its summed inner
iterations are ``velocity_inner_iterations``).  ``summary.json`` group ``timings``
splits the wall time into ``mesh_s``, ``acoustics_s``, ``streaming_s`` and ``output_s``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

import pcaps
from pcaps import io, plot
from pcaps.demo import scene_curve
from pcaps.fem.element import LagrangeTriangle
from pcaps.mesh.generate import MeshSpec, generate_msh
from pcaps.mesh.plex import Mesh
from pcaps.physics.acoustics import AcousticProblem, Fluid, problem_from_scene
from pcaps.physics.streaming import (
    SOLVERS,
    Phase,
    StreamingProblem,
    StreamingSolution,
    acoustic_stress_of,
)
from pcaps.provenance import write_resolved_scene


def _phase(fluid: Fluid) -> Phase:
    """Return the streaming material of an acoustic :class:`~pcaps.physics.acoustics.Fluid`."""
    return Phase(fluid.viscosity, fluid.bulk_viscosity, fluid.bulk_modulus)


def streaming_problem(pb: AcousticProblem, center_m, solver: str = "lu",
                      prefix: str = "streaming_") -> StreamingProblem:
    """Build the fixed-interface :class:`StreamingProblem` on the mesh of ``pb`` (collective).

    Parameters
    ----------
    pb : AcousticProblem
        The first-order problem; its mesh, length scale and fluids are used, and its
        ``rigid`` flag selects a rigid particle (INNER cells left out of B').
    center_m : sequence of float
        Capsule centre (m): the pole of moments and rotations.
    solver : {"lu", "schur", "schur-krylov"}
        Linear solver preset (:data:`pcaps.physics.streaming.SOLVERS`).
    prefix : str
        Options prefix.

    Returns
    -------
    StreamingProblem
        With ``interface = "fixed"`` (zero or rigidly rotating membrane).
    """
    inner = None if pb.rigid else _phase(pb.inner)
    return StreamingProblem(pb.mesh, pb.length_scale, _phase(pb.outer), inner,
                            interface="fixed", rigid=pb.rigid, center_m=center_m,
                            stress_scale_Pa=1.0, solver=solver, prefix=prefix)


@dataclass
class StreamingResult:
    """Fixed-capsule streaming of one acoustic solution (SI units).

    Attributes
    ----------
    fixed : StreamingSolution
        The solve with the interface held at rest.
    moment_N : float
        ``M^a`` (elastic capsule) or the torque ``T0`` on the held rigid particle, per
        unit length (N), from the reaction (N m / m).
    rotation : StreamingSolution or None
        Rigid particle: the solve with ``Omega = 1 rad/s`` and no acoustic forcing.
    torque_per_rate_N_s : float or None
        ``T1``: torque per unit length and unit rotation rate (N s).
    omega_rad_s : float or None
        Torque-free rotation rate ``Omega* = -T0 / T1`` (rad/s, counter-clockwise > 0).
    free_local : ndarray or None
        Local solution of the freely rotating particle, ``fixed + Omega* rotation``.
    stress_max_Pa : float
        Max of ``|S^a|`` over the quadrature points (Pa).
    """

    fixed: StreamingSolution
    moment_N: float
    rotation: StreamingSolution | None = None
    torque_per_rate_N_s: float | None = None
    omega_rad_s: float | None = None
    free_local: np.ndarray | None = None
    stress_max_Pa: float = 0.0


def solve_streaming(pb: AcousticProblem, st: StreamingProblem,
                    rotation: StreamingSolution | None = None) -> StreamingResult:
    """Acoustic stress (2.11) of ``pb`` and the fixed-capsule streaming (collective).

    Parameters
    ----------
    pb : AcousticProblem
        A solved first-order problem on the mesh of ``st``.
    st : StreamingProblem
        From :func:`streaming_problem`.
    rotation : StreamingSolution or None
        A previous ``Omega = 1`` solve of the same ``st`` (rigid particle), reused: it
        does not depend on the acoustic field.

    Returns
    -------
    StreamingResult
    """
    stress = acoustic_stress_of(pb, st.integrator)
    local_max = float(np.max(np.abs(stress))) if stress.size else 0.0
    smax = st.comm.tompi4py().allreduce(local_max, op=MPI.MAX)
    fixed = st.solve(stress)
    res = StreamingResult(fixed=fixed, moment_N=fixed.moment_N, stress_max_Pa=smax)
    if st.rigid:
        if rotation is None:
            rotation = st.solve(None, interface_velocity=st.rotation(1.0))
        t1 = rotation.moment_N
        res.rotation = rotation
        res.torque_per_rate_N_s = t1
        res.omega_rad_s = -fixed.moment_N / t1
        # the flow is linear in the interface velocity: superpose (same scaled units)
        res.free_local = fixed.local + res.omega_rad_s * rotation.local
    return res


def _nodal(st: StreamingProblem, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``<v2>`` (m/s, (nc, nn, 2)) and ``<p2>`` (Pa, (nc, nn)) on the P3 nodes (local)."""
    lay = st.layout
    v = lay.fields["v"].cell_values(local) * st.velocity_scale
    to_k = LagrangeTriangle(st.degree - 1).tabulate(LagrangeTriangle(st.degree).nodes)
    p = np.einsum("mn,cn->cm", to_k, lay.fields["p"].cell_values(local)[..., 0])
    act = st.active[:, None]
    return v * act[..., None], p * st.stress_scale * act


def background_velocity(pb: AcousticProblem, center_m, radius_m: float,
                        n: int = 64) -> np.ndarray:
    """First-order velocity amplitude ``U`` (m/s, complex (2,)) the particle sits in.

    The mean of ``v1`` over a circle of radius ``radius_m`` about the centre: the
    scattered (dipole) potential field has zero mean over any circle about the body and
    its Stokes layer has decayed there, so the mean is that of the incident standing
    waves, ``U J0(k r)`` for ``v ~ cos(k (x - L/2))``; the Bessel factor is divided out
    (collective).
    """
    th = 2 * np.pi * np.arange(n) / n
    c = np.asarray(center_m, float)
    pts = np.stack([c[0] + radius_m * np.cos(th), c[1] + radius_m * np.sin(th)], axis=1)
    xi, _ = pb.point_values(pts)
    k = pb.omega / pb.outer.sound_speed
    from scipy.special import j0

    return 1j * pb.omega * xi.mean(axis=0) / j0(k * radius_m)


def _gather(comm, *arrays):
    """Concatenate per-rank arrays on every rank (small arrays only)."""
    out = []
    for a in arrays:
        parts = comm.allgather(np.asarray(a))
        out.append(np.concatenate(parts, axis=0))
    return out


def traction_curve(st: StreamingProblem, sol: StreamingSolution, comm) -> dict:
    """``Delta f^a`` normal/tangential against the position angle, sorted (all ranks).

    Collective; ranks that hold no interface element contribute empty arrays (the curve
    projection of :meth:`StreamingProblem.traction_jump` works with them).
    """
    tj = st.traction_jump(sol)
    ang, fn, ft, fraw, w = _gather(comm, tj["angle_rad"].ravel(), tj["normal_Pa"].ravel(),
                                   tj["tangential_Pa"].ravel(), tj["normal_raw_Pa"].ravel(),
                                   tj["weights_m"].ravel())
    order = np.argsort(ang)
    return {"angle_rad": ang[order], "normal_Pa": fn[order], "tangential_Pa": ft[order],
            "normal_raw_Pa": fraw[order], "weights_m": w[order]}


def run_streaming(scene, outdir: Path, comm, command_line=()) -> dict:
    """Solve acoustics and fixed-capsule streaming of ``scene``, write outputs (collective).

    Parameters
    ----------
    scene : pcaps.scene.Scene
        Resolved scene with ``scene.physics == ["acoustics", "streaming"]`` and a
        capsule (``elastic``: membrane held fixed; ``rigid``: held fixed and free).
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
    if kind == "none":
        raise ValueError("run_streaming: the scene needs a capsule ('capsule.kind' elastic "
                         "or rigid) for the fixed-capsule streaming problem")
    scale = scene["capsule.radius_m"]
    phases = {}
    t0 = time.perf_counter()
    mspec = MeshSpec.from_scene(scene)
    msh = outdir / "mesh.msh"
    stats = generate_msh(mspec, msh, order=1, comm=comm)
    pcomm = PETSc.COMM_WORLD if comm.size > 1 else PETSc.COMM_SELF
    mesh = Mesh.from_file(msh, comm=pcomm, order=int(scene["mesh.order"]),
                          curve=scene_curve(scene), scale=scale)
    phases["mesh_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    pb = problem_from_scene(scene, mesh, scale)
    t1 = time.perf_counter()
    pb.solve()
    acoustic_time = time.perf_counter() - t1
    phases["acoustics_s"] = time.perf_counter() - t0
    lx, ly = scene.derived["Lx_m"], scene.derived["Ly_m"]
    centre = list(scene["capsule.center_m"] or [lx / 2, ly / 2])
    _, p1 = pb.point_values([[0.0, ly / 2]])
    preset = PETSc.Options().getString("streaming_preset", "schur")
    if preset not in SOLVERS:
        raise ValueError(f"-streaming_preset {preset}: expected one of {', '.join(SOLVERS)}")
    t0 = time.perf_counter()
    st = streaming_problem(pb, centre, solver=preset)
    t1 = time.perf_counter()
    res = solve_streaming(pb, st)
    streaming_time = time.perf_counter() - t1
    phases["streaming_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    curve_data = traction_curve(st, res.fixed, comm)
    v_nodes = st.integrator.node_coordinates("v") * scale
    v2, p2 = _nodal(st, res.fixed.local)
    fields = {"v2": v2, "p2": p2}
    if res.free_local is not None:
        v2f, p2f = _nodal(st, res.free_local)
        fields.update({"v2_free": v2f, "p2_free": p2f})
    io.write_fields(outdir, comm, st.degree, v_nodes, fields, cell_region=mesh.cell_region)
    rigid = kind == "rigid"
    u_bg = background_velocity(pb, centre, 3.0 * scale) if rigid else None
    if scene["output.plots"]:
        _plots(scene, outdir, comm, st, v_nodes, fields, centre, curve_data)
    acoustics = {
        "p1_max_Pa": pb.pressure_max(exclude_wall_strip=True),
        "p1_wall_mid_left_Pa": float(abs(p1[0])),
        "energy_density_mean_J_m3": pb.mean_energy_density(),
        "dofs": pb.dofs,
        "solve_time_s": acoustic_time,
    }
    v_free_max = st.velocity_max(res.free_local) if res.free_local is not None else None
    streaming = {
        "v2_max_m_s": res.fixed.v_max_m_s,
        "moment_acoustic_N": None if rigid else res.moment_N,
        "torque_N": res.moment_N if rigid else None,
        "omega_rigid_rad_s": res.omega_rad_s,
        "schur_iterations": res.fixed.iterations if preset != "lu" else None,
        "velocity_inner_iterations": res.fixed.inner_iterations
        if preset == "schur-krylov" else None,
        "dofs": st.layout.global_size,
        "solve_time_s": streaming_time,
    }
    details = {
        "interface": "rigid particle" if rigid else "membrane held fixed",
        "force_N_m": [float(f) for f in res.fixed.force_N_m],
        "acoustic_stress_max_Pa": res.stress_max_Pa,
        "traction_jump_normal_max_Pa": None if curve_data is None else
        float(np.max(np.abs(curve_data["normal_Pa"]))),
        "traction_jump_tangential_max_Pa": None if curve_data is None else
        float(np.max(np.abs(curve_data["tangential_Pa"]))),
        "solver_preset": preset,
    }
    if rigid:
        details.update({
            "torque_per_rate_N_s": res.torque_per_rate_N_s,
            "rotation_rev_s": res.omega_rad_s / (2 * np.pi),
            "v2_max_free_m_s": v_free_max,
            "background_v1_m_s": [[float(u.real), float(u.imag)] for u in u_bg],
        })
    phases["output_s"] = time.perf_counter() - t0
    summary = {
        "pcaps_version": pcaps.__version__, "scene": scene.name, "ranks": comm.size,
        "wall_time_s": time.perf_counter() - t_start, "steps": 0,
        "acoustics": acoustics, "streaming": streaming, "streaming_details": details,
        "mesh": {"cells": stats.ncells, "min_edge_m": stats.min_edge,
                 "max_edge_m": stats.max_edge, "worst_quality": stats.worst_quality},
        "solver": {"acoustics_ksp": "preonly+lu(mumps)",
                   **{f"acoustics_{k}": v for k, v in pb.timings.items()},
                   **{f"streaming_{k}": v for k, v in st.timings.items()},
                   "frequency_Hz": pb.omega / (2 * np.pi), "length_scale_m": scale,
                   "streaming_preset": preset},
        # wall time per phase: mesh (gmsh + DMPlex), acoustics (assembly + factorization
        # + solve), streaming (assembly + solver set-up + solves), output (fields, plots)
        "timings": {k: comm.allreduce(v, op=MPI.MAX) for k, v in phases.items()},
    }
    io.write_summary(outdir, comm, summary)
    write_resolved_scene(outdir, comm, scene, command_line)
    st.destroy()
    pb.destroy()
    comm.Barrier()
    return summary


def _plots(scene, outdir: Path, comm, st: StreamingProblem, nodes, fields, centre,
           curve_data) -> None:
    """Streamlines over the speed around the capsule (fig. 6b) and ``Delta f^a`` (fig. 17)."""
    plots = outdir / "plots"
    curve = scene_curve(scene)
    outline = curve.point(np.linspace(0, 2 * np.pi, 400)) if curve is not None else None
    c = np.asarray(centre, float)
    a0 = scene["capsule.radius_m"]
    win = 3.0 * a0
    phi = scene["drive.phase_rad"]
    name = "v2_free" if "v2_free" in fields else "v2"
    streamline_plot(plots / "streaming_speed.png", comm, nodes, fields[name], c, win,
                    outline, f"Mean Lagrangian velocity <v2>, phi = {phi:.3g} rad"
                    + (" (free rigid particle)" if name == "v2_free" else ""))
    plot.plot_field(plots / "streaming_speed_cavity.png", st.degree, nodes, fields["v2"],
                    f"|<v2>| in the cavity, phi = {phi:.3g} rad", "|<v2>| (m/s)",
                    curves=[outline] if outline is not None else None, comm=comm)
    if comm.rank == 0 and curve_data is not None:
        traction_plot(plots / "traction_jump.png", curve_data,
                      f"Acoustic stress jump on the fixed interface, phi = {phi:.3g} rad")
    comm.Barrier()


def streamline_plot(path, comm, nodes, velocity, centre, half_width: float, outline,
                    title: str, n: int = 160) -> None:
    """Streamlines of ``<v2>`` over its speed on a regular grid near the capsule.

    The P3 nodal values of the cells near the window are gathered on rank 0 and
    interpolated linearly (``scipy.interpolate.griddata``) onto an ``n x n`` grid
    (collective; rank 0 draws).
    """
    cen = nodes.mean(axis=1)
    near = np.all(np.abs(cen - centre) < 1.3 * half_width, axis=1)
    pts, vals = _gather(comm, nodes[near].reshape(-1, 2), velocity[near].reshape(-1, 2))
    if comm.rank != 0:
        comm.Barrier()
        return
    from matplotlib.figure import Figure
    from scipy.interpolate import griddata

    xs = np.linspace(centre[0] - half_width, centre[0] + half_width, n)
    ys = np.linspace(centre[1] - half_width, centre[1] + half_width, n)
    gx, gy = np.meshgrid(xs, ys)
    u = griddata(pts, vals[:, 0], (gx, gy), method="linear")
    v = griddata(pts, vals[:, 1], (gx, gy), method="linear")
    speed = np.hypot(u, v)
    um = 1e6
    fig = Figure(figsize=(6.4, 5.4), layout="constrained")
    ax = fig.add_subplot()
    art = ax.pcolormesh(gx * um, gy * um, speed, shading="auto", cmap="viridis")
    fig.colorbar(art, ax=ax, label="|<v2>| (m/s)")
    ok = np.isfinite(u) & np.isfinite(v)
    ax.streamplot(xs * um, ys * um, np.where(ok, u, 0.0), np.where(ok, v, 0.0),
                  color="white", density=1.6, linewidth=0.6, arrowsize=0.7)
    if outline is not None:
        ax.plot(outline[:, 0] * um, outline[:, 1] * um, color="red", lw=1.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (um)")
    ax.set_ylabel("y (um)")
    ax.set_title(title)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).print_png(str(path))
    comm.Barrier()


def traction_plot(path, data: dict, title: str) -> None:
    """Plot the normal (mean removed) and tangential ``Delta f^a`` against alpha (fig. 17)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.add_subplot()
    alpha = np.mod(data["angle_rad"], 2 * np.pi)
    order = np.argsort(alpha)
    ax.plot(alpha[order] / np.pi, data["normal_Pa"][order], label="normal (mean removed)")
    ax.plot(alpha[order] / np.pi, data["tangential_Pa"][order], label="tangential")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel("position angle alpha / pi")
    ax.set_ylabel("Delta f^a (Pa)")
    ax.set_title(title)
    ax.legend()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig).print_png(str(path))
