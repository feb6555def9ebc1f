"""The tip from one synchronous image set: candidates per view, every
combination triangulated, checked and either accepted or refused with a
cause (``docs/camera.md``).

A combination (one candidate per view) is accepted when the triangulated
point lies in front of every camera, projects within
``max_reprojection_error_px`` of each view's detection and lies inside the
tracker's workspace box. The frame is valid when the accepted combinations
agree on one ball (closer than ``duplicate_distance_m``); never is a
position made up. Among accepted combinations the ones with the most
views whose ball is whole (:attr:`Ball.whole`) win, then the fewest partly
hidden ones: with three cameras, a ball half behind an obstacle in one
view is left out when the other two see it whole. Causes of an invalid frame, in the order they are
checked:

- ``no_ball``: fewer views than required show any candidate;
- ``several_candidates``: accepted combinations disagree (two balls);
- ``outside_workspace``: every consistent combination lies outside the box;
- ``wrong_size``: the combinations that reproject lie at distances where a
  ball of the tip's radius would look bigger or smaller than it does (with
  two views, a candidate on the other's epipolar line always reprojects;
  its size gives the mismatch away);
- ``reprojection``: no combination is consistent across the views.

Triangulation: the point nearest (in angle) to every view's ray, a
weighted linear least-squares solve re-weighted by the inverse squared
distance twice (hand-written: ``cv2.triangulatePoints`` takes two views
only and minimises an algebraic error).
"""

from __future__ import annotations

import dataclasses as dc
import itertools

import numpy as np

from softarm_drake.errors import InputError
from softarm_drake.vision.ball import Ball, find_balls
from softarm_drake.vision.camera_file import CameraCalibration
from softarm_drake.vision.settings import TrackerParams

CAUSES = ("no_ball", "several_candidates", "outside_workspace", "wrong_size", "reprojection")


@dc.dataclass
class TipFix:
    """The tip from one frame set."""

    valid: bool
    tip_m: np.ndarray  # (3,) frame A; NaN when not valid
    cause: str  # '' when valid, else one of CAUSES
    views: list[dict]  # per camera: camera, candidates, pixel, reprojection_error_px (used views)
    balls: list[list[Ball]]  # per camera: its candidates

    def to_json(self) -> dict:
        return {
            "valid": self.valid,
            "tip_m": [float(v) for v in self.tip_m] if self.valid else None,
            "cause": self.cause or None,
            "views": self.views,
        }


def triangulate(centres: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """The point (3,) closest in angle to the rays c_j + s d_j (frame A)."""
    w = np.ones(len(centres))
    p = np.zeros(3)
    for _ in range(3):
        A = np.zeros((3, 3))
        b = np.zeros(3)
        for c, d, wj in zip(centres, dirs, w, strict=True):
            P = np.eye(3) - np.outer(d, d)
            A += wj * P
            b += wj * P @ c
        p = np.linalg.solve(A, b)
        w = 1.0 / np.maximum(np.sum((p - centres) ** 2, axis=1), 1e-12)
    return p


def check_image_sizes(images, cals) -> None:
    for img, cal in zip(images, cals, strict=True):
        h, w = img.shape[:2]
        if (w, h) != (cal.width, cal.height):
            raise InputError(
                f"camera {cal.name}: image is {w}x{h} but its calibration is {cal.width}x{cal.height}"
            )


def _hypotheses(balls, need: int):
    options = []
    for view in balls:
        fitted = [b for b in view if b.fitted]
        options.append([*fitted, None] if need < len(balls) else fitted)
    for combo in itertools.product(*options):
        if sum(b is not None for b in combo) >= need:
            yield combo


def locate_tip(
    images,
    cals: list[CameraCalibration],
    params: TrackerParams,
    *,
    ball_radius_m: float | None,
    seed: int = 0,
) -> TipFix:
    """The tip in frame A from one image per camera (RGB/RGBA uint8, in
    the order of ``cals``); ``ball_radius_m``: the tip ball's radius (the
    arm's ``tip_ball_radius_m``; None skips the size check)."""
    check_image_sizes(images, cals)
    balls = [
        find_balls(img, cal, params, seed=seed + j)
        for j, (img, cal) in enumerate(zip(images, cals, strict=True))
    ]
    return tip_from_balls(balls, cals, params, ball_radius_m=ball_radius_m)


def _size_ok(p, cals, combo, used, radius: float | None, tolerance: float) -> bool:
    """Does each view's ball look as big as a ball of ``radius`` at ``p`` would?"""
    if not radius:
        return True
    for j in used:
        d = np.linalg.norm(p - cals[j].p_AC)
        expected = cals[j].focal_px * radius / np.sqrt(max(d**2 - radius**2, 1e-12))
        if abs(combo[j].radius_px / expected - 1.0) > tolerance:
            return False
    return True


def tip_from_balls(
    balls: list[list[Ball]], cals, params: TrackerParams, *, ball_radius_m: float | None
) -> TipFix:
    need = params.min_views or len(cals)
    lo, hi = np.array(params.workspace_min_m), np.array(params.workspace_max_m)
    views_seen = sum(any(b.fitted for b in view) for view in balls)
    accepted, consistent, sized = [], 0, 0
    if views_seen >= need:
        for combo in _hypotheses(balls, need):
            used = [j for j, b in enumerate(combo) if b is not None]
            centres = np.array([cals[j].p_AC for j in used])
            dirs = np.array([cals[j].R_AC @ combo[j].axis_C for j in used])
            p = triangulate(centres, dirs)
            if any(cals[j].to_camera(p)[2] <= 0 for j in used):
                continue
            errs = [float(np.linalg.norm(cals[j].project(p)[0] - combo[j].centre_px)) for j in used]
            if max(errs) > params.max_reprojection_error_px:
                continue
            consistent += 1
            if not _size_ok(p, cals, combo, used, ball_radius_m, params.size_tolerance):
                continue
            sized += 1
            if np.all(p >= lo) and np.all(p <= hi):
                accepted.append((len(used), max(errs), p, combo, errs))
    counts = [len(v) for v in balls]
    cause = ""
    if views_seen < need:
        cause = "no_ball"
    elif not accepted:
        cause = "outside_workspace" if sized else ("wrong_size" if consistent else "reprojection")
    else:
        # the most views whose ball is whole, then the fewest partly hidden ones, then the most views
        def rank(a):
            whole = sum(b.whole for b in a[3] if b is not None)
            return (whole, -(a[0] - whole))

        top = max(rank(a) for a in accepted)
        best = sorted((a for a in accepted if rank(a) == top), key=lambda a: a[1])
        # every accepted combination must be this ball, seen by other views (within a few mm)
        if any(np.linalg.norm(a[2] - best[0][2]) > params.duplicate_distance_m for a in accepted):
            cause = "several_candidates"
    if cause:
        views = [
            {"camera": c.name, "candidates": n, "pixel": None, "reprojection_error_px": None}
            for c, n in zip(cals, counts, strict=True)
        ]
        return TipFix(False, np.full(3, np.nan), cause, views, balls)
    _, _, p, combo, errs = best[0]
    views, k = [], 0
    for j, cal in enumerate(cals):
        b = combo[j]
        view = {"camera": cal.name, "candidates": counts[j], "pixel": None, "reprojection_error_px": None}
        if b is not None:
            view.update(
                pixel=[float(v) for v in b.centre_px], reprojection_error_px=errs[k], radius_px=b.radius_px
            )
            k += 1
        views.append(view)
    return TipFix(True, p, "", views, balls)
