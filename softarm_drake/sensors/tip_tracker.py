"""The tip tracker: the yellow ball found in every camera's image and
triangulated (``docs/camera.md``), as a Drake LeafSystem with the kinematic
camera's outputs, timing and latency."""

from __future__ import annotations

import dataclasses as dc

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.sensors import ImageRgba8U

from softarm_drake.sensors.camera import FrameCamera
from softarm_drake.sensors.camera_model import CameraParams, capture
from softarm_drake.sensors.rendering import distort, distortion_maps
from softarm_drake.vision.camera_file import CameraCalibration
from softarm_drake.vision.locate import CAUSES, TipFix, locate_tip

#: why a frame is not valid: the tracker's causes, and a frame lost by the capture itself
FRAME_CAUSES = ("dropped", *CAUSES)


@dc.dataclass
class FrameRecord:
    """What the tracker did with one frame set."""

    t: float  # capture time (trial clock)
    valid: bool
    cause: str  # '' when valid
    tip_m: np.ndarray  # (3,), NaN when not valid
    views: list[dict]


@dc.dataclass
class KeptFrame:
    """One frame set kept for the pictures: the images and what was found."""

    t: float
    images: list[np.ndarray]  # RGB uint8, one per camera
    fix: TipFix | None  # None for a dropped frame


class TipTracker(FrameCamera):
    """Finds the yellow tip ball in one colour image per camera and
    triangulates it (:func:`softarm_drake.vision.locate.locate_tip`).

    .. pydrake_system::

        name: TipTracker
        input_ports:
        - color_image_<camera name> (one per camera)
        output_ports:
        - position
        - valid
        - timestamp

    - ``color_image_<name>`` (``ImageRgba8U``): e.g. an ``RgbdSensor``'s
      ``color_image``, evaluated (rendered) only when a frame is captured.
    - outputs as the kinematic camera's (:class:`~.camera.FrameCamera`):
      ``valid = 0`` when no ball is found, several are, the views
      disagree, the ball lies outside the workspace or the frame is
      dropped (``camera.dropout_*``, fault injection).

    Images get the lens's distortion (if the camera file has any) and
    ``camera.rendered.image_noise_std`` before detection. Diagnostics are
    kept on the system (not in the Context; one simulator per tracker):
    :attr:`records` (every frame of the current trial) and
    :attr:`kept` (its first and last frame sets, with images).
    """

    def __init__(
        self, *, params: CameraParams, cameras: list[CameraCalibration], ball_radius_m: float, seed: int = 0
    ):
        super().__init__(params=params, seed=seed)
        if not ball_radius_m > 0:
            raise ValueError(f"TipTracker: ball_radius_m must be > 0, got {ball_radius_m}")
        self._radius = float(ball_radius_m)
        if len(cameras) < 2:
            raise ValueError(f"TipTracker needs at least 2 cameras, got {len(cameras)}")
        self._cams = list(cameras)
        self._maps = [distortion_maps(c) for c in cameras]
        self._images = [
            self.DeclareAbstractInputPort(f"color_image_{c.name}", AbstractValue.Make(ImageRgba8U()))
            for c in cameras
        ]
        self.records: list[FrameRecord] = []
        self.kept: list[KeptFrame] = []
        #: optional recorder of every frame set (``new_trial()``, ``write(images)``),
        #: e.g. :class:`softarm_drake.vision.video.VideoRecorder`
        self.frame_sink = None

    @property
    def cameras(self) -> list[CameraCalibration]:
        return self._cams

    def image_input_port(self, name: str):
        return self.GetInputPort(f"color_image_{name}")

    def on_clear(self) -> None:
        self.records, self.kept = [], []
        if self.frame_sink is not None:
            self.frame_sink.new_trial()

    def images(self, context, frame_index: int) -> list[np.ndarray]:
        """The frame set as the tracker sees it (RGB uint8, one per camera)."""
        out = []
        noise = self._p.rendered.image_noise_std
        for j, (port, maps) in enumerate(zip(self._images, self._maps, strict=True)):
            rgb = distort(cv2.cvtColor(port.Eval(context).data, cv2.COLOR_RGBA2RGB), maps)  # a copy
            if noise > 0:
                rng = np.random.default_rng([self._seed & 0xFFFFFFFF, frame_index, 1 + j])
                rgb = np.clip(rgb + rng.normal(0.0, noise, rgb.shape), 0, 255).astype(np.uint8)
            out.append(rgb)
        return out

    def measure(self, context, frame_index: int, t: float):
        _, delivered = capture(self._p, np.zeros(3), frame_index, self._seed, t)
        keep = self._p.rendered.keep_images
        if not bool(delivered):  # lost on the way: nothing rendered, recorded or detected
            self.records.append(FrameRecord(t, False, "dropped", np.full(3, np.nan), []))
            if keep:
                self._keep(KeptFrame(t, [], None))
            return np.full(3, np.nan), False
        images = self.images(context, frame_index)
        if self.frame_sink is not None:
            self.frame_sink.write(images)
        fix = locate_tip(images, self._cams, self._p.tracker, ball_radius_m=self._radius, seed=frame_index)
        self.records.append(FrameRecord(t, fix.valid, fix.cause, fix.tip_m.copy(), fix.views))
        if keep:
            self._keep(KeptFrame(t, images, fix))
        return fix.tip_m, fix.valid

    def _keep(self, frame: KeptFrame) -> None:
        if len(self.kept) < 2:
            self.kept.append(frame)
        else:
            self.kept[1] = frame

    def cause_counts(self) -> dict:
        """Frames of the current trial per outcome (``valid`` and each cause)."""
        counts = {"valid": 0, **{c: 0 for c in FRAME_CAUSES}}
        for r in self.records:
            counts["valid" if r.valid else r.cause] += 1
        return counts
