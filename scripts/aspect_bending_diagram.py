"""Figures 15-16-like: dynamical states in the (Eb, alpha0) plane, per phase and mu_in.

    python scripts/aspect_bending_diagram.py [--phases=P,...] OUT.png OUT.json SOURCE [...]

A SOURCE is a sweep folder (every finished case) or one ``pcaps run`` folder.  Each run
is placed from its own ``scene.resolved.toml`` at (bending modulus, initial aspect ratio)
in the panel of its phase difference (a run at another inner viscosity a little to the
right of the scene's), with the marker of its state
(:data:`pcaps.sweep.STATE_MARKERS`, the state of the run's ``summary.json``) and, where
the inner viscosity or the shear modulus is not that of ``scenes/capsule.toml`` (Table 1),
the value next to the marker.  Circular
capsules (alpha0 = 1) tank-tread at every phase (figures 9-11): the line alpha0 = 1 is
drawn as in the paper.  ``--phases`` keeps the phases (in pi/64) listed.  Only runs
at u0 = 1e-11 m are drawn (the figures' amplitude).
The JSON lists every run with its coordinates, state, period, theta amplitude, marker
circulation rate, decision time and folder.
"""

import json
import sys
import tomllib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pcaps.scene import load_scene  # noqa: E402
from pcaps.sweep import STATE_MARKERS, read_rows  # noqa: E402

U0_M = 1e-11
#: the paper's scene (Table 1): runs at other moduli or viscosities are labelled
_TABLE1 = load_scene(Path(__file__).resolve().parents[1] / "scenes" / "capsule.toml")
MU_IN_SCENE = _TABLE1["fluid.inner.viscosity_Pa_s"]
ES_SCENE = _TABLE1["membrane.shear_modulus_N_m"]


def _run(folder: Path) -> dict:
    """Return the coordinates and state of one finished run folder."""
    with open(folder / "scene.resolved.toml", "rb") as f:
        scene = tomllib.load(f)
    summary = json.loads((folder / "summary.json").read_text())
    cap, ob = summary["capsule"], summary["observables"]
    return {"phi_over_pi_64": round(scene["drive"]["phase_rad"] / (np.pi / 64), 6),
            "u0_m": scene["drive"]["amplitude_m"],
            "alpha0": scene["capsule"]["aspect_ratio"],
            "Eb_J": scene["membrane"]["bending_modulus_J"],
            "Es_N_m": scene["membrane"]["shear_modulus_N_m"],
            "mu_in_Pa_s": scene["fluid"]["inner"]["viscosity_Pa_s"],
            "state": cap["state"], "D": ob["D"], "theta_rad": ob["theta_rad"],
            "t_end_s": ob["t_s"],
            "state_period_s": cap.get("state_period_s"),
            "theta_amplitude_rad": cap.get("theta_amplitude_rad"),
            "marker_circulation_rad_s": cap.get("marker_circulation_rad_s"),
            "state_decided_at_s": cap.get("state_decided_at_s"),
            "folder": str(folder)}


def _x(run: dict) -> float:
    """Abscissa of a run: Eb in 1e-18 J, shifted right when mu_in is not the scene's.

    A run at another inner viscosity sits next to the scene's run of the same (Eb,
    alpha0) instead of on top of it; its label says which viscosity it has.
    """
    shift = 1.0 if abs(run["mu_in_Pa_s"] - MU_IN_SCENE) < 1e-12 else 1.2
    return run["Eb_J"] * 1e18 * shift


def runs(source: str) -> list[dict]:
    """Return the finished runs of a sweep folder, or the one run of a run folder."""
    folder = Path(source)
    if (folder / "sweep.json").exists():
        _, rows = read_rows(folder)
        return [_run(folder / r["folder"]) for r in rows if r["status"] == "done"]
    return [_run(folder)]


def main(png: str, out_json: str, sources: list[str],
         phases: list[float] | None = None) -> None:
    """Draw the diagram of ``sources`` into ``png``; write the table to ``out_json``."""
    table = [r for s in sources for r in runs(s) if abs(r["u0_m"] - U0_M) < 1e-15]
    if phases is not None:
        table = [r for r in table if any(abs(r["phi_over_pi_64"] - p) < 1e-6
                                         for p in phases)]
    phases = sorted({r["phi_over_pi_64"] for r in table})
    fig, axes = plt.subplots(1, len(phases), figsize=(4.2 * len(phases), 3.8),
                             squeeze=False)
    moduli = sorted({r["Eb_J"] for r in table})
    for ax, phi in zip(axes[0], phases, strict=True):
        here = [r for r in table if r["phi_over_pi_64"] == phi]
        for state, (marker, colour) in STATE_MARKERS.items():
            pick = [r for r in here if r["state"] == state]
            if pick:
                ax.scatter([_x(r) for r in pick], [r["alpha0"] for r in pick],
                           marker=marker, color=colour, s=70, label=state,
                           facecolors="none" if state != "undecided" else colour)
        for r in here:
            text = []
            if abs(r["mu_in_Pa_s"] - MU_IN_SCENE) > 1e-12:
                text.append(f"mu_in {r['mu_in_Pa_s'] * 1e3:g}")
            if abs(r["Es_N_m"] - ES_SCENE) > 1e-15:
                text.append(f"Es x{r['Es_N_m'] / ES_SCENE:g}")
            if text:
                ax.annotate(", ".join(text), (_x(r), r["alpha0"]),
                            textcoords="offset points", xytext=(6, -10), fontsize=7)
        ax.axhline(1.0, color="tab:purple", lw=2, label="tank-treading (alpha0 = 1)")
        ax.set_xscale("log")
        ax.set_xticks([m * 1e18 for m in moduli])
        ax.set_xticklabels([f"{m * 1e18:g}" for m in moduli])
        ax.set_xlim(0.6 * moduli[0] * 1e18, 1.6 * moduli[-1] * 1e18)
        ax.set_ylim(0.75, 1.02)
        ax.set_xlabel(r"$E_b$ / $10^{-18}$ J")
        ax.set_title(rf"$\phi$ = {phi:g} $\pi$/64", fontsize=10)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(r"$\alpha_0$")
    labelled = {}
    for ax in axes[0]:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            labelled.setdefault(label, handle)
    axes[0][-1].legend(labelled.values(), labelled.keys(), fontsize=7, loc="lower right")
    fig.suptitle(r"States against $E_b$ and $\alpha_0$ (cf. figures 15-16), $u_0$ = 1e-11 m,"
                 r" $\mu_{in}$ = 6 mPa s unless marked", fontsize=10)
    fig.tight_layout()
    fig.savefig(png, dpi=130)
    Path(out_json).write_text(json.dumps({"sources": sources, "runs": table}, indent=1))
    for r in table:
        print(f"phi {r['phi_over_pi_64']:g}  alpha0 {r['alpha0']:g}  Eb {r['Eb_J']:.2g}  "
              f"Es {r['Es_N_m']:.2g}  mu_in {r['mu_in_Pa_s']:.3g}: {r['state']}")


if __name__ == "__main__":
    args = sys.argv[1:]
    keep = None
    if args and args[0].startswith("--phases="):
        keep = [float(p) for p in args.pop(0).split("=", 1)[1].split(",")]
    main(args[0], args[1], args[2:], phases=keep)
