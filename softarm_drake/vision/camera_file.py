"""Camera files: one YAML per camera, the ROS ``camera_info`` fields plus the
camera's pose in frame A (``docs/camera.md``).

::

    image_width: 640
    image_height: 480
    camera_name: left
    camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
    distortion_model: plumb_bob
    distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}
    rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}
    projection_matrix: {rows: 3, cols: 4, data: [fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0]}
    X_AC: {translation: [x, y, z], rpy_deg: [roll, pitch, yaw]}

Frame C is OpenCV's and Drake's camera frame (+x right, +y down, +z along
the optical axis); ``rpy_deg`` are Drake's ``RollPitchYaw`` angles
(R = Rz(yaw) Ry(pitch) Rx(roll)). ``X_AC`` may give ``rotation: {rows: 3,
cols: 3, data: [...]}`` (row-major R_AC) instead of ``rpy_deg``. Pixel
coordinates follow OpenCV: the centre of the top-left pixel is (0, 0).

A calibration directory holds one such file per camera; the cameras are
taken in the order of the files' names.
"""

from __future__ import annotations

import dataclasses as dc
import math
from pathlib import Path

import numpy as np
import yaml

from softarm_drake.errors import InputError
from softarm_drake.io.yamlfile import read_yaml_mapping

REQUIRED = (
    "image_width",
    "image_height",
    "camera_name",
    "camera_matrix",
    "distortion_model",
    "distortion_coefficients",
    "rectification_matrix",
    "projection_matrix",
    "X_AC",
)


@dc.dataclass
class CameraCalibration:
    """One calibrated camera: intrinsics (OpenCV convention) and its pose."""

    name: str
    width: int
    height: int
    K: np.ndarray  # (3, 3)
    dist: np.ndarray  # (5,) plumb_bob k1 k2 p1 p2 k3
    R_AC: np.ndarray  # (3, 3) rotation of frame C in frame A
    p_AC: np.ndarray  # (3,) position of C's origin (the optical centre) in A
    rectification: np.ndarray = dc.field(default_factory=lambda: np.eye(3))
    projection: np.ndarray | None = None  # (3, 4); default [K | 0]

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def focal_px(self) -> float:
        """The mean focal length (fx + fy) / 2: pixels per radian near the axis."""
        return 0.5 * (self.fx + self.fy)

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def distorted(self) -> bool:
        """Whether pixels need OpenCV's model (lens distortion or skew)."""
        return bool(np.any(self.dist != 0) or self.K[0, 1] != 0)

    def rpy_deg(self) -> list[float]:
        from pydrake.math import RollPitchYaw, RotationMatrix

        return [math.degrees(v) for v in RollPitchYaw(RotationMatrix(self.R_AC)).vector()]

    def to_camera(self, p_A) -> np.ndarray:
        """Points (..., 3) in frame A expressed in frame C."""
        return (np.asarray(p_A, dtype=float) - self.p_AC) @ self.R_AC

    def project(self, p_A) -> np.ndarray:
        """Pixels (n, 2) of points (n, 3) in frame A (with distortion)."""
        import cv2

        p_C = self.to_camera(np.atleast_2d(p_A))
        uv, _ = cv2.projectPoints(p_C.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.dist)
        return uv.reshape(-1, 2)

    def rays(self, pixels) -> np.ndarray:
        """Unit directions in frame C (n, 3) of pixels (n, 2) (distortion removed)."""
        import cv2

        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        if self.distorted:
            xy = cv2.undistortPoints(
                px,
                self.K,
                self.dist,
                None,
                None,
                None,
                (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10),
            ).reshape(-1, 2)
        else:
            xy = (px.reshape(-1, 2) - [self.cx, self.cy]) / [self.fx, self.fy]
        r = np.column_stack([xy, np.ones(len(xy))])
        return r / np.linalg.norm(r, axis=1, keepdims=True)

    def to_dict(self) -> dict:
        """The file's content (plain Python types)."""
        P = self.projection if self.projection is not None else np.hstack([self.K, np.zeros((3, 1))])

        def mat(a, rows, cols):
            return {"rows": rows, "cols": cols, "data": [float(v) for v in np.asarray(a).ravel()]}

        return {
            "image_width": int(self.width),
            "image_height": int(self.height),
            "camera_name": self.name,
            "camera_matrix": mat(self.K, 3, 3),
            "distortion_model": "plumb_bob",
            "distortion_coefficients": mat(self.dist, 1, 5),
            "rectification_matrix": mat(self.rectification, 3, 3),
            "projection_matrix": mat(P, 3, 4),
            "X_AC": {
                "translation": [float(v) for v in self.p_AC],
                "rpy_deg": [round(v, 10) for v in self.rpy_deg()],
            },
        }


def _matrix(raw: dict, key: str, rows: int, cols: int, where: str) -> np.ndarray:
    value = raw[key]
    if not isinstance(value, dict) or not {"rows", "cols", "data"} <= set(value):
        raise InputError(f"{where}: {key} must be a mapping with rows, cols and data")
    if value["rows"] != rows or value["cols"] != cols:
        raise InputError(f"{where}: {key} must be {rows}x{cols}, got {value['rows']}x{value['cols']}")
    data = value["data"]
    if (
        not isinstance(data, list)
        or len(data) != rows * cols
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in data)
    ):
        raise InputError(f"{where}: {key}.data must be {rows * cols} finite numbers")
    return np.array(data, dtype=float).reshape(rows, cols)


def _rotation(R: np.ndarray, field: str, where: str) -> np.ndarray:
    err = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if err > 1e-6 or np.linalg.det(R) < 0:
        raise InputError(
            f"{where}: {field} is not a rotation (orthonormal, det +1): |R^T R - I| = {err:.2e}, "
            f"det = {np.linalg.det(R):.6f}"
        )
    return R


def _vector(value, n: int, field: str, where: str) -> np.ndarray:
    if (
        not isinstance(value, list)
        or len(value) != n
        or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value
        )
    ):
        raise InputError(f"{where}: {field} must be {n} finite numbers, got {value!r}")
    return np.array(value, dtype=float)


def calibration_from_dict(raw, where: str) -> CameraCalibration:
    """A checked :class:`CameraCalibration`; InputError naming the field otherwise."""
    if not isinstance(raw, dict):
        raise InputError(f"{where}: a camera file must be a mapping of camera_info fields")
    missing = [k for k in REQUIRED if k not in raw]
    if missing:
        raise InputError(f"{where}: missing field(s) {', '.join(missing)}")
    for key in ("image_width", "image_height"):
        v = raw[key]
        if not isinstance(v, int) or isinstance(v, bool) or v < 2:
            raise InputError(f"{where}: {key} must be an integer >= 2, got {v!r}")
    name = raw["camera_name"]
    if not isinstance(name, str) or not name.strip() or "=" in name or "/" in name:
        raise InputError(f"{where}: camera_name must be a non-empty name without '=' or '/', got {name!r}")
    K = _matrix(raw, "camera_matrix", 3, 3, where)
    if not (K[0, 0] > 0):
        raise InputError(f"{where}: camera_matrix fx (data[0]) must be > 0, got {K[0, 0]}")
    if not (K[1, 1] > 0):
        raise InputError(f"{where}: camera_matrix fy (data[4]) must be > 0, got {K[1, 1]}")
    if abs(K[1, 0]) + abs(K[2, 0]) + abs(K[2, 1]) > 0 or K[2, 2] != 1:
        raise InputError(f"{where}: camera_matrix must be [fx, s, cx, 0, fy, cy, 0, 0, 1]")
    if raw["distortion_model"] != "plumb_bob":
        raise InputError(f"{where}: distortion_model must be plumb_bob, got {raw['distortion_model']!r}")
    dc_raw = raw["distortion_coefficients"]
    cols = dc_raw.get("cols") if isinstance(dc_raw, dict) else None
    if cols not in (4, 5, 8):
        raise InputError(f"{where}: distortion_coefficients must be 1x5 (or 1x4, 1x8), got cols {cols!r}")
    dist = _matrix(raw, "distortion_coefficients", 1, cols, where).ravel()
    if cols == 8:
        if np.any(dist[5:] != 0):
            raise InputError(f"{where}: distortion_coefficients: only plumb_bob's k1 k2 p1 p2 k3 are used")
        dist = dist[:5]
    dist = np.pad(dist, (0, 5 - len(dist)))
    rect = _rotation(_matrix(raw, "rectification_matrix", 3, 3, where), "rectification_matrix", where)
    P = _matrix(raw, "projection_matrix", 3, 4, where)
    X = raw["X_AC"]
    if not isinstance(X, dict) or "translation" not in X:
        raise InputError(f"{where}: X_AC must be a mapping with translation and rpy_deg (or rotation)")
    unknown = set(X) - {"translation", "rpy_deg", "rotation"}
    if unknown:
        raise InputError(f"{where}: X_AC has unknown key(s) {', '.join(sorted(unknown))}")
    p = _vector(X["translation"], 3, "X_AC.translation", where)
    if ("rpy_deg" in X) == ("rotation" in X):
        raise InputError(f"{where}: X_AC needs exactly one of rpy_deg and rotation")
    if "rpy_deg" in X:
        from pydrake.math import RollPitchYaw

        rpy = _vector(X["rpy_deg"], 3, "X_AC.rpy_deg", where)
        R = RollPitchYaw(np.radians(rpy)).ToRotationMatrix().matrix()
    else:
        R = _rotation(_matrix(X, "rotation", 3, 3, where), "X_AC.rotation", where)
    return CameraCalibration(
        name=name.strip(),
        width=raw["image_width"],
        height=raw["image_height"],
        K=K,
        dist=dist,
        R_AC=R,
        p_AC=p,
        rectification=rect,
        projection=P,
    )


def read_camera_file(path: Path) -> CameraCalibration:
    return calibration_from_dict(read_yaml_mapping(path, "camera"), str(path))


def write_camera_file(path: Path, cal: CameraCalibration) -> None:
    Path(path).write_text(yaml.safe_dump(cal.to_dict(), sort_keys=False, default_flow_style=None))


def camera_files(directory: Path) -> list[Path]:
    """The camera files of a calibration directory, in name order."""
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"calibration directory not found: {directory}")
    files = sorted(p for p in directory.iterdir() if p.suffix in (".yaml", ".yml") and p.is_file())
    if not files:
        raise InputError(f"calibration directory {directory} holds no camera files (*.yaml)")
    return files


def load_calibration_dir(directory: Path, *, min_cameras: int = 1) -> list[CameraCalibration]:
    """Every camera of a calibration directory (InputError naming the file and field)."""
    cams = [read_camera_file(p) for p in camera_files(directory)]
    names = [c.name for c in cams]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"calibration directory {directory}: camera_name used twice: {', '.join(dup)}")
    if len(cams) < min_cameras:
        raise InputError(
            f"calibration directory {directory} has {len(cams)} camera(s); triangulating the tip needs "
            f"at least {min_cameras}"
        )
    return cams


def look_at(name: str, *, eye, target, width: int, height: int, fov_x_deg: float, up=(0.0, 0.0, -1.0)):
    """A distortion-free camera at ``eye`` (frame A) looking at ``target``,
    image +y (down) towards -``up`` (default: frame A's -z is up, gravity +z)."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: the view direction is parallel to 'up'")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    f = width / 2 / math.tan(math.radians(fov_x_deg) / 2)
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    return CameraCalibration(
        name=name,
        width=width,
        height=height,
        K=K,
        dist=np.zeros(5),
        R_AC=np.column_stack([x, y, z]),
        p_AC=eye,
    )
