"""The arm's response to a recorded command sequence, for many parameter
sets at once (``docs/model_fit.md``).

The same valve law (:func:`softarm_drake.valves.proportional.valve_step`,
written as the equivalent first-order filter)
and the same compiled dynamics (:func:`softarm_drake.arm.dynamics` one-arm
kernel) as the Drake station, in the station's order: each physics step of
``h`` advances the arm with the valves' current output, then the valves
towards the held command. The valves do not depend on the arm, so their
output is computed once; the arm is integrated for every model in one
compiled loop (a finite-difference Jacobian is one call).

Commands are held over each row of the record (``dt``); the state is
sampled at the start of every row, so row ``i``'s tip is the response to
commands ``0 … i-1``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from scipy import signal

from softarm_drake.arm import dynamics, kinematics
from softarm_drake.arm.dynamics import rk4_step
from softarm_drake.arm.params import ArmModel
from softarm_drake.valves.proportional import ValveParams, target_pressure


def steps_per_row(dt: float, max_step_s: float) -> int:
    """Physics steps per record row (at most ``max_step_s`` each)."""
    return max(1, int(math.ceil(dt / max_step_s - 1e-9)))


def valve_outputs(valves: ValveParams, commands, dt: float, n_sub: int) -> np.ndarray:
    """Delivered pressures (rows * n_sub + 1, 5) from commands (rows, 5),
    starting settled at the first command's output."""
    commands = np.asarray(commands, dtype=float)
    h = dt / n_sub
    a = 1.0 - math.exp(-h / valves.time_constant_s)
    targets = np.repeat(target_pressure(valves, commands), n_sub, axis=0)
    v0 = targets[0]
    # v[k+1] = v[k] + a (T[k] - v[k]): valve_step's exact ZOH update, as a filter
    v, _ = signal.lfilter([a], [1.0, a - 1.0], targets, axis=0, zi=((1.0 - a) * v0)[None, :])
    return np.vstack([v0, v])


@njit(cache=True, parallel=True)
def _integrate(x0s, delivered, ks, h, n_sub, rows, out):
    n = x0s.shape[1]
    for b in prange(x0s.shape[0]):  # one model per thread
        k1 = np.empty(n)
        k2 = np.empty(n)
        k3 = np.empty(n)
        k4 = np.empty(n)
        y = np.empty(n)
        x = x0s[b].copy()
        out[b, 0] = x
        step = 0
        for r in range(rows):
            for _ in range(n_sub):
                rk4_step(x, delivered[step], ks[b], h, k1, k2, k3, k4, y)
                step += 1
            if r + 1 < out.shape[1]:
                out[b, r + 1] = x


def simulate(models: list[ArmModel], delivered, dt: float, n_sub: int, rows: int):
    """(tip (B, rows, 3), chamber pressures (B, rows, 5)) of each model, from
    rest at the first delivered pressures."""
    x0 = np.stack([dynamics.equilibrium_state(m, delivered[0]) for m in models])
    ks = np.stack([m.kernel_params for m in models])
    states = np.empty((len(models), rows, dynamics.NX))
    _integrate(x0, np.ascontiguousarray(delivered), ks, dt / n_sub, n_sub, rows, states)
    l_fold = np.array([m.l_fold for m in models])[:, None]
    tip = kinematics.tip_from_config(l_fold + states[..., 0], states[..., 1:3])
    return tip, states[..., dynamics.P]
