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

from softarm_drake.vision.settings import TrackerParams, validate_tracker_params


@dc.dataclass
class CameraParams:
    """The lab camera: when frames are captured and shown, which are lost,
    and how the tracker finds the ball. What both kinds share; the scenario's
    ``camera:`` is one of the two kinds, a tagged variant: ``!Kinematic``
    (the default, so an untagged ``camera:`` is kinematic) or ``!Rendered``."""

    period_s: float = 0.2
    """Frame period (5 Hz)."""

    offset_s: float = 0.0
    """Capture time of the first frame within each period."""

    latency_s: float = 0.05
    """Time from capture until the measurement is available (< one period)."""

    dropout_probability: float = 0.0
    """Probability that a frame is lost."""

    dropout_windows_s: list[list[float]] = dc.field(default_factory=list)
    """[[start, end], ...] in seconds of trial time: frames captured inside are
    lost (fault injection)."""

    tracker: TrackerParams = dc.field(default_factory=TrackerParams)
    """How the tip tracker finds and accepts the ball (the rendered camera,
    and ``python -m softarm_drake.camera locate / serve``)."""

    @property
    def kind(self) -> str:
        """``kinematic`` or ``rendered``: how summaries and logs name the kind."""
        return "rendered" if isinstance(self, Rendered) else "kinematic"


@dc.dataclass
class Kinematic(CameraParams):
    """``camera: !Kinematic {...}`` (or untagged): the true tip plus
    Gaussian noise, rounded (``docs/model.md``)."""

    noise_std_m: float = 0.0005
    """Gaussian noise per axis (0.5 mm)."""

    resolution_m: float = 0.0001
    """Quantisation of the reported coordinates (0 = none)."""


@dc.dataclass
class Rendered(CameraParams):
    """``camera: !Rendered {...}``: Drake renders colour images of the arm
    from calibrated cameras and the ``TipTracker`` finds the yellow ball in
    them (``docs/camera.md``); the error is what the pixels give."""

    calibration_dir: str = ""
    """A directory of camera files (``python -m softarm_drake.camera
    calibrate`` writes them): one YAML per camera, in file-name order. A
    relative path is taken from the scenario file's directory, then the
    working directory. Empty: the built-in 640x480 pair
    (``diagrams/cameras/stereo_640x480``)."""

    image_noise_std: float = 0.0
    """Gaussian noise added to every rendered colour channel (0-255 scale)."""

    keep_images: bool = True
    """Keep the first and last frame sets of each trial (the run's
    ``camera_trialNN.png`` pictures)."""


def as_kinematic(c: CameraParams) -> Kinematic:
    """``c`` as a kinematic camera with its timing and dropouts (a rendered
    camera's stand-in where nothing renders, e.g. the batch simulator; the
    noise then is the kinematic default)."""
    if isinstance(c, Kinematic):
        return c
    shared = {f.name: getattr(c, f.name) for f in dc.fields(CameraParams)}
    return Kinematic(**shared)


def validate_camera_params(c: CameraParams) -> None:
    """Raise ``ValueError`` naming the first bad field."""
    if isinstance(c, Rendered):
        noise = c.image_noise_std
        if not (math.isfinite(noise) and 0 <= noise <= 100):
            raise ValueError(f"camera.image_noise_std must be in [0, 100], got {noise!r}")
    validate_tracker_params(c.tracker)
    names = ("period_s", "offset_s", "latency_s") + (
        ("noise_std_m", "resolution_m") if isinstance(c, Kinematic) else ()
    )
    for name in names:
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


def capture(c: Kinematic, tip, frame_index: int, seed: int, t: float):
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
