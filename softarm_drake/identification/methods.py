"""ARX, ARMAX, OE, Box–Jenkins and Hammerstein identification
(``docs/identification.md``): estimation, validation fit, residual tests,
continuous conversion, information criteria and honest failure flags.

Model structures (q⁻¹ the backward shift, e white)::

    ARX    A y = B u + e            ARMAX  A y = B u + C e
    OE     y = (B/F) u + e          BJ     y = (B/F) u + (C/D) e
    Hammerstein  y = (B/F) f(u) + (C/D) e, f piecewise linear, B(1)/F(1) = 1

Orders follow MATLAB's System Identification Toolbox: ``nb`` coefficients
in B starting at q^-nk, ``nk`` the input delay in samples (``nk = 0``:
direct feedthrough).

ARX is linear least squares and comes from ``sippy-unipi`` (sound; its
delay ``theta`` counts samples on top of the one it always has, so
``theta = nk - 1``, and for ``nk = 0`` the input is advanced one sample).
ARMAX, OE, BJ and Hammerstein are prediction-error fits
(:mod:`softarm_drake.identification.pem`): sippy's versions of these are
not sound (see that module).

Data are centred (estimation-part means) and scaled to unit variance
before identification, whatever the units. The estimation part is the
first ``split`` of the record, the validation part the rest. The fit is the
*simulation* fit of MATLAB's ``compare``: the model is run on the whole
input from rest (plus the constant output level that best explains the
estimation part) and scored on the validation part,
fit = 100 (1 - ‖y - ŷ‖ / ‖y - mean(y)‖).

A result is marked ``status: failed`` (with its reason) when its plant is
unstable or degenerate (F ≈ 1 although the data have dynamics) or its fit
is far below that of the simple reference model (the better of ARX and
OE at the default orders);
:func:`assess` does that for a set of results.
"""

import contextlib
import dataclasses as dc
import io
import math
import time

import numpy as np
from scipy import signal

from softarm_drake.errors import InputError
from softarm_drake.identification import pem
from softarm_drake.identification import polynomials as poly
from softarm_drake.identification.convert import discrete_to_continuous
from softarm_drake.identification.data import Record
from softarm_drake.identification.residuals import residual_tests

METHODS = ("arx", "armax", "oe", "bj", "hammerstein")
LINEAR_METHODS = ("arx", "armax", "oe", "bj")

#: which orders each structure takes
ORDER_KEYS = {
    "arx": ("na", "nb", "nk"),
    "armax": ("na", "nb", "nc", "nk"),
    "oe": ("nb", "nf", "nk"),
    "bj": ("nb", "nc", "nd", "nf", "nk"),
    "hammerstein": ("nb", "nc", "nd", "nf", "nk", "segments"),
}

#: defaults. BJ: the paper's nb 3, nc 3, nd 1 (its "na 3" has no place in
#: a BJ model) with nf 3 and nk 1. nk 1: our plant, like any pneumatic one,
#: cannot answer within the sample its input changes (the paper's nk 0 is
#: --orders bj:nk=0). nf 3 rather than the paper's 2: the maximum-likelihood
#: BJ fit of the finger at nf 2 weights the fit by the noise model and
#: simulates 1 point worse than at nf 3 (docs/identification.md); the
#: paper's orders are --orders bj:nf=2. Hammerstein: an OE plant behind a
#: six-segment piecewise-linear static map.
DEFAULT_ORDERS = {
    "arx": {"na": 3, "nb": 3, "nk": 1},
    "armax": {"na": 3, "nb": 3, "nc": 3, "nk": 1},
    "oe": {"nb": 3, "nf": 3, "nk": 1},
    "bj": {"nb": 3, "nc": 3, "nd": 1, "nf": 3, "nk": 1},
    "hammerstein": {"nb": 2, "nc": 0, "nd": 0, "nf": 2, "nk": 1, "segments": 6},
}

#: an order spec that asks for the search (selection.py)
AUTO = "auto"

#: a fit this many percentage points below the ARX reference is a failure
FAILED_BELOW_REFERENCE_PP = 5.0


def parse_orders(specs, methods=METHODS) -> dict:
    """``["bj:nb=3,nf=2", "arx:na=2", "oe:auto", "auto"]`` -> orders per
    method (defaults filled in; ``"auto"`` where the search is asked for)."""
    orders = {m: dict(o) for m, o in DEFAULT_ORDERS.items()}
    for spec in specs or []:
        if spec.strip().lower() == AUTO:
            for m in methods:
                orders[m] = AUTO
            continue
        method, sep, rest = spec.partition(":")
        method = method.strip().lower()
        if not sep or method not in METHODS:
            raise InputError(
                f"--orders {spec!r}: expected METHOD:key=value,... or METHOD:auto or auto, "
                f"with METHOD one of {', '.join(METHODS)}"
            )
        if rest.strip().lower() == AUTO:
            orders[method] = AUTO
            continue
        if orders[method] == AUTO:
            orders[method] = dict(DEFAULT_ORDERS[method])
        for item in filter(None, (s.strip() for s in rest.split(","))):
            key, eq, value = item.partition("=")
            key = key.strip()
            if not eq or key not in ORDER_KEYS[method]:
                raise InputError(
                    f"--orders {spec!r}: {method} takes {', '.join(ORDER_KEYS[method])}, got {item!r}"
                )
            try:
                v = int(value)
            except ValueError:
                raise InputError(f"--orders {spec!r}: {key} must be an integer, got {value!r}") from None
            low = {"nk": 0, "nc": 0, "nd": 0, "segments": 2}.get(key, 1)
            if not low <= v <= 20:
                raise InputError(f"--orders {spec!r}: {key} must be in [{low}, 20], got {v}")
            orders[method][key] = v
    return orders


def structure(method: str, orders: dict) -> pem.Structure:
    """The general model's orders for one method's orders."""
    return pem.Structure.of({k: orders[k] for k in ORDER_KEYS[method]})


def _poly(p) -> np.ndarray:
    return np.atleast_1d(np.asarray(np.squeeze(p), dtype=float))


def _normalise(num, den):
    """Monic den, no leading zeros, common factors of z cancelled."""
    num = np.trim_zeros(_poly(num), "f")
    den = np.trim_zeros(_poly(den), "f")
    if num.size == 0:
        num = np.zeros(1)
    num, den = num / den[0], den / den[0]
    while len(num) > 1 and len(den) > 1 and abs(num[-1]) < 1e-14 and abs(den[-1]) < 1e-14:
        num, den = num[:-1], den[:-1]
    return num, den


def lfilter_tf(num, den, x):
    """Filter ``x`` through num(z)/den(z) (positive powers, proper)."""
    num, den = _poly(num), _poly(den)
    if len(num) > len(den):
        raise ValueError("improper transfer function")
    b = np.r_[np.zeros(len(den) - len(num)), num]
    return signal.lfilter(b, den, x)


@dc.dataclass
class Identified:
    """One identified model and its validation."""

    method: str
    orders: dict
    dt: float
    num: np.ndarray  # G = B/F in z, highest power first (physical units; Hammerstein: unit gain)
    den: np.ndarray
    noise_num: np.ndarray  # H = C/D
    noise_den: np.ndarray
    u_mean: float
    y_mean: float
    fit_percent: float
    y_sim: np.ndarray  # simulated output over the whole record
    residuals: dict
    continuous: dict
    poles: np.ndarray
    zeros: np.ndarray
    wall_time_s: float
    cost: float = float("nan")  # mean squared one-step prediction error, estimation part (y units²)
    converged: bool = True
    iterations: int = 0
    message: str = ""
    criteria: dict = dc.field(default_factory=dict)  # aic, bic, fpe on the estimation part
    n_parameters: int = 0
    estimator: str = ""
    input_nonlinearity: dict | None = None
    status: str = "ok"
    failure_reason: str | None = None
    selection: dict | None = None  # the order search, when orders were "auto"
    poles_std: np.ndarray | None = None  # standard deviation of each pole (|Δp|), from the covariance

    def to_json(self) -> dict:
        out = {
            "method": self.method,
            "orders": self.orders,
            "status": self.status,
            "failure_reason": self.failure_reason,
            "fit_percent": self.fit_percent,
            "converged": self.converged,
            "cost": self.cost,
            "iterations": self.iterations,
            "optimiser_message": self.message,
            "estimator": self.estimator,
            "n_parameters": self.n_parameters,
            "criteria": self.criteria,
            "discrete": {"num": self.num.tolist(), "den": self.den.tolist(), "dt": self.dt},
            "noise_model": {"num": self.noise_num.tolist(), "den": self.noise_den.tolist()},
            "continuous": self.continuous,
            "poles": [[float(p.real), float(p.imag)] for p in self.poles],
            "zeros": [[float(z.real), float(z.imag)] for z in self.zeros],
            "poles_std": None if self.poles_std is None else [float(x) for x in self.poles_std],
            "stable": bool(np.all(np.abs(self.poles) < 1)),
            "dc_gain": dc_gain(self.num, self.den),
            "operating_point": {"u_mean": self.u_mean, "y_mean": self.y_mean},
            "residual_whiteness_ok": self.residuals["whiteness_ok"],
            "residual_independence_ok": self.residuals["independence_ok"],
            "residual_tests": {k: v for k, v in self.residuals.items() if not isinstance(v, np.ndarray)},
            "identification_time_s": self.wall_time_s,
        }
        if self.input_nonlinearity is not None:
            out["input_nonlinearity"] = self.input_nonlinearity
        if self.selection is not None:
            out["order_selection"] = self.selection
        return out


def dc_gain(num, den) -> float | None:
    s = float(np.sum(den))
    return float(np.sum(num) / s) if abs(s) > 1e-15 else None


def _call_sippy_arx(orders: dict, y, u, dt: float):
    from sippy_unipi import system_identification

    theta = max(orders["nk"] - 1, 0)
    try:  # sippy prints coloured warnings and calls sys.exit on bad orders
        with contextlib.redirect_stdout(io.StringIO()):
            return system_identification(
                y, u, "ARX", tsample=dt, ARX_orders=[orders["na"], orders["nb"], theta]
            )
    except SystemExit as exc:
        raise InputError(f"arx: sippy refused the orders {orders}: {exc}") from None


def _arx(orders, uc, yc, n_est, dt):
    """ARX by sippy: (G num, den, H num, den) in z and the cost, scaled units."""
    if orders["nk"] == 0:  # advance the input one sample (see the module docstring)
        model = _call_sippy_arx(orders, yc[: n_est - 1], uc[1:n_est], dt)
    else:
        model = _call_sippy_arx(orders, yc[:n_est], uc[:n_est], dt)
    num, den = _poly(model.G.num[0][0]), _poly(model.G.den[0][0])
    if orders["nk"] == 0:
        num = np.r_[num, 0.0]
        den = np.r_[np.zeros(max(0, len(num) - len(den))), den]
    num, den = _normalise(num, den)
    hn, hd = _normalise(model.H.num[0][0], model.H.den[0][0])
    e = lfilter_tf(den, np.r_[1.0, np.zeros(len(den) - 1)], yc[:n_est]) - lfilter_tf(
        num, np.r_[1.0, np.zeros(len(den) - 1)], uc[:n_est]
    )
    skip = len(den)
    cost = float(np.mean(e[skip:] ** 2))
    return num, den, hn, hd, cost, {"converged": True, "iterations": 0, "message": "linear least squares"}


def _knots(u_est, segments: int) -> np.ndarray:
    """Evenly spaced over the estimation input's range."""
    lo, hi = float(np.min(u_est)), float(np.max(u_est))
    return np.linspace(lo, hi, segments + 1)


def information_criteria(cost: float, n_params: int, n: int) -> dict:
    """Ljung's normalised AIC and BIC, and Akaike's FPE, of a prediction-error cost."""
    if not (cost > 0 and math.isfinite(cost)):
        return {"aic": None, "bic": None, "fpe": None}
    d = n_params
    return {
        "aic": math.log(cost) + 2 * d / n,
        "bic": math.log(cost) + d * math.log(n) / n,
        "fpe": cost * (1 + d / n) / (1 - d / n) if d < n else None,
    }


def identify(
    rec: Record,
    method: str,
    orders: dict,
    split: float = 0.5,
    *,
    max_iterations: int = 200,
    restarts: bool = True,
    pole_spread: bool = True,
) -> Identified:
    """Identify one structure on the first ``split`` of ``rec``, validate on the rest
    (``max_iterations`` caps the prediction-error iterations per start;
    ``restarts=False`` tries the first start only; ``pole_spread=False``
    skips the Monte-Carlo pole uncertainty, as the order search's candidates do)."""
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
    if not 0.1 <= split <= 0.9:
        raise InputError(f"the estimation split must be in [0.1, 0.9], got {split}")
    if not isinstance(orders, dict):
        raise InputError(
            f"{method}: orders must be a mapping of order names to integers, got {orders!r} "
            "(the order search is selection.select_orders)"
        )
    t0 = time.perf_counter()
    n = len(rec.t)
    n_est = int(n * split)
    need = 4 * (sum(orders.values()) + 1)
    if n_est < need or n - n_est < need:
        raise InputError(f"{method}: too few samples ({n}) for orders {orders}; need {2 * need} at least")
    u_mean, y_mean = float(rec.u[:n_est].mean()), float(rec.y[:n_est].mean())
    su = float(rec.u[:n_est].std()) or 1.0
    sy = float(rec.y[:n_est].std()) or 1.0
    uc, yc = (rec.u - u_mean) / su, (rec.y - y_mean) / sy
    dt = rec.dt
    nonlinearity = None
    x_phys = rec.u - u_mean  # the linear block's input, physical units
    poles_std = None
    if method == "arx":
        num, den, hn, hd, cost, info = _arx(orders, uc, yc, n_est, dt)
        n_params = orders["na"] + orders["nb"]
        estimator = "least squares (sippy-unipi)"
        num = num * (sy / su)
    else:
        s = structure(method, orders)
        knots = _knots(uc[:n_est], s.segments) if s.segments else None
        f = pem.fit(s, uc[:n_est], yc[:n_est], knots=knots, max_iterations=max_iterations, restarts=restarts)
        p = f.polys
        cost = f.cost
        info = {
            "converged": f.converged,
            "iterations": f.iterations,
            "message": f"{f.message} (start: {f.restart})",
        }
        n_params = s.n_model + s.n_p + s.n_q + 1  # initial conditions and offset are estimated too
        estimator = "prediction error (Levenberg-Marquardt, stable parametrisation)"
        den_q = np.convolve(p.a, p.f)
        if s.segments:
            num, den = _normalise(*poly.q_to_z(p.b_full, den_q))
            knots_u = knots * su + u_mean
            values_y = p.values * sy
            nonlinearity = {
                "kind": "piecewise_linear",
                "knots_u": knots_u.tolist(),
                "values_y": values_y.tolist(),
                "meaning": "static map: output change (y units, about y_mean) at constant input; "
                "the linear block B/F has unit static gain",
            }
            x_phys = pem.hat_basis(rec.u, knots_u) @ values_y  # linear extrapolation outside the knots
        else:
            num, den = _normalise(*poly.q_to_z(p.b_full * (sy / su), den_q))
        hn, hd = _normalise(*poly.q_to_z(p.c, np.convolve(p.a, p.d)))
        block = "f" if s.nf else "a"
        if pole_spread:
            poles_std = _pole_spread(f.covariance.get(block), block, p)
    cost_phys = cost * sy * sy
    y_sim = simulate(num, den, x_phys, rec.y, n_est)
    fit = simulation_fit(rec.y[n_est:], y_sim[n_est:])
    # one-step prediction errors e = H^-1 (y - G u) (H's inverse is stable:
    # C is stable by construction, sippy's ARX has C = 1), tested on the
    # estimation part with the fitted parameters' degrees of freedom taken
    # off (residuals.py) and, as MATLAB's resid does, on the validation part
    e = lfilter_tf(hd, hn, rec.y - y_sim) if len(hd) >= len(hn) else rec.y - y_sim
    n_noise, n_plant = _parameter_split(method, orders)
    skip = min(n_est // 10, 10 * len(den))  # the filters' start-up
    res = residual_tests(
        e[skip:n_est], rec.u[skip:n_est] - u_mean, noise_parameters=n_noise, plant_parameters=n_plant
    )
    res["data"] = "estimation part"
    res["residual_kind"] = "one-step prediction error"
    val = residual_tests(e[n_est:], rec.u[n_est:] - u_mean)
    res["validation"] = {k: v for k, v in val.items() if not isinstance(v, np.ndarray)}
    poles = np.roots(den) if len(den) > 1 else np.zeros(0, complex)
    zeros = np.roots(num) if len(num) > 1 else np.zeros(0, complex)
    cont = discrete_to_continuous(num, den, dt)
    return Identified(
        method=method,
        orders=dict(orders),
        dt=dt,
        num=num,
        den=den,
        noise_num=hn,
        noise_den=hd,
        u_mean=u_mean,
        y_mean=y_mean,
        fit_percent=fit,
        y_sim=y_sim,
        residuals=res,
        continuous=cont,
        poles=poles,
        zeros=zeros,
        wall_time_s=time.perf_counter() - t0,
        cost=cost_phys,
        converged=info["converged"],
        iterations=info["iterations"],
        message=info["message"],
        criteria=information_criteria(cost, n_params, n_est),
        n_parameters=n_params,
        estimator=estimator,
        input_nonlinearity=nonlinearity,
        poles_std=None if poles_std is None else _align(poles_std, poles),
    )


def _parameter_split(method: str, orders: dict) -> tuple[int, int]:
    """(noise-model, plant) parameter counts for the residual tests' degrees of freedom."""
    o = {k: orders.get(k, 0) for k in ("na", "nb", "nc", "nd", "nf")}
    if method in ("arx", "armax"):  # A belongs to both
        return o["na"] + o["nc"], o["na"] + o["nb"]
    plant = o["nb"] + o["nf"] + (orders.get("segments", 0) if method == "hammerstein" else 0)
    return o["nc"] + o["nd"], plant


def _pole_spread(cov, block, p, samples: int = 400):
    """(poles of F (or A), std of |Δp| each) by sampling the estimated
    coefficients from their Gaussian covariance (seeded)."""
    if cov is None or cov.size == 0:
        return None
    coeffs = getattr(p, block)
    roots = np.roots(coeffs)
    rng = np.random.default_rng(0)
    try:
        draws = rng.multivariate_normal(coeffs[1:], 0.5 * (cov + cov.T), size=samples, method="eigh")
    except (np.linalg.LinAlgError, ValueError):
        return None
    dev = np.zeros((samples, len(roots)))
    for i, c in enumerate(draws):
        r = np.roots(np.r_[1.0, c])
        dev[i] = [np.min(np.abs(r - p0)) for p0 in roots]
    return roots, np.sqrt(np.mean(dev**2, axis=0))


def _align(spread, poles):
    """Std per pole of ``poles`` (the z-form poles may add zeros at z = 0)."""
    roots, std = spread
    out = np.zeros(len(poles))
    for i, p0 in enumerate(poles):
        j = int(np.argmin(np.abs(roots - p0))) if len(roots) else -1
        out[i] = std[j] if j >= 0 and abs(roots[j] - p0) < 1e-6 * max(1.0, abs(p0)) else 0.0
    return out


def simulate(num, den, x, y, n_est: int) -> np.ndarray:
    """The model's simulated output on the whole record, as MATLAB's
    ``compare`` with estimated initial conditions: the response to ``x``
    from rest, plus the constant level and the free response (initial
    state) that best explain the estimation part in least squares. A
    record need not start at rest, nor at the level of ``u_mean``; the free
    response decays, so the validation part is scored on the input's
    response and one constant."""
    y_lin = lfilter_tf(num, den, x)
    den = _poly(den)
    n = len(x)
    delta = np.zeros(n)
    delta[0] = 1.0
    cols = [np.ones(n)]
    for k in range(len(den) - 1):  # free responses of 1/den from each initial state
        cols.append(signal.lfilter(np.r_[np.zeros(k), 1.0], den, delta))
    basis = np.column_stack(cols)
    coef = np.linalg.lstsq(basis[:n_est], y[:n_est] - y_lin[:n_est], rcond=None)[0]
    return y_lin + basis @ coef


def simulation_fit(y, y_sim) -> float:
    """MATLAB's ``compare`` fit in percent (−inf when not finite)."""
    denom = np.linalg.norm(y - np.mean(y))
    fit = float(100 * (1 - np.linalg.norm(y - y_sim) / denom)) if denom > 0 else float("nan")
    return fit if math.isfinite(fit) else float("-inf")


def reference_fit(rec: Record, split: float, nk: int = 1, known=()) -> Identified:
    """The simple model failures are judged against: the better of ARX and
    OE with the default orders. ``known`` are results already identified on
    this record and split; one with the same method and orders is reused."""

    def get(method):
        orders = dict(DEFAULT_ORDERS[method], nk=nk)
        same = (r for r in known if r.method == method and r.orders == orders)
        return next(same, None) or identify(rec, method, orders, split)

    return max(
        (get("arx"), get("oe")), key=lambda r: r.fit_percent if math.isfinite(r.fit_percent) else -1e300
    )


def assess(result: Identified, reference: Identified) -> Identified:
    """Mark ``result`` failed (with the reason) when its plant is unstable or
    degenerate or its fit is far below the reference's (module docstring)."""
    reasons = []
    if not math.isfinite(result.fit_percent):
        reasons.append("the validation fit is not finite")
    if result.poles.size and np.max(np.abs(result.poles)) >= 1.0:
        reasons.append(f"unstable plant model (pole magnitude {np.max(np.abs(result.poles)):.4f})")
    ref_pole = float(np.max(np.abs(reference.poles))) if reference.poles.size else 0.0
    nf = result.orders.get("nf", result.orders.get("na", 0))
    own_pole = float(np.max(np.abs(result.poles))) if result.poles.size else 0.0
    if nf and own_pole < 0.05 and ref_pole > 0.5:
        reasons.append(
            f"degenerate F (F ≈ 1: largest pole {own_pole:.3f}) although the data have dynamics "
            f"({reference.method.upper()} pole {ref_pole:.3f})"
        )
    if (
        math.isfinite(result.fit_percent)
        and result.fit_percent < reference.fit_percent - FAILED_BELOW_REFERENCE_PP
    ):
        reasons.append(
            f"fit {result.fit_percent:.1f} % is far below the {reference.method.upper()} reference's "
            f"{reference.fit_percent:.1f} %"
        )
    result.status = "failed" if reasons else "ok"
    result.failure_reason = "; ".join(reasons) or None
    return result


def best_of(results, methods=METHODS) -> Identified | None:
    """The highest validation fit among results that did not fail."""
    ok = [r for r in results if r.status != "failed" and r.method in methods]
    return max(ok, key=lambda r: r.fit_percent) if ok else None
