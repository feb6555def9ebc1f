"""Numeric CSV tables with a header, read with errors that name the problem
(:class:`~softarm_drake.errors.InputError`)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from softarm_drake.errors import InputError


def read_header(path) -> list[str]:
    """The CSV's header cells, stripped ([] for an empty file); the errors of
    :func:`read_columns` for a file that is not there or not text."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"data file not found: {path}")
    try:
        with path.open(newline="") as f:
            return [h.strip() for h in next(csv.reader(f), [])]
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a text CSV file ({exc})") from exc


def read_columns(path, columns, *, optional=(), hint: str = "", empty_is_nan: bool = False):
    """(data (n, k), header) of ``columns`` plus whichever of the
    ``optional`` groups the header has all of (each a sequence of names).

    Blank lines are skipped. A cell that is not a number is an error naming
    its line; an empty cell is NaN when ``empty_is_nan`` and an error
    otherwise. ``hint`` is added to the missing-column message."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"data file not found: {path}")
    try:
        with path.open(newline="") as f:
            reader = csv.reader(f)
            header = [h.strip() for h in next(reader, [])]
            missing = [c for c in columns if c not in header]
            if missing:
                raise InputError(
                    f"{path}: missing column(s) {', '.join(missing)}{hint}; the header is {header}"
                )
            cols = list(columns)
            for group in optional:
                have = [c in header for c in group]
                if any(have) and not all(have):
                    lacking = [c for c, h in zip(group, have, strict=True) if not h]
                    raise InputError(
                        f"{path}: give all of {', '.join(group)} or none; missing {', '.join(lacking)}"
                    )
                if all(have):
                    cols += list(group)
            idx = [header.index(c) for c in cols]
            rows = []
            for line, row in enumerate(reader, start=2):
                if not row or all(not c.strip() for c in row):
                    continue
                try:
                    rows.append([_number(row[i], empty_is_nan) for i in idx])
                except (ValueError, IndexError):
                    raise InputError(
                        f"{path}: line {line} is not {len(cols)} numbers ({','.join(cols)}): {row}"
                    ) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a text CSV file ({exc})") from exc
    return np.array(rows, dtype=float).reshape(-1, len(cols)), cols


def _number(cell: str, empty_is_nan: bool) -> float:
    if not cell.strip():
        if empty_is_nan:
            return float("nan")
        raise ValueError("empty cell")
    return float(cell)
