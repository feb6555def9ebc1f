"""Synthetic photos of the tip ball that Drake did not make: drawn with
OpenCV from a known projection (the ball's exact silhouette, the rim of the
cone of rays tangent to it), with a wall, clutter, blur and noise; for
testing a tracker set-up and in the test suite (``docs/camera.md``)."""

import cv2
import numpy as np

from softarm_drake.vision.camera_file import CameraCalibration

BALL_RGB = (235, 205, 25)
DARK_BALL_RGB = (150, 120, 10)


def ball_silhouette(cal: CameraCalibration, centre_A, radius_m: float, n: int = 720) -> np.ndarray:
    """Pixels (n, 2) of the outline of a sphere seen by ``cal`` (exact:
    the rim of the cone of rays tangent to it)."""
    c = cal.to_camera(centre_A)
    d = np.linalg.norm(c)
    a = c / d
    alpha = np.arcsin(radius_m / d)
    u = np.cross(a, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    phi = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rays = np.cos(alpha) * a + np.sin(alpha) * (np.outer(np.cos(phi), u) + np.outer(np.sin(phi), v))
    pts, _ = cv2.projectPoints(rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cal.K, cal.dist)
    return pts.reshape(-1, 2)


def draw_ball(img, cal, centre_A, radius_m, colour=BALL_RGB, shade=True) -> None:
    """Fill the ball's silhouette (anti-aliased, 1/256 px precision), with a
    darker rim when ``shade``."""
    pts = ball_silhouette(cal, centre_A, radius_m)
    cv2.fillPoly(img, [np.round(pts * 256).astype(np.int32)], colour, cv2.LINE_AA, shift=8)
    if shade:
        centre = pts.mean(axis=0)
        inner = centre + 0.7 * (pts - centre)
        cv2.fillPoly(img, [np.round(inner * 256).astype(np.int32)], (250, 225, 60), cv2.LINE_AA, shift=8)


def scene_image(cal, balls, *, seed=0, noise=3.0, blur=1.0, occluder=None) -> np.ndarray:
    """A 'photo': a shaded wall, grey bars (a stand, a cable), the balls
    ``[(centre_A, radius_m), ...]``, optionally a grey occluder polygon
    (pixels) over them, then Gaussian blur and noise."""
    rng = np.random.default_rng(seed)
    h, w = cal.height, cal.width
    y, x = np.mgrid[0:h, 0:w]
    img = np.stack([150 + 40 * x / w, 160 + 30 * y / h, 175 + 0 * x], axis=-1).astype(np.uint8)
    cv2.rectangle(img, (int(0.1 * w), 0), (int(0.14 * w), h), (90, 90, 95), -1)
    cv2.line(img, (0, int(0.8 * h)), (w, int(0.7 * h)), (60, 60, 60), 3, cv2.LINE_AA)
    for centre, radius in balls:
        draw_ball(img, cal, centre, radius)
    if occluder is not None:
        cv2.fillPoly(
            img,
            [np.round(np.asarray(occluder) * 256).astype(np.int32)],
            (200, 200, 195),
            cv2.LINE_AA,
            shift=8,
        )
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    img = np.clip(img + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8)
    return img
