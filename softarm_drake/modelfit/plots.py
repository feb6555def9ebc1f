"""Figures of the calibration experiment and fit (``docs/calibration.md``)."""

from __future__ import annotations

import numpy as np

from softarm_drake.arm.params import CHANNELS
from softarm_drake.io.figures import save_figure, subplots

AXES = ("x", "y", "z")


def plot_record(rec, path, sections=()) -> None:
    """Commands, measured tip and chamber readings of an excitation record."""
    n = 3 if rec.chamber is not None else 2
    fig, axes = subplots(n, 1, figsize=(12, 2.6 * n + 0.8), sharex=True)
    for j, name in enumerate(CHANNELS):
        axes[0].plot(rec.t, rec.commands[:, j] / 1e3, lw=0.9, label=name)
    axes[0].set(ylabel="command (kPa)", title="calibration experiment")
    axes[0].legend(fontsize=8, ncol=5)
    seen = np.all(np.isfinite(rec.tip), axis=1)
    for j, a in enumerate(AXES):
        axes[1].plot(rec.t[seen], rec.tip[seen, j] * 1e3, ".", ms=1.5, label=f"tip {a}")
    axes[1].set(ylabel="measured tip (mm)")
    axes[1].legend(fontsize=8, ncol=3)
    if rec.chamber is not None:
        for j, name in enumerate(CHANNELS):
            axes[2].plot(rec.t, rec.chamber[:, j] / 1e3, lw=0.8, label=name)
        axes[2].set(ylabel="chamber (kPa)")
    for ax in axes:
        ax.grid(alpha=0.3)
        for name, t0, _t1 in sections:
            if name != "settle":
                ax.axvline(t0, color="0.6", lw=0.5)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


def plot_fit_tip(rec, before, after, split: int, path) -> None:
    """Measured tip against the initial and the fitted model's, per axis;
    the held-out part shaded."""
    fig, axes = subplots(3, 1, figsize=(12, 8), sharex=True)
    seen = np.all(np.isfinite(rec.tip), axis=1)
    for j, (ax, a) in enumerate(zip(axes, AXES, strict=True)):
        ax.plot(rec.t[seen], rec.tip[seen, j] * 1e3, ".", ms=1.5, color="0.4", label="measured")
        ax.plot(rec.t, before[:, j] * 1e3, lw=0.8, color="C3", alpha=0.7, label="initial model")
        ax.plot(rec.t, after[:, j] * 1e3, lw=0.9, color="C0", label="fitted model")
        ax.axvspan(rec.t[split], rec.t[-1], color="C2", alpha=0.08, label="held out")
        ax.set(ylabel=f"tip {a} (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, ncol=4)
    axes[0].set_title("tip: measured and simulated from the commands alone")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


def plot_fit_pressure(rec, before, after, split: int, path) -> None:
    fig, axes = subplots(5, 1, figsize=(12, 10), sharex=True)
    for j, (ax, name) in enumerate(zip(axes, CHANNELS, strict=True)):
        ax.plot(rec.t, rec.chamber[:, j] / 1e3, lw=0.8, color="0.4", label="measured")
        ax.plot(rec.t, before[:, j] / 1e3, lw=0.8, color="C3", alpha=0.7, label="initial model")
        ax.plot(rec.t, after[:, j] / 1e3, lw=0.9, color="C0", label="fitted model")
        ax.axvspan(rec.t[split], rec.t[-1], color="C2", alpha=0.08)
        ax.set(ylabel=f"{name} (kPa)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, ncol=3)
    axes[0].set_title("chamber pressures: measured and simulated")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
