"""Figures of a tracking run: the paper's Fig. 11 B/C and Fig. 12."""

from pathlib import Path

import numpy as np

from softarm_drake.io.figures import save_figure, subplots
from softarm_drake.planning.obstacle_distance import ObstacleDistance
from softarm_drake.planning.viz import plot_plan


def plot_paths(path: Path, scene, planned, executed, title: str, tip_label: str = "true tip") -> None:
    """3D and top view of the planned vs executed path (cf. XU22 Fig. 11 B, C)."""
    plot_plan(path, scene, {"planned": planned, f"executed ({tip_label})": executed}, title)


def plot_obstacle_distance(path: Path, scene, t, tip, target, tip_label: str = "true tip") -> None:
    """Tip-to-obstacle-surface distance vs time, with the alert border (cf. XU22 Fig. 12)."""
    field = ObstacleDistance(scene)
    fig, ax = subplots(figsize=(8, 4))
    if len(field):
        ax.plot(t, field.nearest(target) * 1e3, color="k", lw=1.2, label="planned (target)")
        ax.plot(
            t,
            field.nearest(tip) * 1e3,
            color="tab:red",
            lw=1.2,
            label=f"executed ({tip_label})",
        )
    ax.axhline(scene.alert_margin * 1e3, color="tab:blue", ls="--", label="alert border")
    ax.axhline(0.0, color="0.4", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance tip to obstacle surface (mm)")
    ax.set_title("tip-to-obstacle distance (cf. XU22 Fig. 12)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def plot_tracking_xyz(
    path: Path, t, tip, target, body_t, body_clearance, tip_label="true tip", body_label="body clearance"
) -> None:
    """x, y, z and target vs time, and the arm body's clearance."""
    fig, axes = subplots(4, 1, figsize=(8, 9), sharex=True)
    for i, name in enumerate("xyz"):
        axes[i].plot(t, target[:, i] * 1e3, "k--", lw=1, label="target (waypoint)")
        axes[i].plot(t, tip[:, i] * 1e3, color="tab:red", label=tip_label)
        axes[i].set_ylabel(f"{name} (mm)")
        axes[i].grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[3].plot(body_t, np.asarray(body_clearance) * 1e3, color="tab:green")
    axes[3].axhline(0, color="k", lw=0.8)
    axes[3].set_ylabel(f"{body_label} (mm)", fontsize=8)
    axes[3].set_xlabel("time (s)")
    axes[3].grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
