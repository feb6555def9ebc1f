"""Obstacle-avoiding tip paths: the paper's A*, an optimal A* and OMPL
planners (``docs/planning.md``).

    python -m softarm_drake.plan [path] --scene FILE|NAME [--planner NAME] ...
    python -m softarm_drake.plan compare --scene FILE|NAME [--runs N] [--resume] ...

``path`` is the default sub-command (``plan --scene X`` = ``plan path --scene X``).
Exit codes: 0 path found, 1 no path (the JSON says why), 2 bad input (start
or goal invalid, unknown key, NaN ...), 3 the planner process crashed.
"""

import dataclasses as dc
import json
import math
import time

from softarm_drake import cli
from softarm_drake.errors import EXIT_FAULT, EXIT_NO_SOLUTION, EXIT_OK, InputError
from softarm_drake.io.outputs import atomic_output_dir, to_jsonable, write_json
from softarm_drake.io.tables import fmt
from softarm_drake.planning.api import ALL_PLANNERS, GRID_PLANNERS, check_planner, load_checked_scene
from softarm_drake.planning.checkers import CHECKERS
from softarm_drake.planning.ompl_planners import REQUIRED
from softarm_drake.planning.study import (
    PlanningSettings,
    compare_markdown,
    comparison_key,
    finish_record,
    path_verifiers,
    read_checkpoints,
    run_planner,
    summarise,
)

COMPARE_DEFAULT = GRID_PLANNERS + REQUIRED + ("aorrtc",)
SUBCOMMANDS = ("path", "compare")

EXAMPLES = """\
  python -m softarm_drake.plan --scene paper_scene                        # optimal A*, 10 mm grid
  python -m softarm_drake.plan --scene paper_scene --planner astar-paper
  python -m softarm_drake.plan --scene paper_scene --spacing 0.002
  python -m softarm_drake.plan --scene narrow_passage --planner bitstar --time-limit 2
  python -m softarm_drake.plan --scene my_lab/scene.yaml --meshcat
  python -m softarm_drake.plan --scene shapes_mixed --checker drake     # Drake queries in the search
  python -m softarm_drake.plan compare --scene paper_scene --runs 5 [--resume]
"""


def _common(p):
    cli.add_scenario(p, None, kind="scene", required=True)
    p.add_argument("--spacing", type=float, default=0.01, help="A* grid spacing in metres (default 0.01)")
    p.add_argument("--connectivity", type=int, default=26, choices=(6, 18, 26), help="A* grid connectivity")
    p.add_argument("--time-limit", type=float, default=1.0, help="OMPL planning time per run, seconds")
    p.add_argument("--no-smooth", action="store_true", help="report the raw A* grid path only")
    p.add_argument(
        "--checker",
        default="auto",
        choices=CHECKERS,
        help="validity checker: analytic (compiled: boxes, spheres, capsules), drake (SceneGraph "
        "queries: every shape) or auto (analytic when it covers the scene; default)",
    )


def build_parser():
    top = cli.parser(
        "plan",
        "Plan an obstacle-avoiding tip path for the soft arm (frame A, metres): alert regions, PEA1 and "
        "PEA2 central axes (eq. 6), reachable workspace.",
        EXAMPLES,
    )
    sub = top.add_subparsers(dest="command", required=True, metavar="{path,compare}")
    path = sub.add_parser(
        "path", help="plan one path (the default)", epilog=top.epilog, formatter_class=top.formatter_class
    )
    _common(path)
    path.add_argument("--planner", default="astar", help=f"one of {', '.join(ALL_PLANNERS)}")
    path.add_argument("--seed", type=int, default=0, help="seed for OMPL planners")
    cli.add_outputs(path, "out/plan")
    cli.add_meshcat(path)
    compare = sub.add_parser(
        "compare",
        help="every planner on one scene, N seeds each: tables, box plots, a Planner Arena database",
        epilog=top.epilog,
        formatter_class=top.formatter_class,
    )
    _common(compare)
    compare.add_argument("--runs", type=int, default=5, help="seeds per planner (default 5)")
    compare.add_argument(
        "--planners", default=",".join(COMPARE_DEFAULT), help="comma-separated planner names"
    )
    cli.add_outputs(compare, "out/plan_compare")
    compare.add_argument(
        "--resume",
        action="store_true",
        help="reuse the runs an interrupted comparison with the same settings finished",
    )
    return top


def check_args(args) -> None:
    for name in ("spacing", "time_limit"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"--{name.replace('_', '-')} must be a positive number, got {v}")
    if args.spacing < 5e-4:
        raise InputError(f"--spacing {args.spacing} m is finer than 0.5 mm: choose at least 0.0005")


def load_scene_arg(args):
    """(scene, checker, scene file) of ``--scene`` (InputError if invalid)."""
    path = cli.resolve_file("scene", args.scene)
    scene, checker = load_checked_scene(path, args.checker)
    return scene, checker, path


def path_main(args) -> int:
    check_args(args)
    check_planner(args.planner)
    scene, checker, scene_file = load_scene_arg(args)
    from softarm_drake.planning.clearance import ClearanceQuery
    from softarm_drake.planning.viz import plot_plan

    rec = run_planner(scene, checker, args.planner, planning_settings(args), args.seed)
    rec = finish_record(rec, scene, checker, ClearanceQuery(scene), path_verifiers(scene, checker))
    summary = {
        "scene": scene.name,
        "scene_file": str(scene_file),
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
        "valid": rec.get("valid"),
        "checker": checker.kind,
        "valid_analytic": rec.get("valid_analytic"),
        "valid_drake": rec.get("valid_drake"),
        "crashed": bool(rec.get("crashed")),
        "message": rec["message"],
        "settings": {
            **dc.asdict(planning_settings(args)),
            "seed": args.seed,
            "alert_margin_m": scene.alert_margin,
            "motion_resolution_m": scene.motion_resolution_m,
        },
        "details": rec.get("details", {}),
    }
    meshcat = cli.start_meshcat(args)
    with atomic_output_dir(args.out) as out:
        write_json(out / "plan.json", summary)
        paths = (
            {f"{args.planner} (raw)": rec["raw_waypoints"]}
            if rec["raw_waypoints"] != rec["waypoints"]
            else {}
        )
        paths[args.planner] = rec["waypoints"]
        plot_plan(out / "plan.png", scene, paths, f"{scene.name}: {args.planner} — {rec['message']}")
        write_meshcat_page(out / "plan.html", scene, paths, meshcat)
    if not args.quiet:
        print(f"{args.planner}: {rec['message']}; length {fmt(rec['length_m'], digits=4, unit=' m')}")
        print(f"wrote {args.out}/plan.json, plan.png, plan.html")
    cli.keep_meshcat_open(meshcat)
    if rec.get("crashed"):
        return EXIT_FAULT
    return EXIT_OK if rec.get("success") else EXIT_NO_SOLUTION


def write_meshcat_page(path, scene, paths, meshcat=None):
    """The scene and paths as a self-contained Meshcat page (and in the live
    viewer, if one is open)."""
    from softarm_drake.io.outputs import atomic_write_file
    from softarm_drake.planning.viz import show_in_meshcat
    from softarm_drake.viz.meshcat_viz import make_meshcat

    if meshcat is None:
        meshcat = make_meshcat("localhost", quiet=True)
    show_in_meshcat(meshcat, scene, paths)
    atomic_write_file(path, meshcat.StaticHtml())


def planning_settings(args) -> PlanningSettings:
    return PlanningSettings(
        spacing_m=args.spacing,
        connectivity=args.connectivity,
        time_limit_s=args.time_limit,
        smooth=not args.no_smooth,
        checker=args.checker,
    )


def compare_main(args) -> int:
    check_args(args)
    if args.runs < 1:
        raise InputError(f"--runs must be >= 1, got {args.runs}")
    names = [n.strip() for n in args.planners.split(",") if n.strip()]
    unknown = [n for n in names if n not in ALL_PLANNERS]
    if unknown or not names:
        raise InputError(f"unknown planner(s) {unknown}; choose from {', '.join(ALL_PLANNERS)}")
    scene, checker, scene_file = load_scene_arg(args)
    from softarm_drake.planning.benchmark_log import log_to_sqlite, write_log
    from softarm_drake.planning.clearance import ClearanceQuery
    from softarm_drake.planning.compare_plots import plot_compare

    clearance, verifiers = ClearanceQuery(scene), path_verifiers(scene, checker)
    settings = planning_settings(args)
    key = comparison_key(scene, settings)
    partial = args.out.with_name(f".{args.out.name}.partial.jsonl")
    done = {}
    if args.resume and partial.exists():
        done = read_checkpoints(partial, key)
    else:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        header = {"settings_key": key, "settings": {"scene": scene.name, **dc.asdict(settings)}}
        partial.write_text(json.dumps(header) + "\n")
    jobs = [(n, s) for n in names for s in range(args.runs)]
    t0 = time.perf_counter()
    with cli.progress(total=len(jobs), unit="run", desc="compare", quiet=args.quiet) as bar:
        bar.update(sum(1 for j in jobs if j in done))
        for name, seed in jobs:
            if (name, seed) in done:
                continue
            bar.set_postfix_str(f"{name} seed {seed}")
            rec = finish_record(
                run_planner(scene, checker, name, settings, seed), scene, checker, clearance, verifiers
            )
            done[(name, seed)] = rec
            with partial.open("a") as f:
                f.write(json.dumps(to_jsonable(rec)) + "\n")
            bar.update(1)
    total = time.perf_counter() - t0
    records = {n: [done[(n, s)] for s in range(args.runs)] for n in names}
    planners = [summarise(n, records[n], args.runs) for n in names]
    summary = {
        "scene": scene.name,
        "scene_file": str(scene_file),
        "runs": args.runs,
        "time_limit_s": args.time_limit,
        "spacing_m": args.spacing,
        "connectivity": args.connectivity,
        "checker": checker.kind,
        "settings_key": key,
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
        write_meshcat_page(out / "compare.html", scene, best)
    partial.unlink(missing_ok=True)
    if not args.quiet:
        print(compare_markdown(scene.name, planners, args.time_limit, args.runs))
        print(
            f"wrote {args.out}/compare.json, compare.md, runs.json, compare_*.png, "
            f"benchmark.log, planner_arena.db, compare.html ({total:.0f} s)"
        )
    return EXIT_OK


@cli.command(build_parser, default_subcommand="path")
def main(args) -> int:
    return compare_main(args) if args.command == "compare" else path_main(args)


if __name__ == "__main__":
    cli.run(main)
