"""Plots of the camera commands: a calibration's report, a served run."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from softarm_drake.io.figures import save_figure, subplots


def plot_calibration_report(path: Path, report: dict, residuals_px) -> None:
    """Corner residuals (scatter) and each image's reprojection RMS (bars)."""
    fig, (a, b) = subplots(1, 2, figsize=(10, 4))
    intr = report.get("intrinsics", {})
    if residuals_px is not None and len(residuals_px):
        a.scatter(residuals_px[:, 0], residuals_px[:, 1], s=3, alpha=0.5)
        lim = max(0.2, float(np.max(np.abs(residuals_px))) * 1.1)
        a.set_xlim(-lim, lim)
        a.set_ylim(-lim, lim)
        a.set_aspect("equal")
        a.set_title(
            f"corner residuals, RMS {intr.get('reprojection_rms_px', float('nan')):.3f} px", fontsize=9
        )
        names = list(intr.get("per_image_rms_px", {}))
        b.bar(range(len(names)), [intr["per_image_rms_px"][n] for n in names])
        b.set_xticks(range(len(names)))
        b.set_xticklabels(names, rotation=90, fontsize=6)
        b.set_ylabel("reprojection RMS (px)")
        b.set_title("per image", fontsize=9)
    else:
        a.text(0.5, 0.5, "intrinsics kept from the existing file", ha="center", transform=a.transAxes)
        b.axis("off")
    a.set_xlabel("u residual (px)")
    a.set_ylabel("v residual (px)")
    a.grid(alpha=0.3)
    ext = report.get("extrinsics")
    pose = report.get("X_AC", {})
    note = (
        f"pose from {len(ext['images'])} view(s), RMS {ext['reprojection_rms_px']:.3f} px"
        if ext and "reprojection_rms_px" in ext
        else ("pose kept" if ext else "pose NOT calibrated")
    )
    where = np.round(pose.get("translation", []), 4).tolist()
    fig.suptitle(
        f"camera {report['camera']}: {note}; X_AC translation {where} m",
        fontsize=9,
    )
    fig.tight_layout()
    save_figure(fig, path)


def plot_served(path: Path, published: list[dict]) -> None:
    """The tip each published frame carried, per axis, and the invalid frames."""
    fig, axes = subplots(3, 1, figsize=(8, 6), sharex=True)
    t = np.array([p["capture_time_s"] for p in published]) if published else np.zeros(0)
    valid = np.array([p["valid"] for p in published], dtype=bool) if published else np.zeros(0, bool)
    tips = np.array([p["tip_m"] if p["valid"] else [np.nan] * 3 for p in published]).reshape(-1, 3)
    for k, ax in enumerate(axes):
        ax.plot(t, tips[:, k] * 1e3, ".-", ms=3, lw=0.8)
        bad = t[~valid]
        if len(bad):
            ax.plot(bad, np.full(len(bad), np.nanmin(tips[:, k] * 1e3) if valid.any() else 0.0), "rx", ms=4)
        ax.set_ylabel(f"{'xyz'[k]} (mm)")
        ax.grid(alpha=0.3)
    axes[0].set_title(
        f"published tip: {int(valid.sum())} valid of {len(published)} frames (x: not valid)", fontsize=9
    )
    axes[-1].set_xlabel("capture time (trial clock, s)")
    fig.tight_layout()
    save_figure(fig, path)
