"""Calibration boards in photos the sub-pixel detector gives up on
(``docs/camera.md``): the classic detector with ``cornerSubPix`` takes over,
every image is reported with its detector and residual, a skipped image says
why, and k3 is fitted only when the residuals ask for it. The views are drawn
here from a known pinhole camera (no rendering needed)."""

import json

import cv2
import numpy as np
import pytest

from softarm_drake import camera
from softarm_drake.vision import calibration as vc
from softarm_drake.vision.boards import CLASSIC, SUBPIXEL, BoardSpec

BOARD = BoardSpec("checkerboard", (9, 7), 0.02)
K = np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]])
SIZE = (640, 480)
PPS = 40  # board-image pixels per square


def board_view(rvec, tvec):
    """The board seen by the pinhole camera K from pose (rvec, tvec) (board
    frame B to camera): the board's image warped by H = K [r1 r2 t]."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, float))
    s = BOARD.square_m / PPS  # metres per board-image pixel
    H = K @ np.column_stack([R[:, 0] * s, R[:, 1] * s, np.asarray(tvec, float)])
    return cv2.warpPerspective(BOARD.image(PPS), H / H[2, 2], SIZE, borderValue=255, flags=cv2.INTER_AREA), H


def poses(n, seed=0):
    rng = np.random.default_rng(seed)
    w, h = BOARD.size_m
    for _ in range(n):
        yield (
            rng.normal(0, 0.35, 3),
            np.r_[-w / 2 + rng.normal(0, 0.02), -h / 2 + rng.normal(0, 0.02), rng.uniform(0.35, 0.5)],
        )


def blurred_and_dim(img, blur=5.0, contrast=0.15, noise=4.0, seed=0):
    """A defocused, under-exposed, noisy photo of ``img`` (what a lab's
    camera gives in a dark corner of the bench)."""
    rng = np.random.default_rng(seed)
    g = cv2.GaussianBlur(img, (0, 0), blur).astype(float)
    return (128 + (g - 128) * contrast + rng.normal(0, noise, g.shape)).clip(0, 255).astype(np.uint8)


def true_corners(H):
    nx, ny = BOARD.squares[0] - 1, BOARD.squares[1] - 1
    j, i = np.mgrid[0:ny, 0:nx]
    # (pixel centres at integers: the corner between board pixels 39 and 40 is at 39.5)
    pts = np.column_stack([(i.ravel() + 1) * PPS - 0.5, (j.ravel() + 1) * PPS - 0.5, np.ones(nx * ny)]) @ H.T
    return pts[:, :2] / pts[:, 2:]


@pytest.fixture(scope="module")
def views():
    out = [board_view(r, t) for r, t in poses(9)]
    return [(img, H) for img, H in out if BOARD.find(img).obj is not None][:8]


def test_the_classic_detector_finds_a_board_the_sub_pixel_one_misses(views):
    img, H = views[0]
    hard = blurred_and_dim(img)
    nx, ny = BOARD.squares[0] - 1, BOARD.squares[1] - 1
    # the premise: OpenCV's sub-pixel detector gives up on this photo
    for flags in (cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY, 0):
        assert not cv2.findChessboardCornersSB(hard, (nx, ny), flags=flags)[0]
    found = BOARD.find(hard)
    assert found.detector == CLASSIC
    truth = true_corners(H)

    def rms(pts):
        return float(np.sqrt(np.mean(np.sum((_ordered(pts, truth) - truth) ** 2, axis=1))))

    raw = cv2.findChessboardCorners(
        hard, (nx, ny), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    )[1]
    assert rms(found.img) < 0.75 and rms(found.img) < 0.5 * rms(raw.reshape(-1, 2))  # refined
    sharp = BOARD.find(img)
    assert sharp.detector == SUBPIXEL and rms(sharp.img) < 0.1  # the sharp photo keeps the sub-pixel one


def _ordered(found, truth):
    """A checkerboard's corners are numbered from either end: compare in the truth's order."""
    return found if np.linalg.norm(found - truth) <= np.linalg.norm(found[::-1] - truth) else found[::-1]


def test_calibration_uses_every_image_either_detector_finds(views, tmp_path):
    images = {f"view_{k}.png": img for k, (img, _) in enumerate(views)}
    images["view_0.png"] = blurred_and_dim(views[0][0])
    images["blank.png"] = np.full(SIZE[::-1], 200, np.uint8)
    folder = tmp_path / "shots"
    folder.mkdir()
    for name, img in images.items():
        cv2.imwrite(str(folder / name), img)
    out = tmp_path / "cal"
    args = ["calibrate", "--name", "c", "--board", "checkerboard", "--squares", "9x7", "--square-m", "0.02"]
    assert camera.main([*args, "--images", folder, "--out", out, "--quiet"]) == 0
    report = json.loads((out / "c.fit.json").read_text())["intrinsics"]
    per = report["per_image"]
    assert set(report["used"]) == {f"view_{k}.png" for k in range(len(views))}
    assert report["skipped"] == ["blank.png"] and "neither detector found" in per["blank.png"]["skipped"]
    assert per["view_0.png"]["detector"] == CLASSIC
    assert all(per[f"view_{k}.png"]["detector"] == SUBPIXEL for k in range(1, len(views)))
    assert all(per[n]["rms_px"] < 1.0 for n in report["used"])
    # the views come from a distortion-free camera: k3 buys nothing and is not fitted
    assert report["k3"]["fitted"] is False and "not more than 5 %" in report["k3"]["why"]
    assert report["fx"] == pytest.approx(800, rel=0.01)


def test_k3_is_fitted_when_the_residuals_ask_for_it():
    """Corners projected through a wide-angle lens with a strong k3 (OpenCV's
    own model, 0.05 px noise): fitting k3 lowers the RMS a lot, so it is
    kept; ``fit_k3=False`` still fixes it."""
    K_wide = np.array([[300.0, 0, 320], [0, 300.0, 240], [0, 0, 1]])
    dist = np.array([-0.05, 0.02, 0.0, 0.0, 0.3])
    obj = BOARD.find(BOARD.image(PPS)).obj  # the corners in frame B
    rng = np.random.default_rng(0)
    objs, imgs = [], []
    for rvec, tvec in poses(12, seed=3):
        tvec = tvec * np.r_[1.0, 1.0, 0.6]  # close: the board spans the wide field (r up to 1)
        pts, _ = cv2.projectPoints(obj, rvec, tvec, K_wide, dist)
        objs.append(obj)
        imgs.append((pts.reshape(-1, 2) + rng.normal(0, 0.05, (len(obj), 2))).astype(np.float32))
    _, k3 = vc.fit_intrinsics(objs, imgs, SIZE)
    assert k3["fitted"] is True and k3["rms_px_k3_fitted"] < 0.95 * k3["rms_px_k3_fixed"], k3
    assert k3["rms_px_k3_fitted"] < 0.08
    (_, _, d, _, _), k3 = vc.fit_intrinsics(objs, imgs, SIZE, fit_k3=False)
    assert k3["fitted"] is False and d.ravel()[4] == 0.0
