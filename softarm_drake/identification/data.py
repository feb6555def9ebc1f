"""Identification records: CSV ``t,u,y`` with a header, in the record's own
units (``docs/identification.md``, "Data").

A header cell may declare its column's unit in brackets, ``u[V]``,
``y[mm]``, ``t[ms]``, or ``--units u=V,y=mm`` sets them. The units are
carried into the JSON, the plots and the continuous models; a column whose
unit nobody declared is reported as unknown (``None``), never guessed. Time
is converted to seconds (the sample time and continuous models are in s);
``t`` may be declared in s, ms or us, and is s when undeclared.
"""

import csv
import dataclasses as dc
import re
from pathlib import Path

import numpy as np

from softarm_drake.errors import InputError
from softarm_drake.io.csvfile import read_columns, read_header

COLUMNS = ("t", "u", "y")

#: fewest samples we identify from (each half must hold well over the orders)
MIN_SAMPLES = 100

#: time units a header may declare, in seconds
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}

#: validation-record outputs its initial state is fitted to (``--init-samples``;
#: the benchmark protocols allow the first 4-5)
INIT_SAMPLES = 5

#: the units of the finger rig's generated experiment
RIG_UNITS = {"t": "s", "u": "Pa", "y": "m"}

_CELL = re.compile(r"^\s*([A-Za-z_]\w*)\s*(?:\[\s*([^\]]*?)\s*\])?\s*$")


@dc.dataclass
class Record:
    """One input, one output, uniformly sampled; ``units`` names u's and y's
    units (``None``: not declared)."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    units: dict = dc.field(default_factory=lambda: {"t": "s", "u": None, "y": None})

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.t)))


def validate_record(t, u, y, source: str = "data", units: dict | None = None) -> Record:
    """Check a record; raises :class:`InputError` naming the problem."""
    t, u, y = (np.asarray(v, dtype=float) for v in (t, u, y))
    if not (t.shape == u.shape == y.shape and t.ndim == 1):
        raise InputError(f"{source}: t, u and y must be 1-D columns of the same length")
    if len(t) < MIN_SAMPLES:
        raise InputError(f"{source}: too few samples ({len(t)}); identification needs at least {MIN_SAMPLES}")
    for name, v in (("t", t), ("u", u), ("y", y)):
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise InputError(
                f"{source}: column {name} has a non-finite value (NaN or inf) in data row {bad[0] + 1}"
            )
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        raise InputError(
            f"{source}: t must increase strictly; it does not at data row {bad[0] + 2} "
            f"(t = {t[bad[0]]} then {t[bad[0] + 1]})"
        )
    step = np.median(dt)
    if np.max(np.abs(dt - step)) > 0.01 * step:
        raise InputError(f"{source}: samples must be uniformly spaced (median dt {step:g} s, within 1 %)")
    if np.ptp(u) == 0:
        raise InputError(f"{source}: the input u is constant; nothing can be identified")
    return Record(t, u, y, {"u": None, "y": None, **(units or {}), "t": "s"})


def parse_units(spec: str | None) -> dict:
    """``"u=V,y=mm"`` -> ``{"u": "V", "y": "mm"}`` (``--units``)."""
    out = {}
    for item in filter(None, (s.strip() for s in (spec or "").split(","))):
        key, eq, unit = item.partition("=")
        key, unit = key.strip(), unit.strip()
        if not eq or key not in ("u", "y") or not unit:
            raise InputError(f"--units {spec!r}: expected u=UNIT,y=UNIT (either or both), got {item!r}")
        out[key] = unit
    return out


def read_csv(path: Path, units: dict | None = None) -> Record:
    """A record from ``path`` (module docstring); ``units`` (``--units``)
    take precedence over the header's."""
    path = Path(path)
    header = read_header(path)
    names, declared = {}, {}
    for cell in header:
        m = _CELL.match(cell)
        if m and m.group(1) in COLUMNS and m.group(1) not in names:
            names[m.group(1)] = cell.strip()
            if m.group(2):
                declared[m.group(1)] = m.group(2)
    cols = [names.get(c, c) for c in COLUMNS]
    data, _ = read_columns(path, cols, hint=" (the header must name t,u,y, each optionally with [unit])")
    t_unit = declared.get("t", "s")
    if t_unit not in TIME_UNITS:
        raise InputError(f"{path}: t[{t_unit}]: time must be in one of {', '.join(TIME_UNITS)}")
    declared.update(units or {})
    declared["t"] = "s"
    return validate_record(data[:, 0] * TIME_UNITS[t_unit], data[:, 1], data[:, 2], str(path), declared)


def write_csv(path: Path, rec: Record) -> None:
    """``rec`` as CSV, its units in the header where declared."""
    with Path(path).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow([f"{c}[{rec.units[c]}]" if rec.units.get(c) else c for c in COLUMNS])
        for row in zip(rec.t, rec.u, rec.y, strict=True):
            w.writerow([f"{row[0]:.6f}", f"{row[1]:.9g}", f"{row[2]:.9g}"])
