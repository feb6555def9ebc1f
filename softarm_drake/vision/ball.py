"""Finding the yellow tip ball in one image (``docs/camera.md``).

1. **Candidates**: pixels whose HSV colour lies in the tracker's hue range
   with enough saturation and brightness (``cv2.inRange``), grouped into
   blobs (the mask's outer contours, ``cv2.findContours``); the largest
   ``max_candidates`` blobs of at least ``min_area_px`` are kept.
2. **Sub-pixel outline**: along the radial line through every boundary
   pixel of a blob, the place where a yellowness score ((R + G) / 2 - B,
   linear in the colours an edge pixel mixes) crosses half-way between its
   value inside and outside the ball, by linear interpolation.
3. **Ball fit, exact under perspective**: the rays through a sphere's
   outline form a circular cone around the ray to its centre, so every
   outline ray r (unit, distortion removed) satisfies r . w = 1 with
   w = a / cos(alpha) (a: the axis, alpha: the half-angle). The fit is
   linear in w. Fitting the cone rather than a circle or ellipse in the
   image matters off-axis, where the ellipse's centre is not the
   projection of the ball's centre.
4. **Partial occlusion**: outline points where the arm (or anything else)
   hides the ball lie inside the true outline. A RANSAC over triples of
   outline rays (three rays fix w) keeps the points within
   ``outline_tolerance_px`` of the cone, and the fit is refined on those.

Hand-written because OpenCV has no cone fit and its ``fitEllipse`` neither
refuses occluded points nor gives the perspective-correct centre; the test
suite checks it against balls drawn by OpenCV and rendered by Drake whose
centres are known.
"""

from __future__ import annotations

import dataclasses as dc

import cv2
import numpy as np

from softarm_drake.vision.camera_file import CameraCalibration
from softarm_drake.vision.settings import TrackerParams

#: radial samples (px) either side of a boundary pixel
_STEPS = np.linspace(-3.0, 3.0, 25)
_INSIDE = _STEPS <= -2.0
_OUTSIDE = _STEPS >= 2.0


@dc.dataclass
class Ball:
    """One candidate blob and the ball fitted to its outline (frame C)."""

    area_px: int
    centroid_px: np.ndarray  # (2,) of the blob's pixels
    axis_C: np.ndarray  # (3,) unit ray to the ball's centre; NaN if the fit failed
    half_angle_rad: float
    centre_px: np.ndarray  # (2,) projection of the ball's centre
    radius_px: float  # apparent radius (f * tan(alpha))
    outline_px: np.ndarray  # (n, 2) sub-pixel outline points used
    inliers: int
    outline_points: int
    rms_px: float

    @property
    def fitted(self) -> bool:
        return bool(np.all(np.isfinite(self.axis_C)))

    @property
    def whole(self) -> bool:
        """Is (almost) all of its outline on the fitted ball? A partly hidden
        ball's centre rests on part of its outline only, and is less sure."""
        return self.fitted and self.inliers >= 0.9 * self.outline_points


def ball_mask(rgb: np.ndarray, params: TrackerParams) -> np.ndarray:
    """The 0/255 mask of ball-coloured pixels of an RGB (or RGBA) uint8 image."""
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb[..., :3]), cv2.COLOR_RGB2HSV)
    lo_h, hi_h = (v / 2.0 for v in params.hue_deg)  # OpenCV: H in [0, 180)
    s, v = params.min_saturation * 255, params.min_value * 255
    return cv2.inRange(
        hsv, (int(np.floor(lo_h)), int(np.ceil(s)), int(np.ceil(v))), (int(np.ceil(hi_h)), 255, 255)
    )


def _score(rgb: np.ndarray) -> np.ndarray:
    c = rgb[..., :3].astype(np.float32)
    return 0.5 * (c[..., 0] + c[..., 1]) - c[..., 2]


def _outline(rgb, contour) -> tuple[np.ndarray, np.ndarray]:
    """(sub-pixel outline points (n, 2), blob centroid (2,)) of one external
    contour of the mask (image coordinates)."""
    H, W = rgb.shape[:2]
    pts = contour.reshape(-1, 2).astype(np.float64)
    m = cv2.moments(contour)
    centroid = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]]) if m["m00"] > 0 else pts.mean(axis=0)
    # drop the image border: there the blob's edge is the frame's, not the ball's
    keep = (pts[:, 0] > 0.5) & (pts[:, 1] > 0.5) & (pts[:, 0] < W - 1.5) & (pts[:, 1] < H - 1.5)
    pts = pts[keep]
    if len(pts) < 3:
        return np.zeros((0, 2)), centroid
    x0, y0 = (max(int(v) - 5, 0) for v in pts.min(axis=0))
    x1, y1 = (min(int(v) + 6, lim) for v, lim in zip(pts.max(axis=0), (W, H), strict=True))
    score = _score(rgb[y0:y1, x0:x1])
    normal = pts - centroid
    norm = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.where(norm > 1e-9, normal / np.maximum(norm, 1e-9), [1.0, 0.0])
    sx = (pts[:, None, 0] - x0 + normal[:, None, 0] * _STEPS).astype(np.float32)
    sy = (pts[:, None, 1] - y0 + normal[:, None, 1] * _STEPS).astype(np.float32)
    prof = cv2.remap(score, sx, sy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    inside = prof[:, _INSIDE].max(axis=1)
    outside = prof[:, _OUTSIDE].min(axis=1)
    level = 0.5 * (inside + outside)
    ok = inside - outside > 20.0  # a real edge (0-255 scale)
    # the crossing of the level nearest the boundary pixel
    d = prof - level[:, None]
    cross = (d[:, :-1] >= 0) & (d[:, 1:] < 0)
    mid = 0.5 * (_STEPS[:-1] + _STEPS[1:])
    dist = np.where(cross, np.abs(mid)[None, :], np.inf)
    k = np.argmin(dist, axis=1)
    rows = np.arange(len(pts))
    ok &= np.isfinite(dist[rows, k])
    p0, p1 = d[rows, k], d[rows, k + 1]
    frac = np.clip(p0 / np.maximum(p0 - p1, 1e-6), 0.0, 1.0)
    s = _STEPS[k] + frac * (_STEPS[k + 1] - _STEPS[k])
    out = pts + normal * s[:, None]
    return out[ok], centroid


def _cone_from(rays: np.ndarray):
    """Least-squares w with rays @ w = 1 (None if degenerate)."""
    w, *_ = np.linalg.lstsq(rays, np.ones(len(rays)), rcond=None)
    if not np.all(np.isfinite(w)) or np.linalg.norm(w) <= 1.0:
        return None
    return w


def _residual_px(rays, w, f: float) -> np.ndarray:
    nw = np.linalg.norm(w)
    a, cos_a = w / nw, 1.0 / nw
    sin_a = np.sqrt(max(1.0 - cos_a**2, 1e-16))
    return f * (rays @ a - cos_a) / sin_a


def fit_ball(outline_px: np.ndarray, cal: CameraCalibration, params: TrackerParams, rng) -> tuple:
    """(w, inlier mask, rms px) of the cone through ``outline_px`` (None if it fails)."""
    n = len(outline_px)
    if n < 8:
        return None, np.zeros(n, bool), np.inf
    rays = cal.rays(outline_px)
    f = cal.focal_px
    tol = params.outline_tolerance_px
    w = _cone_from(rays)  # no occlusion: every point on the cone, no RANSAC needed
    if w is not None:
        res = _residual_px(rays, w, f)
        if np.all(np.abs(res) < tol):
            return w, np.ones(n, bool), float(np.sqrt(np.mean(res**2)))
    best, best_count = None, 0
    for _ in range(40):
        idx = rng.choice(n, 3, replace=False)
        try:
            w = np.linalg.solve(rays[idx], np.ones(3))
        except np.linalg.LinAlgError:
            continue
        if not np.all(np.isfinite(w)) or np.linalg.norm(w) <= 1.0:
            continue
        count = int(np.sum(np.abs(_residual_px(rays, w, f)) < tol))
        if count > best_count:
            best, best_count = w, count
            if count > 0.9 * n:
                break
    if best is None:
        return None, np.zeros(n, bool), np.inf
    inl = np.abs(_residual_px(rays, best, f)) < tol
    for _ in range(3):
        if inl.sum() < 6:
            break
        w = _cone_from(rays[inl])
        if w is None:
            break
        best = w
        inl = np.abs(_residual_px(rays, best, f)) < tol
    if inl.sum() < max(8, 0.35 * n):
        return None, inl, np.inf
    res = _residual_px(rays[inl], best, f)
    return best, inl, float(np.sqrt(np.mean(res**2)))


def find_balls(
    rgb: np.ndarray, cal: CameraCalibration, params: TrackerParams, *, seed: int = 0
) -> list[Ball]:
    """The candidate balls of one image, largest first (fits that failed
    are kept with a NaN axis: they count as candidates that cannot be the ball)."""
    mask = ball_mask(rgb, params)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    # pixels of a blob ~ its contour's area plus half its boundary
    areas = [cv2.contourArea(c) + 0.5 * len(c) for c in contours]
    order = [i for i in np.argsort(areas)[::-1] if areas[i] >= params.min_area_px]
    rng = np.random.default_rng(seed)
    balls = []
    for i in order[: params.max_candidates]:
        outline, centroid = _outline(rgb, contours[i])
        w, inl, rms = fit_ball(outline, cal, params, rng)
        if w is None:
            axis, alpha, centre, radius = np.full(3, np.nan), np.nan, np.full(2, np.nan), np.nan
        else:
            axis = w / np.linalg.norm(w)
            alpha = float(np.arccos(min(1.0 / np.linalg.norm(w), 1.0)))
            centre = project_ray(cal, axis)
            radius = cal.focal_px * np.tan(alpha)
        balls.append(
            Ball(
                area_px=int(round(areas[i])),
                centroid_px=centroid,
                axis_C=axis,
                half_angle_rad=alpha,
                centre_px=centre,
                radius_px=float(radius),
                outline_px=outline[inl] if w is not None else outline,
                inliers=int(inl.sum()),
                outline_points=len(outline),
                rms_px=rms,
            )
        )
    return balls


def project_ray(cal: CameraCalibration, ray_C) -> np.ndarray:
    """The pixel (2,) of a direction in frame C (with distortion)."""
    ray_C = np.asarray(ray_C, dtype=float)
    if not cal.distorted:
        return np.array([cal.fx * ray_C[0] / ray_C[2] + cal.cx, cal.fy * ray_C[1] / ray_C[2] + cal.cy])
    uv, _ = cv2.projectPoints(ray_C.reshape(1, 1, 3), np.zeros(3), np.zeros(3), cal.K, cal.dist)
    return uv.reshape(2)
