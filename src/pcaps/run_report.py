"""What ``pcaps run`` prints: the dry run (``--dry-run``) and the end-of-run table.

Not collective (rank 0 prints).
"""

from __future__ import annotations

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
    return "\n".join(lines)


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
