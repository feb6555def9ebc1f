"""What every run writes about its trials, whatever the task: the trajectory
CSV and the pressure extremes of a trial."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from softarm_drake.arm.params import CHANNELS
from softarm_drake.controllers.output_stage import REASON_TEXT

#: trajectory.csv columns (SI units, frame A)
TRAJECTORY_COLUMNS = (
    ["trial", "t_s"]
    + [f"measured_{a}_m" for a in "xyz"]
    + [f"true_{a}_m" for a in "xyz"]
    + [f"target_{a}_m" for a in "xyz"]
    + [f"command_{c}_pa" for c in CHANNELS]
    + [f"chamber_{c}_pa" for c in CHANNELS]
)


def write_trajectory_csv(path: Path, trials) -> None:
    """One row per logged sample of each of ``trials`` (TrialResult)."""
    with Path(path).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRAJECTORY_COLUMNS)
        for tr in trials:
            n = min(len(tr.t), len(tr.measured_tip), len(tr.command), len(tr.target))
            for i in range(n):
                row = [tr.trial, f"{tr.t[i]:.4f}"]
                for block in (tr.measured_tip, tr.true_tip, tr.target, tr.command, tr.chamber_pressure):
                    row += [f"{v:.6g}" for v in block[i]]
                w.writerow(row)


def _column(f, a, width: int):
    """Per-column f, NaN for a log with no samples (a rig lost at once)."""
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[0] == 0 or np.all(np.isnan(a)):
        return np.full(width, np.nan)
    return f(a, axis=0)


def pressure_summary(tr) -> dict:
    """Commanded and chamber pressure extremes of one trial (Pa, per channel)."""
    return {
        "max_pressure_pa": _column(np.nanmax, tr.chamber_pressure, 5),
        "max_command_pa": _column(np.nanmax, tr.command, 5),
        "min_chamber_pressure_pa": _column(np.nanmin, tr.chamber_pressure, 5),
    }


def vent_reason(tr) -> str | None:
    """Why a trial vented (the station's fault first, then the safety
    system's trip, then the controller's reason), None if it did not."""
    if not tr.vented:
        return None
    if tr.link_fault or tr.safety_trip:
        return tr.link_fault or tr.safety_trip
    return REASON_TEXT.get(tr.vent_reason, str(tr.vent_reason))
