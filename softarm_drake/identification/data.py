"""Identification records: CSV ``t,u,y`` (s, Pa, m) with a header."""

import csv
import dataclasses as dc
from pathlib import Path

import numpy as np

from softarm_drake.errors import InputError
from softarm_drake.io.csvfile import read_columns

COLUMNS = ("t", "u", "y")

#: fewest samples we identify from (each half must hold well over the orders)
MIN_SAMPLES = 100


@dc.dataclass
class Record:
    """One input, one output, uniformly sampled."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.t)))


def validate_record(t, u, y, source: str = "data") -> Record:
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
    return Record(t, u, y)


def read_csv(path: Path) -> Record:
    data, _ = read_columns(path, COLUMNS, hint=" (the header must name t,u,y: s, Pa, m)")
    return validate_record(data[:, 0], data[:, 1], data[:, 2], str(path))


def write_csv(path: Path, rec: Record) -> None:
    with Path(path).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for row in zip(rec.t, rec.u, rec.y, strict=True):
            w.writerow([f"{row[0]:.6f}", f"{row[1]:.3f}", f"{row[2]:.9f}"])
