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

#: k3 is kept when fitting it lowers the reprojection RMS by more than this
#: fraction (``k3="auto"``): a fifth coefficient that buys less is fitting the
#: corners' noise, and k3 is what makes a plumb_bob model misbehave outside
#: the views (docs/camera.md)
K3_GAIN = 0.05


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
    images: dict = dc.field(default_factory=dict)  # name -> {detector, corners, rms_px} or {skipped: why}
    k3: dict = dc.field(default_factory=dict)  # fitted?, why, the RMS with and without


def calibrate_intrinsics(images: dict, board: BoardSpec, *, fit_k3: bool | str = "auto") -> IntrinsicsResult:
    """``images``: name -> image (all the same size). ``fit_k3``: True,
    False, or ``"auto"`` (kept when it lowers the RMS by more than
    :data:`K3_GAIN`). InputError when fewer than 4 images show the board,
    or sizes differ."""
    sizes = {name: img.shape[:2] for name, img in images.items()}
    if len(set(sizes.values())) > 1:
        first = next(iter(sizes))
        other = next(n for n in sizes if sizes[n] != sizes[first])
        h0, w0 = sizes[first]
        h1, w1 = sizes[other]
        raise InputError(f"images differ in size: {first} is {w0}x{h0}, {other} is {w1}x{h1}")
    obj, img, used, skipped, per = [], [], [], [], {}
    for name, image in images.items():
        found = board.find(image)
        if found.obj is None or len(found.obj) < 6:
            skipped.append(name)
            per[name] = {"skipped": found.reason or f"only {len(found.obj)} corners (6 needed)"}
            continue
        obj.append(found.obj)
        img.append(found.img)
        used.append(name)
        per[name] = {"detector": found.detector, "corners": len(found.obj)}
    if len(used) < 4:
        raise InputError(
            f"the board ({board.kind} {board.squares[0]}x{board.squares[1]} squares) was found in "
            f"{len(used)} of {len(images)} images; calibration needs at least 4 views"
        )
    h, w = next(iter(sizes.values()))
    (rms, K, dist, rvecs, tvecs), k3 = fit_intrinsics(obj, img, (w, h), fit_k3)
    per_image, residuals = [], []
    for name, o, i, r, t in zip(used, obj, img, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(o, r, t, K, dist)
        res = proj.reshape(-1, 2) - i
        residuals.append(res)
        per_image.append(float(np.sqrt(np.mean(np.sum(res**2, axis=1)))))
        per[name]["rms_px"] = per_image[-1]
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
        images=per,
        k3=k3,
    )


def fit_intrinsics(obj: list, img: list, size: tuple, fit_k3: bool | str = "auto"):
    """``cv2.calibrateCamera`` on corner correspondences, with k3 fixed at 0,
    fitted, or (``"auto"``) fitted when that lowers the RMS by more than
    :data:`K3_GAIN`: ((rms, K, dist, rvecs, tvecs), the k3 report; a forced
    choice fits only its own model, the other RMS is then ``None``)."""
    fixed = (
        cv2.calibrateCamera(obj, img, size, None, None, flags=cv2.CALIB_FIX_K3)
        if fit_k3 is not True
        else None
    )
    free = cv2.calibrateCamera(obj, img, size, None, None, flags=0) if fit_k3 is not False else None
    if fit_k3 is True:
        keep, why = True, "asked for (--fit-k3)"
    elif fit_k3 is False:
        keep, why = False, "fixed at 0 (--fix-k3)"
    else:
        gain = 1.0 - free[0] / fixed[0] if fixed[0] > 0 else 0.0
        keep = gain > K3_GAIN
        why = (
            f"fitting k3 lowers the RMS by {100 * gain:.1f} % "
            f"({'more' if keep else 'not more'} than {100 * K3_GAIN:g} %)"
        )
    report = {
        "fitted": bool(keep),
        "why": why,
        "rms_px_k3_fixed": None if fixed is None else float(fixed[0]),
        "rms_px_k3_fitted": None if free is None else float(free[0]),
    }
    return (free if keep else fixed), report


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
