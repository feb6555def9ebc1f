"""The one source of truth for the arm's dynamics (SPEC §3.4).

:func:`derivatives` is a vectorised numpy function of (state, valve pressures,
model); the Drake LeafSystem (:mod:`softarm_drake.arm.plant`) and the batch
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

from softarm_drake.arm import kinematics, statics
from softarm_drake.arm.elastic import bending_load_coefficient, elongation_load
from softarm_drake.arm.params import N_CHANNELS, ArmModel

NQ = 3
NX = 14
Q = slice(0, 3)
V = slice(3, 6)
P = slice(6, 11)
H = slice(11, 14)
STATE_NAMES = (
    "e",
    "beta_x",
    "beta_y",
    "e_dot",
    "beta_x_dot",
    "beta_y_dot",
    "p_pea",
    "p_b1",
    "p_b2",
    "p_b3",
    "p_b4",
    "hyst_e",
    "hyst_beta_x",
    "hyst_beta_y",
)


def derivatives(m: ArmModel, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Time derivative of the state ``x`` (..., 14) for valve outputs ``u`` (..., 5).

    One function for one arm and for a batch: the per-component arithmetic
    runs on Python floats for a single arm, where numpy's per-call overhead
    would dominate, and on arrays for a batch. The elastic laws come from
    :mod:`softarm_drake.arm.elastic` (shared with statics and the planner).
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    single = x.ndim == 1
    if single:
        comp = x.tolist()
        fmax = max
    else:
        comp = np.moveaxis(x, -1, 0)
        fmax = np.maximum
    e, bx, by, ve, vbx, vby, p0, p1, p2, p3, p4 = comp[:11]

    l = m.l_fold + e
    th2 = bx * bx + by * by
    c_b = bending_load_coefficient(th2, l, m.k_b1, m.k_b3, m.gb_per_length)
    f_e = elongation_load(e, m.p_pre, m.eps, m.k_e1, m.k_e3)
    force_e = p0 + m.g_load_e - f_e - m.c_e * ve
    force_x = (p2 - p4) - c_b * bx - m.c_b * vbx
    force_y = (p1 - p3) - c_b * by - m.c_b * vby

    if m.hysteretic:
        z = x[..., H]
        qd = x[..., V]
        zdot = (qd - 0.5 * (np.abs(qd) * z + qd * np.abs(z))) / m.hyst_zmax
        force_e = force_e - m.hyst_e * z[..., 0]
        force_x = force_x - m.hyst_b * z[..., 1]
        force_y = force_y - m.hyst_b * z[..., 2]
    else:
        zdot = np.zeros(x.shape[:-1] + (3,))

    # Chamber volumes and their rates (gas-structure coupling).
    s = m.bellows_area_arm
    v0, vmin = m.v_b0, 0.2 * m.v_b0
    vol = _stack(
        [
            m.v_pea_dead + 2.0 * m.area_pea * l,
            fmax(v0 + s * by, vmin),
            fmax(v0 + s * bx, vmin),
            fmax(v0 - s * by, vmin),
            fmax(v0 - s * bx, vmin),
        ]
    )
    dvol = _stack([2.0 * m.area_pea * ve, s * vby, s * vbx, -s * vby, -s * vbx])
    p = x[..., P]
    pdot = (m.n_poly * (m.p_atm + p) / vol) * ((u - p) / m.resistance - dvol)
    acc = _stack([force_e / m.mu_e, force_x / m.mu_b, force_y / m.mu_b])
    return np.concatenate([x[..., V], acc, pdot, zdot], axis=-1)


def _stack(items) -> np.ndarray:
    """np.stack(items, axis=-1), without its overhead for numpy scalars."""
    if isinstance(items[0], float):  # single arm: Python floats
        return np.array(items)
    return np.stack(np.broadcast_arrays(*items), axis=-1)


def step(m: ArmModel, x: np.ndarray, u: np.ndarray, h: float, substeps: int = 1) -> np.ndarray:
    """Advance ``x`` by ``h`` seconds with ``u`` held (classical RK4)."""
    dt = h / substeps
    for _ in range(substeps):
        k1 = derivatives(m, x, u)
        k2 = derivatives(m, x + (0.5 * dt) * k1, u)
        k3 = derivatives(m, x + (0.5 * dt) * k2, u)
        k4 = derivatives(m, x + dt * k3, u)
        x = x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
    return x


def pea_length(m: ArmModel, x) -> np.ndarray:
    """Current length l of each PEA."""
    return m.l_fold + np.asarray(x)[..., 0]


def tip_position(m: ArmModel, x) -> np.ndarray:
    """Tip position (..., 3) in frame A."""
    x = np.asarray(x)
    return kinematics.tip_from_config(m.l_fold + x[..., 0], x[..., 1:3])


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
    l, beta = kinematics.config_from_tip(tip)
    x = np.zeros(np.shape(pressures)[:-1] + (NX,))
    x[..., 0] = l - m.l_fold
    x[..., 1:3] = beta
    x[..., P] = pressures
    return x, pressures


assert N_CHANNELS == 5
