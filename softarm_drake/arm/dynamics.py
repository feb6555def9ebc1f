"""The one source of truth for the arm's dynamics (``docs/model.md``).

:func:`derivatives` is a compiled (numba) function of (state, valve pressures,
model) for one arm or a batch of arms; the Drake LeafSystem (:mod:`softarm_drake.arm.plant`) and the batch
simulator (:mod:`softarm_drake.simulation.batch`) both call it, through
:func:`step` when the plant is discrete. The equations are in the docstring
of :mod:`softarm_drake.arm.params`.

State layout (``NX = 14``), leading dimensions are batch::

    0  e        elongation of each PEA past the fold stop (m)
    1  beta_x   bending toward +x (rad)
    2  beta_y   bending toward +y (rad)
    3-5         their rates
    6-10        chamber gauge pressures pea, b1, b2, b3, b4 (Pa)
    11-13       Bouc-Wen hysteresis variables (normalised, in [-1, 1])
"""

from __future__ import annotations

import numpy as np
from numba import njit

from softarm_drake.arm import statics
from softarm_drake.arm.elastic import bending_elastic_coefficient, bending_load_coefficient, elongation_load
from softarm_drake.arm.params import N_CHANNELS, ArmModel

NQ = 3
NX = 14
Q = slice(0, 3)
V = slice(3, 6)
P = slice(6, 11)
H = slice(11, 14)


# Kernel parameter layout (see ArmModel.kernel_params).
_L_FOLD, _P_PRE, _EPS, _KE1, _KE3, _KB1, _KB3, _GBL, _GLE, _CE, _CB, _MUE, _MUB = range(13)
_HYST, _HE, _HB, _Z0, _Z1, _Z2, _SAB, _VB0, _VPD, _APEA, _NPOLY, _PATM = range(13, 25)
_R = 25  # five flow resistances follow
_LMID, _NINERTIA = 30, 31  # mid-stroke length, bending inertia exponent
_SE, _SB = 32, 33  # pressure stiffening of the PEA and of the PBA, per Pa
_NE, _EFULL = 34, 35  # the PEA spring's exponent and its reference elongation (full extension)
_CPEA, _CBEL, _VPEA0 = 36, 37, 38  # the chambers' volume couplings, the pea chamber's rest volume
_XPEA, _XBEL = 39, 40  # the lines' exhaust-to-fill resistance ratios
_ONSET = 41  # the pea pressure's onset: the PEA's actuation is max(p_pea - onset, 0)


@njit(cache=True)
def _derivative_one(x, u, k, out):
    """The equations of :mod:`softarm_drake.arm.params` for one arm."""
    e, bx, by, ve, vbx, vby = x[0], x[1], x[2], x[3], x[4], x[5]
    l = k[_L_FOLD] + e
    th2 = bx * bx + by * by
    c_b = bending_load_coefficient(th2, l, k[_KB1], k[_KB3], k[_GBL])
    f_e = elongation_load(e, k[_P_PRE], k[_EPS], k[_KE1], k[_KE3], k[_NE], k[_EFULL])
    a_e = x[6] if k[_ONSET] == 0.0 else max(x[6] - k[_ONSET], 0.0)
    force_e = a_e + k[_GLE] - f_e - k[_CE] * ve
    # the bending modes' inertia and damping: constant, or growing with the length
    scale = (l / k[_LMID]) ** k[_NINERTIA] if k[_NINERTIA] != 0.0 else 1.0
    force_x = (x[8] - x[10]) - c_b * bx - scale * k[_CB] * vbx
    force_y = (x[7] - x[9]) - c_b * by - scale * k[_CB] * vby
    if k[_SE] != 0.0 or k[_SB] != 0.0:
        # pressure stiffening: s (a - F) - G instead of a - F - G, each segment's
        # stiffness s growing with the pressure that actuates it
        s_e = 1.0 + k[_SE] * max(x[6], 0.0)
        s_b = 1.0 + k[_SB] * (max(x[7], 0.0) + max(x[8], 0.0) + max(x[9], 0.0) + max(x[10], 0.0))
        elastic_b = bending_elastic_coefficient(th2, k[_KB1], k[_KB3])
        force_e += (s_e - 1.0) * (a_e - f_e)
        force_x += (s_b - 1.0) * ((x[8] - x[10]) - elastic_b * bx)
        force_y += (s_b - 1.0) * ((x[7] - x[9]) - elastic_b * by)
    if k[_HYST] > 0:
        for i in range(3):
            qd, z = x[3 + i], x[11 + i]
            out[11 + i] = (qd - 0.5 * (abs(qd) * z + qd * abs(z))) / k[_Z0 + i]
        force_e -= k[_HE] * x[11]
        force_x -= k[_HB] * x[12]
        force_y -= k[_HB] * x[13]
    else:
        out[11] = 0.0
        out[12] = 0.0
        out[13] = 0.0
    out[0], out[1], out[2] = ve, vbx, vby
    out[3] = force_e / k[_MUE]
    out[4] = force_x / (scale * k[_MUB])
    out[5] = force_y / (scale * k[_MUB])
    # Chamber volumes and their rates (gas-structure coupling, as much of it
    # as the chambers see: their rest volumes plus c times the change)
    s, v0 = k[_SAB], k[_VB0]
    if k[_CBEL] != 1.0:
        s *= k[_CBEL]
    vmin = 0.2 * v0
    c_pea = k[_CPEA]
    vol0 = k[_VPD] + 2.0 * k[_APEA] * l
    if c_pea != 1.0:
        vol0 = k[_VPEA0] + c_pea * (vol0 - k[_VPEA0])
    vols = (
        vol0,
        max(v0 + s * by, vmin),
        max(v0 + s * bx, vmin),
        max(v0 - s * by, vmin),
        max(v0 - s * bx, vmin),
    )
    dvols = (c_pea * 2.0 * k[_APEA] * ve, s * vby, s * vbx, -s * vby, -s * vbx)
    for i in range(5):
        p = x[6 + i]
        r = k[_R + i]
        if u[i] < p:  # exhausting: through the line's exhaust resistance
            r *= k[_XPEA] if i == 0 else k[_XBEL]
        out[6 + i] = (k[_NPOLY] * (k[_PATM] + p) / vols[i]) * ((u[i] - p) / r - dvols[i])


@njit(cache=True)
def _derivatives_kernel(xs, us, k, out):
    for a in range(xs.shape[0]):
        _derivative_one(xs[a], us[a], k, out[a])


@njit(cache=True)
def rk4_step(x, u, k, dt, k1, k2, k3, k4, y):
    """One classical RK4 step of one arm, in place on ``x`` (the work arrays
    ``k1 … y`` have the state's length; compiled callers reuse them)."""
    n = x.shape[0]
    _derivative_one(x, u, k, k1)
    for i in range(n):
        y[i] = x[i] + 0.5 * dt * k1[i]
    _derivative_one(y, u, k, k2)
    for i in range(n):
        y[i] = x[i] + 0.5 * dt * k2[i]
    _derivative_one(y, u, k, k3)
    for i in range(n):
        y[i] = x[i] + dt * k3[i]
    _derivative_one(y, u, k, k4)
    for i in range(n):
        x[i] = x[i] + (dt / 6.0) * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])


@njit(cache=True)
def _rk4_kernel(xs, us, k, h, substeps, out):
    n = xs.shape[1]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    y = np.empty(n)
    dt = h / substeps
    for a in range(xs.shape[0]):
        x = xs[a].copy()
        u = us[a]
        for _ in range(substeps):
            rk4_step(x, u, k, dt, k1, k2, k3, k4, y)
        out[a] = x


def _flatten(x, u):
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.ndim == 1 and u.ndim == 1:  # one arm: the Drake plant's hot path
        return x.reshape(1, NX), u.reshape(1, 5), ()
    lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    xs = np.ascontiguousarray(np.broadcast_to(x, lead + (NX,))).reshape(-1, NX)
    us = np.ascontiguousarray(np.broadcast_to(u, lead + (5,))).reshape(-1, 5)
    return xs, us, lead


def derivatives(m: ArmModel, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Time derivative of the state ``x`` (..., 14) for valve outputs ``u`` (..., 5).

    One compiled kernel for one arm and for a batch (leading dimensions are
    arms); the elastic laws come from :mod:`softarm_drake.arm.elastic`
    (shared with statics and the planner).
    """
    xs, us, lead = _flatten(x, u)
    out = np.empty_like(xs)
    _derivatives_kernel(xs, us, m.kernel_params, out)
    return out.reshape(lead + (NX,))


def step(m: ArmModel, x: np.ndarray, u: np.ndarray, h: float, substeps: int = 1) -> np.ndarray:
    """Advance ``x`` by ``h`` seconds with ``u`` held (classical RK4, compiled)."""
    xs, us, lead = _flatten(x, u)
    out = np.empty_like(xs)
    _rk4_kernel(xs, us, m.kernel_params, float(h), int(substeps), out)
    return out.reshape(lead + (NX,))


def tip_position(m: ArmModel, x) -> np.ndarray:
    """Tip position (..., 3) in frame A."""
    x = np.asarray(x)
    return statics.tip_for_config(m, m.l_fold + x[..., 0], x[..., 1:3])


def configuration(m: ArmModel, x) -> np.ndarray:
    """(l, beta_x, beta_y) (..., 3)."""
    x = np.asarray(x)
    out = np.array(x[..., 0:3], dtype=float)
    out[..., 0] += m.l_fold
    return out


def equilibrium_state(m: ArmModel, pressures) -> np.ndarray:
    """State at rest (zero rates, no hysteresis) for chamber pressures (..., 5)."""
    pressures = np.asarray(pressures, dtype=float)
    e, beta = statics.equilibrium_from_pressures(m, pressures)
    x = np.zeros(pressures.shape[:-1] + (NX,))
    x[..., 0] = e
    x[..., 1:3] = beta
    x[..., P] = pressures
    return x


def state_holding_tip(m: ArmModel, tip) -> tuple[np.ndarray, np.ndarray]:
    """State at rest at ``tip`` and the chamber pressures that hold it."""
    pressures, _ = statics.pressures_for_tip(m, tip)
    l, beta = statics.config_for_tip(m, tip)
    x = np.zeros(np.shape(pressures)[:-1] + (NX,))
    x[..., 0] = l - m.l_fold
    x[..., 1:3] = beta
    x[..., P] = pressures
    return x, pressures


assert N_CHANNELS == 5
