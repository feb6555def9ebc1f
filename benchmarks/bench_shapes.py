"""Shapes in planning: Drake-checker throughput, A* with each checker, a
``plan compare`` on a shapes scene, and tracking at the paper's pace.

    .venv/bin/python benchmarks/bench_shapes.py [--out out/benchmarks] [--no-compare] [--no-tracking]

Figures (docs/planning.md, docs/tracking.md):

* point checks per second of the Drake checker (batched SceneGraph queries,
  compiled culling) on 20,000 uniform random tips per scene, and on the
  tips culling cannot skip (the worst case: every one needs a query); the
  analytic kernel on the same points for scale;
* A* (optimal and paper mode, 10 mm grid, smoothed) on every shapes scene
  with the automatic checker, and with the Drake checker forced;
* ``python -m softarm_drake.plan compare --scene shapes_mixed --runs 3``
  (every default planner on the SDFormat scene, Drake checker): total time;
* tracking (``python -m softarm_drake.simulate --scenario
  paper_obstacle_tracking --scene S``) on the four acceptance scenes:
  duration, deviations, clearances.
"""

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from softarm_drake.planning import kernel  # noqa: E402
from softarm_drake.planning.checkers import DrakeChecker, make_checker, random_points  # noqa: E402
from softarm_drake.planning.grid_astar import plan_astar  # noqa: E402
from softarm_drake.planning.scene import load_scene  # noqa: E402

SHAPE_SCENES = (
    "shapes_sphere",
    "shapes_capsule",
    "shapes_cylinder",
    "shapes_tilted_box",
    "shapes_mesh",
    "shapes_mixed",
    "sphere_post_tilted",
)
TRACKING_SCENES = ("paper_scene", "two_obstacles", "narrow_passage", "sphere_post_tilted")


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def checker_rates(scene) -> dict:
    drake = DrakeChecker(scene)
    pts = random_points(scene, 20_000, seed=1)
    drake.status(pts[:200])  # compile the culling kernels
    drake.culled = drake.queries = 0
    t, _ = timed(lambda: drake.status(pts))
    need = kernel.cull_points(pts, drake._spheres, drake.l_lo, drake.l_hi) == 1
    hard = pts[need]
    t_hard, _ = timed(lambda: drake.collision_status(hard))
    out = {
        "drake_points_per_s": len(pts) / t,
        "drake_culled_fraction": drake.culled / len(pts),
        "drake_queries": drake.queries,
        "drake_uncullable_points_per_s": len(hard) / t_hard if len(hard) else None,
    }
    auto = make_checker(scene)
    if auto.kind == "analytic":
        auto.status(pts[:10])
        t, _ = timed(lambda: auto.status(pts))
        out["analytic_points_per_s"] = len(pts) / t
    return out


def astar_times(scene) -> dict:
    out = {}
    for kind in ("auto", "drake"):
        checker = make_checker(scene, kind)
        for mode in ("optimal", "paper"):
            t, r = timed(lambda: plan_astar(scene, spacing=0.01, mode=mode, checker=checker))  # noqa: B023
            out[f"{mode}_{checker.kind}"] = {
                "time_s": t,
                "success": r.success,
                "length_m": r.length_m,
                "expansions": r.details.get("expansions"),
                "validity_checks": r.validity_checks,
            }
    return out


def compare_time(out_dir: Path) -> dict:
    cmd = [sys.executable, "-m", "softarm_drake.plan", "compare", "--scene", "shapes_mixed", "--runs", "3"]
    cmd += ["--out", str(out_dir / "compare_shapes_mixed"), "--quiet"]
    t, proc = timed(lambda: subprocess.run(cmd, capture_output=True, text=True, cwd=REPO))
    if proc.returncode != 0:
        raise SystemExit(proc.stderr)
    summary = json.loads((out_dir / "compare_shapes_mixed" / "compare.json").read_text())
    return {
        "wall_time_s": t,
        "checker": summary["checker"],
        "planners": {
            p["name"]: {
                k: p[k]
                for k in (
                    "success_rate",
                    "time_to_first_solution_median_s",
                    "simplified_length_median_m",
                    "valid_drake",
                )
            }
            for p in summary["planners"]
        },
    }


def tracking_table(out_dir: Path) -> dict:
    rows = {}
    for name in TRACKING_SCENES:
        out = out_dir / f"tracking_{name}"
        cmd = [sys.executable, "-m", "softarm_drake.simulate", "--scenario", "paper_obstacle_tracking"]
        cmd += ["--scene", name, "--out", str(out), "--quiet"]
        t, proc = timed(lambda: subprocess.run(cmd, capture_output=True, text=True, cwd=REPO))  # noqa: B023
        if proc.returncode != 0:
            raise SystemExit(proc.stderr)
        s = json.loads((out / "summary.json").read_text())
        rows[name] = {
            k: s[k]
            for k in (
                "duration_s",
                "max_path_deviation_m",
                "rms_path_deviation_m",
                "final_error_m",
                "min_body_obstacle_distance_m",
                "min_tip_obstacle_distance_m",
                "time_in_alert_region_s",
                "contact",
                "planned_length_m",
            )
        }
        rows[name]["wall_time_s"] = t
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=REPO / "out" / "benchmarks")
    p.add_argument("--no-compare", action="store_true", help="skip the plan compare run")
    p.add_argument("--no-tracking", action="store_true", help="skip the tracking runs")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"checkers": {}, "astar": {}}
    for name in ("paper_scene", "two_obstacles", *SHAPE_SCENES):
        scene = load_scene(REPO / "planning" / f"{name}.yaml")
        result["checkers"][name] = checker_rates(scene)
        if name in SHAPE_SCENES:
            result["astar"][name] = astar_times(scene)
        print(name, json.dumps(result["checkers"][name]), flush=True)
    if not args.no_compare:
        result["compare_shapes_mixed"] = compare_time(args.out)
    if not args.no_tracking:
        result["tracking"] = tracking_table(args.out)
    (args.out / "shapes.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
