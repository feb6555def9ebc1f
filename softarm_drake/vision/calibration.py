"""Camera calibration with OpenCV (``docs/camera.md``): intrinsics from
many views of a board (``cv2.calibrateCamera``, plumb_bob distortion), and
the camera's pose in frame A from one view of a ChArUco board at a known
pose (``cv2.solvePnP`` refined by ``cv2.solvePnPRefineLM``).

Extrinsics need a ChArUco board: a checkerboard's corner order is only
defined up to a half turn (OpenCV may number it from either end), which
does not matter for intrinsics but would turn the camera's pose by 180°.
"""

from __future__ import annotations

import dataclasses as dc

import cv2
import numpy as np

from softarm_drake.errors import InputError
from softarm_drake.vision.boards import BoardSpec
from softarm_drake.vision.camera_file import CameraCalibration  # noqa: F401 (re-exported type)


@dc.dataclass
class IntrinsicsResult:
    K: np.ndarray
    dist: np.ndarray  # (5,)
    rms_px: float  # OpenCV's overall reprojection RMS
    per_image_rms_px: list[float]
    used: list[str]  # images the board was found in
    skipped: list[str]  # images it was not
    residuals_px: np.ndarray  # (n, 2) every corner's reprojection residual
    width: int
    height: int


def calibrate_intrinsics(images: dict, board: BoardSpec, *, fit_k3: bool = False) -> IntrinsicsResult:
    """``images``: name -> image (all the same size). InputError when fewer
    than 4 images show the board, or sizes differ."""
    sizes = {name: img.shape[:2] for name, img in images.items()}
    if len(set(sizes.values())) > 1:
        first = next(iter(sizes))
        other = next(n for n in sizes if sizes[n] != sizes[first])
        h0, w0 = sizes[first]
        h1, w1 = sizes[other]
        raise InputError(f"images differ in size: {first} is {w0}x{h0}, {other} is {w1}x{h1}")
    obj, img, used, skipped = [], [], [], []
    for name, image in images.items():
        found = board.detect(image)
        if found is None or len(found[0]) < 6:
            skipped.append(name)
            continue
        obj.append(found[0])
        img.append(found[1])
        used.append(name)
    if len(used) < 4:
        raise InputError(
            f"the board ({board.kind} {board.squares[0]}x{board.squares[1]} squares) was found in "
            f"{len(used)} of {len(images)} images; calibration needs at least 4 views"
        )
    h, w = next(iter(sizes.values()))
    flags = 0 if fit_k3 else cv2.CALIB_FIX_K3
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, (w, h), None, None, flags=flags)
    per_image, residuals = [], []
    for o, i, r, t in zip(obj, img, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(o, r, t, K, dist)
        res = proj.reshape(-1, 2) - i
        residuals.append(res)
        per_image.append(float(np.sqrt(np.mean(np.sum(res**2, axis=1)))))
    return IntrinsicsResult(
        K=K,
        dist=np.pad(dist.ravel()[:5], (0, max(0, 5 - dist.size))),
        rms_px=float(rms),
        per_image_rms_px=per_image,
        used=used,
        skipped=skipped,
        residuals_px=np.vstack(residuals),
        width=w,
        height=h,
    )


@dc.dataclass
class ExtrinsicsResult:
    R_AC: np.ndarray
    p_AC: np.ndarray
    rms_px: float
    corners: int
    residuals_px: np.ndarray


def calibrate_extrinsics_multi(images, board: BoardSpec, K, dist, poses_AB) -> ExtrinsicsResult:
    """The camera's pose in A from images of a ChArUco board, each at a
    known pose in A (``pydrake.math.RigidTransform``): every corner found
    is a known point in A, and one ``solvePnP`` over all of them gives
    X_CA (more views at different places pin the pose down better)."""
    if board.kind != "charuco":
        raise InputError(
            "--extrinsics needs a ChArUco board (--board charuco): a checkerboard's corner order "
            "is ambiguous by a half turn"
        )
    pts_A, pix = [], []
    for k, (image, X_AB) in enumerate(zip(images, poses_AB, strict=True)):
        found = board.detect(image)
        if found is None:
            raise InputError(f"the ChArUco board was not found in extrinsics image {k + 1}")
        obj, img = found
        R, p = X_AB.rotation().matrix(), X_AB.translation()
        pts_A.append(obj.astype(np.float64) @ R.T + p)
        pix.append(img.astype(np.float64))
    obj, img = np.vstack(pts_A), np.vstack(pix)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        raise InputError("solvePnP found no pose for the extrinsics images")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    res = proj.reshape(-1, 2) - img
    R_CA = cv2.Rodrigues(rvec)[0]
    R_AC = R_CA.T
    p_AC = -R_AC @ tvec.ravel()
    return ExtrinsicsResult(
        R_AC=R_AC,
        p_AC=p_AC,
        rms_px=float(np.sqrt(np.mean(np.sum(res**2, axis=1)))),
        corners=len(obj),
        residuals_px=res,
    )


def calibrate_extrinsics(image, board: BoardSpec, K, dist, X_AB) -> ExtrinsicsResult:
    """:func:`calibrate_extrinsics_multi` for one image."""
    return calibrate_extrinsics_multi([image], board, K, dist, [X_AB])


def make_calibration(name: str, intr_K, dist, width: int, height: int, R_AC, p_AC) -> CameraCalibration:
    K = np.array(intr_K, dtype=float)
    return CameraCalibration(
        name=name, width=width, height=height, K=K, dist=np.asarray(dist, float), R_AC=R_AC, p_AC=p_AC
    )
