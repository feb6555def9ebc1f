"""The rig's camera node (``docs/camera.md``, ``docs/rig.md``): synchronised
frames from OpenCV ``VideoCapture`` sources (cameras or video files), the
tip tracked in each frame set, and ``SOFTARM_TIP_MEASUREMENT`` published on
the rig's LCM URL. A real rig runs it beside the serial bridge.

Trial clock. The controller's first command of a trial (``sequence`` 0, a
new ``trial`` index) starts the trial: its arrival is trial time 0, and the
node numbers the trial's frames 0, 1, ... from there, as the simulated
camera does. With ``trial`` given (e.g. to play a video without a
controller), that trial starts with the first frame, and a video's frame i
is captured at i / fps.

The node drives nothing: when it stops (end of the video, SHUTDOWN, Ctrl-C,
an error) the frames stop, and the controller's link watchdog vents the arm
within ``rig.link_timeout_s``.
"""

from __future__ import annotations

import dataclasses as dc
import math
import time

import cv2
import numpy as np

from softarm_drake.errors import InputError
from softarm_drake.rig import messages as m
from softarm_drake.vision.locate import CAUSES, check_image_sizes, locate_tip


class FrameSources:
    """One ``cv2.VideoCapture`` per camera, read as synchronised sets
    (``grab`` on every source, then ``retrieve``: the frames of a set are
    taken as close together as OpenCV allows)."""

    def __init__(self, sources: list, *, kind: str):
        self.kind = kind
        self._caps = []
        for src in sources:
            cap = cv2.VideoCapture(int(src) if kind == "device" else str(src))
            if not cap.isOpened():
                self.close()
                what = f"camera device {src}" if kind == "device" else f"video {src}"
                raise InputError(f"cannot open {what}")
            if kind == "device":
                cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the newest frame, not a queued one
            self._caps.append(cap)
        self.fps = None
        if kind == "video":
            rates = [cap.get(cv2.CAP_PROP_FPS) for cap in self._caps]
            if not all(r > 0 for r in rates):
                self.close()
                raise InputError(f"video without a frame rate: {sources[rates.index(min(rates))]}")
            if max(rates) - min(rates) > 1e-3 * max(rates):
                self.close()
                raise InputError(f"the videos' frame rates differ: {', '.join(f'{r:g}' for r in rates)} fps")
            self.fps = rates[0]
        self.frames = (
            min(int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) for cap in self._caps) if kind == "video" else None
        )

    def read(self) -> list[np.ndarray] | None:
        """One RGB frame per source, or None when any source has ended."""
        if not all(cap.grab() for cap in self._caps):
            return None
        out = []
        for cap in self._caps:
            ok, bgr = cap.retrieve()
            if not ok:
                return None
            out.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        return out

    def close(self) -> None:
        for cap in self._caps:
            cap.release()
        self._caps = []


@dc.dataclass
class NodeCounters:
    frames_read: int = 0
    frames_published: int = 0
    frames_valid: int = 0
    frames_waiting: int = 0  # read before any trial started (not published)
    causes: dict = dc.field(default_factory=lambda: {c: 0 for c in CAUSES})
    trials: list = dc.field(default_factory=list)
    processing_s: list = dc.field(default_factory=list)


class CameraNode:
    """Tracks and publishes (see the module docstring).

    Args:
        cameras: the calibration (one per source, same order).
        tracker: :class:`~softarm_drake.vision.settings.TrackerParams`.
        ball_radius_m: the tip ball's radius (the arm's ``tip_ball_radius_m``).
        rig: the scenario's :class:`~softarm_drake.rig.config.RigConfig` (channels).
        bus: an :class:`~softarm_drake.rig.transport.LcmBus` on the rig's URL.
        trial: start this trial at the first frame (None: follow the controller).
    """

    def __init__(self, *, cameras, tracker, ball_radius_m: float, rig, bus, trial: int | None = None):
        self.cameras = cameras
        self.tracker = tracker
        self.ball_radius_m = ball_radius_m
        self.rig = rig
        self.bus = bus
        self.counters = NodeCounters()
        self.trial = 0
        self.t0 = None  # wall clock (monotonic) of trial time 0
        self.sequence = 0
        self.shutdown = False
        self._fixed_trial = trial
        self.published: list[dict] = []  # every published frame (for the summary and plot)
        #: ``f(trial, capture_time_s, images, fix)`` after each frame set tracked (e.g. a live view)
        self.frame_sink = None
        bus.subscribe(rig.channels.valve_command, self._on_command)

    def _on_command(self, data: bytes) -> None:
        msg = m.decode(m.valve_command_t, data)
        if msg is None or m.check_command(msg, [math.inf] * 5):
            return  # damaged: never starts or stops anything
        if msg.mode == m.MODE_SHUTDOWN:
            self.shutdown = True
        elif self._fixed_trial is None and msg.sequence == 0 and msg.trial != self.trial and msg.trial > 0:
            self._start(msg.trial, time.monotonic())

    def _start(self, trial: int, t0: float) -> None:
        self.trial, self.t0, self.sequence = trial, t0, 0
        self.counters.trials.append(trial)

    def process(self, images, *, capture_wall: float, capture_time_s: float | None = None):
        """Track one frame set and publish it; returns the message (None
        while no trial runs). ``capture_time_s``: the frame's trial time
        (default: from the wall clock)."""
        check_image_sizes(images, self.cameras)  # every set, also while waiting for a trial
        self.bus.poll(0)
        self.counters.frames_read += 1
        if self._fixed_trial is not None and self.t0 is None:
            self._start(self._fixed_trial, capture_wall - (capture_time_s or 0.0))
        if self.t0 is None:
            self.counters.frames_waiting += 1
            return None
        t_start = time.perf_counter()
        fix = locate_tip(
            images, self.cameras, self.tracker, ball_radius_m=self.ball_radius_m, seed=self.sequence
        )
        self.counters.processing_s.append(time.perf_counter() - t_start)
        t_cap = capture_wall - self.t0 if capture_time_s is None else capture_time_s
        msg = m.tip_measurement_t()
        msg.trial = self.trial
        msg.sequence = self.sequence
        msg.valid = bool(fix.valid)
        msg.capture_time_s = float(max(t_cap, 0.0))
        msg.position_m = [float(v) for v in fix.tip_m] if fix.valid else [float("nan")] * 3
        msg.utime = m.to_utime(max(time.monotonic() - self.t0, msg.capture_time_s))
        msg.wall_utime = m.wall_utime()
        self.bus.publish(self.rig.channels.tip_measurement, msg.encode())
        if self.frame_sink is not None:
            self.frame_sink(msg.trial, msg.capture_time_s, images, fix)
        self.sequence += 1
        self.counters.frames_published += 1
        if fix.valid:
            self.counters.frames_valid += 1
        else:
            self.counters.causes[fix.cause] += 1
        self.published.append(
            {
                "trial": msg.trial,
                "sequence": msg.sequence,
                "capture_time_s": msg.capture_time_s,
                "valid": msg.valid,
                "tip_m": list(msg.position_m) if fix.valid else None,
                "cause": fix.cause or None,
            }
        )
        return msg

    def summary(self) -> dict:
        c = self.counters
        proc = np.array(c.processing_s) * 1e3
        return {
            "frames_read": c.frames_read,
            "frames_published": c.frames_published,
            "frames_valid": c.frames_valid,
            "frames_waiting_for_a_trial": c.frames_waiting,
            "invalid_causes": dict(c.causes),
            "trials": c.trials,
            "tracking_ms": {
                "median": float(np.median(proc)) if len(proc) else None,
                "max": float(proc.max()) if len(proc) else None,
            },
        }


def serve_frames(
    node: CameraNode, frames, period: float, *, max_frames=None, video_clock=False, paced=True, on_frame=None
) -> str:
    """Read, track and publish frame sets until the sources end, SHUTDOWN
    comes or ``max_frames`` were served; returns why it stopped ('' when
    the sources ended).

    ``frames``: the frame source (``read()`` -> images or None at the end,
    ``kind`` ``device`` or ``video``). ``paced``: capture on the tick (else
    as fast as the source reads). ``video_clock``: a recorded video's own
    clock (frame k at k periods), for a given trial; otherwise a recorded
    video waits for the controller's trial to start and, following the
    controller, frame k of a trial is taken k periods after its start, as
    the simulated camera takes it, so that it is there before the control
    update that awaits it."""
    t0 = time.monotonic()
    i = 0
    while max_frames is None or i < max_frames:
        while frames.kind == "video" and not video_clock and node.t0 is None and not node.shutdown:
            node.bus.poll(50)  # a recorded video starts with the controller's trial, not before
        if node.shutdown:
            return "SHUTDOWN from the controller"
        while paced:  # until the next capture tick, handling LCM (a trial start re-times the ticks)
            following = node.t0 is not None and not video_clock
            tick = node.t0 + node.sequence * period if following else t0 + i * period
            delay = tick - time.monotonic()
            if delay <= 0:
                break
            node.bus.poll(max(1, int(min(delay, 0.05) * 1000)))
        images = frames.read()
        if images is None:
            return ""
        node.process(
            images, capture_wall=time.monotonic(), capture_time_s=i * period if video_clock else None
        )
        i += 1
        if on_frame is not None:
            on_frame()
        if node.shutdown:
            return "SHUTDOWN from the controller"
    return f"--frames {max_frames}"
