"""Plan-and-track over LCM against the rig emulator (``docs/tracking.md``, *On the rig*).

    .venv/bin/python benchmarks/bench_rig_tracking.py [--out out/bench_rig_tracking]
                                                      [--only lockstep,realtime,geofence,fitted]

- ``lockstep``: paper_scene and sphere_post_tilted, lockstep: wall time, real-time factor and
  the largest difference of the executed path from the pure simulation's.
- ``realtime``: paper_scene with both processes on the wall clock: goal, contact (truth), max
  deviation, real-time factor, duration against the path's schedule, command lateness.
- ``geofence``: the bench's box 25 mm nearer the path than planned: when the geofence vents, the
  true clearance then and over the trial, and the same run unguarded.
- ``fitted``: for each emulated arm (the model_fit benchmark's soft and slow arms), the
  excitation and fit over LCM, then tracking on paper_scene with the fitted arm against that arm.

Not a test: times depend on the machine. Writes ``bench_rig_tracking.json``.
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
MOVED = REPO / "tests" / "data" / "scenes" / "paper_scene_box_moved.yaml"
LENIENT = "{rig: {link_timeout_s: 10.0, scene_wait_s: 60.0}}"
ARMS = {  # as benchmarks/bench_fit_arm.py
    "soft_low_preload": (
        "{full_length_m: 0.584, full_bend_offset_m: 0.330, elongation_preload_pa: 3000.0}",
        "controller: {pressure_limit_pa: [18000.0, 25000.0, 25000.0, 25000.0, 25000.0]}",
    ),
    "slow_high_preload": (
        "{elongation_natural_frequency_rad_s: 3.5, bending_natural_frequency_rad_s: 4.5, "
        "pea_gas_time_constant_s: 0.3, bellows_gas_time_constant_s: 0.4, elongation_preload_pa: 7000.0}",
        "",
    ),
}
_port = iter(range(7900, 8000))


def url() -> str:
    return f"udpm://239.255.76.67:{next(_port)}?ttl=0"


def emulator(u, out, *args):
    out.parent.mkdir(parents=True, exist_ok=True)
    log = open(out.with_suffix(".log"), "w")
    proc = subprocess.Popen(
        [PY, "-m", "softarm_drake.rig_emulator", "--lcm-url", u, "--out", str(out), *map(str, args)],
        cwd=REPO,
        stdout=log,
        stderr=subprocess.STDOUT,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    deadline = time.monotonic() + 120
    while "waiting for a controller" not in out.with_suffix(".log").read_text():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(out.with_suffix(".log").read_text())
        time.sleep(0.05)
    return proc


def run(*args) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", *map(str, args)], cwd=REPO, capture_output=True, text=True)


def summary(path: Path) -> dict:
    return json.loads((path / "summary.json").read_text())


def pair(out: Path, scenario: str, scene: str, *, emu_scenario=None, emu_scene=None, text=LENIENT, trials=1):
    u = url()
    emu = emulator(
        u,
        out / "emu",
        "--scenario",
        emu_scenario or scenario,
        "--scene",
        emu_scene or scene,
        "--scenario-text",
        text,
        "--trials",
        trials,
    )
    t0 = time.perf_counter()
    p = run(
        "softarm_drake.simulate",
        "--scenario",
        scenario,
        "--scenario-text",
        text,
        "--scene",
        scene,
        "--lcm-url",
        u,
        "--out",
        out / "rig",
        "--quiet",
    )
    wall = time.perf_counter() - t0
    emu.wait(timeout=120)
    if p.returncode not in (0, 3):
        raise RuntimeError(p.stderr)
    return summary(out / "rig"), wall, json.loads((out / "emu" / "emulator.json").read_text())


def lockstep(out: Path) -> dict:
    import numpy as np

    rows = {}
    for scene in ("paper_scene", "sphere_post_tilted"):
        live, wall, _ = pair(out / scene, "rig_tracking", scene)
        run(
            "softarm_drake.simulate",
            "--scenario",
            "paper_obstacle_tracking",
            "--scene",
            scene,
            "--out",
            out / scene / "sim",
            "--quiet",
        )
        pure = summary(out / scene / "sim")
        diff = np.abs(np.array(live["executed"]) - np.array(pure["executed"])).max()
        rows[scene] = {
            "command_wall_s": wall,
            "realtime_factor": live["performance"]["realtime_factor"],
            "max_abs_difference_from_simulation_m": float(diff),
            "max_path_deviation_m": live["max_path_deviation_m"],
            "contact": live["contact"],
            "scene_check": live["scene_check"]["status"],
        }
    return rows


def realtime(out: Path) -> dict:
    text = "{rig: {link_timeout_s: 10.0, scene_wait_s: 60.0, lockstep: false}}"
    live, wall, emu = pair(out, "rig_tracking", "paper_scene", text=text)
    pure = run(
        "softarm_drake.simulate", "--scenario", "paper_obstacle_tracking", "--out", out / "sim", "--quiet"
    )
    assert pure.returncode == 0, pure.stderr
    return {
        "reached_goal": live["reached_goal"],
        "contact": live["contact"],
        "max_path_deviation_m": live["max_path_deviation_m"],
        "duration_s": live["duration_s"],
        "lockstep_duration_s": summary(out / "sim")["duration_s"],
        "realtime_factor": live["performance"]["realtime_factor"],
        "command_wall_s": wall,
        "max_command_lateness_s": emu["max_command_lateness_s"],
        "tip_messages_missing": live["rig"]["tip_messages_missing"],
    }


def geofence(out: Path) -> dict:
    guarded, _, _ = pair(out / "guarded", "rig_tracking", "paper_scene", emu_scene=MOVED)
    off = "{rig: {link_timeout_s: 10.0, scene_wait_s: 60.0}, tracking: {geofence: {enabled: false}}}"
    unguarded, _, _ = pair(out / "unguarded", "rig_tracking", "paper_scene", emu_scene=MOVED, text=off)
    return {
        "guarded": {
            "reason": guarded["vent_reason"],
            "contact": guarded["contact"],
            "min_true_body_clearance_m": guarded["min_body_obstacle_distance_m"],
            "duration_s": guarded["duration_s"],
        },
        "unguarded": {
            "contact": unguarded["contact"],
            "min_true_body_clearance_m": unguarded["min_body_obstacle_distance_m"],
        },
    }


def fitted(out: Path) -> dict:
    rows = {}
    for name, (arm, limits) in ARMS.items():
        d = out / name
        d.mkdir(parents=True, exist_ok=True)
        (d / "emu.yaml").write_text(f"base: rig_tracking\nname: emulated_{name}\narm: {arm}\n{limits}\n")
        (d / "ctl.yaml").write_text(f"base: rig_tracking\nname: controller_{name}\n{limits}\n")
        u = url()
        emu = emulator(u, d / "emu_fit", "--scenario", d / "emu.yaml", "--idle-timeout", 30)
        t0 = time.perf_counter()
        e = run(
            "softarm_drake.fit_arm",
            "experiment",
            "--scenario",
            d / "ctl.yaml",
            "--lcm-url",
            u,
            "--out",
            d / "excitation",
            "--quiet",
        )
        assert e.returncode == 0, e.stderr
        f = run(
            "softarm_drake.fit_arm",
            "fit",
            "--data",
            d / "excitation" / "excitation.csv",
            "--scenario",
            d / "ctl.yaml",
            "--out",
            d / "fit",
            "--quiet",
        )
        assert f.returncode == 0, f.stderr
        fit_s = time.perf_counter() - t0
        emu.terminate()
        emu.wait(timeout=60)
        (d / "fitted.yaml").write_text(
            f"base: ctl.yaml\nname: fitted_{name}\narm_file: fit/arm_fitted.yaml\n"
        )
        live, wall, _ = pair(d, str(d / "fitted.yaml"), "paper_scene", emu_scenario=str(d / "emu.yaml"))
        rows[name] = {
            "fit_held_out": f.stdout.strip().splitlines()[-2] if f.stdout else "",
            "experiment_and_fit_s": fit_s,
            "reached_goal": live["reached_goal"],
            "contact": live["contact"],
            "max_path_deviation_m": live["max_path_deviation_m"],
            "geofence_tripped": live["geofence"]["tripped"],
            "duration_s": live["duration_s"],
        }
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=REPO / "out" / "bench_rig_tracking")
    p.add_argument("--only", default="lockstep,realtime,geofence,fitted")
    args = p.parse_args()
    parts = {"lockstep": lockstep, "realtime": realtime, "geofence": geofence, "fitted": fitted}
    result = {}
    for name in args.only.split(","):
        d = args.out / name
        d.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        result[name] = parts[name](d)
        result[name + "_wall_s"] = time.perf_counter() - t0
        print(json.dumps({name: result[name]}, indent=1), flush=True)
    (args.out / "bench_rig_tracking.json").write_text(json.dumps(result, indent=1))
    print(f"wrote {args.out / 'bench_rig_tracking.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
