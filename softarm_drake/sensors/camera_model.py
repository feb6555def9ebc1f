"""The camera's settings and the kinematic camera model (``docs/model.md``,
``docs/camera.md``): what the lab's external camera reports
about the yellow tip ball, as pure functions shared by the Drake system and
the batch simulator.

A frame is captured every ``period_s`` (5 Hz), at ``offset_s`` past each
period. It carries the true tip plus Gaussian noise (σ = 0.5 mm per axis),
rounded to ``resolution_m``, and becomes visible ``latency_s`` (50 ms) after
capture. A frame can be lost, at random (``dropout_probability``) or inside a
scheduled window (``dropout_windows_s``, for fault injection); a lost frame
reports ``valid = 0`` and NaN coordinates, never a made-up position.

Random numbers are a pure function of (seed, frame index): the stream is
reproducible, independent of how the simulation is stepped, and identical
between a Drake run and a batch run of the same arm. Frame indices keep
counting across repeated trials, so the noise differs from trial to trial
(as in a lab) and iterative learning cannot learn the noise.
"""

import dataclasses as dc
import math

import numpy as np

from softarm_drake.vision.settings import (
    RenderedCameraParams,
    TrackerParams,
    validate_tracker_params,
)

KINDS = ("kinematic", "rendered")


@dc.dataclass
class CameraParams:
    """The lab camera: when frames are captured and shown, and how the tip
    is measured in them."""

    kind: str = "kinematic"
    """``kinematic``: the true tip plus noise (below). ``rendered``: Drake
    renders colour images of the arm from calibrated cameras and the
    ``TipTracker`` finds the yellow ball in them (``docs/camera.md``);
    ``noise_std_m`` and ``resolution_m`` then do not apply (the error is
    what the pixels give), the timing and the dropouts do."""

    period_s: float = 0.2
    """Frame period (5 Hz)."""

    offset_s: float = 0.0
    """Capture time of the first frame within each period."""

    latency_s: float = 0.05
    """Time from capture until the measurement is available (< one period)."""

    noise_std_m: float = 0.0005
    """Gaussian noise per axis (0.5 mm)."""

    resolution_m: float = 0.0001
    """Quantisation of the reported coordinates (0 = none)."""

    dropout_probability: float = 0.0
    """Probability that a frame is lost."""

    dropout_windows_s: list[list[float]] = dc.field(default_factory=list)
    """[[start, end], ...] in seconds of trial time: frames captured inside are
    lost (fault injection)."""

    rendered: RenderedCameraParams = dc.field(default_factory=RenderedCameraParams)
    """The rendered cameras (``kind: rendered``)."""

    tracker: TrackerParams = dc.field(default_factory=TrackerParams)
    """How the tip tracker finds and accepts the ball (``kind: rendered``,
    and ``python -m softarm_drake.camera locate / serve``)."""


def validate_camera_params(c: CameraParams) -> None:
    """Raise ``ValueError`` naming the first bad field."""
    if c.kind not in KINDS:
        raise ValueError(f"camera.kind must be one of {KINDS}, got {c.kind!r}")
    noise = c.rendered.image_noise_std
    if not (math.isfinite(noise) and 0 <= noise <= 100):
        raise ValueError(f"camera.rendered.image_noise_std must be in [0, 100], got {noise!r}")
    validate_tracker_params(c.tracker)
    for name in ("period_s", "offset_s", "latency_s", "noise_std_m", "resolution_m"):
        val = getattr(c, name)
        if not math.isfinite(val) or val < 0:
            raise ValueError(f"camera.{name} must be finite and >= 0, got {val!r}")
    if c.period_s <= 0:
        raise ValueError("camera.period_s must be > 0")
    if c.latency_s >= c.period_s:
        raise ValueError(
            f"camera.latency_s ({c.latency_s}) must be shorter than camera.period_s ({c.period_s})"
        )
    if not 0 <= c.dropout_probability <= 1:
        raise ValueError("camera.dropout_probability must be in [0, 1]")
    for w in c.dropout_windows_s:
        if len(w) != 2 or not all(math.isfinite(v) for v in w) or w[1] < w[0]:
            raise ValueError(f"camera.dropout_windows_s entries must be [start, end], got {w!r}")


def capture(c: CameraParams, tip, frame_index: int, seed: int, t: float):
    """One frame of ``tip`` (..., 3) captured at trial time ``t``.

    Returns (position (..., 3), valid (...,) bool). The leading dimensions
    are arms of a batch; row ``i`` of a batch gets row ``i`` of the stream.
    """
    tip = np.asarray(tip, dtype=float)
    batch_shape = tip.shape[:-1]
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(frame_index)])
    noise = rng.standard_normal(batch_shape + (3,)) * c.noise_std_m
    lost = rng.random(batch_shape) < c.dropout_probability
    if any(w[0] <= t <= w[1] for w in c.dropout_windows_s):
        lost = np.ones(batch_shape, dtype=bool)
    meas = tip + noise
    if c.resolution_m > 0:
        meas = np.round(meas / c.resolution_m) * c.resolution_m
    lost = lost | ~np.all(np.isfinite(meas), axis=-1)
    meas = np.where(lost[..., None], np.nan, meas)
    return meas, ~lost
