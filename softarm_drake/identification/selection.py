"""Order and delay selection (``--orders auto``): a small grid searched by an
information criterion on the estimation part, the table reported with the
validation fits (``docs/identification.md``).

The search is staged, as practitioners do it, so that it stays a few dozen
fits:

1. **Delay.** A long ARX model (A_L y = B_L u + e, 20 poles and zeros from
   q⁰) estimates the impulse response; the delay is the first coefficient
   of B_L more than four standard errors from zero. The search tries that
   delay and one less (with fine sampling, a high-order plant's first
   coefficient is tiny and looks like an extra sample of delay).
2. **Plant** (nb, nf) over nf 1–4, nb nf−1 … nf+1, with a first-order
   ARMA noise model (BJ nc = nd = 1). The plant of every structure is the
   same B/F (ARMAX: B/A). Fitting it with *some* noise model matters: an
   OE criterion on coloured residuals counts far more independent samples
   than there are and keeps adding plant poles to chase the noise.
3. **Noise** orders with that plant, by the structure's own cost (BJ: nc,
   nd 0–2; ARMAX: nc 0–3).

ARX searches na, nb, nk directly (least squares is cheap). The criterion is
BIC by default (consistent: it does not keep adding parameters as the
record grows); AIC and FPE are available.
"""

import time

import numpy as np

from softarm_drake.errors import InputError
from softarm_drake.identification import methods as m
from softarm_drake.identification import pem

CRITERIA = ("bic", "aic", "fpe")
PLANT_NF = range(1, 5)
MAX_NK = 6
NOISE_BJ = range(0, 3)
NOISE_ARMAX = range(0, 4)
#: fit evaluations per candidate, first start only (a wrong structure can
#: wander; the winner is refitted with every restart and no cap)
SEARCH_ITERATIONS = 60
LONG_ARX = 20


def estimate_delay(rec, split: float) -> int:
    """First significant impulse-response coefficient of a long ARX model (see module)."""
    n_est = int(len(rec.t) * split)
    u, y = rec.u[:n_est], rec.y[:n_est]
    u = (u - u.mean()) / (u.std() or 1.0)
    y = (y - y.mean()) / (y.std() or 1.0)
    order = int(min(LONG_ARX, max(4, n_est // 100)))
    start = order + 1
    phi = pem.arx_regressors(y, u, order, order + 1, 0)[start:]
    th, *_ = np.linalg.lstsq(phi, y[start:], rcond=None)
    resid = y[start:] - phi @ th
    sigma2 = float(resid @ resid) / max(1, len(resid) - phi.shape[1])
    cov = sigma2 * np.linalg.pinv(phi.T @ phi)
    b = th[order:]
    se = np.sqrt(np.maximum(np.diag(cov)[order:], 1e-300))
    significant = np.flatnonzero(np.abs(b) > 4.0 * se)
    return int(min(significant[0], MAX_NK)) if significant.size else 1


def _score(r: m.Identified, criterion: str) -> float:
    v = r.criteria.get(criterion)
    return float("inf") if v is None else v


def _row(r: m.Identified) -> dict:
    return {
        "orders": dict(r.orders),
        "n_parameters": r.n_parameters,
        "cost": r.cost,
        **r.criteria,
        "validation_fit_percent": r.fit_percent,
    }


def _search(rec, method, grid, split, criterion, stage, rows):
    best = None
    for orders in grid:
        try:
            r = m.identify(
                rec,
                method,
                orders,
                split,
                max_iterations=SEARCH_ITERATIONS,
                restarts=False,
                pole_spread=False,
            )
        except InputError:
            continue  # too many parameters for this record
        rows.append({"stage": stage, "method": method, **_row(r)})
        if best is None or _score(r, criterion) < _score(best, criterion):
            best = r
    if best is None:
        raise InputError(f"{method}: the record is too short for every order in the search grid")
    return best


def select_orders(
    rec, method: str, split: float, criterion: str = "bic", cache: dict | None = None
) -> m.Identified:
    """The ``method`` model with orders chosen by ``criterion`` (see module).
    ``cache`` (a dict the caller keeps for one record) shares the delay and
    plant stages between methods."""
    if criterion not in CRITERIA:
        raise InputError(f"unknown criterion {criterion!r}; choose from {', '.join(CRITERIA)}")
    t0 = time.perf_counter()
    rows = []
    cache = {} if cache is None else cache
    key = (split, criterion)
    if key not in cache:
        cache[key] = {"delay": estimate_delay(rec, split)}
    shared = cache[key]
    nk0 = shared["delay"]
    delays = sorted({max(nk0 - 1, 0), nk0})
    if method == "arx":
        grid = (
            {"na": na, "nb": nb, "nk": nk}
            for na in PLANT_NF
            for nb in range(max(1, na - 1), na + 2)
            for nk in delays
        )
        best = _search(rec, "arx", grid, split, criterion, "orders", rows)
    else:
        grid = (
            {"nb": nb, "nc": 1, "nd": 1, "nf": nf, "nk": nk}
            for nf in PLANT_NF
            for nb in range(max(1, nf - 1), nf + 2)
            for nk in delays
        )
        if "plant" not in shared:
            plant_rows = []
            plant = _search(rec, "bj", grid, split, criterion, "plant (BJ, nc = nd = 1)", plant_rows)
            shared["plant"] = ({k: plant.orders[k] for k in ("nb", "nf", "nk")}, plant_rows)
        p, plant_rows = shared["plant"]
        rows.extend(plant_rows)
        if method == "oe":
            best = _search(rec, "oe", [p], split, criterion, "final", rows)
        elif method == "bj":
            grid = ({**p, "nc": nc, "nd": nd} for nc in NOISE_BJ for nd in NOISE_BJ)
            best = _search(rec, "bj", grid, split, criterion, "noise (BJ)", rows)
        elif method == "armax":
            grid = ({"na": p["nf"], "nb": p["nb"], "nc": nc, "nk": p["nk"]} for nc in NOISE_ARMAX)
            best = _search(rec, "armax", grid, split, criterion, "noise (ARMAX)", rows)
        else:  # hammerstein: the linear plant's orders behind the default map
            segments = m.DEFAULT_ORDERS["hammerstein"]["segments"]
            best = _search(
                rec, method, [{**p, "nc": 0, "nd": 0, "segments": segments}], split, criterion, "final", rows
            )
    best = m.identify(rec, best.method, best.orders, split)  # the winner, with every restart
    best.selection = {
        "criterion": criterion,
        "estimated_delay": nk0,
        "chosen": dict(best.orders),
        "candidates": rows,
        "search_time_s": time.perf_counter() - t0,
        "note": "the delay and plant stages are shared between the methods of one run",
    }
    best.wall_time_s = time.perf_counter() - t0
    return best
