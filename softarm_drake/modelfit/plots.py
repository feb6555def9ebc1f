"""Figures of the excitation experiment and fit (``docs/model_fit.md``)."""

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
    axes[0].set(ylabel="command (kPa)", title="excitation experiment")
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


def _measured_vs_simulated(t, measured, before, after, split: int, labels, scale: float, title: str, path):
    """One panel per channel: measured (dots where samples are sparse, as
    camera frames are), the initial and the fitted model; held-out part shaded."""
    n = measured.shape[1]
    fig, axes = subplots(n, 1, figsize=(12, 2.0 * n + 2.0), sharex=True)
    for j, (ax, label) in enumerate(zip(axes, labels, strict=True)):
        seen = np.isfinite(measured[:, j])
        style = {"ls": "", "marker": ".", "ms": 1.5} if seen.mean() < 0.5 else {"lw": 0.8}
        ax.plot(t[seen], measured[seen, j] * scale, color="0.4", label="measured", **style)
        ax.plot(t, before[:, j] * scale, lw=0.8, color="C3", alpha=0.7, label="initial model")
        ax.plot(t, after[:, j] * scale, lw=0.9, color="C0", label="fitted model")
        ax.axvspan(t[split], t[-1], color="C2", alpha=0.08, label="held out")
        ax.set(ylabel=label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, ncol=4)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


def plot_fit_tip(rec, before, after, split: int, path) -> None:
    """Measured tip against the initial and the fitted model's, per axis."""
    labels = [f"tip {a} (mm)" for a in AXES]
    title = "tip: measured and simulated from the commands alone"
    _measured_vs_simulated(rec.t, rec.tip, before, after, split, labels, 1e3, title, path)


def plot_fit_pressure(rec, before, after, split: int, path) -> None:
    """Measured chamber pressures against the initial and the fitted model's."""
    labels = [f"{name} (kPa)" for name in CHANNELS]
    title = "chamber pressures: measured and simulated"
    _measured_vs_simulated(rec.t, rec.chamber, before, after, split, labels, 1e-3, title, path)
