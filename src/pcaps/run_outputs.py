"""The outputs of the quasi-static runs: fields, plots and summary groups.

What :func:`pcaps.runner.run` writes for the scenes solved once (``acoustics``;
``acoustics, streaming``; docs/design.md section 5): the first-order field's fields,
``p1_rms*.png`` (figures 6a/7a) and the ``acoustics`` group; the fixed-capsule
streaming's fields, ``streaming_speed*.png`` (figure 6b), ``traction_jump.png``
(figure 17) and the ``streaming`` group.  :func:`p1_plots` also draws the coupled run's
field at t = 0.  Collective on the problem's communicator; rank 0 writes the files.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from mpi4py import MPI

from pcaps import io, plot
from pcaps.mesh import build
from pcaps.physics.streaming import background_velocity, nodal_flow, traction_curve
from pcaps.solvers import STOKES_PRESETS

if TYPE_CHECKING:
    from pcaps.problem import CapsuleProblem


def acoustics_outputs(scene: Any, outdir: Path, pb: CapsuleProblem, write_fields: bool) -> dict:
    """Fields, plots and the ``acoustics`` group of the first-order field (collective)."""
    ac = pb.acoustics
    lx, ly = scene.derived["Lx_m"], scene.derived["Ly_m"]
    centre = list(scene["capsule.center_m"] or [lx / 2, ly / 2])
    xi, p1 = ac.point_values([[0.0, ly / 2], centre])
    nodes, fields = ac.nodal_fields()
    comm = pb.comm.tompi4py()
    if write_fields and scene["output.fields"]:
        names = ("xi_re", "xi_im", "v1_re", "v1_im", "p1_re", "p1_im", "p1_rms",
                 "energy_density")
        io.write_fields(outdir, comm, ac.degree, nodes, {n: fields[n] for n in names},
                        cell_region=pb.mesh.cell_region)
    if scene["output.plots"]:
        p1_plots(scene, outdir, comm, ac.degree, nodes, fields["p1_rms"], centre)
    v1c = 1j * ac.omega * xi[1]
    group = {"p1_max_Pa": ac.pressure_max(exclude_wall_strip=True),
             "p1_wall_mid_left_Pa": float(abs(p1[0])), "p1_center_Pa": float(abs(p1[1])),
             "v1_center_m_s": [[float(v1c[0].real), float(v1c[0].imag)],
                               [float(v1c[1].real), float(v1c[1].imag)]],
             "energy_density_mean_J_m3": ac.mean_energy_density(), "dofs": ac.dofs,
             "solve_time_s": ac.timings["factorization_s"] + ac.timings["solve_s"]}
    # p1_max_Pa is the max over B' (the wall strip, where the corners carry a local spike
    # of the conflicting wall conditions (3.2)/(3.3), excluded)
    details = {"p1_max_with_corners_Pa": ac.pressure_max(),
               "frequency_Hz": ac.omega / (2 * np.pi), "amplitude_m": ac.amplitude,
               "phase_rad": ac.phase,
               "xi_center_m": [[float(xi[1][0].real), float(xi[1][0].imag)],
                               [float(xi[1][1].real), float(xi[1][1].imag)]]}
    return {"acoustics": group, "acoustics_details": details}


def p1_plots(scene: Any, outdir: Path, comm: Any, k: int, nodes: np.ndarray,
             p_rms: np.ndarray, centre: Any) -> None:
    """RMS pressure around the capsule (figures 6a/7a) and in the whole cavity (collective)."""
    curve = build.scene_curve(scene)
    curves = [curve.point(np.linspace(0, 2 * np.pi, 400))] if curve is not None else None
    c = np.asarray(centre, float)
    win = 6.0 * scene["capsule.radius_m"]
    centroid = nodes[:, :3].mean(axis=1)
    shown = (np.abs(centroid - c) < win).all(axis=1)
    lo = p_rms[shown].min() if shown.any() else np.inf
    hi = p_rms[shown].max() if shown.any() else -np.inf
    lo, hi = comm.allreduce(lo, op=MPI.MIN), comm.allreduce(hi, op=MPI.MAX)
    phi = plot.phase_text(scene["drive.phase_rad"])
    label = r"$p_1^\mathrm{rms}$"
    plot.plot_field(outdir / "plots" / "p1_rms.png", k, nodes, p_rms,
                    f"RMS acoustic pressure around the capsule, $\\phi$ = {phi}",
                    label, curves=curves, comm=comm,
                    xlim=(c[0] - win, c[0] + win), ylim=(c[1] - win, c[1] + win),
                    vmin=lo, vmax=hi, unit="Pa")
    # the wall corners carry a spike of the two walls' conflicting motions (3.2)/(3.3):
    # the colour scale is capped below it and the figure says where it is
    plot.plot_field(outdir / "plots" / "p1_rms_cavity.png", k, nodes, p_rms,
                    f"RMS acoustic pressure in the cavity, $\\phi$ = {phi}",
                    label, curves=curves, comm=comm, unit="Pa")


def streaming_outputs(scene: Any, outdir: Path, pb: CapsuleProblem, res: Any) -> dict:
    """Fields, plots and the ``streaming`` group of the fixed-capsule streaming (collective)."""
    st, comm = pb.stokes, pb.comm.tompi4py()
    rigid = scene["capsule.kind"] == "rigid"
    centre = list(scene["capsule.center_m"])
    curve_data = traction_curve(st, res.fixed)
    v_nodes = st.integrator.node_coordinates("v") * pb.length
    v2, p2 = nodal_flow(st, res.fixed.local)
    fields = {"v2": v2, "p2": p2}
    if res.free_local is not None:
        fields["v2_free"], fields["p2_free"] = nodal_flow(st, res.free_local)
    if scene["output.fields"]:
        io.write_fields(outdir, comm, st.degree, v_nodes, fields,
                        cell_region=pb.mesh.cell_region)
    if scene["output.plots"]:
        _streaming_plots(scene, outdir, comm, st.degree, v_nodes, fields, centre, curve_data)
    preset = STOKES_PRESETS[scene["solver.stokes"]]
    streaming = {"v2_max_m_s": res.fixed.v_max_m_s,
                 "moment_acoustic_N": None if rigid else res.moment_N,
                 "torque_N": res.moment_N if rigid else None,
                 "omega_rigid_rad_s": res.omega_rad_s,
                 "schur_iterations": None if preset.direct else res.fixed.iterations,
                 "velocity_inner_iterations": res.fixed.inner_iterations
                 if preset.velocity_amg else None,
                 "dofs": st.layout.global_size,
                 "solve_time_s": st.timings["solve_s"]}
    details = {"interface": "rigid particle" if rigid else "membrane held fixed",
               "force_N_m": [float(f) for f in res.fixed.force_N_m],
               "acoustic_stress_max_Pa": res.stress_max_Pa,
               "traction_jump_normal_max_Pa": float(np.max(np.abs(curve_data["normal_Pa"]))),
               "traction_jump_tangential_max_Pa":
                   float(np.max(np.abs(curve_data["tangential_Pa"]))),
               "solver_preset": preset.name}
    if rigid:
        u_bg = background_velocity(pb.acoustics, centre, 3.0 * pb.length)
        details.update({"torque_per_rate_N_s": res.torque_per_rate_N_s,
                        "rotation_rev_s": res.omega_rad_s / (2 * np.pi),
                        "v2_max_free_m_s": st.velocity_max(res.free_local),
                        "background_v1_m_s": [[float(u.real), float(u.imag)] for u in u_bg]})
    return {"streaming": streaming, "streaming_details": details}


def _streaming_plots(scene, outdir: Path, comm, k: int, nodes, fields, centre,
                     curve_data) -> None:
    """Streamlines over the speed around the capsule (fig. 6b) and ``Delta f^a`` (fig. 17)."""
    plots = outdir / "plots"
    curve = build.scene_curve(scene)
    outline = curve.point(np.linspace(0, 2 * np.pi, 400)) if curve is not None else None
    phi = plot.phase_text(scene["drive.phase_rad"])
    name = "v2_free" if "v2_free" in fields else "v2"
    plot.plot_streamlines(plots / "streaming_speed.png", comm, nodes, fields[name], centre,
                          3.0 * scene["capsule.radius_m"], outline,
                          f"Mean Lagrangian velocity, $\\phi$ = {phi}"
                          + (" (free rigid particle)" if name == "v2_free" else ""))
    plot.plot_field(plots / "streaming_speed_cavity.png", k, nodes, fields["v2"],
                    f"Mean flow in the cavity, $\\phi$ = {phi}",
                    r"$|\langle \mathbf{v}_2 \rangle|$", unit="m/s",
                    curves=[outline] if outline is not None else None, comm=comm)
    if comm.rank == 0:
        plot.plot_traction_jump(plots / "traction_jump.png", curve_data,
                                f"Acoustic stress jump on the fixed interface, "
                                f"$\\phi$ = {phi}")
    comm.Barrier()

