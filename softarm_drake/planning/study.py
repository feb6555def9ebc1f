"""Planner studies (``python -m softarm_drake.plan``, ``docs/planning.md``):
one planner run as a record, its path verified by every checker, the
per-planner summary and table of a comparison, and the checkpoints that let
an interrupted comparison resume with the same settings only."""

import dataclasses as dc
import hashlib
import json
import statistics
from pathlib import Path

import numpy as np

from softarm_drake.errors import InputError
from softarm_drake.io.outputs import to_jsonable
from softarm_drake.io.tables import fmt, markdown_table
from softarm_drake.planning import kernel


@dc.dataclass(frozen=True)
class PlanningSettings:
    """What a planner run depends on besides the scene, the planner and its seed."""

    spacing_m: float
    connectivity: int
    time_limit_s: float
    smooth: bool
    checker: str


def run_planner(scene, checker, name, settings: PlanningSettings, seed):
    """One run -> record dict (lengths, clearance, validity, ...)."""
    from softarm_drake.planning.api import plan_path

    return plan_path(
        scene,
        name,
        spacing=settings.spacing_m,
        connectivity=settings.connectivity,
        smooth=settings.smooth,
        time_limit=settings.time_limit_s,
        seed=seed,
        checker=checker,
    )


def path_verifiers(scene, checker) -> dict:
    """{kind: checker} every returned path is validated with, built once per
    command: the planning checker, the Drake one, and the analytic one where
    it covers the scene."""
    from softarm_drake.planning.checkers import AnalyticChecker, DrakeChecker
    from softarm_drake.planning.obstacles import analytic_uncovered

    out = {checker.kind: checker}
    if "drake" not in out:
        out["drake"] = DrakeChecker(scene)
    if "analytic" not in out and not analytic_uncovered(scene.parts()):
        out["analytic"] = AnalyticChecker(scene)
    return out


def finish_record(rec, scene, checker, clearance, verifiers):
    """Validity of the returned path by the planning checker and by the
    other one of ``verifiers`` (:func:`path_verifiers`; ``valid_analytic``
    is None where the analytic one does not cover the scene), and its
    clearance."""
    if not rec.get("success"):
        rec.update(valid=None, valid_drake=None, valid_analytic=None, min_clearance_m=None)
        return rec
    w = np.asarray(rec["waypoints"], dtype=float)
    code, seg = checker.path_status(w)
    rec["valid"] = code == kernel.VALID and np.allclose(w[0], scene.start) and np.allclose(w[-1], scene.goal)
    valid = {
        kind: rec["valid"] if other is checker else other.path_status(w)[0] == kernel.VALID
        for kind, other in verifiers.items()
    }
    rec["valid_drake"], rec["valid_analytic"] = valid["drake"], valid.get("analytic")
    rec["checker"] = checker.kind
    rec["min_clearance_m"] = clearance.path_clearance(w)
    rec["min_body_clearance_m"] = rec["min_clearance_m"] - scene.arm.outer_width_m / 2
    if not rec["valid"]:
        rec["message"] += f"; INVALID path: segment {seg}: {kernel.REASONS[code]}"
    return rec


def summarise(name, records, runs):
    ok = [r for r in records if r.get("success") and r.get("valid")]

    def med(key):
        vals = [r[key] for r in ok if r.get(key) is not None]
        return statistics.median(vals) if vals else None

    def spread(key):
        vals = sorted(r[key] for r in ok if r.get(key) is not None)
        if len(vals) < 2:
            return None
        q = np.percentile(vals, [25, 75])
        return float(q[1] - q[0])

    return {
        "name": name,
        "runs": runs,
        "successes": sum(bool(r.get("success")) for r in records),
        "valid_paths": len(ok),
        "success_rate": len(ok) / runs if runs else 0.0,
        "crashed": sum(bool(r.get("crashed")) for r in records),
        "invalid_paths": sum(bool(r.get("success")) and not r.get("valid") for r in records),
        "time_to_first_solution_median_s": med("time_to_first_solution_s"),
        "time_to_first_solution_iqr_s": spread("time_to_first_solution_s"),
        "planning_time_median_s": med("planning_time_s"),
        "raw_length_median_m": med("raw_length_m"),
        "simplified_length_median_m": med("length_m"),
        "simplified_length_iqr_m": spread("length_m"),
        "simplified_length_best_m": min((r["length_m"] for r in ok), default=None),
        "min_clearance_m": min((r["min_clearance_m"] for r in ok), default=None),
        "validity_checks_median": med("validity_checks"),
        "valid_drake": sum(bool(r.get("valid_drake")) for r in records),
        "valid_analytic": (
            None
            if any(r.get("success") and r.get("valid_analytic") is None for r in records)
            else sum(bool(r.get("valid_analytic")) for r in records)
        ),
        "errors": sorted({r["error"] for r in records if r.get("error")}),
    }


COMPARE_COLUMNS = (
    "planner",
    "success",
    "crashed",
    "first solution (median, IQR)",
    "raw length",
    "simplified length (median / best)",
    "min clearance",
    "validity checks",
    "valid by Drake / analytic",
)


def compare_markdown(scene_name, planners, time_limit, runs) -> str:
    rows = []
    for p in planners:
        first = fmt(p["time_to_first_solution_median_s"], unit=" s")
        if p["time_to_first_solution_iqr_s"] is not None:
            first += f" ± {p['time_to_first_solution_iqr_s']:.3f}"
        rows.append(
            [
                p["name"],
                f"{p['success_rate']:.0%}",
                p["crashed"],
                first,
                fmt(p["raw_length_median_m"], digits=4),
                " / ".join(
                    fmt(p[k], digits=4) for k in ("simplified_length_median_m", "simplified_length_best_m")
                ),
                fmt(p["min_clearance_m"], digits=1, scale=1e3, unit=" mm"),
                fmt(p["validity_checks_median"], digits=0),
                f"{p['valid_drake']}/{p['successes']} / "
                + ("n/a" if p["valid_analytic"] is None else f"{p['valid_analytic']}/{p['successes']}"),
            ]
        )
    intro = (
        f"Scene `{scene_name}`, {runs} runs per planner, OMPL time limit {time_limit} s; lengths in m.\n\n"
    )
    return intro + markdown_table(COMPARE_COLUMNS, rows)


def comparison_key(scene, settings: PlanningSettings) -> str:
    """A hash of everything that changes a comparison's runs: the scene's
    content (start, goal, obstacles, margin, bounds, arm), the grid, the time
    limit, smoothing, the OMPL planner table and the package version.
    Checkpoints of other settings are never mixed in."""
    from softarm_drake import __version__
    from softarm_drake.planning.ompl_planners import PLANNERS

    blob = json.dumps(
        to_jsonable(
            {
                "scene": {k: v for k, v in dc.asdict(scene).items() if k not in ("name", "description")},
                **dc.asdict(settings),
                "ompl_planners": PLANNERS,
                "version": __version__,
            }
        ),
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def read_checkpoints(partial: Path, key: str) -> dict:
    """The finished runs of an interrupted comparison with the same settings
    (its first line holds their key); InputError for another comparison's."""
    lines = partial.read_text().splitlines()
    try:
        header = json.loads(lines[0]) if lines else {}
    except json.JSONDecodeError:
        header = {}
    if header.get("settings_key") != key:
        raise InputError(
            f"--resume: {partial} holds runs of a comparison with other settings (scene content, spacing, "
            f"connectivity, time limit, smoothing or version differ: {header.get('settings') or 'unknown'}); "
            "rerun without --resume to start afresh"
        )
    done = {}
    for line in lines[1:]:
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut by the interruption
        done[(rec["planner"], rec["seed"])] = rec
    return done
