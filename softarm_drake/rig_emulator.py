"""The rig emulator process: plant, valves and camera behind the rig's LCM
channels (``docs/rig.md``; protocol in :mod:`softarm_drake.emulator.server`).

python -m softarm_drake.rig_emulator [--scenario FILE|NAME] [--scene FILE|NAME] [--lcm-url URL]
                                     [--trials N] [--idle-timeout S] [--out DIR]
"""

import dataclasses as dc
import sys
import time

from softarm_drake import cli
from softarm_drake.errors import EXIT_OK, InputError

EXAMPLES = """\
  python -m softarm_drake.rig_emulator &                     # serve the rig on the default LCM URL
  python -m softarm_drake.simulate --scenario rig --trials 3
  python -m softarm_drake.rig_emulator --lcm-url "udpm://239.255.76.67:7668?ttl=0" --trials 3
  python -m softarm_drake.rig_emulator --scenario my_rig.yaml --idle-timeout 600
  python -m softarm_drake.rig_emulator --scene paper_scene &    # a bench with the paper's obstacle
  python -m softarm_drake.simulate --scenario rig_tracking      # plan and track around it over LCM

The emulator serves trials until the controller's run ends (SHUTDOWN), --trials trials, or
--idle-timeout seconds without a trial start; lockstep or real time as the scenario's rig.lockstep.
With --scene (or a scenario with a tracking: section) it holds that scene's obstacles: it declares
them on SOFTARM_BENCH_SCENE and sends the arm body's true clearance with its ground truth.
Every run writes run.lcmlog (an LCM log of the bus) and emulator.json into --out; with --rerun-view
the emulator's own view of the run (the true arm, the commands it applies, its camera) in Rerun.
"""


def build_parser():
    p = cli.parser(
        "rig_emulator", "Emulate the soft-arm rig (valves, plant, camera) behind its LCM channels.", EXAMPLES
    )
    cli.add_scenario(p, "rig_emulator")
    cli.add_scenario(
        p,
        None,
        kind="scene",
        help="the obstacle scene the bench holds, a file or a built-in name "
        "(default: the scenario's tracking.scene, if it has a tracking: section; else none)",
    )
    cli.add_lcm_url(p)
    p.add_argument("--trials", type=int, help="exit after serving this many trials")
    p.add_argument("--idle-timeout", type=float, help="exit after this long (s) without a trial start")
    cli.add_lab_tools(p, mcap=False)
    cli.add_lcm_log(p)
    cli.add_outputs(p, "out/rig_emulator")
    return p


@cli.command(build_parser)
def main(args) -> int:
    from softarm_drake.config.scenario import load_scenario, validate_scenario
    from softarm_drake.rig.config import with_lcm_url

    scenario_file = cli.resolve_file("scenario", args.scenario)
    scenario = load_scenario(scenario_file, cli.scenario_text(args))
    if args.lcm_url is not None:
        scenario = dc.replace(scenario, rig=with_lcm_url(scenario.rig, args.lcm_url))
    if args.trials is not None and args.trials < 1:
        raise InputError(f"--trials must be >= 1, got {args.trials}")
    if args.idle_timeout is not None and not args.idle_timeout > 0:
        raise InputError(f"--idle-timeout must be > 0 s, got {args.idle_timeout}")
    cli.check_lab_tools(args)
    scene = load_bench_scene(args, scenario, scenario_file)
    from softarm_drake.sensors.rendering import require_rendering

    require_rendering(scenario.camera)
    try:
        validate_scenario(dc.replace(scenario, station="rig"))
    except ValueError as exc:
        raise InputError(f"{scenario_file}: {exc}") from exc

    from softarm_drake.emulator.server import RigEmulator
    from softarm_drake.rig.runlog import scenario_header
    from softarm_drake.rig.transport import LcmBus

    def log(msg):
        if not args.quiet:
            print(f"rig_emulator: {msg}", file=sys.stderr, flush=True)

    url = scenario.rig.lcm.lcm_url
    try:
        bus = LcmBus(scenario.rig.lcm)
    except RuntimeError as exc:
        raise InputError(str(exc)) from exc
    held = scene_record(scene)
    run_log = cli.open_lcm_log(
        args,
        bus,
        scenario_header(scenario, "rig_emulator", scenario_file=str(scenario_file), bench_scene=held),
    )
    emulator = RigEmulator(scenario, bus=bus, log=log, scene=scene, live_view=args.rerun_view is not None)
    session = cli.start_rerun(args, f"rig emulator: {scenario.name}")
    if session is not None:  # the emulator's own view: the true arm, what it applies, its camera
        from softarm_drake.viz.rerun_view import LiveView, RerunFrames, emulator_reader

        session.scene(scene, None, emulator.station.cameras or [])
        emulator.view = LiveView(session, emulator_reader(emulator), scenario.arm)
        if emulator.station.cameras:
            emulator.station.camera.frame_sink = RerunFrames(
                emulator.view, [c.name for c in emulator.station.cameras]
            )
    mode = "lockstep" if scenario.rig.lockstep else "real time"
    holding = f", holding scene {scene.name!r}" if scene is not None else ""
    log(f"serving on {url} ({mode}{holding}); waiting for a controller")
    t0 = time.perf_counter()
    reason = "an error"
    try:
        emulator.serve(max_trials=args.trials, idle_timeout_s=args.idle_timeout)
        reason = "SHUTDOWN from the controller" if emulator.io.shutdown else "done serving"
    except BaseException as exc:
        reason = cli.stop_reason(exc)
        raise
    finally:
        with cli.signals_held():  # a second Ctrl-C cannot skip the vent
            emulator.stop(reason)  # vents the trial being served, says why
            bus.drain()  # our last messages into the run log
            io = emulator.io
            cli.finish_outputs(
                args,
                run_log,
                {
                    "scenario": scenario.name,
                    "scenario_file": str(scenario_file),
                    "lcm_url": url,
                    "mode": mode,
                    "scene": held,
                    "stopped_because": reason,
                    "trials_served": emulator.trials_served,
                    "commands_received": io.received,
                    "commands_rejected": io.rejected,
                    "commands_missing": io.commands_missing(),
                    "frames_published": io.published_frames,
                    "camera": {
                        "kind": scenario.camera.kind,
                        "tracker_frames": emulator.camera_frames or None,
                        "views_without_ball": emulator.views_without_ball or None,
                    },
                    "max_command_lateness_s": io.max_command_lateness_s if not scenario.rig.lockstep else 0.0,
                    "wall_time_s": time.perf_counter() - t0,
                },
                "emulator.json",
                rerun=session,
            )
            log(f"stopped ({reason}): {emulator.trials_served} trial(s); wrote {args.out}/")
    return EXIT_OK


def load_bench_scene(args, scenario, scenario_file):
    """The scene the emulator holds: ``--scene``, else the scenario's
    ``tracking.scene``, else None (InputError, exit 2, for one it cannot load)."""
    from softarm_drake.planning.scene import load_scene

    if args.scene is not None:
        path = cli.resolve_file("scene", args.scene)
    elif scenario.tracking is not None:
        path = cli.resolve_file("scene", scenario.tracking.scene, relative_to=[scenario_file.parent])
    else:
        return None
    try:
        return load_scene(path)
    except InputError as exc:
        raise InputError(f"the emulator cannot load scene {path}: {exc}") from exc


def scene_record(scene) -> dict | None:
    """What the logs say of the scene the emulator holds."""
    if scene is None:
        return None
    from softarm_drake.planning.scene import obstacles_digest

    return {
        "name": scene.name,
        "digest": obstacles_digest(scene),
        "obstacles": [o.name for o in scene.obstacles],
    }


if __name__ == "__main__":
    cli.run(main)
