"""The PID + iterative-learning control law of [XU22 §3] as pure, vectorised
numpy (SPEC §6). The Drake system :class:`~softarm_drake.controllers.
pid_ilc.PidIlcController` and the batch simulator call these functions; the
leading dimension of every array is the batch of arms.

Feedback, per axis ζ in (x, y, z), every control period Ts [XU22 eq. 1, 3]::

    ε_k      = -dir · (ζ_meas - ζ_target)        (> 0: more pressure needed)
    I_k      = I_{k-1} + ε_k Ts
    P_comp   = K_P ε_k + K_I I_k + K_D (ε_k - ε_{k-1}) / Ts
    fb_k     = fb_{k-1} + P_comp  (+ the paper's ILC term, law "paper")
    P_out,k  = clamp(fb_k + ff_k, 0, P_limit),   P_out,0 = 0 (fb_0 = 0)

``dir`` is +1 when pressure on the axis's selected channel increases the
coordinate (quadrant rule). Because eq. 3 accumulates P_comp, K_P acts as an
integral gain on the output, K_D as a proportional one and K_I as a double
integrator: we implement the paper's form literally and tune accordingly.
Anti-windup: when the output clamps, ``fb`` is back-calculated to the clamped
value and the integral is frozen.

Learning laws (``ilc.law``):

* ``paper``: eq. 1 taken literally, P_comp += min(P^{t-1}_{out,k}, P_set)
  [eq. 4], the memory being the previous trial's output. Added at every step,
  the clamped memory acts as a constant ramp of P_set per step: it speeds the
  rise, then the integral must cancel it; learning stops once the memory
  saturates at P_set (after one trial).
* ``norm_optimal`` (default): the memory is a feedforward ff_k added to the
  output. After each trial ff ← clip(ff + γ Δ, 0, P_limit), where Δ minimises
  the norm-optimal cost (Amann/Owens) with a model prior:

      ‖e + T Δ‖²/σe² + ‖Δ‖²/σu² + ‖ff + Δ - u_ref‖²/σr²

  T is the lifted map from ff to the measured tip error of the nominal closed
  loop (plant, valves, camera delay and this PID) and u_ref the static
  inverse-map pressures at the target, see :mod:`.lifted_model`. For the
  linear model this is a preconditioned gradient step on a strictly convex
  cost, and the trial-to-trial operator acting on ff - ff* is
  (H + I/σu²)⁻¹/σu² with H = TᵀT/σe² + I/σr²: symmetric, eigenvalues strictly
  in (0, 1). Its 2-norm (reported, :func:`.lifted_model.design`) bounds the
  contraction of ‖ff - ff*‖_H, i.e. of the weighted error, every trial:
  monotonic convergence, which a spectral radius alone would not prove.
* ``paper_feedforward``: our reading of the paper's prose ("the total output
  contains the output of all historical tasks"): the clamped previous output
  min(P^{t-1}_{out,k}, P_set) enters as feedforward on the output, not on
  the increment, i.e. u^t = min(u^{t-1}, P_set) + fb^t. Accumulating feedback
  trial over trial this way is a P-type ILC on the feedback output; eq. 4 is
  what bounds the drift the paper attributes to delays.
* ``none``: PID only, every trial.

Faults: a measurement that is missing for longer than
``measurement_timeout_s``, or non-finite / out of range, vents every channel
(0 Pa) and latches ``vented`` with a reason code until the next trial.
"""

import dataclasses as dc
import math

import numpy as np

from softarm_drake.controllers import quadrant

LAWS = ("norm_optimal", "paper", "paper_feedforward", "none")
FEEDFORWARDS = ("none", "static_map")

#: Reason codes of the ``status`` output.
REASON_NONE = 0
REASON_CAMERA_TIMEOUT = 1
REASON_BAD_MEASUREMENT = 2
REASON_LINK_LOST = 3
REASON_BAD_TARGET = 4
REASON_TEXT = {
    REASON_NONE: "",
    REASON_CAMERA_TIMEOUT: "no valid tip measurement within the timeout",
    REASON_BAD_MEASUREMENT: "tip measurement non-finite or out of range",
    REASON_LINK_LOST: "link to the rig lost",
    REASON_BAD_TARGET: "target non-finite",
}

#: |coordinate| above this (m) is treated as a corrupt measurement.
MEASUREMENT_RANGE_M = 2.0


@dc.dataclass
class IlcParams:
    """Iterative-learning part of the controller."""

    law: str = "norm_optimal"
    """``norm_optimal`` (default, monotonic for the nominal model), ``paper``
    (eq. 1 + eq. 4 taken literally) or ``none`` (PID only)."""

    paper_set_pa: list[float] = dc.field(default_factory=lambda: [400.0, 400.0, 400.0])
    """P^set of eq. 4 per axis (x, y, z), law ``paper`` only."""

    error_scale_m: float = 0.001
    """Norm-optimal weights: a tip error of this size costs as much as a
    change of ``step_scale_pa`` in the feedforward between trials."""

    step_scale_pa: float = 800.0
    """See ``error_scale_m``; larger = faster, less robust learning."""

    learning_gain: float = 0.6
    """γ in (0, 1]: fraction of the norm-optimal step taken per trial (margin
    for model mismatch and camera noise)."""

    prior_scale_pa: float = 3000.0
    """σr: weight of the model prior u_ref (the static inverse-map pressures at
    the target). Directions of the feedforward the trial barely observes
    (e.g. its last second, whose effect falls after the trial ends) relax to
    u_ref instead of random-walking on camera noise; well-observed directions
    are practically unbiased."""


@dc.dataclass
class PidIlcParams:
    """PID + ILC controller parameters (per axis lists are x, y, z)."""

    period_s: float = 0.2
    """Control period Ts (5 Hz, [XU22 §3.2])."""

    offset_s: float = 0.05
    """Phase of the control update within the period: runs when the camera
    frame of the period has arrived (its latency)."""

    kp: list[float] = dc.field(default_factory=lambda: [4500.0, 4500.0, 1500.0])
    """K_P per axis, Pa per metre of error per step (acts as an integral gain
    on P_out, see module docstring)."""

    ki: list[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """K_I per axis, Pa per (m s) per step."""

    kd: list[float] = dc.field(default_factory=lambda: [600.0, 600.0, 250.0])
    """K_D per axis, Pa s per metre per step (acts as a proportional gain)."""

    pressure_limit_pa: list[float] = dc.field(default_factory=lambda: [25e3] * 5)
    """Safety clamp per channel (pea, b1, b2, b3, b4), far below the valve's
    900 kPa."""

    measurement_timeout_s: float = 1.0
    """A measurement older than this vents all channels (SPEC §12)."""

    output_resolution_pa: float = -1.0
    """Pressure step of the valve DAC. The output is rounded to it with
    first-order error diffusion (sigma-delta), so the *mean* delivered
    pressure equals the computed one while the chamber lag filters the
    one-count toggling. With a 12-bit DAC over 0-0.9 MPa one count is 0.22 kPa,
    about 8 mm of z at the control-test target: without noise shaping z
    limit-cycles over several mm. -1 = take it from the valve model
    (station factory); 0 = no rounding."""

    feedforward: str = "none"
    """``none`` (the paper) or ``static_map``: add the inverse static map of
    the current target (model-based pressures that hold it at rest), so a new
    target is answered at once and the PID only removes the residual; used
    for waypoint tracking."""

    antagonistic_bias_pa: float = 0.0
    """0 = the paper's quadrant rule (one bellows per axis, the other vented).
    > 0: both bellows of an axis carry this bias and the signed bending
    demand is added to one of them (co-contraction). With the 4 kPa valve dead
    zone a single bellows cannot hold small bends (|x| or |y| below ~40 mm);
    a bias above the dead zone can. Net bending then reaches
    pressure_limit - bias."""

    ilc: IlcParams = dc.field(default_factory=IlcParams)
    """Learning law and its parameters."""


def validate_pid_ilc_params(c: PidIlcParams) -> None:
    """Raise ``ValueError`` naming the first bad field."""
    for name in ("period_s", "offset_s", "measurement_timeout_s"):
        v = getattr(c, name)
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"controller.{name} must be finite and >= 0, got {v!r}")
    if c.period_s <= 0:
        raise ValueError("controller.period_s must be > 0")
    if c.offset_s >= c.period_s:
        raise ValueError("controller.offset_s must be smaller than controller.period_s")
    for name in ("kp", "ki", "kd"):
        v = getattr(c, name)
        if len(v) != 3 or not all(math.isfinite(g) and g >= 0 for g in v):
            raise ValueError(f"controller.{name} must be 3 finite gains >= 0 (x, y, z)")
    lim = c.pressure_limit_pa
    if len(lim) != 5 or not all(math.isfinite(p) and p > 0 for p in lim):
        raise ValueError("controller.pressure_limit_pa must be 5 finite pressures > 0")
    if not math.isfinite(c.output_resolution_pa) or (
        c.output_resolution_pa < 0 and c.output_resolution_pa != -1
    ):
        raise ValueError("controller.output_resolution_pa must be >= 0 or -1 (from the valves)")
    if c.feedforward not in FEEDFORWARDS:
        raise ValueError(f"controller.feedforward must be one of {FEEDFORWARDS}, got {c.feedforward!r}")
    bias = c.antagonistic_bias_pa
    if not (math.isfinite(bias) and 0 <= bias < min(c.pressure_limit_pa[1:])):
        raise ValueError("controller.antagonistic_bias_pa must be in [0, the bellows' pressure limit)")
    if c.ilc.law not in LAWS:
        raise ValueError(f"controller.ilc.law must be one of {LAWS}, got {c.ilc.law!r}")
    if len(c.ilc.paper_set_pa) != 3 or min(c.ilc.paper_set_pa) < 0:
        raise ValueError("controller.ilc.paper_set_pa must be 3 pressures >= 0")
    for name in ("error_scale_m", "step_scale_pa", "prior_scale_pa"):
        v = getattr(c.ilc, name)
        if not math.isfinite(v) or v <= 0:
            raise ValueError(f"controller.ilc.{name} must be > 0")
    if not 0 < c.ilc.learning_gain <= 1:
        raise ValueError("controller.ilc.learning_gain must be in (0, 1]")


def steps_per_trial(c: PidIlcParams, trial_duration_s: float) -> int:
    """Number of control updates in a trial (at offset + k Ts < duration)."""
    return int(math.floor((trial_duration_s - c.offset_s) / c.period_s - 1e-9)) + 1


@dc.dataclass
class FeedbackState:
    """Per-trial controller state (leading dim = batch). Reset every trial."""

    k: np.ndarray  # (B,) step index
    fb: np.ndarray  # (B, 3) accumulated feedback output per axis (Pa)
    integ: np.ndarray  # (B, 3) integral of ε (m s)
    eps_prev: np.ndarray  # (B, 3) previous ε (NaN before the first valid one)
    last_valid_t: np.ndarray  # (B,) capture time of the last valid frame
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
            vented=np.zeros(batch),
            reason=np.zeros(batch),
            command=np.zeros((batch, 5)),
            residual=np.zeros((batch, 3)),
            direction=np.zeros((batch, 3)),
        )


def initial_command(c: PidIlcParams, target, model=None) -> np.ndarray:
    """The command before the first update (B, 5): 0 Pa on every channel, as
    in the paper (P_out,0 = 0), except with ``feedforward: static_map``, which
    starts bumplessly from the pressures that hold the initial target."""
    target = np.atleast_2d(np.asarray(target, dtype=float))
    if c.feedforward != "static_map" or model is None or not np.all(np.isfinite(target)):
        return np.zeros((target.shape[0], 5))
    return quadrant.holding_pressures(model, target, dac_bias(c, c.antagonistic_bias_pa))


def check_measurement(timeout_s: float, s: "FeedbackState", meas, valid, meas_time, target, t: float):
    """The watchdog shared by every arm controller (SPEC §12). Updates
    ``s.last_valid_t``, ``s.vented`` and ``s.reason`` in place; returns
    (good: a usable new frame, active: good and not vented, bad_target)."""
    finite = np.all(np.isfinite(meas), axis=-1)
    bad_value = valid & (
        ~finite | np.any(np.abs(np.where(finite[:, None], meas, 0)) > MEASUREMENT_RANGE_M, axis=-1)
    )
    good = valid & ~bad_value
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


def control_update(
    c: PidIlcParams,
    s: FeedbackState,
    records: np.ndarray,
    memory: np.ndarray,
    meas,
    valid,
    meas_time,
    target,
    t: float,
    model=None,
):
    """One control update. Mutates and returns (s, records).

    ``records`` (B, N, 6): per step the measured error e (3, NaN if none) and
    the axis outputs (3). ``memory`` (B, N, 3): the learning memory (law
    ``paper``: previous trial's axis outputs; ``norm_optimal``: feedforward).
    ``model`` (ArmModel) is needed for ``feedforward: static_map``.
    """
    meas = np.atleast_2d(np.asarray(meas, dtype=float))
    target = np.atleast_2d(np.asarray(target, dtype=float))
    valid = np.atleast_1d(np.asarray(valid)).astype(bool)
    meas_time = np.atleast_1d(np.asarray(meas_time, dtype=float))
    batch, n_steps = records.shape[0], records.shape[1]
    k = s.k.astype(int)
    in_range = k < n_steps
    kk = np.minimum(k, n_steps - 1)
    rows = np.arange(batch)

    good, active, bad_target = check_measurement(
        c.measurement_timeout_s, s, meas, valid, meas_time, target, t
    )

    safe_target = np.where(bad_target[:, None], 0.0, target)
    bias = dac_bias(c, c.antagonistic_bias_pa)
    direction, lo_axis, lim_axis = quadrant.axis_layout(safe_target, bias, c.pressure_limit_pa)
    # A bellows change (paper mode, target crossed an axis) restarts that axis.
    switched = (s.direction != 0) & (s.direction != direction)
    for name in ("fb", "integ", "residual"):
        setattr(s, name, np.where(switched, 0.0, getattr(s, name)))
    s.eps_prev = np.where(switched, np.nan, s.eps_prev)
    s.direction = direction
    err = meas - target
    eps = -direction * err
    ts = c.period_s
    kp, ki, kd = (np.asarray(g, dtype=float) for g in (c.kp, c.ki, c.kd))

    integ_new = s.integ + eps * ts
    deps = np.where(np.isnan(s.eps_prev), 0.0, eps - s.eps_prev)
    p_comp = kp * eps + ki * integ_new + kd * deps / ts
    law = c.ilc.law
    mem_k = memory[rows, kk]
    if law == "paper":
        p_comp = p_comp + np.where(in_range[:, None], np.minimum(mem_k, c.ilc.paper_set_pa), 0.0)
        ff = np.zeros_like(mem_k)
    elif law == "norm_optimal":
        ff = np.where(in_range[:, None], mem_k, memory[:, -1])
    elif law == "paper_feedforward":
        ff = np.where(in_range[:, None], np.minimum(mem_k, c.ilc.paper_set_pa), 0.0)
    else:
        ff = np.zeros_like(mem_k)
    if c.feedforward == "static_map":
        if model is None:
            raise ValueError("feedforward static_map needs the arm model")
        ff = ff + quadrant.static_axis_outputs(model, safe_target, bias)
    fb_new = s.fb + p_comp
    raw = fb_new + ff
    out = np.clip(raw, lo_axis, lim_axis)
    clamped = raw != out
    fb_new = np.where(clamped, out - ff, fb_new)  # back-calculation anti-windup
    integ_new = np.where(clamped, s.integ, integ_new)  # conditional integration

    act = active[:, None]
    s.fb = np.where(act, fb_new, s.fb)
    s.integ = np.where(act, integ_new, s.integ)
    s.eps_prev = np.where(act, eps, s.eps_prev)
    held_axis = np.clip(s.fb + ff, lo_axis, lim_axis)  # no new measurement: hold
    axis_out = emit_command(c, s, np.where(act, out, held_axis), lo_axis, lim_axis, safe_target, bias)

    rec = records[rows, kk]
    rec_err = np.where(good[:, None], err, np.nan)
    rec = np.where(in_range[:, None], np.concatenate([rec_err, axis_out], axis=-1), rec)
    records[rows, kk] = rec
    s.k = s.k + 1
    return s, records


def learning_update(c: PidIlcParams, records, memory, design=None, target=None, learned=None):
    """End-of-trial update of the learning memory (B, N, 3); returns the new one.

    ``design`` is the :class:`~.lifted_model.LearningDesign` of the tasks
    (needed for ``norm_optimal``); ``target`` (B, 3) gives the axis limits;
    ``learned`` (B,) counts earlier updates of each memory: an empty memory
    (0, e.g. after the PID-only first trial) starts the norm-optimal step from
    the static prior u_ref, with the measured error extrapolated by the lifted
    model to that base (e + T (u_ref - ff)).
    """
    law = c.ilc.law
    if law == "none":
        return memory
    if law in ("paper", "paper_feedforward"):
        return records[:, :, 3:6].copy()
    if design is None or target is None:
        raise ValueError("norm_optimal learning needs the lifted design and the target")
    err = np.nan_to_num(records[:, :, 0:3], nan=0.0)
    batch, n_steps = err.shape[:2]
    err = err.reshape(batch, 3 * n_steps)
    base = memory.reshape(batch, 3 * n_steps)
    prior = np.tile(design.u_ref, (1, n_steps))
    empty = np.zeros(batch, bool) if learned is None else np.asarray(learned) == 0
    if np.any(empty):
        shift = np.einsum("bij,bj->bi", design.lifted, prior - base)
        err = np.where(empty[:, None], err + shift, err)
        base = np.where(empty[:, None], prior, base)
    step = design.step(err, base)
    _, lo_axis, hi_axis = quadrant.axis_layout(target, c.antagonistic_bias_pa, c.pressure_limit_pa)
    new = base + c.ilc.learning_gain * step
    return np.clip(new.reshape(batch, n_steps, 3), lo_axis[:, None, :], hi_axis[:, None, :])
