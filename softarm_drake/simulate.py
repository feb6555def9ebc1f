"""Run the arm Diagram on a scenario: the paper's control test by default.

Writes summary.json, trajectory.csv, trials.png (XU22 Fig. 7), rmse.png
(Fig. 8), pressures.png, diagram.dot/.svg into the output directory (all or
nothing).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses as dc
import math
import sys
import time
from pathlib import Path

import numpy as np

from softarm_drake.arm import statics
from softarm_drake.arm.params import derive_model
from softarm_drake.config.scenario import Scenario, load_scenario, validate_scenario
from softarm_drake.controllers.pid_ilc_law import REASON_TEXT
from softarm_drake.errors import EXIT_FAULT, EXIT_OK, InputError, cli_main
from softarm_drake.io.outputs import atomic_output_dir, write_json
from softarm_drake.simulation.timeline import make_timeline
from softarm_drake.viz import plots
from softarm_drake.viz.graphviz import write_diagram_graph

REPO = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIO = REPO / "diagrams" / "paper_control_test.yaml"

EXAMPLES = """examples:
  python -m softarm_drake.simulate                       # the paper's control test, 30 trials
  python -m softarm_drake.simulate --trials 5 --out out/quick
  python -m softarm_drake.simulate --target 0.05 -0.08 0.70 --trials 10
  python -m softarm_drake.simulate --scenario diagrams/paper_control_test_paper_law.yaml
  python -m softarm_drake.simulate --meshcat --trials 2  # watch at http://localhost:7000
  python -m softarm_drake.simulate --record out/run.html --trials 30
  python -m softarm_drake.simulate --scenario diagrams/paper_obstacle_tracking.yaml   # plan + track
  python -m softarm_drake.simulate --scenario diagrams/paper_obstacle_tracking.yaml --planner bitstar
  python -m softarm_drake.simulate --scenario diagrams/rig.yaml --trials 3   # against the rig (LCM)
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m softarm_drake.simulate",
        description="Simulate the pneumatic soft arm Diagram (camera, PID + ILC, valves, plant) "
        "on a scenario file and report the control test. Units: metres, seconds.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--scenario",
        type=Path,
        default=DEFAULT_SCENARIO,
        help="scenario YAML (default: diagrams/paper_control_test.yaml)",
    )
    p.add_argument("--trials", type=int, help="number of repeated trials (overrides the scenario)")
    p.add_argument(
        "--target",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="target tip position in frame A, metres",
    )
    p.add_argument("--duration", type=float, help="trial duration in seconds (tracking: the time limit)")
    p.add_argument("--seed", type=int, help="random seed (camera noise, dropouts)")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("out/simulate"),
        help="output directory (default: out/simulate/)",
    )
    p.add_argument("--meshcat", action="store_true", help="serve a live Meshcat view")
    p.add_argument(
        "--meshcat-host",
        default="localhost",
        help="interface Meshcat listens on (default localhost; '*' = all, exposed)",
    )
    p.add_argument(
        "--meshcat-port",
        type=int,
        default=None,
        help="Meshcat port (default: first free from 7000)",
    )
    p.add_argument(
        "--record",
        type=Path,
        metavar="FILE.html",
        help="write a self-contained Meshcat recording of the first and last trial",
    )
    p.add_argument(
        "--graphviz",
        type=Path,
        metavar="FILE",
        help="also write the Diagram's Graphviz DOT to FILE (debugging aid)",
    )
    p.add_argument(
        "--knowledge",
        type=Path,
        metavar="FILE",
        help="knowledge database to seed the learning memory (overrides knowledge_file)",
    )
    p.add_argument("--scene", type=Path, help="tracking scenarios: obstacle scene (overrides tracking.scene)")
    p.add_argument("--planner", help="tracking scenarios: planner (overrides tracking.planner)")
    p.add_argument("--lcm-url", help="station rig: DrakeLcm URL (overrides rig.lcm_url)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def apply_overrides(scenario: Scenario, args) -> Scenario:
    """Command-line overrides, validated like the file."""
    task = scenario.task
    if args.trials is not None:
        if args.trials < 1:
            raise InputError(f"--trials must be >= 1, got {args.trials}")
        task = dc.replace(task, trials=args.trials)
    if args.target is not None:
        if not all(math.isfinite(v) for v in args.target):
            raise InputError(f"--target must be finite numbers, got {args.target}")
        task = dc.replace(task, target_m=list(args.target))
    if args.duration is not None:
        if not (math.isfinite(args.duration) and args.duration > 0):
            raise InputError(f"--duration must be a positive number of seconds, got {args.duration}")
        task = dc.replace(task, trial_duration_s=args.duration)
    sim = scenario.simulation
    if args.seed is not None:
        sim = dc.replace(sim, seed=args.seed)
    scenario = dc.replace(scenario, task=task, simulation=sim)
    if getattr(args, "lcm_url", None) is not None:
        if scenario.station != "rig":
            raise InputError("--lcm-url applies to scenarios with station: rig")
        scenario = dc.replace(scenario, rig=dc.replace(scenario.rig, lcm_url=args.lcm_url))
    try:
        validate_scenario(scenario)
    except ValueError as exc:
        raise InputError(str(exc)) from exc
    return scenario


def check_task(scenario: Scenario) -> dict:
    """Refuse unreachable start/target (SPEC §12); returns the static pressures."""
    model = derive_model(scenario.arm)
    out = {}
    for name, point in (("start", scenario.task.start_m), ("target", scenario.task.target_m)):
        r = statics.reachability(model, np.array(point))
        if not bool(r.reachable):
            if bool(r.needs_vacuum):
                why = "it would need vacuum (it lies above the rest pose)"
            elif bool(r.over_pressure):
                limit_kpa = scenario.arm.rated_pressure_pa / 1e3
                why = f"it would need more than {limit_kpa:g} kPa on a channel"
            else:
                why = "no arm configuration reaches it"
            raise InputError(
                f"{name} {list(point)} m is outside the reachable workspace: {why}. "
                "The positive-pressure workspace lies within x, y in [-0.202, 0.202] m and "
                "z in [0.574, 0.990] m (a curved shell inside that box)."
            )
        out[name] = r.pressures
    try:
        make_timeline(
            scenario.simulation.time_step_s or 0.025,
            scenario.camera,
            scenario.controller.period_s,
            scenario.controller.offset_s,
            scenario.simulation.log_period_s,
        )
    except ValueError as exc:
        raise InputError(str(exc)) from exc
    return out


def resolve_trials(wanted, n: int) -> list[int]:
    """1-based trial numbers from a list that may use -1 for the last."""
    return sorted({k if k > 0 else n + k + 1 for k in wanted if k != 0 and -n <= k <= n})


def open_knowledge(scenario: Scenario, args):
    """Open the knowledge database the run asks for (None if none)."""
    name = (
        args.knowledge
        if args.knowledge is not None
        else (Path(scenario.knowledge_file) if scenario.knowledge_file else None)
    )
    if name is None:
        return None
    path = name if name.is_absolute() or name.exists() or args.knowledge is not None else REPO / name
    from softarm_drake.knowledge.build import BuildSpec
    from softarm_drake.knowledge.seed import seed_for
    from softarm_drake.knowledge.store import KnowledgeStore

    store = KnowledgeStore(path)
    match = store.header.get("params_hash") == BuildSpec(scenario=scenario).params_hash()
    if not match:
        print(
            f"warning: {path} was built with other plant/controller parameters than this scenario "
            "(parameter hashes differ); its feedforward may fit less well",
            file=sys.stderr,
        )
    target = np.asarray(scenario.task.target_m, dtype=float)
    point, _ = store.nearest_reachable(target)
    bias = scenario.controller.antagonistic_bias_pa
    return {
        "file": str(path),
        "knowledge_point_m": point,
        "params_hash_match": match,
        "memory": lambda n: seed_for(store, target, n, bias)[0],
    }


def _col(f, a):
    """Per-column max/min, NaN for a log with no samples (a rig lost at once)."""
    a = np.asarray(a, dtype=float)
    return f(a, axis=0) if a.shape[0] else np.full(a.shape[1] if a.ndim == 2 else 5, np.nan)


def trial_summary(tr) -> dict:
    m = tr.metrics
    return {
        "trial": tr.trial,
        "rmse_m": m["rmse_m"],
        "reach_time_s": np.round(m["reach_time_s"], 6),
        "settle_time_s": np.round(m["settle_time_s"], 6),
        "final_error_m": m["final_error_m"],
        "max_pressure_pa": _col(np.max, tr.chamber_pressure),
        "max_command_pa": _col(np.max, tr.command),
        "min_chamber_pressure_pa": _col(np.min, tr.chamber_pressure),
        "vented": tr.vented,
        "vent_reason": (tr.link_fault or REASON_TEXT.get(tr.vent_reason, str(tr.vent_reason)))
        if tr.vented
        else None,
    }


def write_trajectory_csv(path: Path, trials) -> None:
    names = ("pea", "b1", "b2", "b3", "b4")
    header = (
        [
            "trial",
            "t_s",
            "measured_x_m",
            "measured_y_m",
            "measured_z_m",
            "true_x_m",
            "true_y_m",
            "true_z_m",
        ]
        + [f"command_{c}_pa" for c in names]
        + [f"chamber_{c}_pa" for c in names]
    )
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for tr in trials:
            n = min(len(tr.t), len(tr.measured_tip), len(tr.command))
            for i in range(n):
                row = [tr.trial, f"{tr.t[i]:.4f}"]
                row += [f"{v:.6g}" for v in tr.measured_tip[i]]
                row += [f"{v:.6g}" for v in tr.true_tip[i]]
                row += [f"{v:.6g}" for v in tr.command[i]]
                row += [f"{v:.6g}" for v in tr.chamber_pressure[i]]
                w.writerow(row)


@cli_main
def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    scenario = apply_overrides(load_scenario(args.scenario), args)
    if scenario.tracking is not None:
        return tracking_main(args, scenario)
    if args.scene is not None or args.planner is not None:
        raise InputError("--scene and --planner apply to tracking scenarios (with a 'tracking:' section)")
    check_task(scenario)
    knowledge = open_knowledge(scenario, args)
    if knowledge is not None and scenario.controller_kind != "pid_ilc":
        raise InputError("a knowledge database seeds the learning memory: it needs controller_kind pid_ilc")

    # Heavy imports after the input checks: bad input fails fast.
    from softarm_drake.simulation.diagram import build_diagram
    from softarm_drake.simulation.trials import run_control_test

    if scenario.station == "rig" and args.meshcat:
        raise InputError(
            "--meshcat shows the simulated station; with station: rig use --record after the run"
        )
    meshcat = None
    if args.meshcat:
        from softarm_drake.viz.meshcat_viz import draw_target, make_meshcat

        meshcat = make_meshcat(args.meshcat_host, args.meshcat_port)
        draw_target(meshcat, scenario.task.target_m)
        print(f"Meshcat: {meshcat.web_url()}", flush=True)

    t0 = time.perf_counter()
    ad = build_diagram(scenario, meshcat=meshcat)
    if args.graphviz is not None:
        args.graphviz.parent.mkdir(parents=True, exist_ok=True)
        args.graphviz.write_text(ad.diagram.GetGraphvizString(max_depth=2))

    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=scenario.task.trials, unit="trial", desc="control test", file=sys.stderr)

    def on_trial(tr):
        if bar is not None:
            r = tr.metrics["rmse_m"] * 1e3
            bar.set_postfix_str(f"RMSE mm x {r[0]:.1f} y {r[1]:.1f} z {r[2]:.1f}")
            bar.update(1)
        if meshcat is not None and scenario.visualization.trail:
            from softarm_drake.viz.meshcat_viz import TRAIL_COLORS, draw_trail

            draw_trail(meshcat, tr.true_tip, f"trial_{tr.trial}", TRAIL_COLORS[(tr.trial - 1) % 4])

    before_trial = None
    if knowledge is not None:

        def before_trial(trial, context):
            if trial == 1:
                ctrl = ad.controller
                ctrl.set_memory(
                    ctrl.GetMyMutableContextFromRoot(context), knowledge["memory"](ctrl.steps_per_trial)
                )

    result = run_control_test(ad, scenario, on_trial=on_trial, before_trial=before_trial)
    if bar is not None:
        bar.close()
    wall_total = time.perf_counter() - t0
    trials = result.trials
    first, last = trials[0], trials[-1]

    with atomic_output_dir(args.out) as out:
        graph = write_diagram_graph(ad.diagram, out)
        write_trajectory_csv(out / "trajectory.csv", [first] if last is first else [first, last])
        plots.plot_trials(out / "trials.png", first, last, scenario.task.target_m, scenario.task.tolerance_m)
        plots.plot_rmse(out / "rmse.png", [t.metrics["rmse_m"] for t in trials])
        plots.plot_pressures(out / "pressures.png", first, last, scenario.controller.pressure_limit_pa)
        record = None
        if args.record is not None:
            from softarm_drake.viz.meshcat_viz import record_html

            keep = resolve_trials(scenario.visualization.record_trials, len(trials))
            segments = [
                (f"trial_{k}", trials[k - 1].t, trials[k - 1].configuration, trials[k - 1].true_tip)
                for k in keep
            ]
            size = record_html(scenario.arm, segments, args.record, target=scenario.task.target_m)
            record = {"file": str(args.record), "bytes": size, "trials": keep}
        summary = {
            "scenario": scenario.name,
            "scenario_file": str(args.scenario),
            "start_m": scenario.task.start_m,
            "target_m": scenario.task.target_m,
            "control_period_s": scenario.controller.period_s,
            "trial_duration_s": scenario.task.trial_duration_s,
            "controller_kind": scenario.controller_kind,
            "ilc_law": scenario.controller.ilc.law if scenario.controller_kind == "pid_ilc" else "none",
            "pressure_limit_pa": max(scenario.controller.pressure_limit_pa),
            "pressure_limit_per_channel_pa": scenario.controller.pressure_limit_pa,
            "gravity_m_s2": scenario.arm.gravity_m_s2,
            "seed": scenario.simulation.seed,
            "time_step_s": scenario.simulation.time_step_s,
            "ilc_lifted_contraction": result.contraction,
            "trials": [trial_summary(t) for t in trials],
            "rmse_per_trial_m": [t.metrics["rmse_m"] for t in trials],
            "any_vented": any(t.vented for t in trials),
            "trajectory_file": "trajectory.csv",
            "trajectory_trials": sorted({first.trial, last.trial}),
            "plots": ["trials.png", "rmse.png", "pressures.png"],
            "diagram": graph,
            "recording": record,
            "knowledge": None if knowledge is None else {k: v for k, v in knowledge.items() if k != "memory"},
            "station": scenario.station,
            "rig": rig_summary(ad, scenario, trials),
            "performance": {
                "simulated_time_s": result.simulated_time_s,
                "simulation_wall_time_s": result.wall_time_s,
                "realtime_factor": result.simulated_time_s / result.wall_time_s,
                "command_wall_time_s": wall_total,
            },
        }
        write_json(out / "summary.json", summary)

    perf = summary["performance"]
    print(
        f"wrote {args.out}/summary.json, trajectory.csv, trials.png, rmse.png, pressures.png, "
        f"diagram.dot{', diagram.svg' if graph['svg'] else ''}"
    )
    if graph["note"]:
        print(f"note: {graph['note']}")
    if record:
        print(f"wrote recording {args.record} ({record['bytes'] / 1e6:.1f} MB)")
    r1, rn = first.metrics["rmse_m"] * 1e3, last.metrics["rmse_m"] * 1e3
    r1, rn = np.round(r1, 1).tolist(), np.round(rn, 1).tolist()
    print(f"RMSE (mm) trial 1: {r1}, trial {last.trial}: {rn}")
    print(
        f"simulated {perf['simulated_time_s']:.0f} s in {perf['simulation_wall_time_s']:.1f} s "
        f"({perf['realtime_factor']:.0f}x real time)"
    )
    if meshcat is not None and sys.stdin.isatty():
        input(f"Meshcat is still serving {meshcat.web_url()}; press Enter to exit. ")
    if summary["any_vented"]:
        bad = [t for t in trials if t.vented]
        why = bad[0].link_fault or REASON_TEXT.get(bad[0].vent_reason)
        print(f"FAULT: the controller vented all channels in trial {bad[0].trial}: {why}", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


def rig_summary(ad, scenario, trials) -> dict | None:
    """Link figures of a ``station: rig`` run (None for the simulated station)."""
    if scenario.station != "rig":
        return None
    link = ad.parts.link
    lat = np.asarray(link.latencies_s) * 1e3
    return {
        "lcm_url": scenario.rig.lcm_url,
        "mode": "lockstep" if scenario.rig.lockstep else "real time",
        "channels": dc.asdict(scenario.rig.channels),
        "link_fault": next((t.link_fault for t in trials if t.link_fault), None),
        "latency_ms": None
        if lat.size == 0
        else {"n": int(lat.size), "median": float(np.median(lat)), "p99": float(np.percentile(lat, 99))},
        "tip_messages_received": link.tip_messages_received,
        "tip_messages_missing": link.tip_messages_missing(),
    }


def tracking_main(args, scenario) -> int:
    """Plan on the scene, then track the path through the Diagram."""
    from softarm_drake.tracking.run import plan_for_tracking, resolve_scene, run_tracking, tracking_metrics

    if args.planner is not None:
        from softarm_drake.planning.api import ALL_PLANNERS

        if args.planner not in ALL_PLANNERS:
            raise InputError(f"unknown planner {args.planner!r}; choose from {', '.join(ALL_PLANNERS)}")
        scenario = dc.replace(scenario, tracking=dc.replace(scenario.tracking, planner=args.planner))
    if args.duration is not None:
        scenario = dc.replace(scenario, tracking=dc.replace(scenario.tracking, max_duration_s=args.duration))
    scene, scene_file = resolve_scene(scenario, args.scenario, args.scene)
    cfg = scenario.tracking
    plan = plan_for_tracking(scene, cfg)  # NoSolutionError -> exit 1, before simulating
    path = np.asarray(plan["waypoints"] if cfg.smooth else plan["raw_waypoints"])
    meshcat = None
    if args.meshcat:
        from softarm_drake.planning.viz import show_in_meshcat
        from softarm_drake.viz.meshcat_viz import make_meshcat

        meshcat = make_meshcat(args.meshcat_host, args.meshcat_port)
        show_in_meshcat(meshcat, scene, {"planned": path})
        print(f"Meshcat: {meshcat.web_url()}", flush=True)
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=cfg.max_duration_s, unit="s", desc="tracking", file=sys.stderr)

    def progress(t, index, count):
        if bar is not None:
            bar.n = t
            bar.set_postfix_str(f"waypoint {index + 1}/{count}")
            bar.refresh()

    t0 = time.perf_counter()
    result = run_tracking(scenario, scene, path, meshcat=meshcat, progress=progress)
    if bar is not None:
        bar.close()
    metrics = tracking_metrics(scene, path, result, cfg.goal_tolerance_m)
    from softarm_drake.tracking import plots as tplots
    from softarm_drake.viz.graphviz import write_diagram_graph

    with atomic_output_dir(args.out) as out:
        tplots.plot_paths(
            out / "tracking_paths.png",
            scene,
            path,
            result.true_tip,
            f"{scene.name}: planned ({cfg.planner}) vs executed (cf. XU22 Fig. 11)",
        )
        tplots.plot_obstacle_distance(
            out / "obstacle_distance.png", scene, result.t, result.true_tip, result.target
        )
        tplots.plot_tracking_xyz(
            out / "tracking_xyz.png",
            result.t,
            result.true_tip,
            result.target,
            result.body_t,
            result.body_clearance,
        )
        from softarm_drake.simulation.diagram import build_diagram

        graph = write_diagram_graph(build_diagram(scenario).diagram, out)
        record = None
        if args.record is not None:
            from softarm_drake.viz.meshcat_viz import record_html

            size = record_html(
                scenario.arm,
                [("executed", result.t, result.configuration, result.true_tip)],
                args.record,
                target=scene.goal,
                scene=scene,
                planned=path,
            )
            record = {"file": str(args.record), "bytes": size}
        summary = {
            "scenario": scenario.name,
            "scenario_file": str(args.scenario),
            "scene": scene.name,
            "scene_file": str(scene_file),
            "planner": cfg.planner,
            **metrics,
            "repulsion": cfg.repulsion,
            "antagonistic_bias_pa": scenario.controller.antagonistic_bias_pa,
            "feedforward": scenario.controller.feedforward,
            "vented": result.vented,
            "planned_length_m": plan["length_m"],
            "planned_waypoints_m": path,
            "tracked_waypoint_count": int(len(np.asarray(path))),
            "executed": np.column_stack([result.t, result.true_tip]),
            "plots": ["tracking_paths.png", "obstacle_distance.png", "tracking_xyz.png"],
            "diagram": graph,
            "recording": record,
            "performance": {
                "simulated_time_s": result.simulated_time_s,
                "simulation_wall_time_s": result.wall_time_s,
                "realtime_factor": result.simulated_time_s / max(result.wall_time_s, 1e-9),
                "command_wall_time_s": time.perf_counter() - t0,
            },
        }
        write_json(out / "summary.json", summary)
    print(
        f"{scene.name} with {cfg.planner}: goal {'reached' if metrics['reached_goal'] else 'NOT reached'} "
        f"(final error {metrics['final_error_m'] * 1e3:.2f} mm), max path deviation "
        f"{metrics['max_path_deviation_m'] * 1e3:.2f} mm, min body clearance "
        f"{metrics['min_body_obstacle_distance_m'] * 1e3:.1f} mm, contact {metrics['contact']}, "
        f"{metrics['time_in_alert_region_s']:.1f} s in the alert region"
    )
    perf = summary["performance"]
    print(
        f"simulated {perf['simulated_time_s']:.0f} s in {perf['simulation_wall_time_s']:.1f} s "
        f"({perf['realtime_factor']:.0f}x real time); wrote {args.out}/summary.json and plots"
    )
    if result.vented:
        print(f"FAULT: the controller vented: {REASON_TEXT.get(result.vent_reason)}", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
