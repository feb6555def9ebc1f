"""LCM <-> the valve MCU over a serial port (``docs/rig.md``).

python -m softarm_drake.serial_bridge --port DEV [--baud N] [--lcm-url URL] [--scenario FILE|NAME]
                                      [--duration S] [--out DIR]

Protocol: :mod:`softarm_drake.rig.serial_protocol`.
"""

import copy
import sys
import time

from softarm_drake import cli
from softarm_drake.errors import EXIT_FAULT, EXIT_OK, InputError
from softarm_drake.io.outputs import atomic_output_dir, write_json

EXAMPLES = """\
  python -m softarm_drake.serial_bridge --port /dev/ttyACM0
  python -m softarm_drake.serial_bridge --port /dev/ttyUSB0 --baud 921600 --lcm-url "udpm://239.255.76.67:7667?ttl=0"
  python -m softarm_drake.serial_bridge --port /dev/pts/3 --duration 60 --out out/bridge

Valve commands from SOFTARM_VALVE_COMMAND go to the MCU as SET_PRESSURES / VENT frames; MCU
pressure readings come back as status_t on SOFTARM_RIG_STATUS. Ctrl-C stops it and writes bridge.json.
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
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    p.add_argument("--mcu-timeout", type=float, default=0.5, help="vent when the MCU is silent this long (s)")
    cli.add_outputs(p, "out/serial_bridge")
    return p


@cli.command(build_parser)
def main(args) -> int:
    if args.baud <= 0:
        raise InputError(f"--baud must be > 0, got {args.baud}")
    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration must be > 0 s, got {args.duration}")
    if not args.mcu_timeout > 0:
        raise InputError(f"--mcu-timeout must be > 0 s, got {args.mcu_timeout}")
    from softarm_drake.config.scenario import load_scenario

    scenario = load_scenario(cli.resolve_file("scenario", args.scenario))
    import serial
    from pydrake.lcm import DrakeLcm

    from softarm_drake.rig.bridge import SerialBridge

    try:
        port = serial.Serial(args.port, args.baud, timeout=0)
    except (serial.SerialException, ValueError) as exc:
        raise InputError(f"cannot open serial port {args.port!r}: {exc}") from exc
    params = copy.copy(scenario.rig.lcm)
    if args.lcm_url:
        params.lcm_url = args.lcm_url
    url = params.lcm_url
    lcm = DrakeLcm(params)
    bridge = SerialBridge(
        port,
        lcm,
        channels=scenario.rig.channels,
        pressure_limits_pa=scenario.controller.pressure_limit_pa,
        mcu_timeout_s=args.mcu_timeout,
    )
    if not args.quiet:
        print(f"serial_bridge: {args.port} @ {args.baud} <-> {url}", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    try:
        while args.duration is None or time.monotonic() - t0 < args.duration:
            bridge.poll(5)
    except KeyboardInterrupt:
        pass
    finally:
        port.close()
    summary = {"port": args.port, "baud": args.baud, "lcm_url": url, "wall_time_s": time.monotonic() - t0}
    summary.update(bridge.summary())
    with atomic_output_dir(args.out) as out:
        write_json(out / "bridge.json", summary)
    if not args.quiet:
        print(
            f"serial_bridge: {summary['frames_sent']} frames sent, {summary['mcu_frames']} MCU frames, "
            f"{summary['corrupt_frames_dropped']} corrupt dropped; wrote {args.out}/bridge.json",
            file=sys.stderr,
        )
    if bridge.fault:
        print(f"FAULT: {bridge.fault}", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


if __name__ == "__main__":
    cli.run(main)
