"""Excitation records as CSV (``docs/model_fit.md``): any rig that logs
these columns can be fitted, whatever produced them.

Columns (SI, frame A): ``t_s``; ``cmd_pea_pa, cmd_b1_pa … cmd_b4_pa`` (the
command in effect from that row's time); ``tip_x_m, tip_y_m, tip_z_m`` (the
tip of a camera frame captured at that time, empty or NaN for none or a lost
frame); optionally ``chamber_pea_pa … chamber_b4_pa`` (pressure readings)
and ``settle`` (1 on the rows of a settle the fit leaves out: the start-up
section, and in a resumed experiment each part's own; without the column,
the first :data:`~softarm_drake.modelfit.excitation.SETTLE_SECTION_S`).

A rig's own log keeps its units where its header declares them in the
column's suffix instead of the SI one (``t_ms``, ``tip_x_mm``,
``cmd_pea_kpa``, ``chamber_b1_bar``, ``…_psi``; :data:`UNITS`, the suffix in
any case): each column is converted to SI as it is read, so the fit and
everything after it work in SI. A column named twice (``tip_x_m`` and
``tip_x_mm``) is an error naming both.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from softarm_drake.arm.params import CHANNELS
from softarm_drake.errors import InputError
from softarm_drake.io.csvfile import read_columns, read_header
from softarm_drake.modelfit.fit import Record

CMD = [f"cmd_{c}_pa" for c in CHANNELS]
TIP = ["tip_x_m", "tip_y_m", "tip_z_m"]
CHAMBER = [f"chamber_{c}_pa" for c in CHANNELS]
SETTLE = ["settle"]
#: shortest record a fit accepts
MIN_DURATION_S = 60.0
#: the units a column may declare by its suffix (compared in lower case), per quantity: factor to SI
UNITS = {
    "time": {"s": 1.0, "ms": 1e-3},
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
    "pressure": {"pa": 1.0, "hpa": 1e2, "mbar": 1e2, "kpa": 1e3, "bar": 1e5, "psi": 6894.757293168},
}


def _quantity(si_name: str) -> str:
    return {"s": "time", "m": "length", "pa": "pressure"}[si_name.rsplit("_", 1)[1]]


def _declared(path, header, si_name: str) -> tuple[str, float]:
    """(the header's column for ``si_name`` in whichever unit it declares, its factor to SI);
    ``si_name`` itself, factor 1, where the header has no such column (missing: read_columns says so)."""
    base = si_name.rsplit("_", 1)[0]
    units = UNITS[_quantity(si_name)]
    found = [h for h in header if h.startswith(base + "_") and h[len(base) + 1 :].lower() in units]
    if len(found) > 1:
        raise InputError(f"{path}: {' and '.join(found)} are the same column in two units; give one")
    if not found:
        return si_name, 1.0
    return found[0], units[found[0][len(base) + 1 :].lower()]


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
    header = read_header(path)
    named = [_declared(path, header, c) for c in ("t_s", *CMD, *TIP)]
    chamber = [_declared(path, header, c) for c in CHAMBER]
    hint = (
        " (or the same quantity in another unit: "
        + ", ".join(f"{q} {'/'.join(u)}" for q, u in UNITS.items())
        + ")"
    )
    data, cols = read_columns(
        path, [n for n, _ in named], optional=([n for n, _ in chamber], SETTLE), hint=hint, empty_is_nan=True
    )
    factors = [f for _, f in named] + ([f for _, f in chamber] if chamber[0][0] in cols else [])
    data[:, : len(factors)] *= np.array(factors)
    cols = [*("t_s", *CMD, *TIP), *(CHAMBER if chamber[0][0] in cols else []), *cols[len(factors) :]]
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
