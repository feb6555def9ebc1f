"""Rig-link figures: latency from tip measurement received to
valve command published (median, p99), message loss, and agreement with
the pure simulation, over UDP multicast on loopback, two processes.

    .venv/bin/python benchmarks/bench_rig.py                 # lockstep, 3 trials of the paper's test
    .venv/bin/python benchmarks/bench_rig.py --soak 600      # + real-time soak: 600 s at 5 Hz
    .venv/bin/python benchmarks/bench_rig.py --logging 5     # + run-log overhead: 5 pairs with, 5 without

Latency is taken inside the controller process (wall clock): from the
moment the LCM handler receives tip measurement k to the moment the
valve command computed from it is encoded for publishing. Loss is the
number of sequence numbers missing at each receiver (tip measurements at
the controller, valve commands at the emulator). The logging overhead is
the lockstep run's real-time factor with both processes writing their run
logs against the same run with ``--no-lcm-log``, alternated, medians
compared. Writes out/bench_rig.json.
Not a test: figures depend on the machine.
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

REPO = Path(__file__).resolve().parents[1]


def free_url() -> str:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("", 0))
        return f"udpm://239.255.76.67:{s.getsockname()[1]}?ttl=0"


def run_pair(work: Path, trials: int, duration: float, realtime: bool, log: bool = True) -> dict:
    url = free_url()
    work.mkdir(parents=True, exist_ok=True)
    emu_scn = work / "emu.yaml"
    rig_scn = work / "rig.yaml"
    lockstep = "false" if realtime else "true"
    emu_scn.write_text(f"name: bench_emulator\nrig:\n  lockstep: {lockstep}\n")
    rig_scn.write_text(
        f"name: bench_rig\nstation: rig\nrig:\n  lockstep: {lockstep}\ntask:\n  trials: {trials}\n"
        f"  trial_duration_s: {duration}\n"
    )
    py = sys.executable
    emu = subprocess.Popen(
        [
            py,
            "-m",
            "softarm_drake.rig_emulator",
            "--scenario",
            emu_scn,
            "--lcm-url",
            url,
            "--trials",
            str(trials),
            "--out",
            work / "emu",
            "--quiet",
            *([] if log else ["--no-lcm-log"]),
        ],
        cwd=REPO,
    )
    t0 = time.perf_counter()
    ctl = subprocess.run(
        [
            py,
            "-m",
            "softarm_drake.simulate",
            "--scenario",
            rig_scn,
            "--lcm-url",
            url,
            "--out",
            work / "rig",
            "--quiet",
            *([] if log else ["--no-lcm-log"]),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    emu.wait(timeout=120)
    if ctl.returncode != 0:
        raise SystemExit(ctl.stderr)
    rig = json.loads((work / "rig" / "summary.json").read_text())
    e = json.loads((work / "emu" / "emulator.json").read_text())
    return {"wall_s": wall, "summary": rig, "emulator": e}


def write_cost_s(path: Path, n: int = 20_000) -> float:
    """Seconds per event for RunLog to record a rig status with 4 samples."""
    from softarm_drake.rig import messages as m
    from softarm_drake.rig.runlog import RunLog
    from softarm_drake.rig.transport import LcmBus

    log = RunLog(LcmBus("memq://"), path, {"process": "bench"})
    data = m.make_status(
        t_s=1.0,
        trial=1,
        sequence=1,
        samples={"t_s": [0.0] * 4, "chamber_pressure": np.zeros((4, 5)), "valve_pressure": np.zeros((4, 5))},
    ).encode()
    t0 = time.perf_counter()
    for _ in range(n):
        log._write("SOFTARM_RIG_STATUS", data)
    cost = (time.perf_counter() - t0) / n
    log.close()
    return cost


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=3)
    p.add_argument("--soak", type=float, default=0.0, help="also a real-time soak of this many seconds")
    p.add_argument("--logging", type=int, default=0, help="also the run-log overhead over this many pairs")
    p.add_argument("--out", type=Path, default=REPO / "out" / "bench_rig.json")
    args = p.parse_args()
    result = {}
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        r = run_pair(work / "lockstep", args.trials, 30.0, realtime=False)
        sim = subprocess.run(
            [
                sys.executable,
                "-m",
                "softarm_drake.simulate",
                "--trials",
                str(args.trials),
                "--out",
                work / "sim",
                "--quiet",
            ],
            cwd=REPO,
            capture_output=True,
        )
        assert sim.returncode == 0
        a = json.loads((work / "sim" / "summary.json").read_text())
        diff = max(
            float(np.nanmax(np.abs(np.array(ta["rmse_m"], float) - np.array(tb["rmse_m"], float))))
            for ta, tb in zip(a["trials"], r["summary"]["trials"], strict=True)
        )
        result["lockstep"] = {
            "trials": args.trials,
            "wall_s": r["wall_s"],
            "latency_ms": r["summary"]["rig"]["latency_ms"],
            "tip_messages_missing": r["summary"]["rig"]["tip_messages_missing"],
            "commands_missing": r["emulator"]["commands_missing"],
            "max_rmse_difference_vs_simulation_m": diff,
            "realtime_factor": r["summary"]["performance"]["realtime_factor"],
        }
        if args.soak > 0:
            n = max(1, int(round(args.soak / 30.0)))
            s = run_pair(work / "soak", n, 30.0, realtime=True)
            result["realtime_soak"] = {
                "trials": n,
                "seconds": n * 30.0,
                "wall_s": s["wall_s"],
                "latency_ms": s["summary"]["rig"]["latency_ms"],
                "tip_messages_received": s["summary"]["rig"]["tip_messages_received"],
                "tip_messages_missing": s["summary"]["rig"]["tip_messages_missing"],
                "frames_published": s["emulator"]["frames_published"],
                "commands_received": s["emulator"]["commands_received"],
                "commands_missing": s["emulator"]["commands_missing"],
                "link_fault": s["summary"]["rig"]["link_fault"],
                "rmse_last_trial_m": s["summary"]["trials"][-1]["rmse_m"],
            }
        if args.logging > 0:
            rates = {True: [], False: []}
            for i in range(args.logging):
                for log in (True, False):
                    r = run_pair(work / f"log_{i}_{log}", args.trials, 30.0, realtime=False, log=log)
                    rates[log].append(r["summary"]["performance"]["realtime_factor"])
            with_log, without = float(np.median(rates[True])), float(np.median(rates[False]))
            cost = write_cost_s(work / "cost.lcmlog")
            events = r["summary"]["lcm_log"]["events"]
            result["logging_overhead"] = {
                "write_cost_us_per_event": cost * 1e6,
                "events_per_3_trial_run_controller": events,
                "estimated_overhead_percent": 100.0
                * cost
                * events
                / r["summary"]["performance"]["simulation_wall_time_s"],
                "pairs": args.logging,
                "realtime_factor_with_logs": with_log,
                "realtime_factor_without_logs": without,
                "all_with": rates[True],
                "all_without": rates[False],
                "overhead_percent": 100.0 * (1.0 - with_log / without),
            }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
