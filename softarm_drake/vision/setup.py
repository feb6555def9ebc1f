"""The cameras a scenario names (``camera.rendered.calibration_dir``, or
the built-in pair)."""

from __future__ import annotations

from pathlib import Path

from softarm_drake.resources import builtin_camera_dir, resolve_dir
from softarm_drake.vision.camera_file import CameraCalibration, load_calibration_dir


def calibration_dir(camera_params) -> Path:
    value = camera_params.rendered.calibration_dir
    return Path(value) if value else builtin_camera_dir()


def resolve_calibration_dir(camera_params, *, relative_to=()):
    """``camera_params`` with ``rendered.calibration_dir`` made absolute
    (relative to each of ``relative_to``, then the working directory),
    after checking every camera file in it (InputError naming file and field)."""
    import dataclasses as dc

    value = camera_params.rendered.calibration_dir
    if value:
        path = resolve_dir("camera.rendered.calibration_dir", value, relative_to=[*relative_to, "."])
        rendered = dc.replace(camera_params.rendered, calibration_dir=str(path))
        camera_params = dc.replace(camera_params, rendered=rendered)
    if camera_params.kind == "rendered":
        scenario_cameras(camera_params)
    return camera_params


def scenario_cameras(camera_params) -> list[CameraCalibration]:
    """The rendered cameras (at least two: the tip is triangulated)."""
    return load_calibration_dir(calibration_dir(camera_params), min_cameras=2)
