"""Obstacle-avoiding tip paths: the paper's A*, an optimal A* and OMPL
planners (``docs/planning.md``).

    python -m softarm_drake.plan [path] --scene FILE|NAME [--planner NAME] ...
    python -m softarm_drake.plan compare --scene FILE|NAME [--runs N] [--resume] ...

``path`` is the default sub-command (``plan --scene X`` = ``plan path --scene X``).
Exit codes: 0 path found, 1 no path (the JSON says why), 2 bad input (start
or goal invalid, unknown key, NaN ...), 3 the planner process crashed.
"""

import hashlib
import json
import math
import statistics
import time
from pathlib import Path

import numpy as np

from softarm_drake import cli
from softarm_drake.errors import EXIT_FAULT, EXIT_NO_SOLUTION, EXIT_OK, InputError
from softarm_drake.io.outputs import atomic_output_dir, to_jsonable, write_json
from softarm_drake.io.tables import fmt, markdown_table
from softarm_drake.planning import kernel
from softarm_drake.planning.api import ALL_PLANNERS, GRID_PLANNERS, check_planner, load_checked_scene
from softarm_drake.planning.checkers import CHECKERS
from softarm_drake.planning.ompl_planners import REQUIRED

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


def path_main(args) -> int:
    check_args(args)
    check_planner(args.planner)
    scene, checker, scene_file = load_scene_arg(args)
    from softarm_drake.planning.clearance import ClearanceQuery
    from softarm_drake.planning.viz import plot_plan

    rec = run_planner(scene, checker, args.planner, args, args.seed)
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
            **planning_settings(args),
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


def planning_settings(args) -> dict:
    return {
        "spacing_m": args.spacing,
        "connectivity": args.connectivity,
        "time_limit_s": args.time_limit,
        "smooth": not args.no_smooth,
        "checker": args.checker,
    }


def _summarise(name, records, runs):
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


def comparison_key(scene, args) -> str:
    """A hash of everything that changes a comparison's runs: the scene's
    content (start, goal, obstacles, margin, bounds, arm), the grid, the time
    limit, smoothing, the OMPL planner table and the package version.
    Checkpoints of other settings are never mixed in."""
    import dataclasses as dc

    from softarm_drake import __version__
    from softarm_drake.planning.ompl_planners import PLANNERS

    blob = json.dumps(
        to_jsonable(
            {
                "scene": {k: v for k, v in dc.asdict(scene).items() if k not in ("name", "description")},
                **planning_settings(args),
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
    key = comparison_key(scene, args)
    partial = args.out.with_name(f".{args.out.name}.partial.jsonl")
    done = {}
    if args.resume and partial.exists():
        done = read_checkpoints(partial, key)
    else:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        header = {"settings_key": key, "settings": {"scene": scene.name, **planning_settings(args)}}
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
                run_planner(scene, checker, name, args, seed), scene, checker, clearance, verifiers
            )
            done[(name, seed)] = rec
            with partial.open("a") as f:
                f.write(json.dumps(to_jsonable(rec)) + "\n")
            bar.update(1)
    total = time.perf_counter() - t0
    records = {n: [done[(n, s)] for s in range(args.runs)] for n in names}
    planners = [_summarise(n, records[n], args.runs) for n in names]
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
