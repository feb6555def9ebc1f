"""Tuning PID and FOPID gains by minimising ISE, IAE or ITAE (``docs/identification.md``).

The cost of a gain vector is the chosen criterion of the linear closed-loop
step response: the controller discretised exactly as it will run
(:func:`softarm_drake.controllers.lti.discretize`), the plant model ZOH-
sampled at the controller's period, the loop closed with python-control.
Two guards keep the optimum physical: an unstable loop costs +inf, and a
step that asks the actuator for more than ``u_limit`` (its range) is
penalised in proportion to the excess, so the tuned loop does not rely on
saturation it would hit on the real plant. Minimisation is Nelder–Mead
(scipy) in log-gain space from a model-based start (an IMC-style PI).
"""

import dataclasses as dc
import math

import control as ct
import numpy as np
from numba import njit
from scipy.optimize import minimize

from softarm_drake.analysis.metrics import step_metrics
from softarm_drake.controllers import fractional as fr
from softarm_drake.controllers.lti import discretize
from softarm_drake.controllers.settings import DEFAULT_BAND, FopidGains, OustaloupParams

CRITERIA = ("ISE", "IAE", "ITAE")


def sampled_plant(plant: ct.LTI, dt: float) -> ct.StateSpace:
    """The plant as a discrete state space at ``dt`` (ZOH if continuous,
    resampled through continuous time if discrete at another rate)."""
    plant = ct.ss(plant)
    if plant.isdtime(strict=True):
        if math.isclose(plant.dt, dt, rel_tol=1e-9):
            return plant
        raise ValueError("resample a discrete plant through its continuous model first")
    return ct.sample_system(plant, dt, method="zoh")


@njit(cache=True)
def _simulate_loop(ap, bp, cp, dp, ac, bc, cc, dc, r, n):
    """SISO loop e = r - y, u = C_c x_c + D_c e, y = C_p x_p + D_p u."""
    xp = np.zeros(ap.shape[0])
    xc = np.zeros(ac.shape[0])
    y = np.empty(n)
    u = np.empty(n)
    for k in range(n):
        yp = cp @ xp
        yc = cc @ xc
        # y = yp + dp (yc + dc (r - y))  ->  solve for y (algebraic loop of D terms)
        yk = (yp + dp * (yc + dc * r)) / (1.0 + dp * dc)
        e = r - yk
        uk = yc + dc * e
        y[k] = yk
        u[k] = uk
        xp = ap @ xp + bp * uk
        xc = ac @ xc + bc * e
    return y, u


def closed_loop_step(plant_d: ct.StateSpace, controller: ct.StateSpace, r: float, duration_s: float):
    """(t, y, u, closed-loop A) of the linear loop u = C (r - y), y = G u,
    for a step r (a compiled loop: tuning evaluates it hundreds of times)."""
    dt = plant_d.dt
    n = int(round(duration_s / dt)) + 1
    ap, bp = np.asarray(plant_d.A, float), np.asarray(plant_d.B, float)[:, 0].copy()
    cp, dp = np.asarray(plant_d.C, float)[0].copy(), float(np.asarray(plant_d.D).item())
    ac, bc = np.asarray(controller.A, float), np.asarray(controller.B, float)[:, 0].copy()
    cc, dcc = np.asarray(controller.C, float)[0].copy(), float(np.asarray(controller.D).item())
    y, u = _simulate_loop(ap, bp, cp, dp, ac, bc, cc, dcc, float(r), n)
    # closed-loop state matrix (for the stability check)
    g = 1.0 / (1.0 + dp * dcc)
    a_cl = np.block(
        [
            [ap - g * dcc * np.outer(bp, cp), g * np.outer(bp, cc)],
            [-g * np.outer(bc, cp), ac - g * dp * np.outer(bc, cc)],
        ]
    )
    return np.arange(n) * dt, y, u, a_cl


def controller_ss(kind: str, params: np.ndarray, dt: float, band: OustaloupParams, n_filter: float):
    """Discrete controller (python-control) for a parameter vector."""
    if kind == "pid":
        kp, ki, kd = params
        c = fr.pid_tf(kp, ki, kd, n_filter)
    else:
        kp, ki, kd, lam, mu = params
        c = fr.fopid_ss(FopidGains(kp, ki, kd, lam, mu), band)
    law = discretize(ct.ss(c), dt)
    return ct.ss(law.a, law.b, law.c.reshape(1, -1), [[law.d]], dt), law


@dc.dataclass
class TuningResult:
    kind: str
    criterion: str
    params: dict
    cost: float
    metrics: dict
    evaluations: int


def tune(
    kind: str,
    plant: ct.LTI,
    *,
    dt: float,
    reference: float,
    duration_s: float,
    criterion: str = "ITAE",
    u_limit: float = math.inf,
    u_offset: float = 0.0,
    band: OustaloupParams = DEFAULT_BAND,
    n_filter: float = 100.0,
    x0=None,
    max_evaluations: int = 400,
) -> TuningResult:
    """Tune ``kind`` ('pid' or 'fopid') on ``plant`` (see the module docstring).

    ``u_limit`` bounds |u + u_offset| during the step (u_offset: the
    operating-point input, for a model in deviation variables)."""
    if criterion not in CRITERIA:
        raise ValueError(f"tuning criterion must be one of {CRITERIA}, got {criterion!r}")
    if kind not in ("pid", "fopid"):
        raise ValueError(f"can tune 'pid' or 'fopid', not {kind!r}")
    plant_d = sampled_plant(plant, dt)
    if x0 is None:
        x0 = initial_guess(kind, plant)
    x0 = np.asarray(x0, dtype=float)
    n_gain = 3
    evals = {"n": 0}

    def unpack(z):
        g = np.exp(z[:n_gain])
        if kind == "pid":
            return g
        lam = 0.05 + 1.9 / (1 + math.exp(-z[3]))  # (0.05, 1.95)
        mu = 0.9 / (1 + math.exp(-z[4]))  # (0, 0.9)
        return np.r_[g, lam, mu]

    def pack(p):
        z = np.log(np.maximum(np.asarray(p[:n_gain], dtype=float), 1e-30))
        if kind == "pid":
            return z
        lam = (p[3] - 0.05) / 1.9
        mu = p[4] / 0.9
        return np.r_[z, math.log(lam / (1 - lam)), math.log(mu / (1 - mu))]

    def cost(z):
        evals["n"] += 1
        try:
            c, _ = controller_ss(kind, unpack(z), dt, band, n_filter)
            t, y, u, loop = closed_loop_step(plant_d, c, reference, duration_s)
        except (ValueError, np.linalg.LinAlgError):
            return 1e30
        if not np.all(np.isfinite(y)) or not np.all(np.abs(np.linalg.eigvals(loop)) < 1):
            return 1e30
        m = step_metrics(t, y, reference, y0=0.0)
        excess = max(0.0, float(np.max(np.abs(u + u_offset))) - u_limit) / max(u_limit, 1e-30)
        return m[criterion] * (1 + 10 * excess) if math.isfinite(u_limit) else m[criterion]

    start = pack(x0)
    res = minimize(
        cost,
        start,
        method="Nelder-Mead",
        options={"maxfev": max_evaluations, "xatol": 1e-3, "fatol": 1e-9, "adaptive": True},
    )
    best = unpack(res.x)
    c, _ = controller_ss(kind, best, dt, band, n_filter)
    t, y, _, _ = closed_loop_step(plant_d, c, reference, duration_s)
    names = ("kp", "ki", "kd") if kind == "pid" else ("kp", "ki", "kd", "lam", "mu")
    return TuningResult(
        kind=kind,
        criterion=criterion,
        params={k: float(v) for k, v in zip(names, best, strict=True)},
        cost=float(res.fun),
        metrics=step_metrics(t, y, reference, y0=0.0),
        evaluations=evals["n"],
    )


def initial_guess(kind: str, plant: ct.LTI) -> np.ndarray:
    """IMC-style PI from the model's DC gain K and slowest time constant T:
    K_p = 0.5 / K, K_i = K_p / T, a small K_d; FOPID starts at λ 0.9, μ 0.5."""
    k = float(np.real(ct.dcgain(plant)))
    if not math.isfinite(k) or k == 0:
        raise ValueError("cannot tune on a model without a finite, non-zero DC gain")
    poles = ct.poles(plant)
    if plant.isdtime(strict=True):
        poles = np.log(poles[np.abs(poles) > 1e-12] + 0j) / plant.dt
    slow = np.min(np.abs(poles.real[poles.real < 0])) if np.any(poles.real < 0) else 1.0
    tau = 1.0 / slow
    kp = 0.5 / abs(k)
    g = [kp, kp / tau, 0.05 * kp * tau]
    return np.array(g if kind == "pid" else g + [0.9, 0.5])
