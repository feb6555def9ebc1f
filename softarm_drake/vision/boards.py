"""Calibration boards (``docs/camera.md``): checkerboard and ChArUco, their
corners in the board frame B, detection with OpenCV, and the board's image
(to print, or to texture a rendered board).

Frame B: origin at the board's outer top-left corner (as the board's image
shows it), +x along the first row of squares, +y down the first column,
+z into the board (x cross y). A checkerboard's inner corner (i, j) lies at
((i + 1) s, (j + 1) s, 0), OpenCV's order; ChArUco corner ids follow
OpenCV's ``CharucoBoard`` (row by row).
"""

from __future__ import annotations

import dataclasses as dc

import cv2
import numpy as np

from softarm_drake.errors import InputError

KINDS = ("checkerboard", "charuco")


@dc.dataclass(frozen=True)
class BoardSpec:
    kind: str  # checkerboard | charuco
    squares: tuple[int, int]  # squares along x (columns) and y (rows)
    square_m: float
    marker_m: float = 0.0  # charuco: marker side
    dictionary: str = "DICT_5X5_100"  # charuco: ArUco dictionary

    @property
    def size_m(self) -> tuple[float, float]:
        return self.squares[0] * self.square_m, self.squares[1] * self.square_m

    def check(self) -> None:
        if self.kind not in KINDS:
            raise InputError(f"--board must be one of {', '.join(KINDS)}, got {self.kind!r}")
        nx, ny = self.squares
        if nx < 3 or ny < 3:
            raise InputError(f"--squares must be at least 3x3, got {nx}x{ny}")
        if not (np.isfinite(self.square_m) and self.square_m > 0):
            raise InputError(f"--square-m must be > 0, got {self.square_m}")
        if self.kind == "charuco":
            if not (0 < self.marker_m < self.square_m):
                raise InputError(f"--marker-m must be in (0, --square-m), got {self.marker_m}")
            if not hasattr(cv2.aruco, self.dictionary):
                raise InputError(f"--dictionary {self.dictionary!r} is not an OpenCV ArUco dictionary")

    def charuco(self):
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(self.squares, self.square_m, self.marker_m, dictionary)

    def image(self, pixels_per_square: int = 80) -> np.ndarray:
        """The board as a grey uint8 image (row 0 = the board's top edge)."""
        w, h = self.squares[0] * pixels_per_square, self.squares[1] * pixels_per_square
        if self.kind == "charuco":
            return self.charuco().generateImage((w, h), marginSize=0, borderBits=1)
        j, i = np.mgrid[0:h, 0:w] // pixels_per_square
        return np.where((i + j) % 2 == 0, 0, 255).astype(np.uint8)

    def detect(self, gray: np.ndarray):
        """(object points (n, 3) in B, image points (n, 2)) of the corners
        found, or None when the board is not seen well enough."""
        found = self.find(gray)
        return None if found.obj is None else (found.obj, found.img)

    def find(self, gray: np.ndarray) -> Detection:
        """The board's corners with the detector that found them, or why
        none did.

        Checkerboards: OpenCV's sub-pixel detector
        (``findChessboardCornersSB``, exhaustive and accurate, then plain)
        first; when it misses, the classic quad detector
        (``findChessboardCorners`` with adaptive thresholds) refined by
        ``cornerSubPix``. The classic one finds boards that are blurred and
        of low contrast where the sub-pixel one gives up
        (docs/camera.md)."""
        if gray.ndim == 3:
            gray = cv2.cvtColor(gray, cv2.COLOR_RGB2GRAY)
        if self.kind == "checkerboard":
            nx, ny = self.squares[0] - 1, self.squares[1] - 1
            j, i = np.mgrid[0:ny, 0:nx]
            obj = np.column_stack([(i.ravel() + 1), (j.ravel() + 1), np.zeros(nx * ny)]) * self.square_m
            obj = obj.astype(np.float32)
            # (CALIB_CB_NORMALIZE_IMAGE loses boards on a coloured background)
            for flags in (cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY, 0):
                ok, corners = cv2.findChessboardCornersSB(gray, (nx, ny), flags=flags)
                if ok:
                    return Detection(obj, corners.reshape(-1, 2).astype(np.float32), SUBPIXEL)
            flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
            ok, corners = cv2.findChessboardCorners(gray, (nx, ny), flags=flags)
            if not ok:
                return Detection(
                    None,
                    None,
                    None,
                    f"neither detector found the {nx}x{ny} inner corners ({SUBPIXEL}, {CLASSIC})",
                )
            # cornerSubPix in a window of about half the corner spacing, on a copy smoothed by a
            # tenth of it: on the blurred, noisy photos this detector is for, the gradients of
            # the raw image are mostly noise (0.4 px against 2 px unsmoothed: docs/camera.md)
            c = corners.reshape(ny, nx, 2)
            spacing = float(
                min(
                    np.min(np.linalg.norm(np.diff(c, axis=1), axis=2)),
                    np.min(np.linalg.norm(np.diff(c, axis=0), axis=2)),
                )
            )
            half = int(max(2, 0.45 * spacing))
            smooth = cv2.GaussianBlur(gray, (0, 0), max(0.5, spacing / 10))
            criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
            corners = cv2.cornerSubPix(smooth, corners, (half, half), (-1, -1), criteria)
            return Detection(obj, corners.reshape(-1, 2).astype(np.float32), CLASSIC)
        corners, ids, _, _ = cv2.aruco.CharucoDetector(self.charuco()).detectBoard(gray)
        if ids is None or len(ids) < 6:
            n = 0 if ids is None else len(ids)
            return Detection(None, None, None, f"the ChArUco detector found {n} corners (6 needed)")
        # ChArUco corners are noisier than findChessboardCornersSB's: 0.17 px RMS against
        # 0.05 px on rendered boards (docs/camera.md). Neither cv2.cornerSubPix on top (the
        # markers sit in its window) nor the detector's marker refinement made them better.
        obj, img = self.charuco().matchImagePoints(corners, ids)
        return Detection(
            obj.reshape(-1, 3).astype(np.float32), img.reshape(-1, 2).astype(np.float32), "charuco"
        )


SUBPIXEL = "findChessboardCornersSB"
CLASSIC = "findChessboardCorners+cornerSubPix"


@dc.dataclass
class Detection:
    """A board in one image: its corners (``None``: not found) and which
    detector found them, or ``reason`` why none did."""

    obj: np.ndarray | None
    img: np.ndarray | None
    detector: str | None
    reason: str | None = None


def parse_squares(text: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--squares must be COLSxROWS (e.g. 7x5), got {text!r}") from None
    return a, b
