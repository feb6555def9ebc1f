"""Quadrant rule of SPEC §2 / [XU22 §3.1]: which bellows drives each axis.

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
