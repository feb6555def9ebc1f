"""Fitting emulated "real arms" over LCM, and what the fitted model buys
downstream (``docs/model_fit.md``).

    .venv/bin/python benchmarks/bench_fit_arm.py [--out out/bench_fit_arm] [--arms stiff,...]

For each arm below, the rig emulator runs that arm (its own scenario) and
``fit_arm experiment`` runs the controller-side scenario (the default arm
model) against it over LCM, lockstep; ``fit_arm fit`` then fits the
default model to the record. Reported: held-out tip RMSE per axis before
and after, each parameter's relative error against the emulated truth
(determined ones and the ones the fit flags), fit time.

Then, on the arm ``soft_low_preload``: a knowledge database around the
paper's target (±2 cm, 1 cm grid, 30 trials) built from the fitted model
and one from the default model, each seeding trial 1 of the control test
over LCM on the emulated arm (the controller with the matching model):
reach (first within 2 mm) and settle (within 2 mm from then on) times and
RMSE of trial 1.

Not a test: times depend on the machine.
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable

#: the emulated real arms (ArmParams fields that differ from the defaults)
ARMS = {
    "stiff": {"full_length_m": 0.447, "full_bend_offset_m": 0.142},  # +30 % stiffness, elongation and bending
    "soft_low_preload": {
        "full_length_m": 0.584,
        "full_bend_offset_m": 0.330,
        "elongation_preload_pa": 3000.0,
    },
    "slow_high_preload": {  # natural frequencies x0.5, gas time constants x2, 7 kPa preload
        "elongation_natural_frequency_rad_s": 3.5,
        "bending_natural_frequency_rad_s": 4.5,
        "pea_gas_time_constant_s": 0.3,
        "bellows_gas_time_constant_s": 0.4,
        "elongation_preload_pa": 7000.0,
    },
    "hysteretic": {  # a Bouc-Wen loop, a 2x faster elongation mode, a 2x faster pea line
        "hysteresis_pressure_pa": 300.0,
        "elongation_natural_frequency_rad_s": 14.0,
        "pea_gas_time_constant_s": 0.075,
    },
    "own_valves": {},  # the default arm behind five regulators unlike the datasheet (VALVES)
}
#: the emulated arms' own valves (a scenario valves: section), where they are not the datasheet's
VALVES = {
    "own_valves": {
        "channels": {
            "pea": {"dead_zone_pa": 3000.0, "time_constant_s": 0.03, "exhaust_time_constant_s": 0.08},
            "b1": {"dead_zone_pa": 3500.0, "time_constant_s": 0.05, "exhaust_time_constant_s": 0.15},
            "b2": {"dead_zone_pa": 2500.0, "time_constant_s": 0.02, "exhaust_time_constant_s": 0.06},
            "b3": {"dead_zone_pa": 4500.0, "time_constant_s": 0.15},
            "b4": {
                "dead_zone_pa": 4000.0,
                "time_constant_s": 0.1,
                "exhaust_time_constant_s": 0.3,
                "dac_bits": 8,
            },
        }
    }
}
TARGET_BOX = ["0.08", "0.09", "0.65", "0.12", "0.13", "0.69"]
#: controller pressure limits a lab would set for an arm (the default 25 kPa otherwise)
LIMITS = {"soft_low_preload": [18e3, 25e3, 25e3, 25e3, 25e3]}


def _controller(name: str) -> dict:
    return {"controller": {"pressure_limit_pa": LIMITS[name]}} if name in LIMITS else {}


def _lenient(base: str, out: Path, **changes) -> Path:
    """diagrams/<base> with a long link timeout and ``changes`` (a loaded
    machine can stall a process for a second)."""
    data = yaml.safe_load((REPO / "diagrams" / base).read_text())
    data.setdefault("rig", {})["link_timeout_s"] = 10.0
    data.update(changes)
    path = out / f"{Path(base).stem}_{changes.get('name', 'lenient')}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _run(*args, timeout=1800):
    p = subprocess.run([PY, "-m", *map(str, args)], cwd=REPO, capture_output=True, text=True, timeout=timeout)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, args))} failed:\n{p.stderr[-2000:]}")
    return p


def _with_emulator(arm: dict, out: Path, tag: str, port: int, *controller_args, valves=None):
    url = f"udpm://239.255.76.67:{port}?ttl=0"
    own = {"valves": valves} if valves else {}
    emu_scn = _lenient("rig_emulator.yaml", out, name=f"emu_{tag}", arm=arm, **own)
    log = open(out / f"emulator_{tag}.log", "w")
    emu = subprocess.Popen(
        [
            PY,
            "-m",
            "softarm_drake.rig_emulator",
            "--scenario",
            emu_scn,
            "--lcm-url",
            url,
            "--trials",
            "1",
            "--out",
            out / f"emu_{tag}",
        ],
        cwd=REPO,
        stdout=log,
        stderr=subprocess.STDOUT,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    try:
        time.sleep(2.0)
        _run(*controller_args, "--lcm-url", url)
        if emu.wait(timeout=120) != 0:
            raise RuntimeError(f"the emulator failed: {(out / f'emulator_{tag}.log').read_text()[-2000:]}")
    finally:
        emu.kill()


def bench_arm(name: str, arm: dict, out: Path, port: int) -> dict:
    from softarm_drake.arm.params import ArmParams

    rig = _lenient("rig.yaml", out, name=f"controller_{name}", **_controller(name))
    exc = out / f"exc_{name}"
    t0 = time.perf_counter()
    _with_emulator(
        arm,
        out,
        name,
        port,
        "softarm_drake.fit_arm",
        "experiment",
        "--scenario",
        rig,
        "--out",
        exc,
        "--quiet",
        valves=VALVES.get(name),
    )
    t_exp = time.perf_counter() - t0
    fit = out / f"fit_{name}"
    extra = []  # default options: the fit chooses the structure from the record
    _run(
        "softarm_drake.fit_arm",
        "fit",
        "--data",
        exc / "excitation.csv",
        "--scenario",
        rig,
        "--out",
        fit,
        "--quiet",
        *extra,
    )
    s = json.loads((fit / "fit.json").read_text())
    real = ArmParams(**arm)
    params = {}
    for n, p in s["parameters"].items():
        truth = getattr(real, n)
        params[n] = {
            "true": truth,
            "initial": p["initial"],
            "fitted": p["fitted"],
            "relative_error": (p["fitted"] - truth) / truth if truth else None,
            "determined": p["determined"],
        }
    determined = [v["relative_error"] for v in params.values() if v["determined"]]
    return {
        "arm": arm,
        "experiment_wall_s": t_exp,
        "fit_wall_s": s["wall_time_s"],
        "rmse_before_mm": [1e3 * v for v in s["tip_rmse_holdout_m"]["before"]],
        "rmse_after_mm": [1e3 * v for v in s["tip_rmse_holdout_m"]["after"]],
        "max_error_determined": max(abs(e) for e in determined),
        "undetermined": [n for n, v in params.items() if not v["determined"]],
        "structure": {
            "kept": s["structure"]["kept"],
            "why": s["structure"]["why"],
            "candidates": {
                c["structure"]: [1e3 * v for v in c["holdout_rmse_m"]] for c in s["structure"]["candidates"]
            },
        },
        "verdict": s["verdict"]["verdict"],
        "valves": _valve_errors(s["valves"], VALVES.get(name)),
        "parameters": params,
        "fit_dir": str(fit),
    }


def _valve_errors(report: dict, truth: dict | None) -> dict:
    """Per channel: [fitted, emulated] dead zone, lags and DAC bits."""

    from softarm_drake.valves.proportional import ValveChannel, ValveParams, bank, channel_values, per_channel

    if not report.get("fitted"):
        return {}
    channels = (truth or {}).get("channels", {})
    real = ValveParams(channels={k: ValveChannel(**v) for k, v in channels.items()})
    exhaust = per_channel(bank(real), "exhaust_s")
    out = {}
    for k, (ch, v) in enumerate(report["channels"].items()):
        out[ch] = {
            "dead_zone_pa": [v["dead_zone_pa"]["fitted"], float(channel_values(real, "dead_zone_pa")[k])],
            "dead_zone_interval_pa": v["dead_zone_pa"]["interval"],
            "fill_s": [v["time_constant_s"]["fitted"], float(channel_values(real, "time_constant_s")[k])],
            "exhaust_s": [v["exhaust_time_constant_s"]["fitted"], float(exhaust[k])],
            "dac_bits": [v["dac_bits"]["fitted"], int(channel_values(real, "dac_bits")[k])],
        }
    return out


def bench_knowledge(arm_name: str, arm: dict, fit_dir: Path, out: Path, port: int) -> dict:
    fitted_scn = out / "fitted_model.yaml"
    fitted_scn.write_text(
        yaml.safe_dump(
            {"name": "fitted_model", "arm_file": str(fit_dir / "arm_fitted.yaml"), **_controller(arm_name)}
        )
    )
    default_scn = out / "default_model.yaml"
    default_scn.write_text(yaml.safe_dump({"name": "default_model", **_controller(arm_name)}))
    rows = {}
    for i, (label, scenario) in enumerate((("fitted model", fitted_scn), ("default model", default_scn))):
        kdb = out / f"kdb_{i}.kdb"
        t0 = time.perf_counter()
        _run(
            "softarm_drake.knowledge",
            "build",
            "--scenario",
            scenario,
            "--bounds",
            *TARGET_BOX,
            "--out",
            kdb,
            "--quiet",
        )
        t_build = time.perf_counter() - t0
        changes = {"name": f"rig_{i}", **_controller(arm_name)}
        if label == "fitted model":
            changes["arm_file"] = str(fit_dir / "arm_fitted.yaml")
        rig = _lenient("rig.yaml", out, **changes)
        sim = out / f"trial1_{i}"
        _with_emulator(
            arm,
            out,
            f"kdb{i}",
            port + i,
            "softarm_drake.simulate",
            "--scenario",
            rig,
            "--trials",
            "1",
            "--knowledge",
            kdb,
            "--out",
            sim,
            "--quiet",
        )
        t = json.loads((sim / "summary.json").read_text())["trials"][0]
        rows[label] = {
            "build_wall_s": t_build,
            "reach_time_s": t["reach_time_s"],
            "settle_time_s": t["settle_time_s"],
            "rmse_mm": [1e3 * v for v in t["rmse_m"]],
        }
    return {"arm": arm_name, "box_m": [float(v) for v in TARGET_BOX], "trial_1": rows}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=REPO / "out" / "bench_fit_arm")
    p.add_argument("--arms", default=",".join(ARMS))
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    names = [a for a in args.arms.split(",") if a]
    result = {"arms": {}}
    for k, name in enumerate(names):
        result["arms"][name] = r = bench_arm(name, ARMS[name], args.out, 7800 + k)
        print(
            f"{name:18s} RMSE x/y/z {r['rmse_before_mm'][0]:.1f}/{r['rmse_before_mm'][1]:.1f}/"
            f"{r['rmse_before_mm'][2]:.1f} -> {r['rmse_after_mm'][0]:.2f}/{r['rmse_after_mm'][1]:.2f}/"
            f"{r['rmse_after_mm'][2]:.2f} mm; determined within {100 * r['max_error_determined']:.2f} %; "
            f"flagged {r['undetermined']}; fit {r['fit_wall_s']:.1f} s; kept {r['structure']['kept']} "
            f"{r['structure']['candidates']}; {r['verdict']}"
        )
        for ch, v in r["valves"].items():
            print(f"    valve {ch}: [fitted, emulated] {v}")
    if "soft_low_preload" in result["arms"]:
        k = bench_knowledge(
            "soft_low_preload",
            ARMS["soft_low_preload"],
            Path(result["arms"]["soft_low_preload"]["fit_dir"]),
            args.out,
            7850,
        )
        result["knowledge"] = k
        for label, row in k["trial_1"].items():
            print(
                f"trial 1 with the {label}'s database: reach {row['reach_time_s']} s, settle "
                f"{row['settle_time_s']} s, RMSE {[round(v, 1) for v in row['rmse_mm']]} mm"
            )
    (args.out / "bench_fit_arm.json").write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out / 'bench_fit_arm.json'}")


if __name__ == "__main__":
    main()
