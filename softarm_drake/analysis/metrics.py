"""Per-trial tracking metrics of the control test (vectorised over arms).

``reach_time`` is the first time |error| <= tolerance on an axis;
``settle_time`` the time after which |error| stays <= tolerance to the end of
the trial; both ``nan`` (``null`` in JSON) if it never happens. Errors are
those of the true tip.
"""

from __future__ import annotations

import numpy as np


def _nanmean(a):
    a = np.asarray(a, dtype=float)
    if not np.isnan(a).any():
        return np.mean(a, axis=1)
    n = np.sum(~np.isnan(a), axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.nansum(a, axis=1) / np.maximum(n, 1), np.nan)


def trial_metrics(t, tip, target, tolerance_m: float = 0.002) -> dict:
    """Metrics for logged true tips ``tip`` (B, n, 3) at times ``t`` (n,)."""
    t = np.asarray(t, dtype=float)
    tip = np.asarray(tip, dtype=float)
    target = np.asarray(target, dtype=float)
    err = tip - target[:, None, :]
    inside = np.abs(err) <= tolerance_m
    any_inside = inside.any(axis=1)
    first = np.argmax(inside, axis=1)
    reach = np.where(any_inside, t[first], np.nan)
    # last index outside the band; settled after it (if the last sample is inside)
    outside = ~inside
    n = t.shape[0]
    last_out = n - 1 - np.argmax(outside[:, ::-1, :], axis=1)
    never_out = ~outside.any(axis=1)
    settle_idx = np.where(never_out, 0, last_out + 1)
    settled = settle_idx < n
    settle = np.where(settled, t[np.minimum(settle_idx, n - 1)], np.nan)
    return {
        # nanmean: a rig whose telemetry stopped (lost link) leaves NaN
        # samples; the simulation never does
        "rmse_m": np.sqrt(_nanmean(err**2)),
        "reach_time_s": reach,
        "settle_time_s": settle,
        "final_error_m": err[:, -1, :],
    }


def step_metrics(t, y, r, *, y0=None, settling_threshold: float = 0.02, rise_limits=(0.1, 0.9)) -> dict:
    """Step-response metrics of one output (``docs/identification.md``); the one function every
    controller comparison uses (finger, the paper's G(s), identified models,
    arm axes).

    ``t`` (n,) s from the step, ``y`` (n,) the response, ``r`` the reference
    (scalar or (n,)) and ``y0`` the value before the step (default ``y[0]``).
    The error is e = r - y. Returns

    * ``ISE`` = ∫ e² dt, ``IAE`` = ∫ |e| dt, ``ITAE`` = ∫ t |e| dt
      (trapezoid rule; ITAE >= 0 by construction: t >= 0, |e| >= 0),
      ``RMSE`` = sqrt(mean of e² over the samples), the definition the
      control test's per-trial RMSE uses (:func:`trial_metrics`), so both
      tables agree;
    * ``rise_time_s`` (10 %–90 % of the step), ``settling_time_s`` (first time
      after which |y - r| stays within 2 % of the step), ``overshoot_percent``
      (peak beyond the final value, % of the step): the definitions of
      ``control.step_info``, with the final value taken as the reference (for
      a closed loop with integral action, that is ``step_info``'s DC gain).
      ``None`` when undefined (never reaches the level, never settles).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or y.shape != t.shape or len(t) < 2:
        raise ValueError("step_metrics needs t and y of the same length (>= 2)")
    if np.any(np.diff(t) <= 0):
        raise ValueError("step_metrics: t must increase")
    r_arr = np.broadcast_to(np.asarray(r, dtype=float), t.shape)
    t = t - t[0]
    e = r_arr - y
    ise = float(np.trapezoid(e**2, t))
    iae = float(np.trapezoid(np.abs(e), t))
    itae = float(np.trapezoid(t * np.abs(e), t))
    out = {"ISE": ise, "IAE": iae, "ITAE": itae, "RMSE": float(np.sqrt(np.mean(e**2)))}
    base = float(y[0] if y0 is None else y0)
    step = float(r_arr[-1]) - base
    rel = y - base
    rise = settle = overshoot = None
    # a step below the float resolution of the signal has no defined rise,
    # settling or overshoot (and dividing by it would overflow)
    scale = max(float(np.max(np.abs(y))), abs(base), abs(float(r_arr[-1])))
    meaningful = np.isfinite(step) and abs(step) > 1e-12 * max(scale, 1e-300)
    if meaningful and np.all(np.isfinite(rel)):
        sgn = np.sign(step)
        lo = np.nonzero(sgn * (rel - rise_limits[0] * step) >= 0)[0]
        hi = np.nonzero(sgn * (rel - rise_limits[1] * step) >= 0)[0]
        if len(lo) and len(hi):
            rise = float(t[hi[0]] - t[lo[0]])
        outside = np.nonzero(np.abs(rel / step - 1) >= settling_threshold)[0]
        k = 0 if outside.size == 0 else outside[-1] + 1
        if k < len(t):
            settle = float(t[k])
        peak = float((sgn * rel).max())
        overshoot = float(max(0.0, 100.0 * (peak - abs(step)) / abs(step)))
    out.update(rise_time_s=rise, settling_time_s=settle, overshoot_percent=overshoot)
    return out
