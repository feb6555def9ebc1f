"""Kinematics of the arm [XU22 eq. 6] in frame A (z down along the unbent arm).

PEA1 hangs from the mount (origin) straight down to the PBA at (0, 0, l);
PEA2, of the same length l, points from the PBA to the tip along the unit
vector ``d(beta)``. With the bending vector ``beta = (beta_x, beta_y)`` and
``theta = |beta|``::

    d = (sin(theta) beta_x / theta, sin(theta) beta_y / theta, cos(theta))
    tip = (0, 0, l) + l d

so ``(z - l)^2 + x^2 + y^2 = l^2`` and ``l = (x^2 + y^2 + z^2) / (2 z)``.
All functions are vectorised over leading dimensions.
"""

from __future__ import annotations

import numpy as np


def _sinc(theta):
    """sin(theta) / theta, safe at 0."""
    return np.sinc(theta / np.pi)


def pea_length_from_tip(tip) -> np.ndarray:
    """Eq. 6 solved for l: (x^2 + y^2 + z^2) / (2 z). ``inf`` where z <= 0."""
    tip = np.asarray(tip, dtype=float)
    z = tip[..., 2]
    r2 = np.einsum("...i,...i->...", tip, tip)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(z > 0, r2 / (2 * np.where(z > 0, z, 1.0)), np.inf)


def config_from_tip(tip):
    """Inverse kinematics: tip (..., 3) -> (l (...,), beta (..., 2)).

    Points with z <= 0 have no solution (l = inf, beta = nan).
    """
    tip = np.asarray(tip, dtype=float)
    l = pea_length_from_tip(tip)
    x, y, z = tip[..., 0], tip[..., 1], tip[..., 2]
    r = np.hypot(x, y)
    with np.errstate(invalid="ignore", divide="ignore"):
        theta = np.arctan2(r, z - l)
        scale = 1.0 / (l * _sinc(theta))  # theta / (l sin theta) = theta / r
        beta = np.stack([x * scale, y * scale], axis=-1)
    bad = ~np.isfinite(l)
    if np.any(bad):
        beta = np.where(bad[..., None], np.nan, beta)
    return l, beta


def tip_from_config(l, beta) -> np.ndarray:
    """Forward kinematics: l (...,), beta (..., 2) -> tip (..., 3)."""
    l = np.asarray(l, dtype=float)
    beta = np.asarray(beta, dtype=float)
    theta = np.hypot(beta[..., 0], beta[..., 1])
    s = l * _sinc(theta)
    return np.stack([s * beta[..., 0], s * beta[..., 1], l * (1.0 + np.cos(theta))], axis=-1)


def pba_position(l) -> np.ndarray:
    """Position of the PBA (the joint) for PEA length ``l``: (0, 0, l)."""
    l = np.asarray(l, dtype=float)
    zeros = np.zeros_like(l)
    return np.stack([zeros, zeros, l], axis=-1)


def pea2_direction(beta) -> np.ndarray:
    """Unit vector from the PBA to the tip."""
    beta = np.asarray(beta, dtype=float)
    theta = np.hypot(beta[..., 0], beta[..., 1])
    s = _sinc(theta)
    return np.stack([s * beta[..., 0], s * beta[..., 1], np.cos(theta)], axis=-1)


def axis_segments(tip):
    """The two central axes for a tip (``docs/planning.md``): returns (mount, pba, tip).

    PEA1's axis runs mount -> pba, PEA2's axis pba -> tip.
    """
    tip = np.asarray(tip, dtype=float)
    l = pea_length_from_tip(tip)
    mount = np.zeros_like(tip)
    return mount, pba_position(l), tip
