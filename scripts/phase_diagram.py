"""Figure 12a-like: the dynamical states of several sweep folders in one (phi, u0) diagram.

    python scripts/phase_diagram.py OUT.png OUT.json SOURCE [SOURCE ...]

A SOURCE is a sweep folder or ``TABLE.json@U0``, a docs/results table of earlier runs
(``cases`` with ``phi_over_pi_64``, ``alpha0``, ``state``) made at the amplitude ``U0`` (m).
Every finished case of a folder is placed at (phi / (pi/64), u0) from its own
``scene.resolved.toml`` (so a folder may vary either, or set one with ``--set``), with the
marker of its state (:data:`pcaps.sweep.STATE_MARKERS`); only alpha0 = 0.8 is drawn.  The
JSON lists each case with its state, steady D and theta, period, decision time, wall time
and the folder's command.
"""

import json
import sys
import tomllib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pcaps.sweep import STATE_MARKERS, read_rows  # noqa: E402


def cases(folder: Path) -> list[dict]:
    """Return the finished cases of a sweep folder with their phase and amplitude."""
    _, rows = read_rows(folder)
    out = []
    for r in rows:
        if r["status"] != "done":
            continue
        with open(folder / r["folder"] / "scene.resolved.toml", "rb") as f:
            scene = tomllib.load(f)
        s = r["summary"]
        out.append({"phi_over_pi_64": scene["drive"]["phase_rad"] / (np.pi / 64),
                    "u0_m": scene["drive"]["amplitude_m"],
                    "alpha0": scene["capsule"]["aspect_ratio"], "state": r["state"],
                    "D": r["D"], "theta_rad": r["theta_rad"],
                    "state_period_s": s.get("capsule.state_period_s"),
                    "theta_amplitude_rad": s.get("capsule.theta_amplitude_rad"),
                    "marker_circulation_rad_s": s.get("capsule.marker_circulation_rad_s"),
                    "state_decided_at_s": s.get("capsule.state_decided_at_s"),
                    "wall_time_s": r["wall_time_s"], "folder": str(folder / r["folder"])})
    return out


def table_cases(source: str) -> list[dict]:
    """Return the cases of ``TABLE.json@U0`` with their amplitude."""
    path, u0 = source.rsplit("@", 1)
    rows = json.loads(Path(path).read_text())["cases"]
    return [{**r, "u0_m": float(u0), "folder": path} for r in rows]


def main(png: str, out_json: str, folders: list[str]) -> None:
    """Draw the diagram of ``folders`` into ``png``; write the table to ``out_json``."""
    table = [c for f in folders
             for c in (table_cases(f) if "@" in f else cases(Path(f)))]
    table = [c for c in table if abs(c["alpha0"] - 0.8) < 1e-12]
    fig, ax = plt.subplots(figsize=(6.5, 3.2))
    for state, (marker, colour) in STATE_MARKERS.items():
        pick = [c for c in table if c["state"] == state]
        if pick:
            ax.scatter([c["phi_over_pi_64"] for c in pick], [c["u0_m"] * 1e11 for c in pick],
                       marker=marker, color=colour, s=70, label=state)
    ax.set_xlabel(r"$\phi$ / ($\pi$/64)")
    ax.set_ylabel(r"$u_0$ / $10^{-11}$ m")
    amplitudes = sorted({c["u0_m"] * 1e11 for c in table})
    ax.set_yticks(amplitudes)
    ax.set_ylim(0, 1.3 * max(amplitudes))
    ax.set_xticks(sorted({round(c["phi_over_pi_64"]) for c in table}))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", ncol=4)
    ax.set_title(r"Dynamical states, $\alpha_0$ = 0.8, $\theta_0$ = $\pi$/2 (cf. figure 12a)")
    fig.tight_layout()
    fig.savefig(png, dpi=130)
    commands = []
    for f in folders:
        if "@" in f:
            commands.append({"table": f})
        else:
            commands.append(read_rows(Path(f))[0])
    Path(out_json).write_text(json.dumps({"sweeps": commands, "cases": table}, indent=1))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3:])
