"""Planner-comparison results in OMPL's benchmark log format, converted to
the SQLite database Planner Arena (http://plannerarena.org) opens, with
OMPL's own converter (``ompl._benchmark_statistics.readBenchmarkLog``).

We write the log ourselves (rather than running ``ompl::tools::Benchmark``)
because every planner runs in an isolated process and the A* planners are
not OMPL planners; the converter then guarantees the database layout.
"""

import contextlib
import io
import math
import platform
import time
from pathlib import Path

#: run properties: (log name, SQL type, key in our run records)
PROPERTIES = (
    ("time", "REAL", "planning_time_s"),
    ("solved", "BOOLEAN", "success"),
    ("approximate solution", "BOOLEAN", None),
    ("solution length", "REAL", "raw_length_m"),
    ("simplified solution length", "REAL", "length_m"),
    ("simplification time", "REAL", "simplification_time_s"),
    ("time to first solution", "REAL", "time_to_first_solution_s"),
    ("min clearance", "REAL", "min_clearance_m"),
    ("validity checks", "INTEGER", "validity_checks"),
    ("crashed", "BOOLEAN", "crashed"),
    ("correct solution", "BOOLEAN", "valid"),
)


def _fmt(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return "nan" if not math.isfinite(value) else repr(value)
    return str(value)


def write_log(
    path: Path,
    *,
    experiment: str,
    setup: str,
    time_limit: float,
    runs: int,
    total_time: float,
    planners: dict,
    seed: int = 0,
) -> None:
    """``planners``: name -> list of run records (dicts)."""
    lines = [
        "OMPL version 2.0.1",
        f"Experiment {experiment}",
        "0 experiment properties",
        f"Running on {platform.node() or 'localhost'}",
        f"Starting at {time.strftime('%Y-%m-%d %H:%M:%S')}",
        "<<<|",
        setup.rstrip(),
        "|>>>",
        "<<<|",
        f"{platform.processor() or platform.machine()}",
        "|>>>",
        f"{seed} is the random seed",
        f"{time_limit} seconds per run",
        "0 MB per run",
        f"{runs} runs per planner",
        f"{total_time} seconds spent to collect the data",
        "0 enum types",
        f"{len(planners)} planners",
    ]
    for name, records in planners.items():
        lines += [name, "0 common properties", f"{len(PROPERTIES)} properties for each run"]
        lines += [f"{prop} {kind}" for prop, kind, _ in PROPERTIES]
        lines.append(f"{len(records)} runs")
        for rec in records:
            values = [False if key is None else rec.get(key) for _, _, key in PROPERTIES]
            lines.append("".join(f"{_fmt(v)}; " for v in values))
        lines.append(".")
    path.write_text("\n".join(lines) + "\n")


def log_to_sqlite(log_path: Path, db_path: Path) -> None:
    """Convert with OMPL's benchmark-statistics module (Planner Arena layout)."""
    from ompl import _benchmark_statistics as stats

    if db_path.exists():
        db_path.unlink()
    with contextlib.redirect_stdout(io.StringIO()):
        stats.readBenchmarkLog(str(db_path), [str(log_path)], False)
        stats.computeViews(str(db_path), False)
