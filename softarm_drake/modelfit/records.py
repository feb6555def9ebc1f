"""Excitation records as CSV (``docs/model_fit.md``): any rig that logs
these columns can be fitted, whatever produced them.

Columns (SI, frame A): ``t_s``; ``cmd_pea_pa, cmd_b1_pa … cmd_b4_pa`` (the
command in effect from that row's time); ``tip_x_m, tip_y_m, tip_z_m`` (the
tip of a camera frame captured at that time, empty or NaN for none or a lost
frame); optionally ``chamber_pea_pa … chamber_b4_pa`` (pressure readings)
and ``settle`` (1 on the rows of a settle the fit leaves out: the start-up
section, and in a resumed experiment each part's own; without the column,
the first :data:`~softarm_drake.modelfit.excitation.SETTLE_SECTION_S`).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from softarm_drake.arm.params import CHANNELS
from softarm_drake.errors import InputError
from softarm_drake.io.csvfile import read_columns
from softarm_drake.modelfit.fit import Record

CMD = [f"cmd_{c}_pa" for c in CHANNELS]
TIP = ["tip_x_m", "tip_y_m", "tip_z_m"]
CHAMBER = [f"chamber_{c}_pa" for c in CHANNELS]
SETTLE = ["settle"]
#: shortest record a fit accepts
MIN_DURATION_S = 60.0


def write_csv(path: Path, rec: Record) -> None:
    header = ["t_s", *CMD, *TIP] + (CHAMBER if rec.chamber is not None else [])
    header += SETTLE if rec.settle is not None else []
    with Path(path).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for i in range(len(rec.t)):
            row = [f"{rec.t[i]:.6f}", *(f"{v:.3f}" for v in rec.commands[i])]
            row += ["" if not np.isfinite(v) else f"{v:.7f}" for v in rec.tip[i]]
            if rec.chamber is not None:
                row += [f"{v:.3f}" for v in rec.chamber[i]]
            if rec.settle is not None:
                row.append("1" if rec.settle[i] else "0")
            w.writerow(row)


def read_csv(path: Path, limits_pa=None, *, min_duration_s: float = MIN_DURATION_S) -> Record:
    """Read and check a record; :class:`InputError` names the problem.
    ``min_duration_s``: the shortest record accepted (a fit's need; an
    interrupted experiment's part, to be resumed, may be shorter)."""
    data, cols = read_columns(path, ("t_s", *CMD, *TIP), optional=(CHAMBER, SETTLE), empty_is_nan=True)
    return check(data, cols, str(path), limits_pa, min_duration_s=min_duration_s)


def check(data, cols, source: str, limits_pa=None, *, min_duration_s: float = MIN_DURATION_S) -> Record:
    t = data[:, 0]
    if len(t) < 3:
        raise InputError(f"{source}: too short ({len(t)} rows)")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise InputError(f"{source}: t_s is not a number in data row {bad[0] + 1}")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.flatnonzero(dt <= 0)[0])
        raise InputError(f"{source}: t_s must increase strictly; it does not at data row {i + 2}")
    step = float(np.median(dt))
    if np.max(np.abs(dt - step)) > 0.01 * step:
        raise InputError(f"{source}: rows must be uniformly spaced (median dt {step:g} s, within 1 %)")
    if t[-1] - t[0] < min_duration_s:
        raise InputError(
            f"{source}: too short ({t[-1] - t[0]:.1f} s); a fit needs at least "
            f"{min_duration_s:g} s of excitation"
        )
    commands = data[:, 1:6]
    for j, name in enumerate(CMD):
        bad = np.flatnonzero(~np.isfinite(commands[:, j]))
        if bad.size:
            raise InputError(f"{source}: {name} has a missing or NaN command in data row {bad[0] + 1}")
        low = np.flatnonzero(commands[:, j] < 0)
        if low.size:
            raise InputError(
                f"{source}: {name} is negative ({commands[low[0], j]:g} Pa) in data row {low[0] + 1}"
            )
        if limits_pa is not None:
            high = np.flatnonzero(commands[:, j] > limits_pa[j] * (1 + 1e-9))
            if high.size:
                raise InputError(
                    f"{source}: {name} exceeds the pressure limit {limits_pa[j]:g} Pa "
                    f"({commands[high[0], j]:g} Pa in data row {high[0] + 1})"
                )
    tip = data[:, 6:9]
    seen = np.all(np.isfinite(tip), axis=1)
    if not seen.any():
        raise InputError(
            f"{source}: every tip sample is lost (tip_x_m, tip_y_m, tip_z_m are all empty or NaN)"
        )
    chamber = data[:, 9:14] if CHAMBER[0] in cols else None
    settle = None
    if SETTLE[0] in cols:
        flags = data[:, cols.index(SETTLE[0])]
        bad = np.flatnonzero((flags != 0) & (flags != 1))
        if bad.size:
            raise InputError(
                f"{source}: settle must be 0 or 1; it is {flags[bad[0]]:g} in data row {bad[0] + 1}"
            )
        settle = flags == 1
    tip = np.where(seen[:, None], tip, np.nan)
    return Record(t=t, commands=commands, tip=tip, chamber=chamber, settle=settle)
