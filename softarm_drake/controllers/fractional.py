"""Fractional-order operators and the FOPID controller (``docs/identification.md``).

No maintained Python library ships Oustaloup's filter with FOMCON's
conventions, so it is written here (and tested against FOMCON's numbers).

Oustaloup's recursive approximation of s^α on [ω_b, ω_h] with order N
(2N + 1 zero/pole pairs), FOMCON ``oustapp``::

    μ   = ω_h / ω_b,   k = -N .. N
    z_k = -ω_b μ^((k + N + ½ - ½α) / (2N + 1))
    p_k = -ω_b μ^((k + N + ½ + ½α) / (2N + 1))
    K   = ω_h^α

    s^α ≈ K Π (s - z_k) / (s - p_k)

The FOPID is K_p + K_i / s^λ + K_d s^μ (parallel form; the paper's gains are
given so; the standard form K_p(1 + 1/(τ_i s^λ) + τ_d s^μ) is the same with
K_i = K_p/τ_i, K_d = K_p τ_d). The integral term is realised as
s^(1-λ) / s: a true integrator (zero steady-state error, as an integer PID
has) times the Oustaloup filter of s^(1-λ), rather than the band-limited
filter of s^-λ, whose finite DC gain would leave an offset.
"""

import math

import control as ct
import numpy as np

from softarm_drake.controllers.settings import (
    DEFAULT_BAND,
    FopidGains,
    OustaloupParams,
    validate_fopid,
    validate_oustaloup,
)


def oustaloup_zpk(alpha: float, band: OustaloupParams = DEFAULT_BAND):
    """(zeros, poles, gain) of the approximation of s^alpha (FOMCON ``oustapp``)."""
    validate_oustaloup(band)
    if not (math.isfinite(alpha) and -1 < alpha < 1):
        raise ValueError(f"Oustaloup approximates s^alpha for -1 < alpha < 1, got alpha = {alpha}")
    wb, wh, n = band.omega_low_rad_s, band.omega_high_rad_s, int(band.order)
    mu = wh / wb
    k = np.arange(-n, n + 1)
    zeros = -wb * mu ** ((k + n + 0.5 - 0.5 * alpha) / (2 * n + 1))
    poles = -wb * mu ** ((k + n + 0.5 + 0.5 * alpha) / (2 * n + 1))
    return zeros, poles, wh**alpha


# --- SISO state-space blocks as (A, B, C, D) arrays ------------------------------------
# The tuner builds a FOPID for each of ~1,700 evaluations; python-control's StateSpace
# objects cost ~0.1 ms each to construct and a realisation takes 15 of them, most of the
# tuning's time. These helpers do the same block algebra as python-control's ``series`` /
# ``parallel`` / scalar product, with the same state order and the same operations, on
# plain arrays (tests/test_control_design.py checks them equal to python-control's).


def _static(gain: float):
    return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[float(gain)]])


def _series(first, second):
    """``second`` after ``first`` (python-control ``series(first, second)``)."""
    a1, b1, c1, d1 = first
    a2, b2, c2, d2 = second
    a = np.block([[a1, np.zeros((a1.shape[0], a2.shape[1]))], [b2 @ c1, a2]])
    return a, np.concatenate((b1, b2 @ d1)), np.concatenate((d2 @ c1, c2), axis=1), d2 @ d1


def _parallel(one, other):
    """The sum of two systems (python-control ``parallel``)."""
    a1, b1, c1, d1 = one
    a2, b2, c2, d2 = other
    a = np.block([[a1, np.zeros((a1.shape[0], a2.shape[1]))], [np.zeros((a2.shape[0], a1.shape[1])), a2]])
    return a, np.concatenate((b1, b2)), np.concatenate((c1, c2), axis=1), d1 + d2


def _scaled(k: float, sys):
    """``k * sys`` (python-control scales the input side: B and D)."""
    a, b, c, d = sys
    return a, k * b, c, k * d


def oustaloup_abcd(alpha: float, band: OustaloupParams = DEFAULT_BAND):
    """:func:`oustaloup_ss` as (A, B, C, D) arrays."""
    if alpha == 0:
        return _static(1.0)
    zeros, poles, gain = oustaloup_zpk(alpha, band)
    sys = _static(gain)
    for z, p in zip(zeros, poles, strict=True):
        sys = _series(sys, (np.array([[p]]), np.array([[1.0]]), np.array([[p - z]]), np.array([[1.0]])))
    return sys


def oustaloup_ss(alpha: float, band: OustaloupParams = DEFAULT_BAND) -> ct.StateSpace:
    """The approximation as a state-space cascade of first-order sections
    K Π (1 + (p_k - z_k) / (s - p_k)): no polynomial of degree 2N + 1 is ever
    formed (its coefficients span 20 decades at FOMCON's default band)."""
    return ct.ss(*oustaloup_abcd(alpha, band))


def oustaloup_tf(alpha: float, band: OustaloupParams = DEFAULT_BAND) -> ct.TransferFunction:
    """The approximation as a transfer function (for display; compute with
    :func:`oustaloup_ss`)."""
    if alpha == 0:
        return ct.tf([1.0], [1.0])
    zeros, poles, gain = oustaloup_zpk(alpha, band)
    return ct.tf(gain * np.real(np.poly(zeros)), np.real(np.poly(poles)))


def fopid_abcd(g: FopidGains, band: OustaloupParams = DEFAULT_BAND):
    """:func:`fopid_ss` as (A, B, C, D) arrays."""
    validate_fopid(g)
    sys = _static(g.kp)
    if g.ki:
        integrator = (np.array([[0.0]]), np.array([[1.0]]), np.array([[1.0]]), np.array([[0.0]]))
        # 1 / s^λ = s^(1-λ) / s, with 1 - λ in (-1, 1) for λ in (0, 2)
        sys = _parallel(sys, _scaled(g.ki, _series(oustaloup_abcd(1.0 - g.lam, band), integrator)))
    if g.kd:
        sys = _parallel(sys, _scaled(g.kd, oustaloup_abcd(g.mu, band)))
    return sys


def fopid_ss(g: FopidGains, band: OustaloupParams = DEFAULT_BAND) -> ct.StateSpace:
    """State-space realisation of the FOPID (see the module docstring):
    K_p + K_i s^(1-λ)/s + K_d s^μ, 2 (2N + 1) + 1 states at most."""
    return ct.ss(*fopid_abcd(g, band))


def pid_tf(kp: float, ki: float, kd: float, n: float) -> ct.TransferFunction:
    """PID with a first-order filter on the derivative:
    K_p + K_i / s + K_d N s / (s + N) (MATLAB/Simulink's parallel form)."""
    for name, v in (("kp", kp), ("ki", ki), ("kd", kd)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"PID gain {name} must be finite and >= 0, got {v}")
    if kd > 0 and not (math.isfinite(n) and n > 0):
        raise ValueError(f"PID derivative filter N must be > 0, got {n}")
    s = ct.tf("s")
    c = ct.tf([kp], [1.0])
    if ki:
        c = c + ki / s
    if kd:
        c = c + kd * n * s / (s + n)
    return c
