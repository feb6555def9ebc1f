"""A family of known systems for the identification tests: random low-pass
plants of order 1–4 (ZOH-sampled) with delays 0–3, white, ARMA(1,1) or no noise at
10–40 dB, inputs and outputs on scales from 1e-3 to 1e5."""

import dataclasses as dc
import warnings

import numpy as np
from scipy import signal

from softarm_drake.identification.data import Record
from softarm_drake.identification.methods import simulation_fit

DT = 0.01
# the known plant G = B/F: poles 0.9 and 0.75, B = 0.5 q^-1 + 0.3 q^-2
F_TRUE = np.array([1.0, -1.65, 0.675])
B_TRUE = np.array([0.0, 0.5, 0.3])
# the known noise model H = C/D = (1 + 0.5 q^-1) / (1 - 0.85 q^-1)
C_TRUE = np.array([1.0, 0.5])
D_TRUE = np.array([1.0, -0.85])
BJ_ORDERS = {"nb": 2, "nc": 1, "nd": 1, "nf": 2, "nk": 1}


def prbs(n, rng, hold=8):
    levels = rng.choice([-1.0, 1.0], size=n // hold + 1)
    return np.repeat(levels, hold)[:n]


def bj_record(noise_std, n=4000, seed=0):
    rng = np.random.default_rng(seed)
    u = prbs(n, rng)
    y = signal.lfilter(B_TRUE, F_TRUE, u)
    if noise_std:
        y = y + signal.lfilter(C_TRUE, D_TRUE, noise_std * rng.standard_normal(n))
    t = np.arange(n) * DT
    return Record(t, u, y)


@dc.dataclass
class Known:
    rec: Record
    b: np.ndarray  # B from q^-nk, physical units
    f: np.ndarray
    c: np.ndarray
    d: np.ndarray
    nk: int
    noise: str
    snr_db: float
    true_fit: float

    @property
    def orders(self) -> dict:
        return {
            "nb": len(self.b),
            "nc": len(self.c) - 1,
            "nd": len(self.d) - 1,
            "nf": len(self.f) - 1,
            "nk": self.nk,
        }

    @property
    def armax_orders(self) -> dict:
        return {"na": len(self.f) - 1, "nb": len(self.b), "nc": len(self.c) - 1, "nk": self.nk}

    @property
    def poles(self) -> np.ndarray:
        return np.roots(self.f)


def _plant(rng, order):
    """A continuous low-pass plant of ``order`` (real poles with time
    constants of 3–30 samples, complex pairs with ω_n T 0.05–0.4 and damping
    0.2–0.8), ZOH-sampled: B (from q⁻¹) and F."""
    poles = []
    while len(poles) < order:
        if order - len(poles) >= 2 and rng.random() < 0.5:
            wn, zeta = rng.uniform(0.05, 0.4) / DT, rng.uniform(0.2, 0.8)
            wd = wn * np.sqrt(1 - zeta**2)
            poles += [complex(-zeta * wn, wd), complex(-zeta * wn, -wd)]
        else:
            poles.append(-1.0 / (rng.uniform(3, 30) * DT))
    den = np.real(np.poly(poles))
    with warnings.catch_warnings():  # ZOH numerators of high order start with near-zeros
        warnings.simplefilter("ignore", signal.BadCoefficients)
        sysd = signal.cont2discrete((np.array([den[-1]]), den), DT, method="zoh")
    num = np.trim_zeros(np.squeeze(sysd[0]), "f")
    f = np.squeeze(sysd[1])
    b = num[-order:] if len(num) >= order else np.r_[np.zeros(order - len(num)), num]
    return b, f


def make(
    seed: int,
    n: int = 4000,
    noise: str | None = None,
    order: int | None = None,
    delay: int | None = None,
    snr_db: float | None = None,
) -> Known:
    """One known system: y = q^-nk B/F u + C/D e (+ an offset), nk = 1 + delay.
    ``noise``: white (C = D = 1), arma (first-order C and D), armax (D = F,
    the ARMAX structure) or none; drawn among the first, second and last
    when not given."""
    rng = np.random.default_rng(seed)
    order = int(rng.integers(1, 5)) if order is None else order
    delay = int(rng.integers(0, 4)) if delay is None else delay
    nk = 1 + delay
    noise = str(rng.choice(["white", "arma", "arma", "none"])) if noise is None else noise
    snr_db = float(rng.uniform(10, 40)) if snr_db is None else snr_db
    u_scale = 10 ** rng.uniform(0, 5)
    y_scale = 10 ** rng.uniform(-3, 3)
    b, f = _plant(rng, order)
    hold = int(rng.integers(2, 8))
    u = np.repeat(rng.choice([-1.0, 1.0], n // hold + 1), hold)[:n] * u_scale + u_scale * rng.uniform(0, 3)
    b_phys = b * y_scale / u_scale
    y0 = signal.lfilter(np.r_[np.zeros(nk), b_phys], f, u)
    c, d = np.ones(1), np.ones(1)
    if noise == "arma":
        c = np.array([1.0, rng.uniform(0.2, 0.7)])
        d = np.array([1.0, -rng.uniform(0.5, 0.9)])
    elif noise == "armax":  # the noise shares the plant's poles: A y = B u + C e
        c = np.array([1.0, rng.uniform(0.2, 0.7)])
        d = f.copy()
    v = np.zeros(n)
    if noise != "none":
        v = signal.lfilter(c, d, rng.standard_normal(n))
        v *= np.sqrt(np.var(y0[n // 10 :]) / np.var(v) / 10 ** (snr_db / 10))
    y = y0 + v + y_scale * rng.uniform(-1, 1)
    rec = Record(np.arange(n) * DT, u, y)
    n_est = n // 2
    level = np.mean(y[:n_est] - y0[:n_est])
    true_fit = simulation_fit(y[n_est:], y0[n_est:] + level)
    return Known(rec, b_phys, f, c, d, nk, noise, snr_db if noise != "none" else float("inf"), true_fit)


def poles_match(true, found, rel=0.02) -> bool:
    """Every true pole has an identified pole within ``rel`` of it."""
    found = np.asarray(found)
    return all(found.size and np.min(np.abs(found - p)) <= rel * abs(p) for p in true)


def verdict(k: Known, r) -> dict:
    """What the acceptance asks of one fit of a known system."""
    out = {
        "fit": r.fit_percent >= k.true_fit - 1.0,
        "poles": poles_match(k.poles, r.poles),
        "white": bool(r.residuals["whiteness_ok"]) or k.noise == "none",
    }
    same_noise = len(r.noise_num) == len(k.c) and len(r.noise_den) == len(k.d)
    if k.snr_db >= 20 and k.noise != "none" and same_noise:
        out["noise"] = bool(
            np.all(np.abs(r.noise_num - k.c) <= 0.05) and np.all(np.abs(r.noise_den - k.d) <= 0.05)
        )
    return out
