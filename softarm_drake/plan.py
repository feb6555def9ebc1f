"""Obstacle-avoiding tip paths: the paper's A*, an optimal A* and OMPL planners.

    python -m softarm_drake.plan --scene FILE [--planner NAME] ...
    python -m softarm_drake.plan compare --scene FILE [--runs N] ...

Exit codes: 0 path found, 1 no path (the JSON says why), 2 bad input (start
or goal invalid, unknown key, NaN ...), 3 the planner process crashed.
"""

import argparse
import json
import math
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from softarm_drake.errors import EXIT_FAULT, EXIT_NO_SOLUTION, EXIT_OK, InputError, cli_main
from softarm_drake.io.outputs import atomic_output_dir, to_jsonable, write_json
from softarm_drake.planning import kernel
from softarm_drake.planning.api import ALL_PLANNERS, GRID_PLANNERS
from softarm_drake.planning.ompl_planners import REQUIRED
from softarm_drake.planning.scene import load_scene

REPO = Path(__file__).resolve().parents[1]
COMPARE_DEFAULT = GRID_PLANNERS + REQUIRED + ("aorrtc",)

EXAMPLES = """examples:
  python -m softarm_drake.plan --scene planning/paper_scene.yaml                   # optimal A*, 10 mm grid
  python -m softarm_drake.plan --scene planning/paper_scene.yaml --planner astar-paper
  python -m softarm_drake.plan --scene planning/paper_scene.yaml --spacing 0.002
  python -m softarm_drake.plan --scene planning/narrow_passage.yaml --planner bitstar --time-limit 2
  python -m softarm_drake.plan compare --scene planning/paper_scene.yaml --runs 5
"""


def _common(p):
    p.add_argument("--scene", type=Path, required=True, help="scene YAML (planning/*.yaml)")
    p.add_argument("--spacing", type=float, default=0.01, help="A* grid spacing in metres (default 0.01)")
    p.add_argument("--connectivity", type=int, default=26, choices=(6, 18, 26), help="A* grid connectivity")
    p.add_argument("--time-limit", type=float, default=1.0, help="OMPL planning time per run, seconds")
    p.add_argument("--no-smooth", action="store_true", help="report the raw A* grid path only")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def build_parsers():
    plan = argparse.ArgumentParser(
        prog="python -m softarm_drake.plan",
        description="Plan an obstacle-avoiding tip path for the soft arm (frame A, metres). "
        "Validity per SPEC §8.2: alert regions, PEA1/PEA2 central axes (eq. 6), reachable workspace.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(plan)
    plan.add_argument("--planner", default="astar", help=f"one of {', '.join(ALL_PLANNERS)}")
    plan.add_argument("--seed", type=int, default=0, help="seed for OMPL planners")
    plan.add_argument("--out", type=Path, default=Path("out/plan"), help="output directory")
    plan.add_argument("--meshcat", action="store_true", help="show the result in a live Meshcat (localhost)")
    plan.add_argument("--meshcat-host", default="localhost", help="Meshcat interface (default localhost)")
    compare = argparse.ArgumentParser(
        prog="python -m softarm_drake.plan compare",
        description="Run every planner on one scene, N seeds each; writes compare.json, compare.md, "
        "box plots and an SQLite database for Planner Arena.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(compare)
    compare.add_argument("--runs", type=int, default=5, help="seeds per planner (default 5)")
    compare.add_argument(
        "--planners", default=",".join(COMPARE_DEFAULT), help="comma-separated planner names"
    )
    compare.add_argument("--out", type=Path, default=Path("out/plan_compare"), help="output directory")
    compare.add_argument(
        "--resume", action="store_true", help="reuse the runs an interrupted comparison finished"
    )
    return plan, compare


def check_args(args) -> None:
    for name in ("spacing", "time_limit"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"--{name.replace('_', '-')} must be a positive number, got {v}")
    if args.spacing < 5e-4:
        raise InputError(f"--spacing {args.spacing} m is finer than 0.5 mm: choose at least 0.0005")


def load_checked_scene(path: Path):
    """Scene with valid start and goal, or InputError saying which and why."""
    from softarm_drake.planning.checkers import AnalyticChecker

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scene = load_scene(path)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    checker = AnalyticChecker(scene)
    for which, point in (("start", scene.start), ("goal", scene.goal)):
        code = int(checker.status(np.array(point))[0])
        if code != kernel.VALID:
            raise InputError(f"{which} {list(point)} m is invalid: {kernel.REASONS[code]}")
    return scene, checker


def run_planner(scene, checker, name, args, seed):
    """One run -> record dict (lengths, clearance, validity, ...)."""
    from softarm_drake.planning.api import plan_path

    return plan_path(
        scene,
        name,
        spacing=args.spacing,
        connectivity=args.connectivity,
        smooth=not args.no_smooth,
        time_limit=args.time_limit,
        seed=seed,
        checker=checker,
    )


def finish_record(rec, scene, checker, clearance):
    """Validity of the returned path by both checkers and its clearance."""
    from softarm_drake.planning.checkers import DrakeChecker
    from softarm_drake.planning.grid_astar import densify

    if not rec.get("success"):
        rec.update(valid=None, valid_drake=None, min_clearance_m=None)
        return rec
    w = np.asarray(rec["waypoints"], dtype=float)
    code, seg = checker.path_status(w)
    rec["valid"] = code == kernel.VALID and np.allclose(w[0], scene.start) and np.allclose(w[-1], scene.goal)
    drake = DrakeChecker(scene)
    dense = densify(w, scene.motion_resolution_m)
    rec["valid_drake"] = bool(np.all(drake.collision_status(dense) == 0))
    rec["min_clearance_m"] = clearance.path_clearance(w)
    rec["min_body_clearance_m"] = rec["min_clearance_m"] - scene.arm.outer_width_m / 2
    if not rec["valid"]:
        rec["message"] += f"; INVALID path: segment {seg}: {kernel.REASONS[code]}"
    return rec


@cli_main
def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    plan_parser, compare_parser = build_parsers()
    if argv and argv[0] == "compare":
        return compare_main(compare_parser.parse_args(argv[1:]))
    args = plan_parser.parse_args(argv)
    check_args(args)
    if args.planner not in ALL_PLANNERS:
        raise InputError(f"unknown planner {args.planner!r}; choose from {', '.join(ALL_PLANNERS)}")
    scene, checker = load_checked_scene(args.scene)
    from softarm_drake.planning.clearance import ClearanceQuery
    from softarm_drake.planning.viz import plot_plan

    rec = run_planner(scene, checker, args.planner, args, args.seed)
    rec = finish_record(rec, scene, checker, ClearanceQuery(scene))
    summary = {
        "scene": scene.name,
        "scene_file": str(args.scene),
        "planner": args.planner,
        "success": bool(rec.get("success")),
        "waypoints_m": rec["waypoints"],
        "raw_waypoints_m": rec["raw_waypoints"],
        "length_m": rec["length_m"],
        "raw_length_m": rec["raw_length_m"],
        "min_clearance_m": rec.get("min_clearance_m"),
        "min_body_clearance_m": rec.get("min_body_clearance_m"),
        "planning_time_s": rec.get("planning_time_s"),
        "time_to_first_solution_s": rec.get("time_to_first_solution_s"),
        "validity_checks": rec.get("validity_checks"),
        "valid_analytic": rec.get("valid"),
        "valid_drake": rec.get("valid_drake"),
        "crashed": bool(rec.get("crashed")),
        "message": rec["message"],
        "settings": {
            "spacing_m": args.spacing,
            "connectivity": args.connectivity,
            "time_limit_s": args.time_limit,
            "seed": args.seed,
            "smooth": not args.no_smooth,
            "alert_margin_m": scene.alert_margin,
            "motion_resolution_m": scene.motion_resolution_m,
        },
        "details": rec.get("details", {}),
    }
    with atomic_output_dir(args.out) as out:
        write_json(out / "plan.json", summary)
        paths = (
            {f"{args.planner} (raw)": rec["raw_waypoints"]}
            if rec["raw_waypoints"] != rec["waypoints"]
            else {}
        )
        paths[args.planner] = rec["waypoints"]
        plot_plan(out / "plan.png", scene, paths, f"{scene.name}: {args.planner} — {rec['message']}")
        _write_meshcat(out / "plan.html", scene, paths, live=args.meshcat, host=args.meshcat_host)
    if not args.quiet:
        length = f"{rec['length_m']:.4f} m" if rec["length_m"] is not None else "-"
        print(f"{args.planner}: {rec['message']}; length {length}")
        print(f"wrote {args.out}/plan.json, plan.png, plan.html")
    if rec.get("crashed"):
        return EXIT_FAULT
    return EXIT_OK if rec.get("success") else EXIT_NO_SOLUTION


def _write_meshcat(path, scene, paths, live=False, host="localhost"):
    from softarm_drake.io.outputs import atomic_write_file
    from softarm_drake.planning.viz import show_in_meshcat
    from softarm_drake.viz.meshcat_viz import make_meshcat

    meshcat = make_meshcat(host if live else "localhost", quiet=not live)
    show_in_meshcat(meshcat, scene, paths)
    atomic_write_file(path, meshcat.StaticHtml())
    if live:
        print(f"Meshcat: {meshcat.web_url()}")
        if sys.stdin.isatty():
            input("press Enter to exit ")


def _summarise(name, records, runs):
    ok = [r for r in records if r.get("success") and r.get("valid")]

    def med(key):  # noqa: E306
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
        "errors": sorted({r["error"] for r in records if r.get("error")}),
    }


def _fmt(v, unit="", scale=1.0, digits=3):
    if v is None:
        return "-"
    return f"{v * scale:.{digits}f}{unit}"


def compare_markdown(scene_name, planners, time_limit, runs) -> str:
    lines = [
        f"Scene `{scene_name}`, {runs} runs per planner, OMPL time limit {time_limit} s; lengths in metres.",
        "",
        "| planner | success | crashed | first solution (median, IQR) | raw length | simplified length "
        "(median / best) | min clearance | validity checks |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in planners:
        first = _fmt(p["time_to_first_solution_median_s"], " s", 1, 3)
        if p["time_to_first_solution_iqr_s"] is not None:
            first += f" ± {p['time_to_first_solution_iqr_s']:.3f}"
        raw = _fmt(p["raw_length_median_m"], "", 1, 4)
        simplified = _fmt(p["simplified_length_median_m"], "", 1, 4)
        best = _fmt(p["simplified_length_best_m"], "", 1, 4)
        clearance = _fmt(p["min_clearance_m"], " mm", 1e3, 1)
        checks = _fmt(p["validity_checks_median"], "", 1, 0)
        lines.append(
            f"| {p['name']} | {p['success_rate']:.0%} | {p['crashed']} | {first} | {raw} | "
            f"{simplified} / {best} | {clearance} | {checks} |"
        )
    return "\n".join(lines) + "\n"


def compare_main(args) -> int:
    check_args(args)
    if args.runs < 1:
        raise InputError(f"--runs must be >= 1, got {args.runs}")
    names = [n.strip() for n in args.planners.split(",") if n.strip()]
    unknown = [n for n in names if n not in ALL_PLANNERS]
    if unknown or not names:
        raise InputError(f"unknown planner(s) {unknown}; choose from {', '.join(ALL_PLANNERS)}")
    scene, checker = load_checked_scene(args.scene)
    from softarm_drake.planning.benchmark_log import log_to_sqlite, write_log
    from softarm_drake.planning.clearance import ClearanceQuery
    from softarm_drake.planning.compare_plots import plot_compare

    clearance = ClearanceQuery(scene)
    partial = args.out.with_name(f".{args.out.name}.partial.jsonl")
    done = {}
    if args.resume and partial.exists():
        for line in partial.read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut by the interruption
            done[(rec["planner"], rec["seed"])] = rec
    elif partial.exists():
        partial.unlink()
    jobs = [(n, s) for n in names for s in range(args.runs)]
    t0 = time.perf_counter()
    from tqdm import tqdm

    with tqdm(total=len(jobs), unit="run", desc="compare", disable=args.quiet, file=sys.stderr) as bar:
        bar.update(sum(1 for j in jobs if j in done))
        for name, seed in jobs:
            if (name, seed) in done:
                continue
            bar.set_postfix_str(f"{name} seed {seed}")
            rec = finish_record(run_planner(scene, checker, name, args, seed), scene, checker, clearance)
            done[(name, seed)] = rec
            with partial.open("a") as f:
                f.write(json.dumps(to_jsonable(rec)) + "\n")
            bar.update(1)
    total = time.perf_counter() - t0
    records = {n: [done[(n, s)] for s in range(args.runs)] for n in names}
    planners = [_summarise(n, records[n], args.runs) for n in names]
    summary = {
        "scene": scene.name,
        "scene_file": str(args.scene),
        "runs": args.runs,
        "time_limit_s": args.time_limit,
        "spacing_m": args.spacing,
        "connectivity": args.connectivity,
        "planners": planners,
        "total_time_s": total,
    }
    with atomic_output_dir(args.out) as out:
        write_json(out / "compare.json", summary)
        write_json(out / "runs.json", {n: records[n] for n in names})
        (out / "compare.md").write_text(compare_markdown(scene.name, planners, args.time_limit, args.runs))
        setup = f"scene {scene.name}: start {scene.start}, goal {scene.goal}, margin {scene.alert_margin} m"
        write_log(
            out / "benchmark.log",
            experiment=f"softarm {scene.name}",
            setup=setup,
            time_limit=args.time_limit,
            runs=args.runs,
            total_time=total,
            planners=records,
        )
        log_to_sqlite(out / "benchmark.log", out / "planner_arena.db")
        plot_compare(out, scene, records)
        best = {}
        for n in names:
            ok = [r for r in records[n] if r.get("valid")]
            if ok:
                best[n] = min(ok, key=lambda r: r["length_m"])["waypoints"]
        _write_meshcat(out / "compare.html", scene, best)
    partial.unlink(missing_ok=True)
    if not args.quiet:
        print(compare_markdown(scene.name, planners, args.time_limit, args.runs))
        print(
            f"wrote {args.out}/compare.json, compare.md, runs.json, compare_*.png, "
            f"benchmark.log, planner_arena.db, compare.html ({total:.0f} s)"
        )
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
