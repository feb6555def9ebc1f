"""Matplotlib figures for the control test (``docs/architecture.md``): the paper's Fig. 7
(tip vs time, first against last trial) and Fig. 8 (RMSE vs trial).
Axes show mm and kPa, labelled; data stay SI."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from softarm_drake.io.figures import save_figure, subplots

AXES = ("x", "y", "z")


def plot_trials(path: Path, first, last, target, tolerance_m: float) -> None:
    """x, y, z vs time of two trials with the target and its band: the true
    tip, or the camera's where there is no ground truth (a real rig)."""
    truth = first.truth_source != "none"
    fig, axes = subplots(3, 1, figsize=(8, 8), sharex=True)
    for i, ax in enumerate(axes):
        tgt = target[i] * 1e3
        ax.axhspan(tgt - tolerance_m * 1e3, tgt + tolerance_m * 1e3, color="0.85", label="±tol")
        ax.axhline(tgt, color="k", lw=0.8, ls="--", label="target")
        if truth:
            ax.plot(first.t, first.true_tip[:, i] * 1e3, color="tab:blue", label=f"trial {first.trial}")
            ax.plot(last.t, last.true_tip[:, i] * 1e3, color="tab:red", label=f"trial {last.trial}")
        else:
            for tr, color in ((first, "tab:blue"), (last, "tab:red")):
                ax.step(
                    tr.t, tr.measured_tip[:, i] * 1e3, where="post", color=color, label=f"trial {tr.trial}"
                )
        if truth:
            ax.plot(
                last.t,
                last.measured_tip[:, i] * 1e3,
                ".",
                ms=2,
                color="tab:red",
                alpha=0.4,
                label=f"trial {last.trial} camera",
            )
        ax.set_ylabel(f"{AXES[i]} (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right", fontsize=8, ncol=3)
    axes[-1].set_xlabel("time (s)")
    what = "Tip position" if truth else "Tip position as the camera saw it (no ground truth)"
    fig.suptitle(f"{what}: first vs last trial (cf. XU22 Fig. 7)")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def plot_rmse(path: Path, rmse_m, *, camera: bool = False) -> None:
    """RMSE per axis vs trial number (the paper's Fig. 8); ``camera``: of
    the measured tip (a run without ground truth)."""
    rmse = np.asarray(rmse_m) * 1e3
    trials = np.arange(1, rmse.shape[0] + 1)
    fig, ax = subplots(figsize=(7, 4))
    for i in range(3):
        ax.plot(trials, rmse[:, i], "o-", ms=3, label=AXES[i])
    ax.set_xlabel("trial")
    ax.set_ylabel("camera RMSE (mm)" if camera else "RMSE (mm)")
    ax.set_title(
        "Tracking RMSE per trial" + (" as the camera saw it" if camera else "") + " (cf. XU22 Fig. 8)"
    )
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def plot_pressures(path: Path, first, last, limit_pa) -> None:
    """Commanded and chamber pressures of two trials (kPa)."""
    fig, axes = subplots(2, 1, figsize=(8, 6), sharex=True)
    names = ("pea", "b1", "b2", "b3", "b4")
    for ax, tr in zip(axes, (first, last), strict=True):
        for c in range(5):
            line = ax.plot(tr.t, tr.chamber_pressure[:, c] / 1e3, label=names[c])[0]
            ax.step(tr.t, tr.command[:, c] / 1e3, where="post", ls=":", color=line.get_color())
        ax.axhline(max(limit_pa) / 1e3, color="k", ls="--", lw=0.8, label="limit")
        ax.set_ylabel(f"trial {tr.trial} (kPa)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, ncol=6)
    axes[-1].set_xlabel("time (s)  — solid: chamber, dotted: command")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
