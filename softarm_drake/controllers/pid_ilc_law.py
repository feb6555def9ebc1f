"""The PID + iterative-learning control law of [XU22 §3] as pure, vectorised
numpy (``docs/control.md``). The Drake system :class:`~softarm_drake.controllers.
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

Faults and the output stage (DAC rounding, quadrant rule, vent) are shared
with the other arm controllers: :mod:`.output_stage`.
"""

import numpy as np

from softarm_drake.controllers import quadrant
from softarm_drake.controllers.output_stage import (
    FeedbackState,
    check_measurement,
    dac_bias,
    emit_command,
)
from softarm_drake.controllers.settings import PidIlcParams


def pid_increment(c: PidIlcParams, eps, integ, eps_prev):
    """The paper's PID increment [XU22 eq. 1] per axis:
    ``P_comp = K_P ε + K_I ∫ε dt + K_D Δε / Ts``; returns (P_comp, new integral).

    ``eps_prev`` NaN (no earlier error this trial) gives Δε = 0. The one
    recursion both the controller (:func:`control_update`) and the lifted
    learning model (:func:`.lifted_model.lifted_matrix`) run."""
    kp, ki, kd = (np.asarray(g, dtype=float) for g in (c.kp, c.ki, c.kd))
    ts = c.period_s
    integ_new = integ + eps * ts
    deps = np.where(np.isnan(eps_prev), 0.0, eps - eps_prev)
    return kp * eps + ki * integ_new + kd * deps / ts, integ_new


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
    p_comp, integ_new = pid_increment(c, eps, s.integ, s.eps_prev)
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


def learning_update(c: PidIlcParams, records, memory, design=None, target=None, learned=None, gain=None):
    """End-of-trial update of the learning memory (B, N, 3); returns the new one.

    ``gain`` (B,) scales the learning gain (the supervisor's reductions;
    default 1). The norm-optimal memory is filtered by the design's Q filter.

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
    scale = np.ones(batch) if gain is None else np.broadcast_to(np.asarray(gain, dtype=float), (batch,))
    new = base + (c.ilc.learning_gain * scale)[:, None] * step
    new = design.filter(new.reshape(batch, n_steps, 3))  # the robustness (Q) filter
    return np.clip(new, lo_axis[:, None, :], hi_axis[:, None, :])


#: why the supervisor refused an update (the summary's ``learning`` says it)
LEARN_OK, LEARN_ROLLBACK_RISE, LEARN_ROLLBACK_CHATTER = 0, 1, 2


def chatter(memory) -> np.ndarray:
    """(B, 3): RMS over the trial of ff_k - (ff_{k-1} + ff_{k+1}) / 2, the
    learnt input's step-to-step alternation per axis (Pa)."""
    m = np.asarray(memory, dtype=float)
    alt = m[:, 1:-1] - 0.5 * (m[:, :-2] + m[:, 2:])
    return np.sqrt(np.mean(alt**2, axis=1))


def trial_rmse(records) -> np.ndarray:
    """(B, 3): RMS of the measured tip error over the trial's valid frames."""
    e = np.asarray(records, dtype=float)[:, :, 0:3]
    n = np.maximum(np.sum(np.isfinite(e), axis=1), 1)
    return np.sqrt(np.nansum(e**2, axis=1) / n)
