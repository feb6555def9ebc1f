"""Static maps of the reduced arm: the inverse static map (tip -> pressures),
the forward static map (pressures -> tip) and the reachable workspace.

The dynamics in :mod:`softarm_drake.arm.dynamics` are written in force form,
so the *inverse* map is explicit: the pressure needed to hold a configuration
is its elastic plus gravity load. The forward map solves monotone 1-D
equations by bisection (compiled).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from numba import njit

from softarm_drake.arm import correction
from softarm_drake.arm.elastic import (
    bending_demand,
    bending_load_coefficient,
    elongation_load,
    past_onset,
    stiffened_demand,
)
from softarm_drake.arm.params import N_CHANNELS, ArmModel

#: Tolerance on "needs negative pressure": the fold stop leaves the rest pose
#: a few Pa below zero demand in lab gravity.
NEGATIVE_PRESSURE_TOLERANCE_PA = 5.0


def elastic_elongation(m: ArmModel, e):
    """Elastic restoring pressure F_e(e) of one PEA (Pa)."""
    return elongation_load(np.asarray(e, dtype=float), m.p_pre, m.eps, m.k_e1, m.k_e3, m.n_e, m.e_full)


@njit(cache=True)
def _demands(elastic, load, k, out):
    for i in range(elastic.shape[0]):
        out[i] = stiffened_demand(elastic[i], load[i], k[i])


@njit(cache=True)
def _bending_demands(theta, l, k1, k3, gb_per_length, k, out):
    for i in range(theta.shape[0]):
        out[i] = bending_demand(theta[i], l[i], k1, k3, gb_per_length, k[i])


def stiffened_demands(elastic, load, k) -> np.ndarray:
    """:func:`~softarm_drake.arm.elastic.stiffened_demand` on arrays (broadcast)."""
    e, w, s = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (elastic, load, k)))
    out = np.empty(e.size)
    _demands(*(np.ascontiguousarray(v).ravel() for v in (e, w, s)), out)
    return out.reshape(e.shape)


def bending_coefficient(m: ArmModel, beta, l):
    """Scalar c with a_b = c * beta: the bending actuation that holds beta
    at length l against the elastic and gravity loads (isotropic bending;
    with pressure stiffening it depends on the direction too, through the
    bellows' total pressure ``|a_x| + |a_y|`` of the least-pressure choice)."""
    beta = np.asarray(beta, dtype=float)
    th2 = beta[..., 0] ** 2 + beta[..., 1] ** 2
    l = np.broadcast_to(np.asarray(l, dtype=float), th2.shape)
    if m.stiffening_b == 0.0:
        return bending_load_coefficient(th2, l, m.k_b1, m.k_b3, m.gb_per_length)
    theta = np.sqrt(th2)
    safe = np.where(theta > 0, theta, 1.0)
    l1 = np.where(theta > 0, (np.abs(beta[..., 0]) + np.abs(beta[..., 1])) / safe, 1.0)  # |u|_1
    demand = np.empty(theta.size)
    flat = [np.ascontiguousarray(v, dtype=float).ravel() for v in (theta, l, m.stiffening_b * l1)]
    _bending_demands(flat[0], flat[1], m.k_b1, m.k_b3, m.gb_per_length, flat[2], demand)
    demand = demand.reshape(theta.shape)
    return np.where(
        theta > 0, demand / safe, bending_load_coefficient(th2, l, m.k_b1, m.k_b3, m.gb_per_length)
    )


def elongation_demand(m: ArmModel, e):
    """The ``pea`` actuation (Pa) that holds elongation e at rest against the
    weight below the PEA (negative: the arm needs vacuum there); past an
    actuation onset, with its stiffening as :func:`~softarm_drake.arm.elastic.past_onset` says."""
    f = elastic_elongation(m, e)
    if m.stiffening_e == 0.0:
        return f - m.w_e * m.g
    return stiffened_demands(f, *past_onset(-m.w_e * m.g, m.stiffening_e, m.onset_e))


def actuation_for_config(m: ArmModel, l, beta):
    """Generalised actuation (a_e, a_x, a_y) in Pa that holds (l, beta) at rest."""
    l = np.asarray(l, dtype=float)
    beta = np.asarray(beta, dtype=float)
    a_e = elongation_demand(m, l - m.l_fold)
    c = bending_coefficient(m, beta, l)
    return np.stack(np.broadcast_arrays(a_e, c * beta[..., 0], c * beta[..., 1]), axis=-1)


def pressures_from_actuation(a, onset_pa: float = 0.0) -> np.ndarray:
    """Map (a_e, a_x, a_y) to the five channel pressures with the least
    pressure: the bending sign picks the bellows (b2/b4 for x, b1/b3 for y),
    which is exactly the quadrant rule of ``docs/model.md``. Negative demands clip to 0.
    ``onset_pa``: the PEA's actuation onset (``ArmModel.onset_e``): a positive
    ``a_e`` takes ``a_e + onset_pa`` of ``pea``; none takes it vented.
    """
    a = np.asarray(a, dtype=float)
    out = np.zeros(a.shape[:-1] + (N_CHANNELS,))
    if onset_pa:
        out[..., 0] = np.where(a[..., 0] > 0.0, a[..., 0] + onset_pa, 0.0)
    else:
        out[..., 0] = np.maximum(a[..., 0], 0.0)
    out[..., 2] = np.maximum(a[..., 1], 0.0)  # b2 bends toward +x
    out[..., 4] = np.maximum(-a[..., 1], 0.0)  # b4 bends toward -x
    out[..., 1] = np.maximum(a[..., 2], 0.0)  # b1 bends toward +y
    out[..., 3] = np.maximum(-a[..., 2], 0.0)  # b3 bends toward -y
    return out


def actuation_from_pressures(p, onset_pa: float = 0.0) -> np.ndarray:
    """(a_e, a_x, a_y) from the five channel pressures (``onset_pa``: the
    PEA's actuation onset, ``ArmModel.onset_e``: ``a_e = max(p_pea - onset, 0)``)."""
    p = np.asarray(p, dtype=float)
    a_e = p[..., 0] if not onset_pa else np.maximum(p[..., 0] - onset_pa, 0.0)
    return np.stack([a_e, p[..., 2] - p[..., 4], p[..., 1] - p[..., 3]], axis=-1)


def tip_for_config(m: ArmModel, l, beta) -> np.ndarray:
    """The model's tip (..., 3) at configurations (l, beta): eq. 6 plus the
    model's learnt correction, if it has one (:mod:`~softarm_drake.arm.correction`)."""
    return correction.tip(m.params.tip_correction, l, beta)


def config_for_tip(m: ArmModel, tip) -> tuple[np.ndarray, np.ndarray]:
    """The model's configuration (l, beta) whose tip is ``tip``: eq. 6's
    inverse, through the model's learnt correction if it has one."""
    return correction.config_for_tip(m.params.tip_correction, tip)


def pressures_for_tip(m: ArmModel, tip):
    """Inverse static map: the pressures that hold the tip at ``tip`` (..., 3).

    Returns (pressures (..., 5), demand (..., 3)); ``demand`` is the raw
    generalised actuation, whose first entry is negative where the point lies
    above the rest length (needs vacuum). Non-finite where z <= 0.
    """
    l, beta = config_for_tip(m, tip)
    a = actuation_for_config(m, l, beta)
    return pressures_from_actuation(a, m.onset_e), a


@dc.dataclass
class Reachability:
    """Result of :func:`reachability` (arrays broadcast like the query)."""

    reachable: np.ndarray
    pressures: np.ndarray
    needs_vacuum: np.ndarray
    over_pressure: np.ndarray
    no_solution: np.ndarray


def reachability(m: ArmModel, tip, max_pressure_pa: float | None = None) -> Reachability:
    """Which tips can be held with every channel in [0, max_pressure_pa].

    ``max_pressure_pa`` defaults to the rated pressure (20 kPa), which defines
    the paper's positive-pressure workspace; the controller's own limit
    (25 kPa) leaves headroom above it.
    """
    if max_pressure_pa is None:
        max_pressure_pa = m.params.rated_pressure_pa
    tip = np.asarray(tip, dtype=float)
    finite = np.all(np.isfinite(tip), axis=-1) & (tip[..., 2] > 0)
    safe_tip = np.where(finite[..., None], tip, np.array([0.0, 0.0, 1.0]))
    pressures, a = pressures_for_tip(m, safe_tip)
    l, beta = config_for_tip(m, safe_tip)
    theta = np.hypot(beta[..., 0], beta[..., 1])
    no_solution = ~finite | ~np.isfinite(l) | ~(theta <= np.pi / 2)  # NaN: no configuration
    needs_vacuum = a[..., 0] < -NEGATIVE_PRESSURE_TOLERANCE_PA
    over = np.max(pressures, axis=-1) > max_pressure_pa * (1 + 1e-9)
    ok = ~no_solution & ~needs_vacuum & ~over
    return Reachability(ok, pressures, needs_vacuum & ~no_solution, over & ~no_solution, no_solution)


#: bisection steps of the forward static map (below 1e-15 m / rad of bracket)
BISECTION_STEPS = 80


@njit(cache=True)
def _equilibrium(a, target_e, elong, l_fold, k_b1, k_b3, gb_per_length, e_out, theta_out):
    """The two monotone 1-D equations of the forward static map, by
    bisection, compiled: F_e(e) = a_e + w_e g / s_e on [-0.2, 1] m, then
    (F_b + G_b / s_b)(theta) = |a_b| on [0, pi] at that length (the
    stiffenings s of the given pressures are in ``target_e`` and in each
    point's ``gb_per_length``)."""
    for i in range(a.shape[0]):
        lo, hi = -0.2, 1.0
        for _ in range(BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            if elongation_load(mid, elong[0], elong[1], elong[2], elong[3], elong[4], elong[5]) < target_e[i]:
                lo = mid
            else:
                hi = mid
        e = 0.5 * (lo + hi)
        l = l_fold + e
        mag = np.hypot(a[i, 1], a[i, 2])
        lo, hi = 0.0, np.pi
        for _ in range(BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            if bending_load_coefficient(mid * mid, l, k_b1, k_b3, gb_per_length[i]) * mid < mag:
                lo = mid
            else:
                hi = mid
        e_out[i] = e
        theta_out[i] = 0.5 * (lo + hi)


def equilibrium_from_pressures(m: ArmModel, pressures):
    """Forward static map (no hysteresis): pressures (..., 5) -> (e, beta)."""
    p = np.asarray(pressures, dtype=float)
    a = actuation_from_pressures(p, m.onset_e)
    flat = np.ascontiguousarray(a.reshape(-1, 3))
    chambers = np.maximum(p.reshape(-1, N_CHANNELS), 0.0)
    s_e = 1.0 + m.stiffening_e * chambers[:, 0]  # the stiffening these pressures give (docs/model.md)
    s_b = 1.0 + m.stiffening_b * chambers[:, 1:].sum(axis=1)
    target_e = flat[:, 0] + m.w_e * m.g / s_e
    gb = np.ascontiguousarray(m.gb_per_length / s_b)
    e = np.empty(len(flat))
    theta = np.empty(len(flat))
    elong = np.array([m.p_pre, m.eps, m.k_e1, m.k_e3, m.n_e, m.e_full])
    _equilibrium(flat, target_e, elong, m.l_fold, m.k_b1, m.k_b3, gb, e, theta)
    e, theta = e.reshape(a.shape[:-1]), theta.reshape(a.shape[:-1])
    mag = np.hypot(a[..., 1], a[..., 2])
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(mag[..., None] > 0, a[..., 1:] / np.where(mag > 0, mag, 1)[..., None], 0.0)
    return e, theta[..., None] * unit


def tip_from_pressures(m: ArmModel, pressures) -> np.ndarray:
    """Static tip position for the given chamber pressures."""
    e, beta = equilibrium_from_pressures(m, pressures)
    return tip_for_config(m, m.l_fold + e, beta)
