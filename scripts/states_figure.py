"""Figure 12b-like: theta(t) and D(t) of the runs of a sweep folder, one curve per case.

    python scripts/states_figure.py SWEEP_DIR OUT.png OUT.json [LABEL=RUN_DIR ...]

Writes the plot and a JSON with each case's varied values, state, period and the
decision time (from the cases' summaries), for docs/results.  Each ``LABEL=RUN_DIR`` (a
finished ``pcaps run`` folder, e.g. the reference case of figures 13-14 made by another
sweep) is drawn in black with its label and listed under ``references``.
"""

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from pcaps.io import read_timeseries  # noqa: E402
from pcaps.materials import Scales  # noqa: E402
from pcaps.runner import _state, _state_group  # noqa: E402
from pcaps.scene import load_scene  # noqa: E402
from pcaps.sweep import read_rows  # noqa: E402


def run_state(folder: Path) -> tuple:
    """Return the scene, time series and state of a finished run folder.

    The state is measured anew by this pcaps' classifier (a run may predate a fix of it),
    as the ``summary.json`` keys ``state``, ``state_period_s``, ... (also used by
    ``scripts/state_panels.py``).
    """
    scene = load_scene(folder / "scene.resolved.toml")
    ts = read_timeseries(folder / "timeseries.csv")
    rows = [dict(zip(ts, values, strict=True)) for values in zip(*ts.values(), strict=True)]
    return scene, ts, _state_group(_state(scene, rows, Scales.from_scene(scene)))


def _reference(spec: str) -> tuple[str, Path, dict]:
    """``LABEL=RUN_DIR`` -> label, folder and the numbers of the run's summary."""
    label, folder = spec.split("=", 1)
    cap = json.loads((Path(folder) / "summary.json").read_text())["capsule"]
    _, _, state = run_state(Path(folder))
    return label, Path(folder), {"label": label, "folder": folder, **state,
                                 "accepted_steps": cap.get("accepted_steps")}


def main(folder: str, png: str, out_json: str, references: list[str] = ()) -> None:
    """Plot theta(t), D(t) of every finished case of ``folder``; write the table."""
    definition, rows = read_rows(Path(folder))
    varied = [k for k, _ in definition["vary"]]
    fig, (ax_t, ax_d) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    table = []
    for r in rows:
        if r["status"] != "done":
            continue
        case = Path(folder) / r["folder"]
        ts = read_timeseries(case / "timeseries.csv")
        # a case continued by hand (pcaps run --resume with a later end) has a newer
        # summary than the sweep's table: take the state from the case's own summary
        summary = json.loads((case / "summary.json").read_text())
        cap, ob = summary["capsule"], summary["observables"]
        r = {**r, "state": cap["state"], "D": ob["D"], "theta_rad": ob["theta_rad"],
             "summary": {**r["summary"], **{f"capsule.{k}": v for k, v in cap.items()}}}
        label = ", ".join(f"{k.rsplit('.', 1)[-1]} = {r[k]:.4g}" for k in varied)
        label += f": {r['state']}"
        ax_t.plot(ts["t_s"], ts["theta_rad"] / 3.141592653589793, label=label)
        ax_d.plot(ts["t_s"], ts["D"])
        s = r["summary"]
        table.append({**{k: r[k] for k in varied}, "state": r["state"], "D": r["D"],
                      "theta_rad": r["theta_rad"],
                      "state_period_s": s.get("capsule.state_period_s"),
                      "theta_amplitude_rad": s.get("capsule.theta_amplitude_rad"),
                      "state_decided_at_s": s.get("capsule.state_decided_at_s"),
                      "marker_circulation_rad_s": s.get("capsule.marker_circulation_rad_s"),
                      "accepted_steps": s.get("capsule.accepted_steps"),
                      "wall_time_s": r["wall_time_s"]})
    refs = []
    for spec in references:
        label, run, numbers = _reference(spec)
        ts = read_timeseries(run / "timeseries.csv")
        ax_t.plot(ts["t_s"], ts["theta_rad"] / 3.141592653589793, "k",
                  label=f"{label}: {numbers['state']}")
        ax_d.plot(ts["t_s"], ts["D"], "k")
        refs.append(numbers)
    ax_t.set_ylabel("theta / pi")
    ax_d.set_ylabel("D")
    ax_d.set_xlabel("t (s)")
    ax_t.legend(fontsize=8)
    for ax in (ax_t, ax_d):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    Path(out_json).write_text(json.dumps({"sweep": definition, "cases": table,
                                          "references": refs}, indent=1))


if __name__ == "__main__":
    main(*sys.argv[1:4], references=sys.argv[4:])
