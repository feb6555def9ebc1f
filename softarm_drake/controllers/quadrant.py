"""Quadrant rule of ``docs/model.md`` / [XU22 §3.1]: which bellows drives each axis.

B4 sits on +x, B2 on -x, B3 on +y, B1 on -y; an inflated bellows lengthens
its side, so the arm bends away from it. A target with x >= 0 therefore uses
B2 for x (B4 for x < 0); y >= 0 uses B1 (B3 for y < 0); ``pea`` always
drives z. A coordinate of exactly 0 counts as positive (documented choice;
with a zero target the selected bellows simply stays vented).
"""

from __future__ import annotations

import numpy as np

#: channel indices in CHANNELS order ("pea", "b1", "b2", "b3", "b4")
PEA, B1, B2, B3, B4 = range(5)


def axis_channels(target) -> np.ndarray:
    """Channel index driving (x, y, z) for each target (..., 3) -> (..., 3) int."""
    target = np.asarray(target, dtype=float)
    cx = np.where(target[..., 0] >= 0, B2, B4)
    cy = np.where(target[..., 1] >= 0, B1, B3)
    cz = np.full(cx.shape, PEA)
    return np.stack([cx, cy, cz], axis=-1).astype(int)


def axis_directions(target) -> np.ndarray:
    """+1 where pressure on the selected channel increases the coordinate."""
    target = np.asarray(target, dtype=float)
    dx = np.where(target[..., 0] >= 0, 1.0, -1.0)
    dy = np.where(target[..., 1] >= 0, 1.0, -1.0)
    return np.stack([dx, dy, np.ones_like(dx)], axis=-1)


def selection_matrix(target) -> np.ndarray:
    """(..., 5, 3) matrix S with channel pressures = S @ axis pressures."""
    ch = axis_channels(target)
    s = np.zeros(ch.shape[:-1] + (5, 3))
    for axis in range(3):
        np.put_along_axis(s[..., axis], ch[..., axis : axis + 1], 1.0, axis=-1)
    return s


def axis_to_channels(axis_pressure, target) -> np.ndarray:
    """Five channel pressures from the three axis pressures (others 0)."""
    return np.einsum("...ca,...a->...c", selection_matrix(target), axis_pressure)


# --- actuation modes -----------------------------------------------------------
# Paper mode (bias = 0): each axis drives the one bellows the quadrant rule
# selects, with a pressure >= 0; the other vents. Antagonistic mode (bias > 0):
# each bending axis carries a *signed* demand u (+ bends toward +x / +y); both
# of its bellows hold ``bias`` and u is added to the bellows that bends the
# right way (B2 for +x, B4 for -x, B1 for +y, B3 for -y). pea drives z in both.


def axis_layout(target, bias: float, limits):
    """(direction (B, 3), low (B, 3), high (B, 3)) of the axis outputs.

    ``direction`` is the coordinate change per unit of axis output; the axis
    outputs are clamped to [low, high] so no channel leaves [0, limit]."""
    target = np.atleast_2d(np.asarray(target, dtype=float))
    lim = np.asarray(limits, dtype=float)
    if bias <= 0:
        return axis_directions(target), np.zeros(target.shape), lim[axis_channels(target)]
    batch = target.shape[0]
    direction = np.ones((batch, 3))
    low = np.broadcast_to([-(lim[B4] - bias), -(lim[B3] - bias), 0.0], (batch, 3)).copy()
    high = np.broadcast_to([lim[B2] - bias, lim[B1] - bias, lim[PEA]], (batch, 3)).copy()
    return direction, low, high


def channels_from_axes(axis_out, target, bias: float) -> np.ndarray:
    """Five channel pressures from the three axis outputs in either mode."""
    if bias <= 0:
        return axis_to_channels(axis_out, target)
    u = np.atleast_2d(np.asarray(axis_out, dtype=float))
    out = np.empty(u.shape[:-1] + (5,))
    out[..., PEA] = u[..., 2]
    out[..., B2] = bias + np.maximum(u[..., 0], 0.0)
    out[..., B4] = bias + np.maximum(-u[..., 0], 0.0)
    out[..., B1] = bias + np.maximum(u[..., 1], 0.0)
    out[..., B3] = bias + np.maximum(-u[..., 1], 0.0)
    return out


def channel_jacobian(target, bias: float, demand=None) -> np.ndarray:
    """(B, 5, 3) d(channel pressures) / d(axis outputs) at the operating point
    (for linearisation). In antagonistic mode the sign of ``demand`` (B, 3)
    picks the bellows in use (+x: B2 with +1, -x: B4 with -1, same for y)."""
    if bias <= 0:
        return selection_matrix(target)
    demand = np.atleast_2d(np.asarray(demand, dtype=float))
    s = np.zeros(demand.shape[:-1] + (5, 3))
    s[..., PEA, 2] = 1.0
    pos_x, pos_y = demand[..., 0] >= 0, demand[..., 1] >= 0
    s[..., B2, 0] = np.where(pos_x, 1.0, 0.0)
    s[..., B4, 0] = np.where(pos_x, 0.0, -1.0)
    s[..., B1, 1] = np.where(pos_y, 1.0, 0.0)
    s[..., B3, 1] = np.where(pos_y, 0.0, -1.0)
    return s


def static_axis_outputs(model, target, bias: float) -> np.ndarray:
    """Axis outputs that hold ``target`` at rest (inverse static map), in the
    units of the mode: selected-bellows pressures (paper) or signed net
    bending demands (antagonistic)."""
    from softarm_drake.arm import statics

    target = np.atleast_2d(np.asarray(target, dtype=float))
    l, beta = statics.config_for_tip(model, target)
    a = statics.actuation_for_config(model, l, beta)  # (a_e, a_x, a_y)
    axis = np.stack([a[..., 1], a[..., 2], np.maximum(a[..., 0], 0.0)], axis=-1)
    if bias <= 0:
        axis[..., :2] = np.maximum(axis_directions(target)[..., :2] * axis[..., :2], 0.0)
    return np.nan_to_num(axis)


def holding_pressures(model, tip, bias: float) -> np.ndarray:
    """The channel pressures (B, 5) that hold ``tip`` (B, 3) at rest in the
    actuation mode given by ``bias``: :func:`static_axis_outputs` through
    :func:`channels_from_axes`."""
    tip = np.atleast_2d(np.asarray(tip, dtype=float))
    return channels_from_axes(static_axis_outputs(model, tip, bias), tip, bias)
