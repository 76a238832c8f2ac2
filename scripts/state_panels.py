"""Figure 12b-e-like panels: one run of each dynamical state, side by side.

    python scripts/state_panels.py [--tmax=T] OUT.png OUT.json LABEL=RUN_DIR [...]

Each ``RUN_DIR`` is a finished ``pcaps run`` folder (a sweep case folder will do).  The
figure has, on top, theta(t) and D(t) of every run (figure 12b); below, one column per
run (figures 12c-e; ``--tmax`` limits the time axis of the top two, the lower ones show
each whole run): the two material markers' paths about the centroid with the last
membrane shape (from the run's checkpoint) and its major axis, and the markers' angle in
the body frame, psi - theta, against time.  That angle is what tells the states apart:
constant when the capsule is stable, decreasing without bound when the membrane
circulates (swinging, tank-treading), oscillating about a constant while theta itself
turns (tumbling: the markers turn with the body).

The JSON lists, per run, the state measured anew by this pcaps' classifier, its period,
the total turn of theta and of the markers in the body frame (in turns), and the run's
cost.
"""

import json
import sys
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from states_figure import run_state  # noqa: E402  (scripts/ is on sys.path)

from pcaps.materials import Scales  # noqa: E402

COLOURS = {"stable": "tab:green", "swinging": "tab:blue", "tumbling": "tab:red",
           "tank-treading": "tab:purple", "rotating": "tab:orange",
           "undecided": "tab:gray"}


def _marker_angles(ts: dict, marker: int) -> np.ndarray:
    """Unwrapped angle of a marker about the centroid (rad)."""
    dx = ts[f"marker{marker}_x_m"] - ts["centroid_x_m"]
    dy = ts[f"marker{marker}_y_m"] - ts["centroid_y_m"]
    return np.unwrap(np.arctan2(dy, dx))


def _last_shape(run: Path, length_m: float) -> np.ndarray | None:
    """Membrane nodes of the run's checkpoint (m) ordered around the centroid, closed."""
    path = run / "checkpoint" / "state.npz"
    if not path.exists():
        return None
    # stored in units of the capsule radius (pcaps.materials.Scales)
    positions = np.load(path, allow_pickle=True)["positions"] * length_m
    centre = positions.mean(axis=0)
    order = np.argsort(np.arctan2(*(positions - centre).T[::-1]))
    return np.vstack([positions[order], positions[order[:1]]])


def _run(spec: str) -> dict:
    """``LABEL=RUN_DIR`` (no "=" in the label) -> the run's series and numbers."""
    label, folder = spec.split("=", 1)
    run = Path(folder)
    scene, ts, state = run_state(run)
    theta = np.unwrap(2.0 * ts["theta_rad"]) / 2.0  # theta is an axis: defined mod pi
    body = [_marker_angles(ts, m) - theta for m in (1, 2)]
    cap = json.loads((run / "summary.json").read_text())["capsule"]
    numbers = {"label": label, "folder": folder, **state,
               "t_end_s": float(ts["t_s"][-1]),
               "theta_turns": float((theta[-1] - theta[0]) / (2 * np.pi)),
               "marker_body_turns": [float((b[-1] - b[0]) / (2 * np.pi)) for b in body],
               "accepted_steps": cap.get("accepted_steps"),
               "mean_step_s": cap.get("mean_step_s")}
    return {"label": label, "run": run, "ts": ts,
            "shape": _last_shape(run, Scales.from_scene(scene).length_m),
            "theta": theta, "body": body,
            "numbers": numbers}


def main(png: str, out_json: str, specs: list[str], tmax: float | None = None) -> None:
    """Draw the panels of the runs ``specs`` (``LABEL=RUN_DIR``); write the table."""
    runs = [_run(s) for s in specs]
    n = len(runs)
    fig = plt.figure(figsize=(4.0 * n, 10))
    grid = fig.add_gridspec(4, n, height_ratios=[1, 1, 1.6, 1])
    ax_t = fig.add_subplot(grid[0, :])
    ax_d = fig.add_subplot(grid[1, :], sharex=ax_t)
    for j, r in enumerate(runs):
        state = r["numbers"]["state"]
        colour = COLOURS.get(state, "k")
        ts = r["ts"]
        ax_t.plot(ts["t_s"], r["theta"] / np.pi, color=colour,
                  label=f"{r['label']}: {state}")
        ax_d.plot(ts["t_s"], ts["D"], color=colour)
        ax_p = fig.add_subplot(grid[2, j])
        cx, cy = ts["centroid_x_m"], ts["centroid_y_m"]
        for m, style in ((1, "tab:blue"), (2, "tab:pink")):
            x = (ts[f"marker{m}_x_m"] - cx) * 1e6
            y = (ts[f"marker{m}_y_m"] - cy) * 1e6
            ax_p.plot(x, y, color=style, lw=0.8, alpha=0.7)
            ax_p.plot(x[-1], y[-1], "o", color=style)
        shape = r["shape"]
        if shape is not None:
            sx, sy = (shape - shape[:-1].mean(axis=0)).T * 1e6
            ax_p.plot(sx, sy, color=colour)
            half = 1.2 * np.max(np.hypot(sx, sy))
            t_end = r["theta"][-1]
            ax_p.plot([-half * np.cos(t_end), half * np.cos(t_end)],
                      [-half * np.sin(t_end), half * np.sin(t_end)], "r--", lw=0.8)
        ax_p.set_aspect("equal")
        ax_p.set_title(f"{r['label']} ({state})", fontsize=9)
        ax_p.set_xlabel("x - x_c (um)")
        if j == 0:
            ax_p.set_ylabel("y - y_c (um)")
        ax_b = fig.add_subplot(grid[3, j])
        for b, style in zip(r["body"], ("tab:blue", "tab:pink"), strict=True):
            ax_b.plot(ts["t_s"], b / (2 * np.pi), color=style)
        ax_b.set_xlabel("t (s)")
        if j == 0:
            ax_b.set_ylabel("marker angle - theta (turns)")
        ax_b.grid(alpha=0.3)
    ax_t.set_ylabel("theta / pi")
    ax_d.set_ylabel("D")
    ax_d.set_xlabel("t (s)")
    if tmax is not None:
        ax_t.set_xlim(0.0, tmax)
        shown = [r["theta"][r["ts"]["t_s"] <= tmax] / np.pi for r in runs]
        ax_t.set_ylim(min(s.min() for s in shown) - 0.1, max(s.max() for s in shown) + 0.1)
    ax_t.legend(fontsize=8)
    for ax in (ax_t, ax_d):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    Path(out_json).write_text(json.dumps({"runs": [r["numbers"] for r in runs]},
                                         indent=1))
    for r in runs:
        print(json.dumps(r["numbers"]))


if __name__ == "__main__":
    args = sys.argv[1:]
    limit = None
    if args and args[0].startswith("--tmax="):
        limit = float(args.pop(0).split("=", 1)[1])
    main(args[0], args[1], args[2:], tmax=limit)
