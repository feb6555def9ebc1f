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

from softarm_drake.arm import dynamics
from softarm_drake.arm.dynamics import rk4_step
from softarm_drake.arm.params import ArmModel
from softarm_drake.valves.proportional import bank, per_channel, target_pressure


def steps_per_row(dt: float, max_step_s: float) -> int:
    """Physics steps per record row (at most ``max_step_s`` each)."""
    return max(1, int(math.ceil(dt / max_step_s - 1e-9)))


def valve_outputs(valves, commands, dt: float, n_sub: int) -> np.ndarray:
    """Delivered pressures (rows * n_sub + 1, 5) from commands (rows, 5),
    starting settled at the first command's output: each channel's own dead
    zone, DAC step and filling / exhausting lags (``valves``: ValveParams
    or a resolved ValveBank)."""
    b = bank(valves)
    commands = np.asarray(commands, dtype=float)
    h = dt / n_sub
    a_fill = 1.0 - np.exp(-h / per_channel(b, "fill_s"))
    a_exhaust = 1.0 - np.exp(-h / per_channel(b, "exhaust_s"))
    targets = np.repeat(target_pressure(b, commands), n_sub, axis=0)
    v0 = targets[0]
    if b.symmetric:  # v[k+1] = v[k] + a (T[k] - v[k]): valve_step's exact ZOH update, as a filter
        v = np.column_stack(
            [
                signal.lfilter([a], [1.0, a - 1.0], targets[:, j], zi=[(1.0 - a) * v0[j]])[0]
                for j, a in enumerate(a_fill)
            ]
        )
    else:  # the gain depends on the sign of the change: valve_step step by step
        v = _asymmetric_lag(np.ascontiguousarray(targets), v0.copy(), a_fill, a_exhaust)
    return np.vstack([v0, v])


@njit(cache=True)
def _asymmetric_lag(targets, v0, a_fill, a_exhaust):
    out = np.empty_like(targets)
    v = v0.copy()
    for k in range(targets.shape[0]):
        for j in range(targets.shape[1]):
            t = targets[k, j]
            v[j] += (a_fill[j] if t >= v[j] else a_exhaust[j]) * (t - v[j])
        out[k] = v
    return out


@njit(cache=True, parallel=True, nogil=True)  # nogil: fits side by side (kernel_threads)
def _integrate(x0s, delivered, ks, h, n_sub, rows, out):
    n = x0s.shape[1]
    shared = delivered.shape[0] == 1
    for b in prange(x0s.shape[0]):  # one model per thread
        p = delivered[0] if shared else delivered[b]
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
                rk4_step(x, p[step], ks[b], h, k1, k2, k3, k4, y)
                step += 1
            if r + 1 < out.shape[1]:
                out[b, r + 1] = x


#: numba's threading layers under which two threads may launch :func:`_integrate` at once
#: (``workqueue``, its fallback where neither library is found, aborts the process then)
THREAD_SAFE_LAYERS = ("omp", "tbb")


def kernel_threading_layer() -> str:
    """The threading layer numba runs :func:`_integrate` on (started by an
    empty call if nothing ran it yet)."""
    import numba

    out = np.empty((0, 1, dynamics.NX))
    _integrate(np.empty((0, dynamics.NX)), np.zeros((1, 1, 5)), np.empty((0, 1)), 0.01, 1, 1, out)
    return numba.threading_layer()


def kernel_threads() -> int:
    """How many fits may run :func:`_integrate` side by side by default
    (``modelfit.tasks``): 2 where the threading layer is thread-safe
    (:data:`THREAD_SAFE_LAYERS`) and the process may use two cores or more
    (its CPU affinity, and numba's ``NUMBA_NUM_THREADS``: a process told to
    use one core, as each of two test workers on two cores is, fits in
    turn), else 1. Two, not more: measured on two cores (``docs/model_fit.md``)."""
    import os

    import numba

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    cores = min(cores, numba.config.NUMBA_NUM_THREADS)
    return 2 if cores >= 2 and kernel_threading_layer() in THREAD_SAFE_LAYERS else 1


def states(models: list[ArmModel], delivered, dt: float, n_sub: int, rows: int) -> np.ndarray:
    """The state (B, rows, NX) of each model at the start of every row, from
    rest at the first delivered pressures: one (steps, 5) sequence for all
    models, or one per model (B, steps, 5)."""
    d = np.asarray(delivered, dtype=float)
    d = d[None] if d.ndim == 2 else d
    x0 = np.stack([dynamics.equilibrium_state(m, d[min(i, len(d) - 1), 0]) for i, m in enumerate(models)])
    ks = np.stack([m.kernel_params for m in models])
    out = np.empty((len(models), rows, dynamics.NX))
    _integrate(x0, np.ascontiguousarray(d), ks, dt / n_sub, n_sub, rows, out)
    return out


def simulate(models: list[ArmModel], delivered, dt: float, n_sub: int, rows: int):
    """(tip (B, rows, 3), chamber pressures (B, rows, 5)) of each model (:func:`states`)."""
    x = states(models, delivered, dt, n_sub, rows)
    tip = np.stack([dynamics.tip_position(m, s) for m, s in zip(models, x, strict=True)])
    return tip, x[..., dynamics.P]
