"""What the controller side makes of the rig's messages, written once for
the live link (:class:`~softarm_drake.stations.rig.RigLink`) and for
replaying its log (:mod:`softarm_drake.replaying`): which frame the
controller is shown, and a trial's telemetry on the controller's log grid.
"""

from __future__ import annotations

import math

import numpy as np

from softarm_drake.rig import messages as m
from softarm_drake.signals import ALL_TRUTH

#: what the station shows before a trial's first frame and from a fault on
NO_FRAME = (np.full(3, np.nan), 0.0, -math.inf)


def usable_frame(frame, rig, trial: int, fault: str) -> bool:
    """Whether ``frame`` (a ``tip_measurement_t`` or None) may be shown."""
    return frame is not None and not fault and not m.check_measurement(frame, rig, trial)


def shown(frame, rig, trial: int, fault: str) -> tuple[np.ndarray, float, float]:
    """(position, valid, capture time) the controller is shown for the
    newest ``frame``: verbatim (a dropout frame too), :data:`NO_FRAME` when
    there is none, it fails its checks or the link has a fault."""
    if not usable_frame(frame, rig, trial, fault):
        return NO_FRAME
    return np.asarray(frame.position_m, dtype=float), 1.0 if frame.valid else 0.0, float(frame.capture_time_s)


def declare_camera_outputs(system, shown_of, *tickets) -> None:
    """Declare ``tip_measurement`` (3), ``tip_valid`` (1) and
    ``tip_timestamp`` (1) on the LeafSystem ``system``, computed from
    ``shown_of(context)`` -> (position, valid, capture time) as
    :func:`shown` gives it. They depend on the system's state (the frame
    taken at the last gate), never on its input: like the simulated camera,
    the station has no direct feedthrough from ``pressure_command``.
    ``tickets``: what else they depend on (e.g. the trial index parameter)."""
    deps = {system.all_state_ticket(), *tickets}
    system.DeclareVectorOutputPort(
        "tip_measurement", 3, lambda c, out: out.SetFromVector(shown_of(c)[0]), deps
    )
    system.DeclareVectorOutputPort("tip_valid", 1, lambda c, out: out.SetFromVector([shown_of(c)[1]]), deps)
    system.DeclareVectorOutputPort(
        "tip_timestamp", 1, lambda c, out: out.SetFromVector([shown_of(c)[2]]), deps
    )


def frames_missing(sequences_per_trial) -> int:
    """Frames never received: the gaps in each trial's sequence numbers
    (an iterable of per-trial collections of the sequences received)."""
    return sum(max(seqs) + 1 - len(seqs) for seqs in sequences_per_trial if seqs)


def on_grid(grid, t, rows, width: int) -> np.ndarray:
    """``rows`` sampled at ``t``, placed on ``grid`` (NaN where absent)."""
    out = np.full((len(grid), width), np.nan)
    t = np.asarray(t, dtype=float)
    if len(t) and len(grid):
        idx = np.searchsorted(grid, t - 1e-9)
        ok = (idx < len(grid)) & (np.abs(grid[np.minimum(idx, len(grid) - 1)] - t) < 1e-6)
        out[idx[ok]] = np.asarray(rows)[ok]
    return out


def assemble(statuses, truths, t_end: float):
    """A trial's telemetry from its rig statuses and emulator truth messages
    (each in sequence order): (t (n,), {signal: (n, size)}, truth source).
    Measured signals come from the status telemetry, the simulation-only
    ones from the emulator's truth (NaN without it; source ``none``), the
    body clearance too (NaN when the emulator holds no scene)."""
    t = np.array([v for msg in statuses for v in msg.t_s], dtype=float)
    keep = t <= t_end + 1e-9
    out = {}
    for s in ALL_TRUTH:
        if s.name in m.STATUS_FIELDS:
            rows = [r for msg in statuses for r in getattr(msg, m.STATUS_FIELDS[s.name])]
            out[s.name] = np.asarray(rows, dtype=float).reshape(-1, s.size)[keep]
        else:  # on the truth's own sample times, put onto the status's
            tt = np.array([v for msg in truths for v in msg.t_s], dtype=float)
            rows = np.asarray(
                [r for msg in truths for r in getattr(msg, m.TRUTH_FIELDS[s.name])], dtype=float
            ).reshape(-1, s.size)
            out[s.name] = on_grid(t[keep], tt, rows, s.size)
    return t[keep], out, "emulator" if truths else "none"


def ground_truth_on(grid, statuses, truths, t_end: float):
    """:func:`assemble` placed on the controller's log ``grid``:
    ({signal: (len(grid), size)}, source)."""
    grid = np.asarray(grid, dtype=float)
    t, logs, source = assemble(statuses, truths, t_end)
    return {s.name: on_grid(grid, t, logs[s.name], s.size) for s in ALL_TRUTH}, source
