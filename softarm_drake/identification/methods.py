"""ARX, ARMAX, OE and Box–Jenkins identification (``docs/identification.md``) with
``sippy-unipi``, plus what it does not give: a validation fit by simulation,
residual tests, continuous conversion and MATLAB's delay convention.

Model structures (q⁻¹ the backward shift, e white)::

    ARX    A y = B u + e            ARMAX  A y = B u + C e
    OE     y = (B/F) u + e          BJ     y = (B/F) u + (C/D) e

Orders follow MATLAB's System Identification Toolbox: ``nb`` coefficients
in B starting at q^-nk, ``nk`` the input delay in samples (``nk = 0``:
direct feedthrough). sippy's own delay ``theta`` counts *extra* samples on
top of one it always has (B starts at q⁻¹), so ``theta = nk - 1``; for
``nk = 0`` the input is advanced by one sample before calling sippy and the
model multiplied by z afterwards.

Data are centred (estimation-half means) and scaled to unit variance
before identification, which keeps sippy's optimiser (CasADi/IPOPT for OE
and BJ) well conditioned whatever the units. An OE or BJ fit whose F comes
out unstable is redone with sippy's stability constraint (margin 0.999). The estimation half is the first
``split`` of the record, the validation half the rest. The fit is the
*simulation* fit of MATLAB's ``compare``: the model is run on the whole
input from rest (plus the constant output level that best explains the
estimation half) and scored on the validation half,
fit = 100 (1 - ‖y - ŷ‖ / ‖y - mean(y)‖).
"""

import contextlib
import dataclasses as dc
import io
import math
import time

import numpy as np
from scipy import signal

from softarm_drake.errors import InputError
from softarm_drake.identification.convert import discrete_to_continuous
from softarm_drake.identification.data import Record
from softarm_drake.identification.residuals import residual_tests

METHODS = ("arx", "armax", "oe", "bj")

#: which orders each structure takes
ORDER_KEYS = {
    "arx": ("na", "nb", "nk"),
    "armax": ("na", "nb", "nc", "nk"),
    "oe": ("nb", "nf", "nk"),
    "bj": ("nb", "nc", "nd", "nf", "nk"),
}

#: defaults. BJ: the paper's nb 3, nc 3, nd 1, nf 2 (its "na 3" has no
#: place in a BJ model) with nk 1: our plant, like any pneumatic one, cannot
#: answer within the sample its input changes (the paper's nk 0 is
#: available: --orders bj:nk=0).
DEFAULT_ORDERS = {
    "arx": {"na": 3, "nb": 3, "nk": 1},
    "armax": {"na": 3, "nb": 3, "nc": 3, "nk": 1},
    "oe": {"nb": 3, "nf": 3, "nk": 1},
    "bj": {"nb": 3, "nc": 3, "nd": 1, "nf": 2, "nk": 1},
}


def parse_orders(specs) -> dict:
    """``["bj:nb=3,nf=2", "arx:na=2"]`` -> orders per method (defaults filled in)."""
    orders = {m: dict(o) for m, o in DEFAULT_ORDERS.items()}
    for spec in specs or []:
        method, sep, rest = spec.partition(":")
        method = method.strip().lower()
        if not sep or method not in METHODS:
            raise InputError(
                f"--orders {spec!r}: expected METHOD:key=value,... with METHOD one of {', '.join(METHODS)}"
            )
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
            low = 0 if key in ("nk", "nc", "nd") else 1
            if not low <= v <= 20:
                raise InputError(f"--orders {spec!r}: {key} must be in [{low}, 20], got {v}")
            orders[method][key] = v
    return orders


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
    num: np.ndarray  # G = B/F in z, highest power first (physical units)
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

    def to_json(self) -> dict:
        return {
            "method": self.method,
            "orders": self.orders,
            "fit_percent": self.fit_percent,
            "discrete": {"num": self.num.tolist(), "den": self.den.tolist(), "dt": self.dt},
            "noise_model": {"num": self.noise_num.tolist(), "den": self.noise_den.tolist()},
            "continuous": self.continuous,
            "poles": [[float(p.real), float(p.imag)] for p in self.poles],
            "zeros": [[float(z.real), float(z.imag)] for z in self.zeros],
            "stable": bool(np.all(np.abs(self.poles) < 1)),
            "dc_gain": dc_gain(self.num, self.den),
            "operating_point": {"u_mean": self.u_mean, "y_mean": self.y_mean},
            "residual_whiteness_ok": self.residuals["whiteness_ok"],
            "residual_independence_ok": self.residuals["independence_ok"],
            "residual_tests": {k: v for k, v in self.residuals.items() if not isinstance(v, np.ndarray)},
            "identification_time_s": self.wall_time_s,
        }


def dc_gain(num, den) -> float | None:
    s = float(np.sum(den))
    return float(np.sum(num) / s) if abs(s) > 1e-15 else None


def _call_sippy(method: str, orders: dict, y, u, dt: float):
    from sippy_unipi import system_identification

    theta = max(orders["nk"] - 1, 0)
    kw = {"tsample": dt}
    if method == "arx":
        kw["ARX_orders"] = [orders["na"], orders["nb"], theta]
    elif method == "armax":
        kw["ARMAX_orders"] = [orders["na"], orders["nb"], orders["nc"], theta]
    elif method == "oe":
        kw["OE_orders"] = [orders["nb"], orders["nf"], theta]
    else:
        kw["BJ_orders"] = [orders["nb"], orders["nc"], orders["nd"], orders["nf"], theta]
    try:  # sippy prints coloured warnings and calls sys.exit on bad orders
        with contextlib.redirect_stdout(io.StringIO()):
            model = system_identification(y, u, method.upper(), **kw)
            if method in ("oe", "bj") and np.any(np.abs(np.roots(_poly(model.G.den[0][0]))) >= 1):
                # unconstrained prediction-error fit came out unstable: refit
                # with sippy's stability constraint on F (it slows IPOPT down
                # and can stop short, so it is the fallback, not the default)
                model = system_identification(y, u, method.upper(), stab_cons=True, stab_marg=0.999, **kw)
            return model
    except SystemExit as exc:
        raise InputError(f"{method}: sippy refused the orders {orders}: {exc}") from None


def identify(rec: Record, method: str, orders: dict, split: float = 0.5) -> Identified:
    """Identify one structure on the first ``split`` of ``rec``, validate on the rest."""
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
    if not 0.1 <= split <= 0.9:
        raise InputError(f"the estimation split must be in [0.1, 0.9], got {split}")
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
    if orders["nk"] == 0:  # advance the input one sample (see the module docstring)
        model = _call_sippy(method, orders, yc[: n_est - 1], uc[1:n_est], dt)
    else:
        model = _call_sippy(method, orders, yc[:n_est], uc[:n_est], dt)
    num, den = _poly(model.G.num[0][0]), _poly(model.G.den[0][0])
    if orders["nk"] == 0:
        num = np.r_[num, 0.0]
        den = np.r_[np.zeros(max(0, len(num) - len(den))), den]
    num, den = _normalise(num * (sy / su), den)
    if method in ("arx", "armax", "bj"):
        hn, hd = _normalise(model.H.num[0][0], model.H.den[0][0])
    else:
        hn, hd = np.ones(1), np.ones(1)
    # the operating-point output: the level that best explains the
    # estimation half (a record need not start at rest, nor y_mean equal
    # G(1) u_mean over a finite window)
    y_lin = lfilter_tf(num, den, rec.u - u_mean)
    y_sim = y_lin + float(np.mean(rec.y[:n_est] - y_lin[:n_est]))
    yv, sv = rec.y[n_est:], y_sim[n_est:]
    denom = np.linalg.norm(yv - yv.mean())
    fit = float(100 * (1 - np.linalg.norm(yv - sv) / denom)) if denom > 0 else float("nan")
    if not math.isfinite(fit):
        fit = float("-inf")
    # one-step prediction errors e = H^-1 (y - G u) on the validation half;
    # output errors when H has no stable inverse (noise-free data can give
    # a C with zeros outside the unit circle: the noise model is then moot)
    invertible = len(hd) >= len(hn) and (len(hn) == 1 or np.all(np.abs(np.roots(hn)) < 1))
    e = lfilter_tf(hd, hn, rec.y - y_sim) if invertible else rec.y - y_sim
    res = residual_tests(e[n_est:], rec.u[n_est:] - u_mean)
    res["residual_kind"] = "prediction error" if invertible else "output error (noise model not invertible)"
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
    )
