"""The rig emulator process: plant, valves and camera behind the rig's LCM
channels (``docs/rig.md``; protocol in :mod:`softarm_drake.emulator.server`).

python -m softarm_drake.rig_emulator [--scenario FILE|NAME] [--lcm-url URL] [--trials N]
                                     [--idle-timeout S] [--out DIR]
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

The emulator serves trials until the controller's run ends (SHUTDOWN), --trials trials, or
--idle-timeout seconds without a trial start; lockstep or real time as the scenario's rig.lockstep.
Every run writes run.lcmlog (an LCM log of the bus) and emulator.json into --out.
"""


def build_parser():
    p = cli.parser(
        "rig_emulator", "Emulate the soft-arm rig (valves, plant, camera) behind its LCM channels.", EXAMPLES
    )
    cli.add_scenario(p, "rig_emulator")
    cli.add_lcm_url(p)
    p.add_argument("--trials", type=int, help="exit after serving this many trials")
    p.add_argument("--idle-timeout", type=float, help="exit after this long (s) without a trial start")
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
    run_log = cli.open_lcm_log(
        args, bus, scenario_header(scenario, "rig_emulator", scenario_file=str(scenario_file))
    )
    emulator = RigEmulator(scenario, bus=bus, log=log)
    mode = "lockstep" if scenario.rig.lockstep else "real time"
    log(f"serving on {url} ({mode}); waiting for a controller")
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
                    "stopped_because": reason,
                    "trials_served": emulator.trials_served,
                    "commands_received": io.received,
                    "commands_rejected": io.rejected,
                    "commands_missing": io.commands_missing(),
                    "frames_published": io.published_frames,
                    "camera": {
                        "kind": scenario.camera.kind,
                        "tracker_frames": emulator.camera_frames or None,
                    },
                    "max_command_lateness_s": io.max_command_lateness_s if not scenario.rig.lockstep else 0.0,
                    "wall_time_s": time.perf_counter() - t0,
                },
                "emulator.json",
            )
            log(f"stopped ({reason}): {emulator.trials_served} trial(s); wrote {args.out}/")
    return EXIT_OK


if __name__ == "__main__":
    cli.run(main)
