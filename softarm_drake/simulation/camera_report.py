"""What every run reports about its camera (``docs/camera.md``): the tip
error of every frame shown (measured minus the true tip at the capture
time, where ground truth exists), the frames lost and why, and for the
rendered camera the first and last trials' images with the detection drawn.

Files: ``camera_error.png`` (measured minus true tip per axis over trial
time, first and last trial) and, rendered, ``camera_trialNN.png``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from softarm_drake.io.figures import save_figure, subplots


def frame_errors(tr) -> np.ndarray:
    """(m, 4) capture time and measured minus true tip of every valid frame
    shown in trial ``tr`` (empty without ground truth). The true tip is
    interpolated linearly on the log grid at the capture time (exact when
    the capture falls on the grid, as with the default timing)."""
    f = tr.frames
    if len(f) == 0 or not np.all(np.isfinite(tr.true_tip)):
        return np.zeros((0, 4))
    f = f[(f[:, 4] > 0.5) & (f[:, 0] <= tr.t[-1] + 1e-9)]
    true = np.column_stack([np.interp(f[:, 0], tr.t, tr.true_tip[:, k]) for k in range(3)])
    return np.column_stack([f[:, 0], f[:, 1:4] - true])


def camera_summary(trials, kind: str, errs: list) -> dict:
    """The ``camera`` section of ``summary.json`` (``errs``: each trial's
    :func:`frame_errors`)."""
    shown = sum(len(tr.frames) for tr in trials)
    valid = sum(int(np.sum(tr.frames[:, 4] > 0.5)) for tr in trials if len(tr.frames))
    out = {
        "kind": kind,
        "frames_shown": shown,
        "frames_valid": valid,
        "frames_invalid": shown - valid,
        "tip_error_rms_m": None,
        "tip_error_max_m": None,
        "tip_error_frames": 0,
    }
    allerr = np.vstack(errs)[:, 1:] if errs and sum(len(e) for e in errs) else np.zeros((0, 3))
    if len(allerr):
        out["tip_error_rms_m"] = dict(zip("xyz", np.sqrt(np.mean(allerr**2, axis=0)).tolist(), strict=True))
        out["tip_error_max_m"] = dict(zip("xyz", np.max(np.abs(allerr), axis=0).tolist(), strict=True))
        out["tip_error_frames"] = len(allerr)
    diags = [tr.camera for tr in trials if tr.camera is not None]
    if diags:
        counts: dict = {}
        for d in diags:
            for k, v in d["counts"].items():
                counts[k] = counts.get(k, 0) + v
        out["tracker_frames"] = counts
        out["tracker_frames_per_trial"] = [
            {"trial": tr.trial, **tr.camera["counts"]} for tr in trials if tr.camera
        ]
    return out


def plot_camera_error(path: Path, trials_errors) -> None:
    """``trials_errors``: [(trial, its :func:`frame_errors`)], drawn solid then dashed."""
    fig, axes = subplots(3, 1, figsize=(8, 6.5), sharex=True)
    for (tr, e), style in zip(trials_errors, ("-", "--"), strict=False):
        if not len(e):
            continue
        for k, ax in enumerate(axes):
            ax.plot(e[:, 0], e[:, 1 + k] * 1e3, style, marker=".", ms=3, lw=0.8, label=f"trial {tr.trial}")
    for k, ax in enumerate(axes):
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylabel(f"{'xyz'[k]} error (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title("camera: measured minus true tip at each frame's capture time")
    axes[-1].set_xlabel("trial time (s)")
    fig.tight_layout()
    save_figure(fig, path)


def write_camera_report(out: Path, trials, station, kind: str) -> tuple[dict, list[str]]:
    """The camera summary and the plots written (names in ``out``)."""
    errs = [frame_errors(tr) for tr in trials]
    summary = camera_summary(trials, kind, errs)
    plots = []
    if any(len(e) for e in errs):
        shown = [0, len(trials) - 1] if len(trials) > 1 else [0]  # the first and the last trial
        plot_camera_error(out / "camera_error.png", [(trials[i], errs[i]) for i in shown])
        plots.append("camera_error.png")
    kept = getattr(station, "kept_frames", {}) or {}
    if kept and trials:
        from softarm_drake.vision.drawing import frame_set_picture

        cams = station.cameras
        for trial in sorted({trials[0].trial, trials[-1].trial}):
            frames = [f for f in kept.get(trial, []) if f.images]
            if frames:
                name = f"camera_trial{trial:02d}.png"
                frame_set_picture(out / name, frames, cams, title=f"trial {trial}")
                plots.append(name)
    return summary, plots
