"""One camera calibrated (``python -m softarm_drake.camera calibrate``,
``docs/camera.md``): intrinsics from board images, the pose in frame A from
ChArUco views at known board poses, or either kept from the camera's
existing file, with the report of what was fitted and how well."""

from __future__ import annotations

import dataclasses as dc
import json
from pathlib import Path

import numpy as np

from softarm_drake.errors import InputError
from softarm_drake.vision import calibration as vc
from softarm_drake.vision.camera_file import CameraCalibration, read_camera_file


@dc.dataclass
class CameraFit:
    """What :func:`calibrate_camera` found."""

    calibration: CameraCalibration
    report: dict  # camera, board, intrinsics, extrinsics (None: not calibrated), X_AC
    residuals_px: object  # the intrinsics' reprojection residuals (None: intrinsics kept)
    pose_calibrated: bool


def calibrate_camera(
    name: str,
    out: Path,
    board,
    images: dict | None,
    ext_images: list,
    ext_files: list,
    poses: list,
    fit_k3: bool | str,
) -> CameraFit:
    """Calibrate camera ``name`` of the calibration directory ``out``.

    ``images``: {file name: image} of the board for the intrinsics (None:
    keep the intrinsics of ``out/<name>.yaml``); ``ext_images`` (from
    ``ext_files``) with the board's poses in frame A ``poses``: the camera's
    pose (none: keep the existing pose if the image size matches, else the
    identity, reported as not calibrated). Raises InputError for what
    cannot be done."""
    existing_path = out / f"{name}.yaml"
    existing = read_camera_file(existing_path) if existing_path.is_file() else None
    report = {
        "camera": name,
        "board": {"kind": board.kind, "squares": list(board.squares), "square_m": board.square_m},
    }
    if images is not None:
        intr = vc.calibrate_intrinsics(images, board, fit_k3=fit_k3)
        K, dist, width, height = intr.K, intr.dist, intr.width, intr.height
        report["intrinsics"] = {
            "images": len(images),
            "used": intr.used,
            "skipped": intr.skipped,
            "reprojection_rms_px": intr.rms_px,
            "per_image_rms_px": dict(zip(intr.used, intr.per_image_rms_px, strict=True)),
            "per_image": intr.images,
            "k3": intr.k3,
            "fx": float(K[0, 0]),
            "fy": float(K[1, 1]),
            "cx": float(K[0, 2]),
            "cy": float(K[1, 2]),
            "distortion": dist.tolist(),
        }
        residuals = intr.residuals_px
    elif existing is not None:
        K, dist, width, height = existing.K, existing.dist, existing.width, existing.height
        report["intrinsics"] = {"from": str(existing_path)}
        old = out / f"{name}.fit.json"
        if old.is_file():  # keep the intrinsics' figures of the earlier run
            try:
                report["intrinsics"] = {**json.loads(old.read_text()).get("intrinsics", {}), "kept": True}
            except (ValueError, AttributeError):
                pass
        residuals = None
    else:
        raise InputError(f"no intrinsics: give --images, or calibrate them first into {existing_path}")
    if ext_images:
        for p, img in zip(ext_files, ext_images, strict=True):
            if img.shape[1] != width or img.shape[0] != height:
                raise InputError(
                    f"{p} is {img.shape[1]}x{img.shape[0]} but the camera's images are {width}x{height}"
                )
        ext = vc.calibrate_extrinsics_multi(ext_images, board, K, dist, poses)
        R_AC, p_AC = ext.R_AC, ext.p_AC
        report["extrinsics"] = {
            "images": [str(p) for p in ext_files],
            "corners": ext.corners,
            "reprojection_rms_px": ext.rms_px,
        }
    elif existing is not None and existing.width == width and existing.height == height:
        R_AC, p_AC = existing.R_AC, existing.p_AC
        report["extrinsics"] = {"from": str(existing_path)}
    else:
        R_AC, p_AC = np.eye(3), np.zeros(3)
        report["extrinsics"] = None
    cal = vc.make_calibration(name, K, dist, width, height, R_AC, p_AC)
    report["X_AC"] = cal.to_dict()["X_AC"]
    return CameraFit(cal, report, residuals, report["extrinsics"] is not None)
