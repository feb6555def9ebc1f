"""One entry point for every planner and for loading a scene to plan on
(the ``plan`` command and tracking use both; ``docs/planning.md``)."""

import sys
import warnings

import numpy as np

from softarm_drake.errors import InputError
from softarm_drake.planning import kernel
from softarm_drake.planning.checkers import make_checker
from softarm_drake.planning.grid_astar import path_length, plan_astar
from softarm_drake.planning.ompl_planners import PLANNERS
from softarm_drake.planning.scene import load_scene

GRID_PLANNERS = ("astar", "astar-paper")
ALL_PLANNERS = GRID_PLANNERS + tuple(PLANNERS)


def check_planner(name: str) -> None:
    """InputError unless ``name`` is a planner."""
    if name not in ALL_PLANNERS:
        raise InputError(f"unknown planner {name!r}; choose from {', '.join(ALL_PLANNERS)}")


def load_checked_scene(path, checker: str = "auto"):
    """(scene, its checker: auto | analytic | drake) with valid start and
    goal, or InputError saying which is invalid and why. A thin alert margin
    is warned about on stderr."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scene = load_scene(path)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    checker = make_checker(scene, checker)
    for which, point in (("start", scene.start), ("goal", scene.goal)):
        code = int(checker.status(np.array(point))[0])
        if code != kernel.VALID:
            raise InputError(f"{which} {list(point)} m is invalid: {kernel.REASONS[code]}")
    return scene, checker


def plan_path(
    scene, planner: str, *, spacing=0.01, connectivity=26, smooth=True, time_limit=1.0, seed=0, checker=None
) -> dict:
    """Run one planner once with ``checker`` (default: :func:`make_checker`'s
    auto choice; OMPL planners build the same kind in their own process);
    returns a record with ``success``, ``waypoints`` (final),
    ``raw_waypoints``, lengths, times, validity checks, ``message``."""
    if planner not in ALL_PLANNERS:
        raise ValueError(f"unknown planner {planner!r}; choose from {', '.join(ALL_PLANNERS)}")
    if planner in GRID_PLANNERS:
        r = plan_astar(
            scene,
            spacing=spacing,
            connectivity=connectivity,
            smooth=smooth,
            mode="optimal" if planner == "astar" else "paper",
            checker=checker,
        )
        rec = {
            "planner": planner,
            "seed": seed,
            "success": r.success,
            "crashed": False,
            "waypoints": r.waypoints.tolist(),
            "raw_waypoints": r.raw_waypoints.tolist(),
            "planning_time_s": r.planning_time_s,
            "time_to_first_solution_s": r.planning_time_s if r.success else None,
            "validity_checks": r.validity_checks,
            "message": r.message,
            "details": r.details,
            "simplification_time_s": r.details.get("smoothing_time_s", 0.0),
        }
    else:
        from softarm_drake.planning.ompl_planners import run_isolated

        rec = run_isolated(scene, planner, [seed], time_limit, checker.kind if checker else "auto")[0]
        if rec.get("crashed"):
            rec["message"] = f"crashed: {rec.get('error')}"
        elif rec.get("success"):
            rec["message"] = f"path found ({rec['status']})"
        else:
            rec["message"] = f"no path found within {time_limit} s ({rec.get('status')})"
    if rec.get("success"):
        rec["length_m"] = path_length(rec["waypoints"])
        rec["raw_length_m"] = path_length(rec["raw_waypoints"])
    else:
        rec.setdefault("waypoints", [])
        rec.setdefault("raw_waypoints", [])
        rec["length_m"] = rec["raw_length_m"] = None
    return rec
