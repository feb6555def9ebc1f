"""Speed of the arm Diagram: real-time factor of the 30-trial
control test, the whole command's wall time, and per-call costs; and the
plant's effective lags (63 % rise times of a step, ``docs/model.md``).

    .venv/bin/python benchmarks/bench_simulate.py [--out out/benchmarks]

Writes ``simulate.json`` and prints a table. Not a test: the speed figures
depend on the machine (``docs/model.md`` reports those of the 2-core machine).
"""

import argparse
import json
import subprocess
import sys
import time
import timeit
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from softarm_drake.arm import dynamics  # noqa: E402
from softarm_drake.arm.params import ArmParams, derive_model  # noqa: E402
from softarm_drake.config.scenario import load_scenario  # noqa: E402
from softarm_drake.simulation.diagram import build_diagram  # noqa: E402
from softarm_drake.simulation.trials import run_trials  # noqa: E402


def per_call_us(fn, number=2000):
    return min(timeit.repeat(fn, number=number, repeat=3)) / number * 1e6


def rise_time_63(m, channel: int, coord: int, base, step_pa: float = 4e3, h: float = 0.001) -> float:
    """63 % rise time of tip coordinate ``coord`` after a ``step_pa`` step on
    ``channel`` from the rest state held by ``base`` (the plant alone, valve
    pressure stepped)."""
    x0 = dynamics.equilibrium_state(m, np.asarray(base, dtype=float))
    p = np.asarray(base, dtype=float).copy()
    p[channel] += step_pa
    end = dynamics.tip_position(m, dynamics.equilibrium_state(m, p))[coord]
    start = dynamics.tip_position(m, x0)[coord]
    x, t = x0.copy(), 0.0
    while (dynamics.tip_position(m, x)[coord] - start) / (end - start) < 0.632:
        x = dynamics.step(m, x, p, h)
        t += h
    return t


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=REPO / "out" / "benchmarks")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    scenario = load_scenario(REPO / "diagrams" / "paper_control_test.yaml")
    t0 = time.perf_counter()
    ad = build_diagram(scenario)
    build_s = time.perf_counter() - t0
    result = run_trials(ad, scenario)
    rtf = result.simulated_time_s / result.wall_time_s

    t0 = time.perf_counter()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "softarm_drake.simulate",
            "--quiet",
            "--out",
            str(args.out / "simulate_run"),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    command_s = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(proc.stderr)

    m = derive_model(ArmParams())
    x = dynamics.equilibrium_state(m, np.array([7e3, 15e3, 14e3, 0, 0]))
    u = x[dynamics.P] + 500
    xb = np.repeat(x[None], 10_000, axis=0)
    ub = np.repeat(u[None], 10_000, axis=0)
    figures = {
        "control_test_trials": scenario.task.trials,
        "simulated_s": result.simulated_time_s,
        "simulation_wall_s": result.wall_time_s,
        "realtime_factor": rtf,
        "diagram_build_s": build_s,
        "command_wall_s": command_s,
        "derivatives_one_arm_us": per_call_us(lambda: dynamics.derivatives(m, x, u)),
        "rk4_step_one_arm_us": per_call_us(lambda: dynamics.step(m, x, u, 0.025)),
        "rk4_step_per_arm_in_batch_of_10000_us": per_call_us(lambda: dynamics.step(m, xb, ub, 0.025), 20)
        / 10_000,
        "pea_step_6_to_10_kpa_z_rise_63_s": rise_time_63(m, 0, 2, [6e3, 0, 6e3, 0, 0]),
        "b2_step_6_to_10_kpa_x_rise_63_s": rise_time_63(m, 2, 0, [6e3, 0, 6e3, 0, 0]),
    }
    (args.out / "simulate.json").write_text(json.dumps(figures, indent=2) + "\n")
    for k, v in figures.items():
        print(f"{k:45s} {v:10.3f}" if isinstance(v, float) else f"{k:45s} {v:10d}")


if __name__ == "__main__":
    main()
