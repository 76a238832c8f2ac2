"""What ``pcaps run`` prints: the dry run (``--dry-run``) and the end-of-run table.

Not collective (rank 0 prints).
"""

from __future__ import annotations

import math
import time
from pathlib import Path


def dry_run(scene) -> str:
    """Return what ``pcaps run --dry-run`` prints: values, derived values, the mesh.

    The mesh is generated in a temporary folder (gmsh, serial) and deleted; not
    collective, nothing is written elsewhere.
    """
    import tempfile

    from pcaps.mesh.generate import MeshSpec, generate_msh
    from pcaps.scene import KEYS

    lines = [f"scene '{scene.name}' ({', '.join(scene.physics)}): every value "
             f"(* = set by the file or --set)"]
    for name in KEYS:
        unit = KEYS[name].unit
        mark = "*" if name in scene.explicit else " "
        lines.append(f" {mark} {name} = {scene[name]!r}{f' {unit}' if unit else ''}")
    lines.append("derived:")
    lines += [f"   {k} = {v:.6g}" for k, v in scene.derived.items()]
    with tempfile.TemporaryDirectory(prefix="pcaps-dry-run-") as tmp:
        t0 = time.perf_counter()
        stats = generate_msh(MeshSpec.from_scene(scene), Path(tmp) / "mesh.msh", order=1)
        lines.append(f"the mesh it would build ({time.perf_counter() - t0:.1f} s to mesh):")
        lines.append(stats.format_table())
    lines.append(cost_estimate(scene, 2 * (stats.dof_counts(3, 2) + stats.dof_counts(2))))
    return "\n".join(lines)


#: measured coupled steps (``pcaps bench capsule``, bench/results/capsule-demo.json and
#: capsule-default.json; 2-core AMD EPYC VM, one rank, fixed 1 ms steps): acoustic DOFs,
#: seconds a step, and the wall time of the run to steady from rest
MEASURED_STEPS = ((47158, 2.084, 62.5), (194298, 8.307, 294.5))


def cost_estimate(scene, acoustic_dofs: int) -> str:
    """Return the dry run's cost estimate of a coupled run, scaled from measured steps.

    The time of a step grows as a power of the first-order DOFs fitted through the two
    measured meshes (exponent 0.98: the factorizations of the moving disc dominate);
    the number of steps is ``time.end_s / time.dt_s`` for fixed steps, a range between
    the largest and the smallest step for adaptive ones, and, for a run that stops at
    steady state, what the measured runs to steady took (30-35 steps).  One core of the
    measuring machine; another machine scales it by its own speed.
    """
    if not ("membrane" in scene.physics and "acoustics" in scene.physics):
        return "cost: quasi-static or shear scene: one solve per step, no estimate given"
    (n0, s0, r0), (n1, s1, r1) = MEASURED_STEPS
    exponent = math.log(s1 / s0) / math.log(n1 / n0)
    step = s0 * (acoustic_dofs / n0) ** exponent
    per_step_to_steady = (r0 / s0, r1 / s1)
    end, dt = scene["time.end_s"], scene["time.dt_s"]
    if scene["time.until_steady"] or scene["time.until_state"]:
        lo, hi = (step * n for n in per_step_to_steady)
        what = (f"to steady: about {lo:.0f}-{hi:.0f} s ({min(per_step_to_steady):.0f}-"
                f"{max(per_step_to_steady):.0f} steps measured from rest at the paper's "
                f"drive; at most {end:g} s of physical time)")
    elif scene["time.adaptive"]:
        fewest = end / scene["time.dt_max_s"]
        what = (f"{fewest:.0f}-{end / dt:.0f} adaptive steps: about "
                f"{step * fewest:.0f}-{step * end / dt:.0f} s")
    else:
        what = f"{end / dt:.0f} steps: about {step * end / dt:.0f} s"
    return (f"cost (estimated, one core of a 2-core AMD EPYC VM): about {step:.1f} s a "
            f"coupled step at {acoustic_dofs} first-order DOFs; {what}")


#: the end-of-run report: (group, key, label, format)
REPORT = (("capsule", "state", "state", "{}"), ("shear", "state", "state", "{}"),
          ("observables", "D", "D", "{:.5g}"), ("observables", "theta_rad", "theta (rad)",
                                                "{:.5g}"),
          ("observables", "omega_tt_rad_s", "omega_tt (rad/s)", "{:.5g}"),
          ("observables", "t_s", "t (s)", "{:.5g}"), ("acoustics", "p1_max_Pa",
                                                      "p1 max (Pa)", "{:.4g}"),
          ("capsule", "steady", "steady", "{}"), ("capsule", "accepted_steps", "steps", "{}"),
          ("shear", "accepted_steps", "steps", "{}"))


def report(summary: dict, everything: bool = False) -> str:
    """Return the end-of-run report: a short table (``everything``: every summary value)."""
    if everything:
        return "\n".join(f"  {name}.{key} = {value}" for name, group in summary.items()
                         if isinstance(group, dict) for key, value in group.items())
    rows = [(label, fmt.format(summary[g][k])) for g, k, label, fmt in REPORT
            if isinstance(summary.get(g), dict) and summary[g].get(k) is not None]
    rows.append(("wall time (s)", f"{summary.get('wall_time_s', float('nan')):.1f}"))
    width = max(len(label) for label, _ in rows)
    return "\n".join(f"  {label:<{width}}  {value}" for label, value in rows) + \
        "\n  (pcaps -v run ... prints every value; all are in summary.json)"
