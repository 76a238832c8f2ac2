"""The figures of ``pcaps fit``: observed against fitted, and the misfit profiles.

* ``plots/observed-vs-fitted.png``: one panel per observable; steady rows as observed
  values (with their 95 % bars, ``1.96 sigma``, where the data carry sigma) and fitted
  values over the rows, series rows as curves in time;
* ``plots/profiles.png``: one panel per parameter: chi^2 against the change of
  ``ln(parameter)`` from the optimum: the profile (the others re-fitted, in the local
  Gauss-Newton model; it crosses the 95 % bounds at ``chi2 + q^2 s^2``), the slice (the
  others held) and the forward runs on it (the finite-difference run, the ``--profile``
  runs), the 95 % interval dashed.

Not collective.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pcaps.fit.observations import OBSERVABLES

LABELS = {"D": r"$D$", "theta_rad": r"$\theta$ (rad)", "omega_tt_rad_s": r"$\omega_{tt}$ (rad/s)"}


def _observed_panel(ax, name: str, rows: list[dict]) -> None:
    steady = [r for r in rows if r["observable"] == name and r["t_s"] is None]
    series = [r for r in rows if r["observable"] == name and r["t_s"] is not None]
    if steady:
        x = np.arange(len(steady))
        obs = [r["observed"] for r in steady]
        bars = [1.96 * r["sigma"] if r["sigma"] else 0.0 for r in steady]
        ax.errorbar(x, obs, yerr=bars, fmt="o", color="k", capsize=3, label="observed")
        ax.plot(x, [r["fitted"] for r in steady], "s", mfc="none", color="tab:red", ms=8,
                label="fitted")
        ax.set_xticks(x, [f"row {r['row']}" for r in steady], fontsize=8)
    for number in sorted({r["row"] for r in series}):
        pts = [r for r in series if r["row"] == number]
        t = [r["t_s"] for r in pts]
        ax.errorbar(t, [r["observed"] for r in pts],
                    yerr=[1.96 * r["sigma"] if r["sigma"] else 0.0 for r in pts], fmt="o",
                    ms=3, color="k", capsize=2,
                    label="observed" if number == series[0]["row"] else None)
        ax.plot(t, [r["fitted"] for r in pts], "-", color="tab:red",
                label="fitted" if number == series[0]["row"] else None)
        ax.set_xlabel(r"$t$ (s)")
    ax.set_ylabel(LABELS.get(name, name))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def plot_fit(problem, data: dict) -> list[Path]:
    """Draw the figures of a fit into ``OUT/plots``; return their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    plots = problem.outdir / "plots"
    plots.mkdir(exist_ok=True)
    names = [n for n in OBSERVABLES if any(r["observable"] == n for r in data["rows"])]
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.6), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        _observed_panel(ax, name, data["rows"])
    fig.suptitle(f"Observed (95 % bars) and fitted: {problem.observations.path.name}",
                 fontsize=10)
    fig.tight_layout()
    first = plots / "observed-vs-fitted.png"
    fig.savefig(first, dpi=130)
    plt.close(fig)
    profiles = data["profiles"]
    fig, axes = plt.subplots(1, len(profiles), figsize=(4.2 * len(profiles), 3.6),
                             squeeze=False)
    for ax, prof in zip(axes[0], profiles, strict=True):
        p = data["parameters"][prof["parameter"]]
        reach = max([abs(d) for d, _ in prof["runs"]] + [abs(prof["fd_offset"])]
                    + ([2.5 * p["stderr_log"]] if p["stderr_log"] else []))
        d = np.linspace(-1.2 * reach, 1.2 * reach, 201)
        chi2 = prof["optimum_chi2"]
        if prof.get("profile_curvature"):
            ax.plot(d, chi2 + prof["profile_curvature"] * d * d, "-", color="tab:red",
                    label="profile (others re-fitted)")
        ax.plot(d, chi2 + prof["slope"] * d + prof["curvature"] * d * d, "-", color="0.5",
                label="slice (others held)")
        ax.set_ylim(chi2 - 1.0, chi2 + 4.0 * data_quantile(data) ** 2 * (data["s2"] or 1.0))
        ax.plot([0.0], [prof["optimum_chi2"]], "o", color="tab:red", label="optimum")
        ax.plot([prof["fd_offset"]], [prof["fd_chi2"]], "^", color="k",
                label="finite-difference run" if prof["fd_is_run"] else
                "slice at the difference step")
        if prof["runs"]:
            ax.plot(*zip(*prof["runs"], strict=True), "s", color="tab:blue",
                    label="profile runs")
        if p["stderr_log"]:
            for side in (-1, 1):
                ax.axvline(side * data_quantile(data) * p["stderr_log"], color="tab:green",
                           ls="--", lw=0.8)
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.set_xlabel(r"$\Delta \ln$ " + prof["parameter"].rsplit(".", 1)[-1])
        ax.set_ylabel(r"$\chi^2$")
        ax.set_title(prof["parameter"] if p["identifiable"] else
                     f"{prof['parameter']} (not identifiable)", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Misfit along each parameter through the optimum\n(dashed: the 95 % "
                 "interval)", fontsize=10)
    fig.tight_layout()
    second = plots / "profiles.png"
    fig.savefig(second, dpi=130)
    plt.close(fig)
    return [first, second]


def data_quantile(data: dict) -> float:
    """Return the 95 % quantile the intervals of a fit used (1.96 or Student's t)."""
    for p in data["parameters"].values():
        if p["stderr_log"] and p["ci95"]:
            import math

            return math.log(p["ci95"][1] / p["estimate"]) / p["stderr_log"]
    return 1.96
