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
        if gray.ndim == 3:
            gray = cv2.cvtColor(gray, cv2.COLOR_RGB2GRAY)
        if self.kind == "checkerboard":
            nx, ny = self.squares[0] - 1, self.squares[1] - 1
            # (CALIB_CB_NORMALIZE_IMAGE loses boards on a coloured background)
            for flags in (cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY, 0):
                ok, corners = cv2.findChessboardCornersSB(gray, (nx, ny), flags=flags)
                if ok:
                    break
            else:
                return None
            j, i = np.mgrid[0:ny, 0:nx]
            obj = np.column_stack([(i.ravel() + 1), (j.ravel() + 1), np.zeros(nx * ny)]) * self.square_m
            return obj.astype(np.float32), corners.reshape(-1, 2).astype(np.float32)
        corners, ids, _, _ = cv2.aruco.CharucoDetector(self.charuco()).detectBoard(gray)
        if ids is None or len(ids) < 6:
            return None
        # ChArUco corners are noisier than findChessboardCornersSB's: 0.17 px RMS against
        # 0.05 px on rendered boards (docs/camera.md). Neither cv2.cornerSubPix on top (the
        # markers sit in its window) nor the detector's marker refinement made them better.
        obj, img = self.charuco().matchImagePoints(corners, ids)
        return obj.reshape(-1, 3).astype(np.float32), img.reshape(-1, 2).astype(np.float32)


def parse_squares(text: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--squares must be COLSxROWS (e.g. 7x5), got {text!r}") from None
    return a, b
