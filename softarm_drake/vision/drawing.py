"""Images with the detection drawn (``locate --out``, a run's
``camera_trialNN.png``)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from softarm_drake.io.figures import save_figure, subplots

GREEN, RED, BLUE = (40, 220, 40), (230, 40, 40), (40, 90, 255)


def draw_detection(rgb: np.ndarray, balls, view: dict | None, cal=None, tip_m=None) -> np.ndarray:
    """A copy of ``rgb`` with every candidate's outline (red) and the
    chosen ball (green circle and centre cross), plus the triangulated tip
    projected back (blue cross) when ``cal`` and ``tip_m`` are given."""
    img = np.ascontiguousarray(rgb[..., :3]).copy()
    chosen = view.get("pixel") if view else None
    for b in balls:
        for u, v in b.outline_px[::2]:
            cv2.circle(img, (round(u), round(v)), 0, RED, -1)
    if chosen is not None:
        u, v = chosen
        r = max(view.get("radius_px") or 6.0, 3.0)
        cv2.circle(img, (round(u), round(v)), round(r + 3), GREEN, 1, cv2.LINE_AA)
        cv2.drawMarker(img, (round(u), round(v)), GREEN, cv2.MARKER_CROSS, 8, 1)
    if cal is not None and tip_m is not None and np.all(np.isfinite(tip_m)):
        u, v = cal.project(tip_m)[0]
        cv2.drawMarker(img, (round(u), round(v)), BLUE, cv2.MARKER_TILTED_CROSS, 10, 1)
    return img


def zoom(img: np.ndarray, centre, half: int = 60) -> np.ndarray:
    """A square crop around ``centre`` (pixels), padded at the borders."""
    h, w = img.shape[:2]
    u, v = (int(round(c)) for c in centre)
    pad = np.pad(img, ((half, half), (half, half), (0, 0)), constant_values=255)
    return pad[v : v + 2 * half, u : u + 2 * half]


def frame_set_picture(path: Path, frames, cams, *, title: str = "") -> None:
    """Rows: the kept frame sets; columns: each camera's full image and a
    zoom on the detection."""
    n, m = len(frames), len(cams)
    fig, axes = subplots(n, 2 * m, figsize=(4.2 * m * 1.5, 3.1 * n), squeeze=False)
    for i, fr in enumerate(frames):
        fix = fr.fix
        for j, cal in enumerate(cams):
            view = fix.views[j] if fix is not None else None
            balls = fix.balls[j] if fix is not None else []
            img = draw_detection(fr.images[j], balls, view, cal, fix.tip_m if fix is not None else None)
            ax, az = axes[i, 2 * j], axes[i, 2 * j + 1]
            ax.imshow(img)
            ax.set_title(f"{cal.name}, t = {fr.t:.1f} s", fontsize=8)
            centre = (view or {}).get("pixel") or (balls[0].centroid_px if balls else (cal.cx, cal.cy))
            az.imshow(zoom(img, centre), interpolation="nearest")
            err = (view or {}).get("reprojection_error_px")
            az.set_title(
                "zoom: "
                + (f"reprojection {err:.2f} px" if err is not None else (fix.cause if fix else "dropped")),
                fontsize=8,
            )
            for a in (ax, az):
                a.set_xticks([])
                a.set_yticks([])
        if fix is not None and fix.valid:
            tip = ", ".join(f"{v * 1e3:.1f}" for v in fix.tip_m)
            axes[i, 0].set_ylabel(f"tip ({tip}) mm", fontsize=8)
        else:
            axes[i, 0].set_ylabel(f"not valid: {fix.cause if fix else 'dropped'}", fontsize=8)
    fig.suptitle(
        f"{title}: ball outline (red), fitted ball (green), triangulated tip reprojected (blue)", fontsize=9
    )
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
