"""Figures and Meshcat views of planning results (``docs/architecture.md``)."""

from pathlib import Path

import numpy as np
from matplotlib.patches import Polygon
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from softarm_drake.arm import kinematics
from softarm_drake.io.figures import figure, save_figure

COLORS = (
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#9467bd",
    "#ff7f0e",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#bcbd22",
    "#7f7f7f",
    "#000000",
)


def _draw_parts(ax3, ax2, scene) -> None:
    """Every part solid (brown) and its alert region (orange: the expanded
    box, or the rounded distance band) in 3D and projected on x-y (mm)."""
    from scipy.spatial import ConvexHull

    from softarm_drake.planning.obstacles import part_surface

    for part in scene.parts():
        for alert in (False, True):
            v, tris = part_surface(part, alert=alert)
            v = v * 1e3
            style = (
                {"facecolor": "#ffa500", "alpha": 0.07, "edgecolor": "none"}
                if alert
                else {"facecolor": "#a0522d", "alpha": 0.6, "edgecolor": "none"}
            )
            ax3.add_collection3d(Poly3DCollection(v[tris], **style))
            xy = v[:, :2]
            outline = xy[ConvexHull(xy).vertices]
            if alert:
                ax2.add_patch(Polygon(outline, closed=True, fill=False, ls="--", color="#ff8c00"))
            else:
                ax2.add_patch(Polygon(outline, closed=True, color="#a0522d", alpha=0.7))


def plot_plan(path: Path, scene, paths: dict, title: str = "") -> None:
    """3D view and top view (x-y) of obstacles, alert regions and paths (mm)."""
    fig = figure(figsize=(12, 5.5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    _draw_parts(ax3, ax2, scene)
    for i, (name, w) in enumerate(paths.items()):
        w = np.asarray(w, dtype=float) * 1e3
        if len(w) == 0:
            continue
        c = COLORS[i % len(COLORS)]
        ax3.plot(w[:, 0], w[:, 1], w[:, 2], color=c, lw=1.8, label=name)
        ax2.plot(w[:, 0], w[:, 1], color=c, lw=1.8, label=name)
    s, g = np.asarray(scene.start) * 1e3, np.asarray(scene.goal) * 1e3
    for ax in (ax3,):
        ax.scatter(*s, color="g", s=40, label="start")
        ax.scatter(*g, color="r", marker="*", s=80, label="goal")
    ax2.plot(*s[:2], "go")
    ax2.plot(*g[:2], "r*", ms=12)
    lo, hi = np.asarray(scene.bounds_min) * 1e3, np.asarray(scene.bounds_max) * 1e3
    centre = (s + g) / 2
    span = max(250.0, 1.4 * np.max(np.abs(s - g)))
    ax3.set_xlim(centre[0] - span / 2, centre[0] + span / 2)
    ax3.set_ylim(centre[1] - span / 2, centre[1] + span / 2)
    ax3.set_zlim(min(hi[2], centre[2] + span / 2), max(lo[2], centre[2] - span / 2))  # z down
    ax3.set_xlabel("x (mm)")
    ax3.set_ylabel("y (mm)")
    ax3.set_zlabel("z (mm, down)")
    ax3.legend(fontsize=7, loc="upper left")
    ax2.set_aspect("equal")
    ax2.set_xlabel("x (mm)")
    ax2.set_ylabel("y (mm)")
    ax2.set_title("top view (x-y)")
    ax2.grid(alpha=0.3)
    if ax2.get_legend_handles_labels()[0]:
        ax2.legend(fontsize=7)
    fig.suptitle(title or f"scene {scene.name}: obstacles (brown) and alert regions (orange, dashed)")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def show_obstacles(meshcat, scene) -> None:
    """Obstacles solid, alert regions transparent (frame A, under /drake):
    every part of every shape, alert bands rounded."""
    from pydrake.geometry import Rgba

    from softarm_drake.planning.obstacles import alert_display_shape

    for k, part in enumerate(scene.parts()):
        name = f"{part.obstacle}/{k}"
        meshcat.SetObject(f"/drake/obstacles/{name}", part.shape, Rgba(0.63, 0.32, 0.18, 1.0))
        meshcat.SetTransform(f"/drake/obstacles/{name}", part.X_AG)
        shape, X_AG = alert_display_shape(part)
        meshcat.SetObject(f"/drake/alert/{name}", shape, Rgba(1.0, 0.65, 0.0, 0.18))
        meshcat.SetTransform(f"/drake/alert/{name}", X_AG)


def show_in_meshcat(meshcat, scene, paths: dict) -> None:
    """Obstacles solid, alert regions transparent, the arm at start and goal,
    each path in its own colour; the legend is the controls panel (one
    button per path, named with its colour) and the scene tree."""
    from pydrake.geometry import Cylinder, Rgba, Sphere

    from softarm_drake.arm.geometry import body_poses

    show_obstacles(meshcat, scene)
    arm = scene.arm
    for label, tip, color in (
        ("start", scene.start, Rgba(0.2, 0.7, 0.2, 0.45)),
        ("goal", scene.goal, Rgba(0.8, 0.2, 0.2, 0.45)),
    ):
        l, beta = kinematics.config_from_tip(np.asarray(tip, dtype=float))
        poses = body_poses([l, beta[0], beta[1]], arm, 10)
        for i, pose in enumerate(poses[:-2]):
            meshcat.SetObject(
                f"/drake/arms/{label}/seg{i}",
                Cylinder(arm.outer_width_m / 2, arm.full_length_m / 10),
                color,
            )
            meshcat.SetTransform(f"/drake/arms/{label}/seg{i}", pose)
        meshcat.SetObject(f"/drake/arms/{label}/pba", Sphere(arm.pba_radius_m), color)
        meshcat.SetTransform(f"/drake/arms/{label}/pba", poses[-2])
        meshcat.SetObject(
            f"/drake/arms/{label}/tip", Sphere(arm.tip_ball_radius_m), Rgba(1.0, 0.85, 0.0, 1.0)
        )
        meshcat.SetTransform(f"/drake/arms/{label}/tip", poses[-1])
    names = (
        "blue",
        "red",
        "green",
        "purple",
        "orange",
        "brown",
        "pink",
        "cyan",
        "olive",
        "grey",
        "black",
    )
    for i, (name, w) in enumerate(paths.items()):
        w = np.asarray(w, dtype=float)
        if len(w) < 2:
            continue
        hexc = COLORS[i % len(COLORS)].lstrip("#")
        rgb = [int(hexc[j : j + 2], 16) / 255 for j in (0, 2, 4)]
        meshcat.SetLine(f"/drake/paths/{name}", w.T, 4.0, Rgba(*rgb, 1.0))
        meshcat.AddButton(f"{name}: {names[i % len(names)]}")
