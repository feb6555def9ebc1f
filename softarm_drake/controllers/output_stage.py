"""What every arm controller shares (PID + ILC, PID, FOPID, MPC): the
per-trial feedback state, the measurement watchdog, the output stage and the
trial timing. One implementation, so a scenario swaps the control law
without changing what makes the arm safe.

* :func:`check_measurement`: no valid frame for ``measurement_timeout_s``, a
  non-finite or out-of-range measurement, or a non-finite target vents every
  channel (0 Pa) and latches the reason until the next trial;
* :func:`emit_command`: sigma-delta rounding to the valve DAC's levels, the
  quadrant rule (or the antagonistic layout) to the five channels, 0 Pa on
  every channel once vented.

Arrays carry a leading batch dimension (the batch simulator runs thousands of
arms through the same functions). Background: ``docs/control.md``.
"""

import dataclasses as dc
import math

import numpy as np

from softarm_drake.controllers import quadrant
from softarm_drake.controllers.settings import PidIlcParams

#: Reason codes of the ``status`` output.
REASON_NONE = 0
REASON_CAMERA_TIMEOUT = 1
REASON_BAD_MEASUREMENT = 2
REASON_BAD_TARGET = 4
REASON_TEXT = {
    REASON_NONE: "",
    REASON_CAMERA_TIMEOUT: "no valid tip measurement within the timeout",
    REASON_BAD_MEASUREMENT: "tip measurement non-finite or out of range",
    REASON_BAD_TARGET: "target non-finite",
}

#: |coordinate| above this (m) is treated as a corrupt measurement.
MEASUREMENT_RANGE_M = 2.0


@dc.dataclass
class FeedbackState:
    """Per-trial controller state (leading dim = batch). Reset every trial."""

    k: np.ndarray  # (B,) step index
    fb: np.ndarray  # (B, 3) accumulated feedback output per axis (Pa)
    integ: np.ndarray  # (B, 3) integral of ε (m s)
    eps_prev: np.ndarray  # (B, 3) previous ε (NaN before the first valid one)
    last_valid_t: np.ndarray  # (B,) capture time of the last valid frame
    last_frame_t: np.ndarray  # (B,) capture time of the newest frame taken (valid or not)
    vented: np.ndarray  # (B,) 1 after a fault
    reason: np.ndarray  # (B,) reason code
    command: np.ndarray  # (B, 5) channel pressures commanded
    residual: np.ndarray  # (B, 3) error-diffusion residual per axis (Pa)
    direction: np.ndarray  # (B, 3) actuation sign of the bellows in use (0 = none yet)

    FIELDS = (
        ("k", 1),
        ("fb", 3),
        ("integ", 3),
        ("eps_prev", 3),
        ("last_valid_t", 1),
        ("last_frame_t", 1),
        ("vented", 1),
        ("reason", 1),
        ("command", 5),
        ("residual", 3),
        ("direction", 3),
    )

    @classmethod
    def slice_of(cls, name: str) -> slice:
        """Where field ``name`` sits in the packed vector."""
        i = 0
        for n, w in cls.FIELDS:
            if n == name:
                return slice(i, i + w)
            i += w
        raise KeyError(name)

    def pack(self) -> np.ndarray:
        parts = [np.reshape(getattr(self, n), (-1, w)) for n, w in self.FIELDS]
        return np.concatenate(parts, axis=-1)

    @classmethod
    def unpack(cls, flat) -> "FeedbackState":
        flat = np.atleast_2d(np.asarray(flat, dtype=float))
        out, i = {}, 0
        for name, w in cls.FIELDS:
            v = flat[:, i : i + w].copy()
            out[name] = v[:, 0] if w == 1 else v
            i += w
        return cls(**out)

    @classmethod
    def initial(cls, batch: int, t0: float = 0.0) -> "FeedbackState":
        return cls(
            k=np.zeros(batch),
            fb=np.zeros((batch, 3)),
            integ=np.zeros((batch, 3)),
            eps_prev=np.full((batch, 3), np.nan),
            last_valid_t=np.full(batch, t0),
            last_frame_t=np.full(batch, -np.inf),
            vented=np.zeros(batch),
            reason=np.zeros(batch),
            command=np.zeros((batch, 5)),
            residual=np.zeros((batch, 3)),
            direction=np.zeros((batch, 3)),
        )


def steps_per_trial(c: PidIlcParams, trial_duration_s: float) -> int:
    """Number of control updates in a trial (at offset + k Ts < duration)."""
    return int(math.floor((trial_duration_s - c.offset_s) / c.period_s - 1e-9)) + 1


def initial_command(c: PidIlcParams, target, model=None) -> np.ndarray:
    """The command before the first update (B, 5): 0 Pa on every channel, as
    in the paper (P_out,0 = 0), except with ``feedforward: static_map``, which
    starts bumplessly from the pressures that hold the initial target."""
    target = np.atleast_2d(np.asarray(target, dtype=float))
    if c.feedforward != "static_map" or model is None or not np.all(np.isfinite(target)):
        return np.zeros((target.shape[0], 5))
    return quadrant.holding_pressures(model, target, dac_bias(c, c.antagonistic_bias_pa))


def check_measurement(timeout_s: float, s: "FeedbackState", meas, valid, meas_time, target, t: float):
    """The watchdog shared by every arm controller (``docs/control.md``, "Faults").

    **Fresh frames only**: a frame counts only when its capture time is
    strictly later than that of the newest frame taken this trial; a repeated
    or older frame counts as no frame (a camera that repeats itself, a
    duplicated message), so an accumulating law never takes one error twice,
    and the timeout vents if no fresh frame comes.

    Updates ``s.last_frame_t``, ``s.last_valid_t``, ``s.vented`` and
    ``s.reason`` in place; returns (good: a usable fresh frame, active: good
    and not vented, bad_target)."""
    meas_time = np.asarray(meas_time, dtype=float)
    fresh = meas_time > s.last_frame_t
    s.last_frame_t = np.where(fresh, meas_time, s.last_frame_t)
    finite = np.all(np.isfinite(meas), axis=-1)
    bad_value = (
        fresh
        & valid
        & (~finite | np.any(np.abs(np.where(finite[:, None], meas, 0)) > MEASUREMENT_RANGE_M, axis=-1))
    )
    good = fresh & valid & ~bad_value
    s.last_valid_t = np.where(good, meas_time, s.last_valid_t)
    timed_out = (t - s.last_valid_t) > timeout_s + 1e-9
    bad_target = ~np.all(np.isfinite(target), axis=-1)
    new_fault = (s.vented == 0) & (bad_value | timed_out | bad_target)
    reason = np.where(bad_value, REASON_BAD_MEASUREMENT, REASON_CAMERA_TIMEOUT)
    reason = np.where(bad_target, REASON_BAD_TARGET, reason)
    s.reason = np.where(new_fault, reason, s.reason)
    s.vented = np.where(new_fault, 1.0, s.vented)
    return good, good & (s.vented == 0), bad_target


def dac_bias(c, bias: float) -> float:
    """The antagonistic bias on the DAC grid (when the output is rounded)."""
    res = c.output_resolution_pa
    return round(bias / res) * res if bias > 0 and res > 0 else bias


def emit_command(c, s: "FeedbackState", axis_out, lo_axis, hi_axis, target, bias: float):
    """The output stage shared by every arm controller: sigma-delta rounding
    of the axis outputs to the DAC levels, the quadrant rule to the five
    channels, 0 Pa on every channel once vented. Sets ``s.command`` and
    ``s.residual``; returns the axis outputs actually sent (0 when vented)."""
    res = c.output_resolution_pa
    if res > 0:  # sigma-delta rounding to the DAC levels
        wanted = axis_out + s.residual
        axis_out = np.clip(np.round(wanted / res) * res, lo_axis, hi_axis)
        s.residual = np.clip(wanted - axis_out, -res, res)
    command = quadrant.channels_from_axes(axis_out, target, bias)
    vent = s.vented > 0
    s.command = np.where(vent[:, None], 0.0, command)
    return np.where(vent[:, None], 0.0, axis_out)
