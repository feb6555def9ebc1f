"""The cameras a scenario names (``camera: !Rendered {calibration_dir:
...}``, or the built-in pair)."""

from __future__ import annotations

from pathlib import Path

from softarm_drake.resources import builtin_camera_dir, resolve_dir
from softarm_drake.vision.camera_file import CameraCalibration, load_calibration_dir


def calibration_dir(camera_params) -> Path:
    """The rendered camera's calibration directory (the built-in pair when empty)."""
    value = camera_params.calibration_dir
    return Path(value) if value else builtin_camera_dir()


def resolve_calibration_dir(camera_params, *, relative_to=()):
    """A rendered camera's ``camera_params`` with ``calibration_dir`` made
    absolute (relative to each of ``relative_to``, then the working
    directory), after checking every camera file in it (InputError naming
    file and field); any other camera as it is."""
    import dataclasses as dc

    if camera_params.kind != "rendered":
        return camera_params
    value = camera_params.calibration_dir
    if value:
        path = resolve_dir("camera.calibration_dir", value, relative_to=[*relative_to, "."])
        camera_params = dc.replace(camera_params, calibration_dir=str(path))
    scenario_cameras(camera_params)
    return camera_params


def scenario_cameras(camera_params) -> list[CameraCalibration]:
    """The rendered cameras (at least two: the tip is triangulated)."""
    return load_calibration_dir(calibration_dir(camera_params), min_cameras=2)
