"""Order and delay selection (``--orders auto``): each method's orders
searched in that method's own structure, by a stated criterion, the whole
table reported (``docs/identification.md``, "Order search").

The search is staged, as practitioners do it, so that it stays a few dozen
fits per method:

1. **Delay.** A long ARX model (A_L y = B_L u + e, 20 poles and zeros from
   q⁰) estimates the impulse response; the delay is the first coefficient
   of B_L more than four standard errors from zero. The search tries that
   delay and one less (with fine sampling, a high-order plant's first
   coefficient is tiny and looks like an extra sample of delay). Shared by
   the methods of one run.
2. **Plant**, in the method's own structure: ARX na 1–4, nb na−1 … na+1;
   OE nf 1–4, nb nf−1 … nf+1; ARMAX the same over na with nc = 1; BJ the
   same over nf with nc = nd = 1 (fitting the plant with *some* noise
   model matters for BJ: a pure output-error criterion on coloured
   residuals counts far more independent samples than there are);
   Hammerstein nf 1–3 with its default map; NLSS nx 1–3. Each at both
   delays.
3. **Noise or nonlinearity** orders with that plant, by the structure's
   own cost: BJ nc, nd 0–2; ARMAX nc 0–3; Hammerstein 4, 6 or 8 map
   segments; NLSS 2–4 hidden units.

The criterion is BIC by default (consistent: it does not keep adding
parameters as the record grows); AIC and FPE (all three on the estimation
data's cost) and ``validation`` (the highest validation fit, what MATLAB
users compare; a choice on the validation data, so that data no longer
validates the choice) are selectable. Every candidate is kept with its
validation fit, so the run's ``best`` can be taken over all of them.
"""

import time

import numpy as np

from softarm_drake.errors import InputError
from softarm_drake.identification import methods as m
from softarm_drake.identification import pem

CRITERIA = ("bic", "aic", "fpe", "validation")
PLANT_ORDERS = range(1, 5)
HAMMERSTEIN_NF = range(1, 4)
NLSS_NX = range(1, 4)
MAX_NK = 6
NOISE_BJ = range(0, 3)
NOISE_ARMAX = range(0, 4)
SEGMENTS = (4, 6, 8)
HIDDEN = (2, 3, 4)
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
    """Lower is better."""
    if criterion == "validation":
        return -r.fit_percent if np.isfinite(r.fit_percent) else float("inf")
    v = r.criteria.get(criterion)
    return float("inf") if v is None else v


def _row(r: m.Identified, stage: str) -> dict:
    return {
        "stage": stage,
        "method": r.method,
        "orders": dict(r.orders),
        "n_parameters": r.n_parameters,
        "cost": r.cost,
        **r.criteria,
        "validation_fit_percent": r.fit_percent,
        "validation_rmse": r.rmse.get("validation"),
    }


def _plant_grid(method, delays):
    """Stage 2 (module docstring)."""
    if method == "hammerstein":
        segments = m.DEFAULT_ORDERS["hammerstein"]["segments"]
        return [
            {"nb": nb, "nc": 0, "nd": 0, "nf": nf, "nk": nk, "segments": segments}
            for nf in HAMMERSTEIN_NF
            for nb in range(max(1, nf - 1), nf + 2)
            for nk in delays
        ]
    if method == "nlss":
        return [{"nx": nx, "nh": m.DEFAULT_ORDERS["nlss"]["nh"]} for nx in NLSS_NX]
    shape = {  # the plant order n, B's length nb and the delay nk in the method's own structure
        "arx": lambda n, nb, nk: {"na": n, "nb": nb, "nk": nk},
        "oe": lambda n, nb, nk: {"nb": nb, "nf": n, "nk": nk},
        "armax": lambda n, nb, nk: {"na": n, "nb": nb, "nc": 1, "nk": nk},
        "bj": lambda n, nb, nk: {"nb": nb, "nc": 1, "nd": 1, "nf": n, "nk": nk},
    }[method]
    return [shape(n, nb, nk) for n in PLANT_ORDERS for nb in range(max(1, n - 1), n + 2) for nk in delays]


def _second_grid(method, p):
    """Stage 3 with the plant ``p`` (module docstring)."""
    if method == "bj":
        return [{**p, "nc": nc, "nd": nd} for nc in NOISE_BJ for nd in NOISE_BJ]
    if method == "armax":
        return [{**p, "nc": nc} for nc in NOISE_ARMAX]
    if method == "hammerstein":
        return [{**p, "segments": k} for k in SEGMENTS]
    if method == "nlss":
        return [{**p, "nh": k} for k in HIDDEN]
    return []


def _search(fit, method, grid, criterion, stage, rows, kept):
    best = None
    for orders in grid:
        if any(r.orders == orders for r in kept):
            continue  # already fitted in an earlier stage
        try:
            r = fit(method, orders)
        except InputError:
            continue  # too many parameters for this record
        r.role = "candidate"
        rows.append(_row(r, stage))
        kept.append(r)
        if best is None or _score(r, criterion) < _score(best, criterion):
            best = r
    return best


def select_orders(
    rec,
    method: str,
    split: float = 0.5,
    criterion: str = "bic",
    cache: dict | None = None,
    *,
    validation=None,
    init_samples: int = m.INIT_SAMPLES,
) -> m.Identified:
    """The ``method`` model with orders chosen by ``criterion`` (see module).
    ``cache`` (a dict the caller keeps for one record) shares the delay
    between methods. The result's ``candidates`` hold every model fitted."""
    if criterion not in CRITERIA:
        raise InputError(f"unknown criterion {criterion!r}; choose from {', '.join(CRITERIA)}")
    t0 = time.perf_counter()
    rows, kept = [], []
    cache = {} if cache is None else cache
    key = (split, validation is None)
    if key not in cache:
        cache[key] = estimate_delay(rec, split if validation is None else 1.0)
    nk0 = cache[key]
    delays = sorted({max(nk0 - 1, 0), nk0})

    def fit(method_, orders, **full):
        options = full or {"max_iterations": SEARCH_ITERATIONS, "restarts": False, "pole_spread": False}
        return m.identify(
            rec, method_, orders, split, validation=validation, init_samples=init_samples, **options
        )

    best = _search(fit, method, _plant_grid(method, delays), criterion, "plant", rows, kept)
    if best is None:
        raise InputError(f"{method}: the record is too short for every order in the search grid")
    second = _second_grid(method, dict(best.orders))
    if second:
        stage = {"bj": "noise", "armax": "noise", "hammerstein": "map segments", "nlss": "hidden units"}[
            method
        ]
        better = _search(fit, method, second, criterion, stage, rows, kept)
        if better is not None and _score(better, criterion) < _score(best, criterion):
            best = better
    final = fit(method, best.orders, max_iterations=200, restarts=True, pole_spread=True)
    chosen = final if _score(final, criterion) <= _score(best, criterion) else best
    chosen.role = "result"
    chosen.selection = {
        "criterion": criterion,
        "estimated_delay": nk0,
        "chosen": dict(chosen.orders),
        "candidates": rows,
        "search_time_s": time.perf_counter() - t0,
        "note": "candidates are fitted from the first start only (NLSS: "
        f"{m.nlss.SEARCH_STARTS} starts) with at most {SEARCH_ITERATIONS} iterations; the chosen "
        "orders are refitted with every start",
    }
    chosen.candidates = [r for r in kept if r is not chosen]
    chosen.wall_time_s = time.perf_counter() - t0
    return chosen
