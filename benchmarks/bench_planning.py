"""Planning speed: A* (both modes) at 10 mm and 2 mm on the paper's
scene, validity checks per second (analytic vs Drake), and the same
checks and an A* search on an arm with a learnt tip correction (the one
fitted to the Cosserat rod, its coefficients rounded: every check inverts
the corrected map).

    .venv/bin/python benchmarks/bench_planning.py [--out out/benchmarks]

OMPL figures come from ``python -m softarm_drake.plan compare --scene
planning/paper_scene.yaml --runs 5`` (compare.md). Times are warm (numba's
compiled code loaded from its cache by a first call).
"""

import argparse
import dataclasses as dc
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from softarm_drake.planning.checkers import AnalyticChecker, DrakeChecker, random_points  # noqa: E402
from softarm_drake.planning.grid_astar import plan_astar  # noqa: E402
from softarm_drake.planning.scene import load_scene  # noqa: E402
from tests.corrections import cosserat_rod_correction  # noqa: E402


def best_of(fn, n=3):
    best, out = float("inf"), None
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=REPO / "out" / "benchmarks")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    scene = load_scene(REPO / "planning" / "paper_scene.yaml")
    plan_astar(scene, spacing=0.05)  # load the compiled kernel
    rows = {}
    for mode in ("optimal", "paper"):
        for spacing in (0.01, 0.002):
            t, r = best_of(lambda: plan_astar(scene, spacing=spacing, mode=mode, smooth=False))  # noqa: B023
            rows[f"astar_{mode}_{spacing}"] = {
                "time_s": t,
                "search_time_s": r.details["search_time_s"],
                "expansions": r.details["expansions"],
                "raw_length_m": r.raw_length_m,
                "validity_checks": r.validity_checks,
            }
    smooth = plan_astar(scene, spacing=0.01)
    rows["astar_optimal_0.01_smoothed_length_m"] = smooth.length_m
    analytic = AnalyticChecker(scene)
    pts = random_points(scene, 2_000_000, seed=1)
    analytic.status(pts[:10])
    t, _ = best_of(lambda: analytic.status(pts))
    rows["analytic_points_per_s"] = len(pts) / t
    drake = DrakeChecker(scene)
    few = pts[:5000]
    t, _ = best_of(lambda: drake.collision_status(few), 1)
    rows["drake_points_per_s"] = len(few) / t
    rod = cosserat_rod_correction()
    corrected = dc.replace(scene, arm=dc.replace(scene.arm, tip_correction=rod))
    checker = AnalyticChecker(corrected)
    few = pts[:200_000]
    checker.status(few[:10])
    t, _ = best_of(lambda: checker.status(few))
    rows["corrected_arm_points_per_s"] = len(few) / t
    for spacing in (0.02, 0.01):
        t, r = best_of(lambda: plan_astar(corrected, spacing=spacing, smooth=False), 1)  # noqa: B023
        rows[f"corrected_arm_astar_optimal_{spacing}"] = {
            "time_s": t,
            "success": r.success,
            "expansions": r.details["expansions"],
            "validity_checks": r.validity_checks,
        }
    (args.out / "planning.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
