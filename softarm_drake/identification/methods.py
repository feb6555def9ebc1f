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
import functools
import io
import math
import time

import control as ct
import numpy as np
from scipy import signal
from threadpoolctl import threadpool_limits

from softarm_drake.errors import InputError
from softarm_drake.identification import nlss, pem
from softarm_drake.identification import polynomials as poly
from softarm_drake.identification.convert import discrete_to_continuous
from softarm_drake.identification.data import INIT_SAMPLES, Record
from softarm_drake.identification.residuals import residual_tests

METHODS = ("arx", "armax", "oe", "bj", "hammerstein", "nlss")
LINEAR_METHODS = ("arx", "armax", "oe", "bj")

#: which orders each structure takes
ORDER_KEYS = {
    "arx": ("na", "nb", "nk"),
    "armax": ("na", "nb", "nc", "nk"),
    "oe": ("nb", "nf", "nk"),
    "bj": ("nb", "nc", "nd", "nf", "nk"),
    "hammerstein": ("nb", "nc", "nd", "nf", "nk", "segments"),
    "nlss": ("nx", "nh"),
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
    "nlss": {"nx": 2, "nh": 3},
}

#: weight of the least-transient term of the initial-state fit (:func:`simulate_from_start`)
INIT_RIDGE = 1e-2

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
    fit_percent: float  # simulation fit on the validation data
    y_est: np.ndarray  # simulated output on the estimation data
    y_val: np.ndarray  # simulated output on the validation data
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
    estimation_fit_percent: float = float("nan")
    rmse: dict = dc.field(default_factory=dict)  # estimation, validation (y units)
    units: dict = dc.field(default_factory=dict)  # t, u, y (None: not declared)
    role: str = "result"  # result | reference | candidate (the order search's)
    candidates: list = dc.field(default_factory=list, repr=False)  # the order search's other fits

    @property
    def label(self) -> str:
        """``"OE"``, or ``"OE (reference)"`` / ``"OE (candidate)"`` for a model
        that is not its method's result."""
        name = self.method.upper()
        return name if self.role == "result" else f"{name} ({self.role})"

    def to_json(self) -> dict:
        out = {
            "method": self.method,
            "orders": self.orders,
            "status": self.status,
            "failure_reason": self.failure_reason,
            "role": self.role,
            "fit_percent": self.fit_percent,
            "estimation_fit_percent": self.estimation_fit_percent,
            "rmse": self.rmse,
            "rmse_units": self.units.get("y"),
            "converged": self.converged,
            "cost": self.cost,
            "iterations": self.iterations,
            "optimiser_message": self.message,
            "estimator": self.estimator,
            "n_parameters": self.n_parameters,
            "criteria": self.criteria,
            "discrete": {"num": self.num.tolist(), "den": self.den.tolist(), "dt": self.dt},
            "noise_model": {"num": self.noise_num.tolist(), "den": self.noise_den.tolist()},
            "continuous": {
                **self.continuous,
                "input_units": self.units.get("u"),
                "output_units": self.units.get("y"),
                "time_units": "s",
            },
            "poles": [[float(p.real), float(p.imag)] for p in self.poles],
            "zeros": [[float(z.real), float(z.imag)] for z in self.zeros],
            "poles_std": None if self.poles_std is None else [float(x) for x in self.poles_std],
            "stable": bool(np.all(np.abs(self.poles) < 1)),  # NLSS: of its linearisation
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


@dc.dataclass
class Experiment:
    """Where a model is estimated and where it is validated: the two parts of
    one record (``--split``; the validation part is simulated straight on
    from the estimation part) or two records (``--validation``; the
    validation record's initial state is fitted to its first
    ``init_samples`` outputs, as MATLAB's ``compare`` and the benchmark
    protocols do)."""

    est: Record
    val: Record
    joined: bool
    init_samples: int = INIT_SAMPLES
    whole: Record | None = None  # the one record, when joined

    @classmethod
    def of(cls, rec: Record, split: float = 0.5, validation: Record | None = None, init_samples=INIT_SAMPLES):
        if validation is not None:
            if abs(validation.dt - rec.dt) > 0.01 * rec.dt:
                raise InputError(
                    f"the validation record's sample time ({validation.dt:g} s) differs from the "
                    f"estimation record's ({rec.dt:g} s)"
                )
            return cls(rec, validation, False, init_samples)
        if not 0.1 <= split <= 0.9:
            raise InputError(f"the estimation split must be in [0.1, 0.9], got {split}")
        n_est = int(len(rec.t) * split)
        part = lambda sl: Record(rec.t[sl], rec.u[sl], rec.y[sl], rec.units)  # noqa: E731
        return cls(part(slice(0, n_est)), part(slice(n_est, None)), True, init_samples, rec)


def _one_blas_thread(fn):
    """Run ``fn`` with one BLAS thread. A multi-start fit of a nonlinear model
    amplifies the last-digit differences that a multi-threaded BLAS leaves
    between runs into a different winning start (NLSS on the tanks: 75.9 or
    76.5 % from one run to the next); single-threaded, a run repeats exactly,
    and these problems are too small to gain from threads."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)

    return wrapper


@_one_blas_thread
def identify(
    rec: Record,
    method: str,
    orders: dict,
    split: float = 0.5,
    *,
    validation: Record | None = None,
    init_samples: int = INIT_SAMPLES,
    max_iterations: int = 200,
    restarts: bool = True,
    pole_spread: bool = True,
) -> Identified:
    """Identify one structure on the first ``split`` of ``rec`` and validate on
    the rest, or, with ``validation``, on all of ``rec`` and validate on that
    record (:class:`Experiment`). ``max_iterations`` caps the
    prediction-error iterations per start; ``restarts=False`` tries the first
    start only; ``pole_spread=False`` skips the Monte-Carlo pole uncertainty,
    as the order search's candidates do."""
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
    if not isinstance(orders, dict):
        raise InputError(
            f"{method}: orders must be a mapping of order names to integers, got {orders!r} "
            "(the order search is selection.select_orders)"
        )
    exp = Experiment.of(rec, split, validation, init_samples)
    t0 = time.perf_counter()
    est, val = exp.est, exp.val
    n_est = len(est.t)
    need = 4 * (sum(orders.values()) + 1)
    if n_est < need or len(val.t) < need:
        raise InputError(
            f"{method}: too few samples ({n_est} estimation, {len(val.t)} validation) for orders "
            f"{orders}; need {need} in each"
        )
    u_mean, y_mean = float(est.u.mean()), float(est.y.mean())
    su = float(est.u.std()) or 1.0
    sy = float(est.y.std()) or 1.0
    uc, yc = (est.u - u_mean) / su, (est.y - y_mean) / sy
    dt = rec.dt
    if method == "nlss":
        starts = nlss.STARTS if restarts else nlss.SEARCH_STARTS
        return _identify_nlss(exp, orders, u_mean, y_mean, su, sy, uc, yc, t0, starts)
    nonlinearity = None
    input_map = lambda u: u - u_mean  # noqa: E731  (the linear block's input, physical units)
    poles_std = None
    if method == "arx":
        num, den, hn, hd, cost, info = _arx(orders, uc, yc, n_est, dt)
        n_params = orders["na"] + orders["nb"]
        estimator = "least squares (sippy-unipi)"
        num = num * (sy / su)
    else:
        s = structure(method, orders)
        knots = _knots(uc, s.segments) if s.segments else None
        f = pem.fit(s, uc, yc, knots=knots, max_iterations=max_iterations, restarts=restarts)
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
            input_map = lambda u: pem.hat_basis(u, knots_u) @ values_y  # noqa: E731  (linear outside the knots)
        else:
            num, den = _normalise(*poly.q_to_z(p.b_full * (sy / su), den_q))
        hn, hd = _normalise(*poly.q_to_z(p.c, np.convolve(p.a, p.d)))
        block = "f" if s.nf else "a"
        if pole_spread:
            poles_std = _pole_spread(f.covariance.get(block), block, p)
    if exp.joined:
        y_all = simulate(num, den, input_map(exp.whole.u), exp.whole.y, n_est)
        y_est, y_val = y_all[:n_est], y_all[n_est:]
    else:
        y_est, level = simulate(num, den, input_map(est.u), est.y, n_est, with_level=True)
        y_val = simulate_from_start(num, den, input_map(val.u), val.y, level, exp.init_samples)
    # one-step prediction errors e = H^-1 (y - G u) (H's inverse is stable:
    # C is stable by construction, sippy's ARX has C = 1), tested on the
    # estimation part with the fitted parameters' degrees of freedom taken
    # off (residuals.py) and, as MATLAB's resid does, on the validation part
    whiten = (lambda v: lfilter_tf(hd, hn, v)) if len(hd) >= len(hn) else (lambda v: v)
    if exp.joined:
        e = whiten(exp.whole.y - y_all)
        e_est, e_val = e[:n_est], e[n_est:]
    else:
        e_est, e_val = whiten(est.y - y_est), whiten(val.y - y_val)
    model = {"num": num, "den": den, "hn": hn, "hd": hd, "u_mean": u_mean, "y_mean": y_mean}
    return _result(
        exp=exp,
        method=method,
        orders=orders,
        **model,
        y_est=y_est,
        y_val=y_val,
        resid=(e_est, e_val, _parameter_split(method, orders), 10 * len(den)),
        cost_phys=cost * sy * sy,
        info=info,
        criteria=information_criteria(cost, n_params, n_est),
        n_params=n_params,
        estimator=estimator,
        nonlinearity=nonlinearity,
        poles_std=None
        if poles_std is None
        else _align(poles_std, np.roots(den) if len(den) > 1 else np.zeros(0)),
        t0=t0,
    )


def _result(
    *,
    exp,
    method,
    orders,
    num,
    den,
    hn,
    hd,
    u_mean,
    y_mean,
    y_est,
    y_val,
    resid,
    cost_phys,
    info,
    criteria,
    n_params,
    estimator,
    nonlinearity,
    poles_std,
    t0,
    kind="one-step prediction error",
):
    """The :class:`Identified` of a fitted model, its fits and residual tests."""
    est, val = exp.est, exp.val
    e_est, e_val, (n_noise, n_plant), startup = resid
    skip = min(len(est.t) // 10, startup)  # the filters' start-up
    res = residual_tests(
        e_est[skip:], est.u[skip:] - u_mean, noise_parameters=n_noise, plant_parameters=n_plant
    )
    res["data"] = "estimation part" if exp.joined else "estimation record"
    res["residual_kind"] = kind
    v = residual_tests(e_val, val.u - u_mean)
    res["validation"] = {k: x for k, x in v.items() if not isinstance(x, np.ndarray)}
    poles = np.roots(den) if len(den) > 1 else np.zeros(0, complex)
    zeros = np.roots(num) if len(num) > 1 else np.zeros(0, complex)
    return Identified(
        method=method,
        orders=dict(orders),
        dt=exp.est.dt,
        num=num,
        den=den,
        noise_num=hn,
        noise_den=hd,
        u_mean=u_mean,
        y_mean=y_mean,
        fit_percent=simulation_fit(val.y, y_val),
        y_est=y_est,
        y_val=y_val,
        residuals=res,
        continuous=discrete_to_continuous(num, den, exp.est.dt),
        poles=poles,
        zeros=zeros,
        wall_time_s=time.perf_counter() - t0,
        cost=cost_phys,
        converged=info["converged"],
        iterations=info["iterations"],
        message=info["message"],
        criteria=criteria,
        n_parameters=n_params,
        estimator=estimator,
        input_nonlinearity=nonlinearity,
        poles_std=poles_std,
        estimation_fit_percent=simulation_fit(est.y, y_est),
        rmse={"estimation": _rms(est.y - y_est), "validation": _rms(val.y - y_val)},
        units=dict(exp.est.units),
    )


def _rms(e) -> float:
    return float(np.sqrt(np.mean(np.square(e))))


def _identify_nlss(exp, orders, u_mean, y_mean, su, sy, uc, yc, t0, starts) -> Identified:
    """The nonlinear state-space model (:mod:`.nlss`), started from the
    output-error model of order nx."""
    nx, nh = orders["nx"], orders["nh"]
    s = pem.Structure(nb=nx, nf=nx, nk=1)
    start = pem.fit(s, uc, yc, max_iterations=100, restarts=False).polys
    sysd = ct.ss(ct.tf(*poly.q_to_z(start.b_full, start.f), 1.0))
    layout = nlss.Layout(sysd.nstates, nh)  # fewer than nx when the start cancels a pole
    theta0 = nlss.linear_start(layout, sysd.A, sysd.B, sysd.C, sysd.D)
    tr = nlss.train(layout, uc, yc, theta0, starts=starts)
    to_phys = lambda yh: y_mean + sy * yh  # noqa: E731
    est, val = exp.est, exp.val
    if exp.joined:
        y_all = to_phys(nlss.simulate(tr.theta, layout, (exp.whole.u - u_mean) / su))
        n_est = len(est.t)
        y_est, y_val = y_all[:n_est], y_all[n_est:]
    else:
        y_est = to_phys(nlss.simulate(tr.theta, layout, uc))
        uv, yv = (val.u - u_mean) / su, (val.y - y_mean) / sy
        x0 = nlss.initial_state(tr.theta, layout, uv, yv, exp.init_samples)
        y_val = to_phys(nlss.simulate(tr.theta, layout, uv, x0))
    a, b, c, d = nlss.linearisation(tr.theta, layout)
    lin = ct.tf(ct.ss(a, b, c, d, 1.0))
    num, den = _normalise(_poly(lin.num[0][0]) * (sy / su), lin.den[0][0])
    n_params = layout.n
    one = np.ones(1)
    info = {
        "converged": tr.converged,
        "iterations": tr.iterations,
        "message": f"{tr.message} (start: {tr.start}; estimation cost per start "
        + ", ".join(f"{k} {v:.4g}" for k, v in tr.cost_per_start.items())
        + ")",
    }
    network = {
        "kind": "nonlinear_state_space",
        "states": layout.nx,
        "hidden_units": nh,
        "parameters": tr.theta.tolist(),
        "layout": list(layout.sizes),
        "scaling": {"u_mean": u_mean, "u_std": su, "y_mean": y_mean, "y_std": sy},
        "meaning": "x+ = A x + B u + W h, y = C x + D u + w h + c, h = tanh(V [x; u] + b), on "
        "scaled signals (u - u_mean)/u_std, (y - y_mean)/y_std; the transfer function given "
        "is its linearisation at the mean input",
    }
    return _result(
        exp=exp,
        method="nlss",
        orders=orders,
        num=num,
        den=den,
        hn=one,
        hd=one,
        u_mean=u_mean,
        y_mean=y_mean,
        y_est=y_est,
        y_val=y_val,
        resid=(est.y - y_est, val.y - y_val, (0, n_params), 10),
        cost_phys=tr.cost * sy * sy,
        info=info,
        criteria=information_criteria(tr.cost, n_params, len(est.t)),
        n_params=n_params,
        estimator="simulation error (Levenberg-Marquardt from the output-error model; seeded starts)",
        nonlinearity=network,
        poles_std=None,
        t0=t0,
        kind="simulation error (output-error model)",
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


def _free_responses(den, n: int) -> np.ndarray:
    """Free responses of 1/den from each initial state (n × order)."""
    den = _poly(den)
    delta = np.zeros(n)
    delta[0] = 1.0
    cols = [signal.lfilter(np.r_[np.zeros(k), 1.0], den, delta) for k in range(len(den) - 1)]
    return np.column_stack(cols) if cols else np.zeros((n, 0))


def simulate(num, den, x, y, n_est: int, *, with_level: bool = False):
    """The model's simulated output on the whole record, as MATLAB's
    ``compare`` with estimated initial conditions: the response to ``x``
    from rest, plus the constant level and the free response (initial
    state) that best explain the estimation part in least squares. A
    record need not start at rest, nor at the level of ``u_mean``; the free
    response decays, so the validation part is scored on the input's
    response and one constant. ``with_level``: also return that level."""
    y_lin = lfilter_tf(num, den, x)
    n = len(x)
    basis = np.column_stack([np.ones(n), _free_responses(den, n)])
    coef = np.linalg.lstsq(basis[:n_est], y[:n_est] - y_lin[:n_est], rcond=None)[0]
    out = y_lin + basis @ coef
    return (out, float(coef[0])) if with_level else out


def simulate_from_start(num, den, x, y, level: float, init_samples: int) -> np.ndarray:
    """The simulated output on a record of its own: the response to ``x``,
    the estimation's constant ``level``, and the free response (initial
    state) fitted to the first ``init_samples`` outputs only.

    A few samples do not pin a higher-order model's initial state down:
    slow modes with huge coefficients can cancel over those samples and then
    swamp the record (RMSE 73 V for a 4-pole OE model on the cascaded
    tanks). So the fit is regularised towards the least transient: it
    minimises ‖y − ŷ‖² over the first samples plus :data:`INIT_RIDGE` times
    their count times the transient's mean square over the whole record.
    Where the state is well determined that term changes nothing (< 1 mV on
    the tanks)."""
    y_lin = lfilter_tf(num, den, x) + level
    free = _free_responses(den, len(x))
    if free.shape[1] == 0 or init_samples <= 0:
        return y_lin
    k = min(init_samples, len(x))
    a = np.vstack([free[:k], math.sqrt(INIT_RIDGE * k / len(x)) * free])
    b = np.r_[y[:k] - y_lin[:k], np.zeros(len(x))]
    coef = np.linalg.lstsq(a, b, rcond=None)[0]
    return y_lin + free @ coef


def simulation_fit(y, y_sim) -> float:
    """MATLAB's ``compare`` fit in percent (−inf when not finite)."""
    denom = np.linalg.norm(y - np.mean(y))
    fit = float(100 * (1 - np.linalg.norm(y - y_sim) / denom)) if denom > 0 else float("nan")
    return fit if math.isfinite(fit) else float("-inf")


def references(rec: Record, split: float, nk: int = 1, known=(), **experiment) -> list:
    """The simple models failures are judged against: ARX and OE with the
    default orders and delay ``nk`` (role ``reference``). ``known`` are
    results already identified on this experiment; one with the same method
    and orders is reused. ``experiment``: :func:`identify`'s ``validation``
    and ``init_samples``."""

    def get(method):
        orders = dict(DEFAULT_ORDERS[method], nk=nk)
        same = (r for r in known if r.method == method and r.orders == orders)
        found = next(same, None)
        if found is not None:
            return found
        r = identify(rec, method, orders, split, **experiment)
        r.role = "reference"
        return r

    return [get("arx"), get("oe")]


def reference_fit(rec: Record, split: float, nk: int = 1, known=(), **experiment) -> Identified:
    """The better of the two :func:`references`."""
    return max(references(rec, split, nk, known, **experiment), key=fit_key)


def fit_key(r) -> float:
    """Sort key of a model by its validation fit (a non-finite fit last)."""
    return r.fit_percent if math.isfinite(r.fit_percent) else -1e300


def assess(result: Identified, reference: Identified) -> Identified:
    """Mark ``result`` failed (with the reason) when its plant is unstable or
    degenerate or its fit is far below the reference's (module docstring)."""
    reasons = []
    if not math.isfinite(result.fit_percent):
        reasons.append("the validation fit is not finite")
    # (NLSS: its poles are a linearisation at the mean input, which may be locally unstable
    # where the simulated model is bounded; its simulation fits judge it)
    if result.method != "nlss" and result.poles.size and np.max(np.abs(result.poles)) >= 1.0:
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
    return max(ok, key=fit_key) if ok else None


def every_model(results, refs=()) -> list:
    """Each distinct model of a run once: the results, the references and
    the order search's candidates (what ``best`` is taken over)."""
    out, seen = [], set()
    for r in [*results, *refs, *(c for res in results for c in res.candidates)]:
        if id(r) not in seen:
            seen.add(id(r))
            out.append(r)
    return out
