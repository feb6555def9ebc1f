"""Seeding the controller's learning memory from the knowledge database."""

import numpy as np

from softarm_drake.controllers import quadrant


def memory_from_outputs(outputs, target, n_steps: int, bias: float = 0.0) -> np.ndarray:
    """(n_steps, 3) axis memory from stored channel outputs (steps, 5).

    Paper mode: each axis takes its quadrant-selected channel; antagonistic
    mode: the net bending (B2 - B4, B1 - B3). Steps past the stored ones hold
    the last (the steady state)."""
    ch = np.asarray(outputs, dtype=float)
    target = np.asarray(target, dtype=float)
    if bias > 0:
        axis = np.stack(
            [
                ch[:, quadrant.B2] - ch[:, quadrant.B4],
                ch[:, quadrant.B1] - ch[:, quadrant.B3],
                ch[:, quadrant.PEA],
            ],
            axis=-1,
        )
    else:
        axis = ch[:, quadrant.axis_channels(target)]
    if len(axis) >= n_steps:
        return axis[:n_steps].copy()
    return np.vstack([axis, np.repeat(axis[-1:], n_steps - len(axis), axis=0)])
