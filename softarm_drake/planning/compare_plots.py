"""Box plots and path overlays for ``plan compare``."""

from pathlib import Path

import numpy as np

from softarm_drake.io.figures import save_figure, subplots
from softarm_drake.planning.viz import plot_plan


def _box(ax, records, key, scale, ylabel, title):
    names, data = [], []
    for name, recs in records.items():
        vals = [r[key] * scale for r in recs if r.get("valid") and r.get(key) is not None]
        names.append(name)
        data.append(vals if vals else [np.nan])
    ax.boxplot(data, tick_labels=names, showfliers=True)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.tick_params(axis="x", rotation=45)
    ax.grid(alpha=0.3, axis="y")


def plot_compare(out: Path, scene, records: dict) -> None:
    """compare_boxplots.png (first-solution time, lengths, clearance) and
    compare_paths.png (each planner's shortest valid path)."""
    fig, axes = subplots(1, 4, figsize=(18, 4.8))
    _box(axes[0], records, "time_to_first_solution_s", 1e3, "ms", "time to first solution")
    axes[0].set_yscale("log")
    _box(axes[1], records, "raw_length_m", 1e3, "mm", "raw path length")
    _box(axes[2], records, "length_m", 1e3, "mm", "simplified / smoothed length")
    _box(axes[3], records, "min_clearance_m", 1e3, "mm", "min clearance (axes to obstacles)")
    axes[3].axhline(scene.alert_margin * 1e3, ls="--", color="orange", label="alert margin")
    axes[3].legend(fontsize=8)
    fig.suptitle(f"planner comparison on {scene.name}")
    fig.tight_layout()
    save_figure(fig, out / "compare_boxplots.png", dpi=110)
    best = {}
    for name, recs in records.items():
        ok = [r for r in recs if r.get("valid")]
        if ok:
            best[name] = min(ok, key=lambda r: r["length_m"])["waypoints"]
    plot_plan(out / "compare_paths.png", scene, best, f"{scene.name}: shortest valid path of each planner")
