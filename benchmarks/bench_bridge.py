"""Serial-bridge reaction time: from the controller falling silent to the
VENT frame on the wire.

    .venv/bin/python benchmarks/bench_bridge.py [--repeats 20]

The real command (``python -m softarm_drake.serial_bridge``) on one end of a
pseudo-terminal wire (:class:`softarm_drake.rig.ptywire.PtyWire`), the
reference MCU program on the other, and a controller in this process that
publishes valve commands at 5 Hz for 1 s and then stops. The reaction time
is measured on the wire: from the last set-point frame the bridge sent to
its VENT frame; the bridge's ``--command-timeout`` (0.5 s) is the floor, the
rest is the bridge's reaction. Each repeat is a new trial (the bridge
resumes on a new trial's first command). Writes out/bench_bridge.json. Not a
test: figures depend on the machine.
"""

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from softarm_drake.config.scenario import load_scenario
from softarm_drake.rig import messages as m
from softarm_drake.rig.ptywire import PtyWire
from softarm_drake.rig.transport import LcmBus

REPO = Path(__file__).resolve().parents[1]
MCU = REPO / "softarm_drake" / "rig" / "mcu" / "main.py"
TARGET = [10000.0, 2000.0, 0.0, 3000.0, 0.0]


def free_url() -> str:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        return f"udpm://239.255.76.67:{s.getsockname()[1]}?ttl=0"


def wait_for(condition, limit_s=60.0, poll=lambda: time.sleep(0.002)):
    deadline = time.monotonic() + limit_s
    while not condition():
        if time.monotonic() > deadline:
            raise SystemExit("timed out: a peer hung")
        poll()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--command-timeout", type=float, default=0.5)
    p.add_argument("--out", type=Path, default=REPO / "out" / "bench_bridge.json")
    args = p.parse_args()
    channel = load_scenario(REPO / "diagrams" / "rig.yaml").rig.channels.valve_command
    url = free_url()
    wire = PtyWire()
    wire.start()
    with tempfile.TemporaryDirectory() as d:
        mcu = subprocess.Popen([sys.executable, str(MCU), "--port", wire.mcu], stderr=subprocess.DEVNULL)
        bridge = subprocess.Popen(
            [sys.executable, "-m", "softarm_drake.serial_bridge", "--port", wire.host, "--lcm-url", url]
            + ["--command-timeout", str(args.command_timeout), "--out", str(Path(d) / "bridge"), "--quiet"],
            cwd=REPO,
        )
        bus = LcmBus(url)
        reactions = []
        try:
            for trial in range(1, args.repeats + 1):
                sent_before = len(wire.commands())
                seq = 0
                # the trial's first command until the bridge forwards it (it may still be starting)
                while len([c for _, c in wire.commands()[sent_before:] if c != "vent"]) == 0:
                    msg = m.make_command(
                        t_s=0.0, trial=trial, sequence=0, measurement_sequence=-1, pressures=TARGET
                    )
                    bus.publish(channel, msg.encode())
                    time.sleep(0.05)
                for seq in range(1, 6):  # 1 s at 5 Hz, then silence
                    time.sleep(0.2)
                    msg = m.make_command(
                        t_s=0.2 * seq,
                        trial=trial,
                        sequence=seq,
                        measurement_sequence=seq - 1,
                        pressures=TARGET,
                    )
                    bus.publish(channel, msg.encode())
                wait_for(lambda: wire.commands() and wire.commands()[-1][1] == "vent")
                mine = wire.commands()[sent_before:]
                last_set = max(t for t, c in mine if c != "vent")
                vent = min(t for t, c in mine if c == "vent" and t > last_set)
                reactions.append(vent - last_set)
        finally:
            bridge.terminate()
            bridge.wait(timeout=30)
            mcu.terminate()
            mcu.wait(timeout=30)
            wire.close()
    r = np.array(reactions)
    result = {
        "repeats": len(r),
        "command_timeout_s": args.command_timeout,
        "silence_to_vent_s": {"median": float(np.median(r)), "max": float(r.max()), "min": float(r.min())},
        "beyond_timeout_ms": {
            "median": float(np.median(r - args.command_timeout) * 1e3),
            "max": float((r.max() - args.command_timeout) * 1e3),
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
