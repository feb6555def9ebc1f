"""The one table format of every command's printed and written tables."""

from __future__ import annotations

import math


def fmt(value, *, digits: int = 3, scale: float = 1.0, unit: str = "", missing: str = "-") -> str:
    """A number for a table: scaled, fixed digits, unit; ``missing`` for None/NaN."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return missing
    return f"{value * scale:.{digits}f}{unit}"


def sig(value, *, digits: int = 4, missing: str = "—") -> str:
    """A number to ``digits`` significant figures (scientific outside 1e-3..1e5)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return missing
    if isinstance(value, float):
        if value == 0:
            return "0"
        return f"{value:.{digits}g}" if 1e-3 <= abs(value) < 1e5 else f"{value:.{digits - 1}e}"
    return str(value)


def markdown_table(columns, rows) -> str:
    """A Markdown table of ``rows`` (lists of cells, already formatted)."""
    lines = ["| " + " | ".join(map(str, columns)) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
    return "\n".join(lines) + "\n"
