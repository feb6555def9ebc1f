"""LCM <-> the valve MCU over a serial port (``docs/rig.md``, "Serial bridge";
the rules: :mod:`softarm_drake.rig.bridge`).

python -m softarm_drake.serial_bridge --port DEV [--baud N] [--lcm-url URL] [--scenario FILE|NAME]
                                      [--command-timeout S] [--mcu-timeout S] [--hello-timeout S]
                                      [--duration S] [--out DIR]

It first asks the MCU for its protocol version and payload sizes (MCU_HELLO)
and sends no set-point to an MCU that differs from it or does not answer
within --hello-timeout: a fault, exit 3. Whatever ends it (SHUTDOWN from the
controller, --duration, Ctrl-C, SIGTERM, an error), the last frame it writes
to the MCU is VENT. Exit codes: 0
SHUTDOWN or --duration, 2 bad input, 3 the MCU link failed (at any time) or the MCU was refused, 130 Ctrl-C,
143 SIGTERM.
"""

import copy
import math
import sys
import time

from softarm_drake import cli
from softarm_drake.errors import EXIT_FAULT, EXIT_OK, InputError

EXAMPLES = """\
  python -m softarm_drake.serial_bridge --port /dev/ttyACM0
  python -m softarm_drake.serial_bridge --port /dev/ttyUSB0 --baud 921600 --lcm-url "udpm://239.255.76.67:7667?ttl=0"
  python -m softarm_drake.serial_bridge --port /dev/pts/3 --duration 60 --out out/bridge

Valve commands from SOFTARM_VALVE_COMMAND go to the MCU as SET_PRESSURES / VENT frames; MCU
pressure readings come back as status_t on SOFTARM_RIG_STATUS. Every run writes run.lcmlog
(an LCM log of the bus) and bridge.json into --out.
"""


def build_parser():
    p = cli.parser(
        "serial_bridge",
        "Bridge the rig's LCM channels to the valve MCU over serial (framed, CRC-16).",
        EXAMPLES,
    )
    p.add_argument("--port", required=True, help="serial device, e.g. /dev/ttyACM0")
    p.add_argument("--baud", type=int, default=115200, help="baud rate (default 115200)")
    cli.add_lcm_url(p)
    cli.add_scenario(
        p, "rig", help="channels, LCM settings and pressure limits: a scenario file or built-in name"
    )
    p.add_argument(
        "--duration", type=float, help="stop after this many seconds (default: until SHUTDOWN or Ctrl-C)"
    )
    p.add_argument(
        "--command-timeout",
        type=float,
        default=None,
        help="vent when the controller is silent this long during a trial (s; default: the scenario's "
        "rig.command_timeout_s, 0.5)",
    )
    p.add_argument("--mcu-timeout", type=float, default=0.5, help="vent when the MCU is silent this long (s)")
    p.add_argument(
        "--hello-timeout",
        type=float,
        default=2.0,
        help="refuse the MCU when it has not answered HELLO with its protocol version within this (s)",
    )
    cli.add_lcm_log(p)
    cli.add_outputs(p, "out/serial_bridge")
    return p


@cli.command(build_parser)
def main(args) -> int:
    for name in ("duration", "mcu_timeout", "command_timeout", "hello_timeout"):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InputError(f"--{name.replace('_', '-')} must be > 0 s, got {v}")
    if args.baud <= 0:
        raise InputError(f"--baud must be > 0, got {args.baud}")
    from softarm_drake.config.scenario import load_scenario

    scenario = load_scenario(cli.resolve_file("scenario", args.scenario), cli.scenario_text(args))
    import serial

    from softarm_drake.rig.bridge import SerialBridge
    from softarm_drake.rig.runlog import scenario_header
    from softarm_drake.rig.transport import LcmBus

    params = copy.copy(scenario.rig.lcm)
    if args.lcm_url:
        params.lcm_url = args.lcm_url
    try:
        port = serial.Serial(args.port, args.baud, timeout=0)
    except (serial.SerialException, ValueError, OSError) as exc:
        raise InputError(f"cannot open serial port {args.port!r}: {exc}") from exc
    try:
        bus = LcmBus(params)
    except RuntimeError as exc:
        port.close()
        raise InputError(str(exc)) from exc
    log = cli.open_lcm_log(args, bus, scenario_header(scenario, "serial_bridge"))
    bridge = SerialBridge(
        port,
        bus,
        channels=scenario.rig.channels,
        pressure_limits_pa=scenario.controller.pressure_limit_pa,
        mcu_timeout_s=args.mcu_timeout,
        command_timeout_s=args.command_timeout or scenario.rig.command_timeout_s,
        hello_timeout_s=args.hello_timeout,
    )
    if not args.quiet:
        print(f"serial_bridge: {args.port} @ {args.baud} <-> {params.lcm_url}", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    reason = "an error"
    try:
        if bridge.connect() and not args.quiet:
            version, watchdog_ms = bridge.mcu_hello[:2]
            print(
                f"serial_bridge: MCU accepted (protocol {version}, watchdog {watchdog_ms} ms)",
                file=sys.stderr,
                flush=True,
            )
        while not bridge.stop_reason and (args.duration is None or time.monotonic() - t0 < args.duration):
            bridge.poll(5)
        reason = bridge.stop_reason or f"--duration {args.duration:g} s elapsed"
    except BaseException as exc:
        reason = cli.stop_reason(exc)
        raise
    finally:
        with cli.signals_held():  # a second Ctrl-C cannot skip the VENT
            try:
                bridge.close(reason)  # VENT first
            finally:
                port.close()
                bus.drain()  # the final status into the run log
                summary = {
                    "port": args.port,
                    "baud": args.baud,
                    "lcm_url": params.lcm_url,
                    "stopped_because": reason,
                    "wall_time_s": time.monotonic() - t0,
                    **bridge.summary(),
                }
                cli.finish_outputs(args, log, summary, "bridge.json")
                if not args.quiet:
                    print(
                        f"serial_bridge: stopped ({reason}), vented; {summary['frames_sent']} frames sent, "
                        f"{summary['mcu_frames']} MCU frames, {summary['corrupt_frames_dropped']} corrupt "
                        f"dropped; wrote {args.out}/",
                        file=sys.stderr,
                    )
    if bridge.fault:
        print(f"FAULT: {bridge.fault}", file=sys.stderr)
        return EXIT_FAULT
    if bridge.counters.link_losses:
        print(
            f"FAULT: lost the MCU link {bridge.counters.link_losses} time(s) "
            "(each vented; heard again after)",
            file=sys.stderr,
        )
        return EXIT_FAULT
    return EXIT_OK


if __name__ == "__main__":
    cli.run(main)
