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
from softarm_drake.sensors.camera_model import CameraParams, as_kinematic, capture
from softarm_drake.sensors.rendering import distort, distortion_maps
from softarm_drake.vision.camera_file import CameraCalibration
from softarm_drake.vision.locate import CAUSES, TipFix, locate_tip

#: why a frame is not valid: the tracker's causes, and a frame lost by the capture itself
FRAME_CAUSES = ("dropped", *CAUSES)


@dc.dataclass(frozen=True)
class FrameRecord:
    """What the tracker did with one frame set."""

    t: float  # capture time (trial clock)
    valid: bool
    cause: str  # '' when valid
    tip_m: np.ndarray  # (3,), NaN when not valid
    views: list[dict]


@dc.dataclass(frozen=True)
class KeptFrame:
    """One frame set kept for the pictures: the images and what was found."""

    t: float
    images: list[np.ndarray]  # RGB uint8, one per camera
    fix: TipFix | None  # None for a dropped frame


@dc.dataclass(frozen=True)
class TrackerLog:
    """The tracker's abstract state: what it did in the current trial."""

    records: tuple = ()  # a FrameRecord per frame set
    kept: tuple = ()  # the first and the latest KeptFrame (``camera: !Rendered {keep_images}``)
    #: the frame set captured last, for a frame sink (None: dropped, or no sink attached)
    images: tuple | None = None

    def counts(self) -> dict:
        """Frames per outcome (``valid`` and each cause)."""
        counts = {"valid": 0, **{c: 0 for c in FRAME_CAUSES}}
        for r in self.records:
            counts["valid" if r.valid else r.cause] += 1
        return counts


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
    ``camera: !Rendered {image_noise_std}`` before detection. What the tracker
    did is Context state (:class:`TrackerLog`, :meth:`tracker_log`): a
    record of every frame set of the current trial, and its first and latest
    frame sets with their images; it is cleared when a trial starts. The
    capture is therefore an unrestricted update; it changes the frame state
    exactly as the kinematic camera's discrete capture does, and with the
    camera's latency (> 0; 50 ms by default) no other event of the same
    instant sees the new frame.

    ``frame_sink``: an optional output device for every frame set
    (``new_trial()``, ``write(images, record)`` with the frame set's
    :class:`FrameRecord`; e.g.
    :class:`softarm_drake.vision.video.VideoRecorder`), written by publish
    events (at each capture, after the update; at initialization, a new
    trial), never by an update.
    """

    def __init__(
        self, *, params: CameraParams, cameras: list[CameraCalibration], ball_radius_m: float, seed: int = 0
    ):
        super().__init__(params=params, seed=seed)
        self._delivery = as_kinematic(params)  # which frames arrive: the shared dropout stream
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
        self.frame_sink = None

    def _declare_capture(self, params: CameraParams) -> None:
        if not params.latency_s > 0:
            raise ValueError(
                f"a rendered camera needs camera.latency_s > 0 (detection takes time), got {params.latency_s}"
            )
        self._log = self.DeclareAbstractState(AbstractValue.Make(TrackerLog()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(params.period_s, params.offset_s, self._capture_set)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._clear_log)
        self.DeclarePeriodicPublishEvent(params.period_s, params.offset_s, self._write_frames)
        self.DeclareInitializationPublishEvent(self._new_trial)

    def tracker_log(self, context) -> TrackerLog:
        """What the tracker did in the current trial (in ``context``)."""
        return context.get_abstract_state(int(self._log)).get_value()

    @property
    def cameras(self) -> list[CameraCalibration]:
        return self._cams

    def image_input_port(self, name: str):
        return self.GetInputPort(f"color_image_{name}")

    def _clear_log(self, context, state) -> None:
        state.get_mutable_abstract_state(int(self._log)).set_value(TrackerLog())

    def _new_trial(self, context) -> None:
        if self.frame_sink is not None:
            self.frame_sink.new_trial()

    def _write_frames(self, context) -> None:
        log = self.tracker_log(context)
        if self.frame_sink is not None and log.images is not None:
            self.frame_sink.write(list(log.images), log.records[-1] if log.records else None)

    def images(self, context, frame_index: int) -> list[np.ndarray]:
        """The frame set as the tracker sees it (RGB uint8, one per camera)."""
        out = []
        noise = self._p.image_noise_std
        for j, (port, maps) in enumerate(zip(self._images, self._maps, strict=True)):
            rgb = distort(cv2.cvtColor(port.Eval(context).data, cv2.COLOR_RGBA2RGB), maps)  # a copy
            if noise > 0:
                rng = np.random.default_rng([self._seed & 0xFFFFFFFF, frame_index, 1 + j])
                rgb = np.clip(rgb + rng.normal(0.0, noise, rgb.shape), 0, 255).astype(np.uint8)
            out.append(rgb)
        return out

    def measure(self, context, frame_index: int, t: float):
        """The frame set captured now (see :meth:`detect`): (position, valid)."""
        record, _, _ = self.detect(context, frame_index, t)
        return record.tip_m, record.valid

    def detect(self, context, frame_index: int, t: float):
        """One frame set: (its FrameRecord, its images (None: dropped), the
        tracker's fix (None: dropped)). A pure function of the Context."""
        _, delivered = capture(self._delivery, np.zeros(3), frame_index, self._seed, t)
        if not bool(delivered):  # lost on the way: nothing rendered or detected
            return FrameRecord(t, False, "dropped", np.full(3, np.nan), []), None, None
        images = self.images(context, frame_index)
        fix = locate_tip(images, self._cams, self._p.tracker, ball_radius_m=self._radius, seed=frame_index)
        return FrameRecord(t, fix.valid, fix.cause, fix.tip_m.copy(), fix.views), images, fix

    def _capture_set(self, context, state) -> None:
        t = context.get_time()
        record, images, fix = self.detect(context, self.frame_count(context), t)
        frame = self._advanced(context, record.tip_m, record.valid)
        state.get_mutable_discrete_state(self._xd).SetFromVector(frame)
        log = self.tracker_log(context)
        kept = log.kept
        if self._p.keep_images:
            frame = KeptFrame(t, [] if images is None else images, fix)
            kept = (*kept, frame) if len(kept) < 2 else (kept[0], frame)
        keep_images = images is not None and self.frame_sink is not None
        new = TrackerLog(
            records=(*log.records, record), kept=kept, images=tuple(images) if keep_images else None
        )
        state.get_mutable_abstract_state(int(self._log)).set_value(new)
