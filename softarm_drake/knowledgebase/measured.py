"""A completed run's learnt outputs into the knowledge database
(``knowledge add RUN_DIR DB``; ``docs/knowledge.md``, "Learning from the arm").

A control-test run directory (``simulate``'s ``--out``, against the simulated
station or the rig) holds what it learnt on the arm in front of it: the
commands of its last trial, on the log grid, in ``trajectory.csv``, with the
scenario it ran (``scenario.yaml``: its target and control timing) and its
summary. The database stores, per point, the channel set-points of the first
``steps`` control updates of a trial; :func:`measured_outputs` takes the same
from the run (the command in effect after each update), and :func:`add_run`
writes the database again with that entry among its measured ones, marked
with where it came from. A run that vented, a tracking run, a run whose
control timing differs from the database's, or a target outside its grid is
refused (exit 2).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from softarm_drake.arm.params import CHANNELS
from softarm_drake.errors import InputError


def _read_run(run_dir: Path):
    from softarm_drake.config.scenario import scenario_from_text

    run_dir = Path(run_dir)
    need = {name: run_dir / name for name in ("summary.json", "scenario.yaml", "trajectory.csv")}
    missing = [n for n, p in need.items() if not p.is_file()]
    if missing:
        raise InputError(f"{run_dir}: not a run directory of simulate (no {', '.join(missing)})")
    try:
        summary = json.loads(need["summary.json"].read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{need['summary.json']}: not JSON ({exc})") from exc
    scenario = scenario_from_text(need["scenario.yaml"].read_text(), str(need["scenario.yaml"]))
    if scenario.tracking is not None or "trials" not in summary:
        raise InputError(f"{run_dir}: a tracking run; only a control-test run has a target to store")
    with need["trajectory.csv"].open() as f:
        rows = list(csv.DictReader(f))
    return summary, scenario, rows


def measured_outputs(rows, trial: int, *, period_s: float, offset_s: float, steps: int) -> np.ndarray:
    """(steps, 5) the set-points in effect after each of the first ``steps``
    control updates of ``trial`` (the first log row after each update)."""
    mine = [r for r in rows if int(r["trial"]) == trial]
    t = np.array([float(r["t_s"]) for r in mine])
    cmd = np.array([[float(r[f"command_{c}_pa"]) for c in CHANNELS] for r in mine])
    out = np.zeros((steps, 5))
    for k in range(steps):
        tk = offset_s + k * period_s
        after = np.flatnonzero((t > tk + 1e-9) & (t <= tk + period_s + 1e-9))
        if not len(after):
            raise InputError(
                f"trial {trial} of the run has no logged command after control update {k} (t = {tk:.3f} s)"
            )
        out[k] = cmd[after[0]]
    return out


def add_run(run_dir, db_path, out_path=None, *, trial: int | None = None) -> dict:
    """Add ``run_dir``'s learnt outputs to the database ``db_path`` (written
    to ``out_path``, default in place, atomically); returns the entry."""
    from softarm_drake.knowledgebase.store import SAME_TARGET_M, KnowledgeStore, write_store

    summary, scenario, rows = _read_run(Path(run_dir))
    store = KnowledgeStore(db_path)
    trials = {int(r["trial"]) for r in rows}
    if trial is None:
        trial = max(trials)
    if trial not in trials:
        raise InputError(f"trajectory.csv holds trials {sorted(trials)}, not trial {trial}")
    done = {t["trial"]: t for t in summary["trials"]}
    if trial in done and done[trial].get("vented"):
        raise InputError(
            f"trial {trial} of {run_dir} vented ({done[trial].get('vent_reason')}); nothing learnt"
        )
    c = scenario.controller
    for what, mine, theirs in (
        ("controller period", c.period_s, store.header.get("step_period_s")),
        ("controller offset", c.offset_s, store.header.get("step_offset_s")),
    ):
        if theirs is not None and abs(mine - theirs) > 1e-12:
            raise InputError(f"the run's {what} {mine} s differs from the database's {theirs} s")
    steps = int(store.header["data_shape"][1])
    target = np.asarray(scenario.task.target_m, dtype=float)
    store.nearest(target)  # InputError outside the grid
    outputs = measured_outputs(rows, trial, period_s=c.period_s, offset_s=c.offset_s, steps=steps)
    entry = {
        "target_m": [float(v) for v in target],
        "run": str(Path(run_dir).resolve()),
        "station": summary.get("station"),
        "scenario": summary.get("scenario"),
        "trial": trial,
        "trials_learnt": len(summary["trials"]),
        "rmse_m": done.get(trial, {}).get("measured_rmse_m"),
        "steps": steps,
    }
    entries, data = list(store.measured_entries), list(store.measured)
    keep = [
        i for i, e in enumerate(entries) if np.linalg.norm(np.array(e["target_m"]) - target) > SAME_TARGET_M
    ]
    replaced = len(entries) - len(keep)
    entries = [entries[i] for i in keep] + [entry]
    data = [data[i] for i in keep] + [np.clip(np.round(outputs), 0, 65535).astype(np.uint16)]
    write_store(  # the layout keys of the old header are written anew
        Path(out_path or db_path),
        dict(store.header, measured=entries),
        np.asarray(store.flags),
        np.asarray(store.data),
        measured=np.array(data, dtype=np.uint16),
    )
    return {**entry, "replaced": replaced, "measured_entries": len(entries), "file": str(out_path or db_path)}
