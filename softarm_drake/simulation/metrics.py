"""Per-trial tracking metrics of the control test (vectorised over arms).

``reach_time`` is the first time |error| <= tolerance on an axis;
``settle_time`` the time after which |error| stays <= tolerance to the end of
the trial; both ``nan`` (``null`` in JSON) if it never happens. Errors are
those of the true tip.
"""

from __future__ import annotations

import numpy as np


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
        "rmse_m": np.sqrt(np.mean(err**2, axis=1)),
        "reach_time_s": reach,
        "settle_time_s": settle,
        "final_error_m": err[:, -1, :],
    }
