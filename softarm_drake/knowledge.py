"""The experiential knowledge database [XU22 §3.2]: build, inspect, look up.

python -m softarm_drake.knowledge build [--scenario FILE|NAME] [--spacing M] [--trials N] [--out FILE]
                                        [--workers N] [--executor process|dask] [--resume]
python -m softarm_drake.knowledge info FILE
python -m softarm_drake.knowledge lookup FILE X Y Z [--json]
python -m softarm_drake.knowledge add RUN_DIR FILE [--trial N] [--to FILE]   (a run's learnt outputs)

Background and measured figures: ``docs/knowledge.md``.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np

from softarm_drake import cli
from softarm_drake.errors import EXIT_OK, InputError

DEFAULT_OUT = Path("out/knowledge.kdb")

EXAMPLES = """\
  python -m softarm_drake.knowledge build                  # the full 1 cm grid, 30 trials, 2 workers
  python -m softarm_drake.knowledge build --resume         # finish an interrupted build
  python -m softarm_drake.knowledge build --spacing 0.05 --trials 5 --out out/small.kdb
  python -m softarm_drake.knowledge build --executor dask --workers 4
  python -m softarm_drake.knowledge info out/knowledge.kdb
  python -m softarm_drake.knowledge lookup out/knowledge.kdb 0.111 0.098 0.733
  python -m softarm_drake.knowledge add out/rig out/knowledge.kdb    # what a rig run learnt, at its target
"""


def build_parser():
    p = cli.parser("knowledge", __doc__.split("\n")[0], EXAMPLES)
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser(
        "build",
        help="simulate every knowledge point and write the database",
        epilog=p.epilog,
        formatter_class=p.formatter_class,
    )
    cli.add_scenario(
        b,
        "paper_control_test",
        help="plant, valves, camera and controller to use: a scenario file or built-in name",
    )
    b.add_argument("--spacing", type=float, default=0.01, help="grid spacing in metres (default 0.01)")
    b.add_argument("--trials", type=int, default=30, help="repeated trials per point (default 30)")
    b.add_argument(
        "--bounds",
        type=float,
        nargs=6,
        metavar=("XMIN", "YMIN", "ZMIN", "XMAX", "YMAX", "ZMAX"),
        help="grid box in metres (default: the paper's X, Y ±0.202, Z 0.574..0.990)",
    )
    b.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"database file (default {DEFAULT_OUT})")
    b.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    b.add_argument("--executor", choices=("process", "dask"), default="process", help="process pool or Dask")
    b.add_argument("--scheduler", help="Dask scheduler address (default: a local cluster)")
    b.add_argument("--resume", action="store_true", help="continue an interrupted build")
    b.add_argument("--chunk-size", type=int, default=2048, help="points per work unit (default 2048)")
    b.add_argument(
        "--time-step",
        type=float,
        default=0.05,
        help="plant step of the build's simulations in s (default 0.05, docs/knowledge.md)",
    )
    b.add_argument("--seed", type=int, default=0, help="camera-noise seed")
    cli.add_outputs(b, None)  # --out is the database file
    i = sub.add_parser("info", help="grid, counts, size, parameters")
    i.add_argument("file", type=Path)
    i.add_argument("--json", action="store_true")
    i.add_argument("--plot", type=Path, metavar="PNG", help="also draw the database to this image")
    a = sub.add_parser(
        "add",
        help="store a completed run's learnt outputs at its target (measured; preferred at lookup)",
    )
    a.add_argument("run", type=Path, help="the run's --out directory (simulate: sim or rig)")
    a.add_argument("file", type=Path, help="the knowledge database to extend")
    a.add_argument("--trial", type=int, help="which trial's outputs (default: the run's last)")
    a.add_argument(
        "--to", type=Path, metavar="FILE", help="write the extended database here (default: in place)"
    )
    a.add_argument("--json", action="store_true")
    lk = sub.add_parser("lookup", help="the knowledge point used for a target")
    lk.add_argument("file", type=Path)
    # one metavar: argparse (Python < 3.12) cannot format a tuple metavar on a positional
    lk.add_argument("xyz", type=float, nargs=3, metavar="XYZ", help="the target tip in frame A: X Y Z (m)")
    lk.add_argument("--json", action="store_true")
    return p


def cmd_build(args) -> int:
    from softarm_drake.config.scenario import load_scenario
    from softarm_drake.knowledgebase.build import PAPER_BOX, BuildSpec, build_database

    scenario = load_scenario(cli.resolve_file("scenario", args.scenario), cli.scenario_text(args))
    if scenario.camera.kind == "rendered" and not args.quiet:
        print(
            "note: the batch simulator measures the tip with the kinematic camera model (the same "
            "timing; noise_std_m instead of pixels): it has no renderer (docs/camera.md)",
            file=sys.stderr,
        )
    lo, hi = (args.bounds[:3], args.bounds[3:]) if args.bounds else PAPER_BOX
    if args.workers < 1:
        raise InputError("--workers must be >= 1")
    spec = BuildSpec.from_scenario(
        scenario,
        spacing_m=args.spacing,
        bounds_min=tuple(lo),
        bounds_max=tuple(hi),
        trials=args.trials,
        time_step_s=args.time_step,
        chunk_size=args.chunk_size,
        seed=args.seed,
    )
    bar = cli.progress(total=0, unit="pt", desc="knowledge", quiet=args.quiet)

    def progress(done, total):
        bar.total = total
        bar.n = done
        bar.refresh()

    try:
        options = {k: getattr(args, k) for k in ("workers", "executor", "resume", "scheduler")}
        stats = build_database(spec, args.out, progress=progress, **options)
    finally:
        bar.close()
    from softarm_drake.knowledgebase.plots import plot_database
    from softarm_drake.knowledgebase.store import KnowledgeStore

    rate = stats["reachable"] / stats["wall_time_s"]
    plot_path = plot_database(KnowledgeStore(args.out, verify=False), args.out.with_suffix(".png"))
    summary = dict(
        stats,
        points_per_second=rate,
        file=str(args.out),
        file_bytes=args.out.stat().st_size,
        plot=str(plot_path),
    )
    summary_path = args.out.with_suffix(".build.json")
    summary_path.write_text(json.dumps(summary, indent=2) + "\n")
    print(
        f"wrote {args.out}: {stats['points']} grid points, {stats['reachable']} reachable, "
        f"{stats['wall_time_s']:.0f} s ({rate:.0f} knowledge points/s); summary {summary_path}, "
        f"plot {plot_path}"
    )
    return EXIT_OK


def cmd_info(args) -> int:
    from softarm_drake.knowledgebase.store import KnowledgeStore

    store = KnowledgeStore(args.file)
    info = store.info()
    if args.plot is not None:
        from softarm_drake.knowledgebase.plots import plot_database

        info["plot"] = str(plot_database(store, args.plot))
    if args.json:
        print(json.dumps(info, indent=2))
        return EXIT_OK
    p = info["paper"]
    b = info["build"]
    print(f"file          {info['file']}")
    print(
        f"grid          {' x '.join(map(str, info['grid_shape']))} points at {info['spacing_m'] * 100:g} cm, "
        f"{info['grid_min_m']} .. {info['grid_max_m']} m"
    )
    print(
        f"points        {info['points_total']} total, {info['points_reachable']} reachable "
        f"({info['points_reachable'] / info['points_total']:.0%}); paper: {p['points']}"
    )
    channels = ", ".join(info["channels"])
    print(f"per point     {info['steps']} steps x {len(info['channels'])} channels ({channels}), uint16 Pa")
    size = f"{info['file_bytes']} B = {info['file_MiB']:.2f} MiB (data {info['data_MiB']:.2f} MiB)"
    print(f"size          {size}; paper: {p['bytes']} B = {p['MiB']:.2f} MiB")
    print(
        f"built with    {b['trials']} trials of {b['trial_duration_s']} s from home {b['home_m']} m, "
        f"plant step {b['time_step_s']} s, seed {b['seed']}"
    )
    print(f"params hash   {info['params_hash']}")
    for e in info["measured_entries"]:  # learnt on an arm (knowledge add), preferred at lookup
        print(
            f"measured      at {e['target_m']} m: trial {e['trial']} of {e['run']} "
            f"({e['station']} station, {e['trials_learnt']} trials)"
        )
    if "plot" in info:
        print(f"plot          {info['plot']}")
    return EXIT_OK


def cmd_add(args) -> int:
    from softarm_drake.knowledgebase.measured import add_run

    entry = add_run(args.run, args.file, args.to, trial=args.trial)
    if args.json:
        print(json.dumps(entry))
    else:
        print(
            f"stored trial {entry['trial']} of {args.run} ({entry['station']} station, "
            f"{entry['trials_learnt']} trials learnt) at target {entry['target_m']} m as a measured entry "
            f"of {entry['file']} ({entry['measured_entries']} measured, {entry['replaced']} replaced)"
        )
    return EXIT_OK


def cmd_lookup(args) -> int:
    from softarm_drake.knowledgebase.store import KnowledgeStore

    store = KnowledgeStore(args.file)
    t0 = time.perf_counter()
    point, flat, reachable = store.nearest(np.array(args.xyz))
    elapsed = time.perf_counter() - t0
    out = {
        "query_m": list(args.xyz),
        "knowledge_point_m": [round(v, 9) for v in point.tolist()],
        "reachable": reachable,
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"query {out['query_m']} m -> knowledge point {out['knowledge_point_m']} m "
            f"({'reachable' if reachable else 'NOT reachable: no data'}; lookup {elapsed * 1e6:.1f} µs)"
        )
    return EXIT_OK


@cli.command(build_parser)
def main(args) -> int:
    if args.command == "lookup" and not all(np.isfinite(args.xyz)):
        raise InputError(f"X Y Z must be finite numbers, got {args.xyz}")
    return {"build": cmd_build, "info": cmd_info, "lookup": cmd_lookup, "add": cmd_add}[args.command](args)


if __name__ == "__main__":
    cli.run(main)
