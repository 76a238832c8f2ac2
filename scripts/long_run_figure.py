"""Long-run invariants: theta, the area correction and the energy balance of every step.

    python scripts/long_run_figure.py OUT.png OUT.json LABEL=RUN_DIR [LABEL=RUN_DIR ...]

For each run folder (a finished ``pcaps run``): theta(t), the relative area correction of
every step (``time.conserve_area``: what the step would have lost or gained) and, for a
coupled run, the power balance ``energy_balance_rel`` of every step.  The JSON has the
summary numbers of each run (steps, remeshes, area drift, the corrections' sum, the
largest / median / 95th-percentile balance residual, the state and its period, the turns
of the body and the revolutions of the membrane's first marker).
"""

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pcaps.io import read_timeseries  # noqa: E402


def summarize(folder: Path) -> tuple[dict, dict]:
    """Return the time series and the summary numbers of one run folder."""
    ts = read_timeseries(folder / "timeseries.csv")
    summary = json.loads((folder / "summary.json").read_text())
    group = summary.get("capsule") or summary.get("shear")
    out = {k: group.get(k) for k in ("state", "state_period_s", "accepted_steps",
                                     "rejected_steps", "remeshes", "area_drift",
                                     "area_correction_total", "conserve_area",
                                     "energy_balance_max_rel", "energy_balance_end_rel",
                                     "mean_step_s", "tolerance", "adaptive", "dt_s")}
    out["t_end_s"] = float(ts["t_s"][-1])
    out["area_correction_signed_sum"] = float(np.sum(ts["area_correction"]))
    out["area_correction_max_step"] = float(np.abs(ts["area_correction"]).max())
    out["turns"] = float((ts["theta_rad"][0] - ts["theta_rad"][-1]) / (2 * np.pi))
    # membrane revolutions: the first marker's angle about the centroid, unwrapped
    marker = np.unwrap(np.arctan2(ts["marker1_y_m"] - ts["centroid_y_m"],
                                  ts["marker1_x_m"] - ts["centroid_x_m"]))
    out["membrane_revolutions"] = float(abs(marker[-1] - marker[0]) / (2 * np.pi))
    out["centroid_offset_max_m"] = float(np.max(np.hypot(
        ts["centroid_x_m"] - ts["centroid_x_m"][0], ts["centroid_y_m"] - ts["centroid_y_m"][0])))
    if "energy_balance_rel" in ts:
        eb = ts["energy_balance_rel"]
        eb = np.abs(eb[np.isfinite(eb)])
        out.update(energy_balance_median=float(np.median(eb)),
                   energy_balance_p95=float(np.percentile(eb, 95)))
    out["wall_s"] = float(np.sum(ts["step_s"]))
    return ts, out


def main(png: str, out_json: str, runs: list[str]) -> None:
    """Plot the runs ``LABEL=DIR`` into ``png``; write their numbers to ``out_json``."""
    fig, axes = plt.subplots(3, 1, figsize=(7, 8))
    table = {}
    for spec in runs:
        label, folder = spec.split("=", 1)
        ts, out = summarize(Path(folder))
        out["folder"] = folder
        table[label] = out
        t = ts["t_s"] / ts["t_s"][-1]
        axes[0].plot(t, ts["theta_rad"] / np.pi, label=label)
        axes[1].semilogy(t[1:], np.abs(ts["area_correction"][1:]) + 1e-18, ".", ms=2,
                         label=label)
        if "energy_balance_rel" in ts:
            axes[2].semilogy(t, np.abs(ts["energy_balance_rel"]), ".", ms=2, label=label)
    axes[0].set_ylabel("theta / pi")
    axes[1].set_ylabel("|area correction| per step")
    axes[2].set_ylabel("|(P_a - Phi - dE/dt) / P_a|")
    axes[2].set_xlabel("t / t_end")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    Path(out_json).write_text(json.dumps(table, indent=1))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3:])
