"""Run the arm Diagram on a scenario: the paper's control test by default, or
plan-and-track when the scenario has a ``tracking:`` section, against the
simulated station or the rig (``station: rig``).

Every run goes through the same Diagram builder and trial runner
(``docs/architecture.md``); the task decides what the Diagram's target is and
what is reported. Outputs (all or nothing): ``summary.json``,
``trajectory.csv``, the task's figures, ``diagram.dot``/``.svg`` of the
Diagram that ran; with ``--rerun-view`` the run's Rerun recording ``run.rrd``
(live while it runs), with ``--mcap FILE`` the run as a ROS 2 bag. Exit codes: 0 ok,
1 no path (tracking), 2 bad input
(including a rig that holds other obstacles than the plan's), 3 the
controller vented (a fault, the tracking geofence included).
"""

from __future__ import annotations

import contextlib
import dataclasses as dc
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

from softarm_drake import cli, runs
from softarm_drake.config.scenario import load_scenario, validate_scenario
from softarm_drake.errors import EXIT_FAULT, EXIT_OK, InputError
from softarm_drake.io.outputs import atomic_output_dir, stale_prefix, write_json

DEFAULT_SCENARIO = "paper_control_test"

EXAMPLES = """\
  python -m softarm_drake.simulate                       # the paper's control test, 30 trials
  python -m softarm_drake.simulate --trials 5 --out out/quick
  python -m softarm_drake.simulate --target 0.05 -0.08 0.70 --trials 10
  python -m softarm_drake.simulate --scenario paper_control_test_paper_law
  python -m softarm_drake.simulate --meshcat --trials 2  # watch at http://localhost:7000
  python -m softarm_drake.simulate --record out/run.html --trials 30
  python -m softarm_drake.simulate --scenario paper_obstacle_tracking              # plan + track
  python -m softarm_drake.simulate --scenario paper_obstacle_tracking --planner bitstar
  python -m softarm_drake.simulate --scenario rig --trials 3  # against the rig over LCM
  python -m softarm_drake.simulate --scenario rig_tracking --scene sphere_post_tilted  # plan + track, rig
  python -m softarm_drake.simulate --rerun-view --trials 3     # watch it live in Rerun (+ --out/run.rrd)
  python -m softarm_drake.simulate --mcap out/run.mcap          # the run as a ROS 2 bag (Foxglove, ros2 bag)
"""

#: options every kind of run accepts; the rest only where the task lists them
COMMON_OPTIONS = ("duration", "seed", "record", "meshcat", "graphviz")
OPTION_FLAGS = {
    "trials": "--trials",
    "target": "--target",
    "knowledge": "--knowledge",
    "scene": "--scene",
    "planner": "--planner",
    "lcm_url": "--lcm-url",
    "lcm_log": "--lcm-log",
    "no_lcm_log": "--no-lcm-log",
}


def build_parser():
    p = cli.parser(
        "simulate",
        "Simulate the pneumatic soft arm Diagram (camera, controller, valves, plant) on a scenario "
        "file and report the run. Units: metres, seconds.",
        EXAMPLES,
    )
    cli.add_scenario(p, DEFAULT_SCENARIO)
    p.add_argument("--trials", type=int, help="number of repeated trials (control test)")
    p.add_argument(
        "--target", type=float, nargs=3, metavar=("X", "Y", "Z"), help="target tip in frame A, metres"
    )
    p.add_argument("--duration", type=float, help="trial duration in seconds (tracking: the time limit)")
    p.add_argument("--seed", type=int, help="random seed (camera noise, dropouts)")
    cli.add_outputs(p, "out/simulate")
    cli.add_meshcat(p, record=True)
    p.add_argument("--graphviz", type=Path, metavar="FILE", help="also write the Diagram's DOT to FILE")
    p.add_argument(
        "--knowledge",
        type=Path,
        metavar="FILE",
        help="knowledge database seeding the learning memory (overrides knowledge_file)",
    )
    cli.add_scenario(p, None, kind="scene", help="tracking: obstacle scene, a file or a built-in name")
    p.add_argument("--planner", help="tracking: planner (as python -m softarm_drake.plan --planner)")
    p.add_argument(
        "--camera-video",
        action="store_true",
        help="camera: !Rendered: also write every camera's frames, per trial, into --out/camera_video/",
    )
    cli.add_lab_tools(p, images=True)
    cli.add_lcm_url(p)
    cli.add_lcm_log(p)
    return p


def apply_overrides(scenario, args):
    """Command-line overrides, validated like the file."""
    task, sim = scenario.task, scenario.simulation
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
        if scenario.tracking is None:
            task = dc.replace(task, trial_duration_s=args.duration)
    if args.seed is not None:
        sim = dc.replace(sim, seed=args.seed)
    scenario = dc.replace(scenario, task=task, simulation=sim)
    scenario = cli.apply_rig_options(scenario, args)
    if args.camera_video and (scenario.camera.kind != "rendered" or scenario.station != "sim"):
        raise InputError("--camera-video needs the simulated station with camera: !Rendered")
    cli.check_lab_tools(args)
    if args.mcap_images and (scenario.camera.kind != "rendered" or scenario.station != "sim"):
        raise InputError("--mcap-images needs the simulated station with camera: !Rendered")
    if args.meshcat and scenario.station == "rig":
        raise InputError(
            "--meshcat shows the simulated station; with station: rig use --record after the run"
        )
    try:
        validate_scenario(scenario)
    except ValueError as exc:
        raise InputError(str(exc)) from exc
    return scenario


def make_task(scenario, scenario_file, args):
    """The task the scenario describes; refuses options that do not apply to it."""
    if scenario.tracking is not None:
        from softarm_drake.tracking.task import TrackingTask as kind
    else:
        from softarm_drake.reaching.task import ReachingTask as kind
    given = [name for name in OPTION_FLAGS if getattr(args, name) not in (None, False)]
    refused = [OPTION_FLAGS[n] for n in given if n not in kind.options]
    if refused:
        what = "tracking scenarios (a 'tracking:' section)" if scenario.tracking else "control-test scenarios"
        raise InputError(f"{', '.join(refused)} does not apply to {what}")
    if scenario.tracking is not None:
        bench = bench_scene(scenario) if scenario.station == "rig" else None
        return kind(
            scenario,
            scenario_file,
            scene=args.scene,
            planner=args.planner,
            duration_s=args.duration,
            bench=bench,
        )
    return kind(scenario, scenario_file, knowledge=args.knowledge)


def bench_scene(scenario):
    """The scene the rig declares within ``rig.scene_wait_s`` (None: none)."""
    from softarm_drake.planning.scene import obstacles_digest, scene_from_yaml
    from softarm_drake.rig.bench import listen_for_scene

    try:
        msg = listen_for_scene(scenario.rig, scenario.rig.scene_wait_s)
    except RuntimeError as exc:
        raise InputError(str(exc)) from exc
    if msg is None:
        return None
    scene = scene_from_yaml(msg.yaml, f"the scene the rig declares ({msg.name!r})")
    if obstacles_digest(scene) != msg.digest:
        raise InputError(f"the rig's scene declaration {msg.name!r} is damaged (its digest does not match)")
    return scene


@cli.command(build_parser)
def main(args) -> int:
    scenario_file = cli.resolve_file("scenario", args.scenario)
    scenario = apply_overrides(load_scenario(scenario_file, cli.scenario_text(args)), args)
    task = make_task(scenario, scenario_file, args)
    scenario = task.scenario

    # Heavy imports (build_and_run's) after the input checks: bad input fails fast.
    if scenario.station == "sim":  # the rig renders nothing here
        from softarm_drake.sensors.rendering import require_rendering

        require_rendering(scenario.camera)

    meshcat = cli.start_meshcat(args)
    if meshcat is not None:
        task.draw(meshcat)
    t0 = time.perf_counter()
    session = cli.start_rerun(args, f"{task.name}: {scenario.name}")
    try:
        return build_and_run(args, scenario, scenario_file, task, meshcat, session, t0)
    finally:
        if session is not None and not session.closed:
            session.discard()  # the run did not finish: no recording in --out


def build_and_run(args, scenario, scenario_file, task, meshcat, session, t0) -> int:
    """Build the Diagram (with the live view's observer), open the run log, run and report."""
    from softarm_drake.simulation.diagram import build_diagram

    view = None
    if session is not None:
        from softarm_drake.viz.rerun_view import LiveView

        view = LiveView(session, None, scenario.arm)
    ad = build_diagram(
        scenario,
        meshcat=meshcat,
        scene_setup=task.scene_setup(),
        target_source=task.target_source(),
        safety=task.safety(),
        observer=view.observer if view is not None else None,
    )
    if meshcat is not None and ad.station.cameras:
        from softarm_drake.viz.meshcat_viz import draw_camera_frusta

        draw_camera_frusta(meshcat, ad.station.cameras)
    if args.graphviz is not None:
        args.graphviz.parent.mkdir(parents=True, exist_ok=True)
        args.graphviz.write_text(ad.diagram.GetGraphvizString(max_depth=2))
    run_log = None
    if ad.station.kind == "rig":
        from softarm_drake.rig.runlog import scenario_header

        knowledge = getattr(task, "knowledge", None)
        header = scenario_header(
            scenario,
            "simulate",
            scenario_file=str(scenario_file),
            knowledge_file=str(Path(knowledge["file"]).resolve()) if knowledge else "",
            **task.log_header(),
        )
        run_log = cli.open_lcm_log(args, ad.station.bus, header)
    try:
        return run_and_report(args, scenario, scenario_file, task, ad, meshcat, run_log, t0, view)
    finally:
        if run_log is not None and run_log.path.exists() and run_log.path.name.endswith(".partial"):
            run_log.close()  # the run did not finish: the log stays beside --out
            print(f"the run's LCM log is kept at {run_log.path}", file=sys.stderr)


def run_and_report(args, scenario, scenario_file, task, ad, meshcat, run_log, t0, view) -> int:
    """Run the trials and write the outputs (``main`` after the Diagram is built)."""
    session = view.session if view is not None else None
    with contextlib.ExitStack() as stack:
        sinks = live_view(view, task, ad)
        video = stack.enter_context(camera_video(args, scenario, ad))
        bag_frames = None
        if args.mcap_images:
            from softarm_drake.replaying.bag import BagFrames

            bag_frames = BagFrames([c.name for c in ad.station.cameras])
        stack.enter_context(frame_sinks(ad, [video, bag_frames, *sinks]))
        t0_ns = time.time_ns()
        run = runs.run_task(scenario, task, ad, quiet=args.quiet, meshcat=meshcat, view=view)
        if video is not None:
            video.close()
        with atomic_output_dir(args.out) as out:
            summary = runs.write_run(
                out,
                scenario=scenario,
                scenario_file=scenario_file,
                task=task,
                run=run,
                ad=ad,
                record=args.record,
            )
            if video is not None:
                shutil.move(str(video.folder), out / "camera_video")
                summary["camera"]["videos"] = {
                    "folder": "camera_video",
                    "fps": video.fps,
                    "files": video.files,
                }
            summary["lcm_log"] = cli.place_lcm_log(run_log, out)
            contents = None
            if run_log is not None and args.mcap is not None:
                from softarm_drake.rig.runlog import read_log

                contents = read_log(out / "run.lcmlog" if run_log.into_out else run_log.path)
            runs.write_lab_views(
                args,
                out,
                summary,
                scenario=scenario,
                task=task,
                run=run,
                t0_ns=t0_ns,
                contents=contents,
                session=session,
                images=bag_frames.frames if bag_frames is not None else (),
            )
            summary["performance"] = runs.performance(run, t0)
            write_json(out / "summary.json", summary)
    runs.print_report(args.out, summary, task)
    cli.keep_meshcat_open(meshcat)
    cli.keep_rerun_open(args, args.out / "run.rrd" if session is not None else None)
    fault = task.fault(run)
    if fault:
        print(f"FAULT: {fault}", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


def live_view(view, task, ad) -> list:
    """Connect the live Rerun view (None: none) to the built Diagram: its
    logs, the task's scene; returns its frame sinks (the rendered cameras')."""
    if view is None:
        return []
    from softarm_drake.viz.rerun_view import RerunFrames, diagram_reader

    info = task.static_scene()
    view.session.scene(info.get("scene"), info.get("planned"), ad.station.cameras or [])
    view.reader = diagram_reader(ad)
    return [RerunFrames(view, [c.name for c in ad.station.cameras])] if ad.station.cameras else []


@contextlib.contextmanager
def frame_sinks(ad, sinks):
    """The tracker's frame sink for the run: every one of ``sinks`` (none: untouched)."""
    sinks = [s for s in sinks if s is not None]
    if not sinks:
        yield
        return
    from softarm_drake.vision.video import FrameTee

    tracker = ad.station.camera
    tracker.frame_sink = FrameTee(sinks)
    try:
        yield
    finally:
        tracker.frame_sink = None


@contextlib.contextmanager
def camera_video(args, scenario, ad):
    """``--camera-video``: a recorder on the tracker, writing beside ``--out``
    until the run's outputs move it in (removed if the run fails)."""
    if not args.camera_video:
        yield None
        return
    from softarm_drake.vision.video import VideoRecorder

    args.out.parent.mkdir(parents=True, exist_ok=True)
    # named for the sweep of what a killed run leaves (io.outputs.sweep_stale)
    folder = Path(tempfile.mkdtemp(prefix=stale_prefix(args.out, "video"), dir=args.out.parent))
    recorder = VideoRecorder(folder, [c.name for c in ad.station.cameras], 1.0 / scenario.camera.period_s)
    try:
        yield recorder
    finally:
        recorder.close()
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    cli.run(main)
