"""Controller-toolchain figures: MPC solve time per step, system
identification time per method, FOPID filter evaluation cost.

    .venv/bin/python benchmarks/bench_control.py [--steps 20000] [--out out/bench_control.json]

* MPC: the warm-started OSQP solve of each step (``CondensedMpc.solve``,
  including the update of q and the bounds), in closed loop with the linear
  model as plant, a square-wave reference (period 1 s, so constraints become
  active and inactive again) and white measurement noise; for the paper's
  G(s) at 1 ms (2 states), the finger's identified OE model at 10 ms
  (3 states) and the arm's 3-axis MPC (the lifted station model).
* Identification: each method on the finger's 120 s identification
  experiment (12,000 samples, the scenario's defaults), 50/50 split.
* FOPID: one update of the discrete FOPID law (Oustaloup N = 5: 12 states
  with the filtered derivative and the integrator's fractional part),
  called as the ``LtiController`` calls it, and one full Drake step of a
  controller + linear-plant Diagram at 1 kHz.

Not a test: figures depend on the machine.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import control as ct
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from softarm_drake.comparison import loops  # noqa: E402
from softarm_drake.comparison import paper as pp  # noqa: E402
from softarm_drake.controllers import fractional as fr  # noqa: E402
from softarm_drake.controllers.lti import discretize, lti_update  # noqa: E402
from softarm_drake.controllers.mpc import CondensedMpc, strictly_proper  # noqa: E402
from softarm_drake.controllers.settings import FopidGains, OustaloupParams  # noqa: E402
from softarm_drake.finger.scenario import load_finger_scenario  # noqa: E402
from softarm_drake.finger.station import generate_identification_data  # noqa: E402
from softarm_drake.identification.data import validate_record  # noqa: E402
from softarm_drake.identification.methods import DEFAULT_ORDERS, METHODS, identify  # noqa: E402


def stats(samples_s) -> dict:
    a = np.asarray(samples_s) * 1e6
    return {
        "n": int(a.size),
        "median_us": float(np.median(a)),
        "p99_us": float(np.percentile(a, 99)),
        "max_us": float(a.max()),
    }


def mpc_closed_loop(mpc: CondensedMpc, amplitude, steps: int, dt: float, noise, seed=0) -> dict:
    """Run ``mpc`` against its own model (x+ = A x + B u, y = C x)."""
    rng = np.random.default_rng(seed)
    a, b, c = mpc.a, mpc.b, mpc.c
    n, nu = b.shape
    x = np.zeros(n)
    u = np.zeros(nu)
    times = np.empty(steps)
    for k in range(steps):
        r = amplitude * (1.0 if (k * dt) % 1.0 < 0.5 else 0.2)
        y = c @ x + noise * rng.standard_normal(c.shape[0])
        t0 = time.perf_counter()
        du = mpc.solve(x, u, r, y - c @ x)
        times[k] = time.perf_counter() - t0
        u = np.clip(u + du[:nu], mpc.u_lo, mpc.u_hi)
        x = a @ x + b @ u
    return stats(times)


def bench_mpc(design_finger, steps: int) -> dict:
    out = {}
    # the paper's G(s) at 1 ms (its MPC settings)
    g = ct.sample_system(ct.ss(pp.paper_plant()), pp.PAPER_MPC_DT, method="zoh")
    a, b, c = strictly_proper(g.A, g.B, g.C, g.D)
    out["paper_G_1ms"] = mpc_closed_loop(
        CondensedMpc(a, b, c, pp.PAPER_MPC), np.ones(1), steps, pp.PAPER_MPC_DT, 1e-4
    )
    # the finger's identified model at 10 ms (its scenario's MPC)
    scenario = load_finger_scenario(REPO / "diagrams" / "finger_actuator.yaml")
    gd = ct.ss(design_finger.discrete())
    a, b, c = strictly_proper(gd.A, gd.B, gd.C, gd.D)
    out["finger_oe_10ms"] = mpc_closed_loop(
        CondensedMpc(a, b, c, scenario.control.mpc), np.ones(1) * 0.1, steps, design_finger.dt, 3e-4
    )
    # the arm's three-axis MPC (lifted model of the station at the paper's target)
    out["arm_3axis"] = bench_arm_mpc(steps)
    return out


def bench_arm_mpc(steps: int) -> dict:
    from softarm_drake.config.scenario import load_scenario
    from softarm_drake.simulation.diagram import build_diagram

    scenario = load_scenario(REPO / "diagrams" / "arm_mpc.yaml")
    ad = build_diagram(scenario=scenario)
    mpc = ad.controller.design_for(np.asarray(scenario.task.target_m)).mpc
    period = scenario.controller.period_s
    return mpc_closed_loop(mpc, np.full(mpc.ny, 0.01), steps, period, 2e-4) | {
        "states": int(mpc.a.shape[0]),
        "inputs": int(mpc.nu),
    }


def bench_sysid() -> tuple[dict, object]:
    scenario = load_finger_scenario(REPO / "diagrams" / "finger_actuator.yaml")
    t0 = time.perf_counter()
    g = generate_identification_data(scenario)
    gen = time.perf_counter() - t0
    rec = validate_record(g.t, g.u, g.y, "generated")
    out = {"samples": len(rec.t), "generate_data_s": gen}
    oe = None
    for m in METHODS:
        r = identify(rec, m, DEFAULT_ORDERS[m])
        out[m] = {"orders": r.orders, "time_s": r.wall_time_s, "fit_percent": r.fit_percent}
        if m == "oe":
            oe = r
    from softarm_drake.comparison.designs import from_identified

    return out, from_identified(oe, "finger OE")


def bench_fopid(n_calls: int) -> dict:
    gains = FopidGains(kp=2.0, ki=1.0, kd=0.1, lam=0.9, mu=0.5)
    law = discretize(fr.fopid_ss(gains, OustaloupParams(1e-2, 1e3, 5)), 1e-3)
    x = np.zeros(law.n)
    lti_update(law, x, 0.1, -1e9, 1e9)  # compile / warm up
    t0 = time.perf_counter()
    for k in range(n_calls):
        _, x = lti_update(law, x, 0.1 * np.sin(k * 1e-3), -1e9, 1e9)
    per_call = (time.perf_counter() - t0) / n_calls
    # the same law as a Drake LeafSystem against a linear plant, 10 s at 1 kHz
    ctrl = loops.fopid_system(
        dict(kp=2.0, ki=1.0, kd=0.1, lam=0.9, mu=0.5), OustaloupParams(1e-2, 1e3, 5), 1e-3, -1e9, 1e9
    )
    plant = ct.sample_system(ct.ss(ct.tf([1.0], [0.1, 1.0])), 1e-3, method="zoh")
    run = loops.run_linear_plant(plant, ctrl, 1.0, 10.0, 1e-3)
    return {
        "states": law.n,
        "lti_update_us": per_call * 1e6,
        "drake_closed_loop_step_us": run.wall_time_s / 10_000 * 1e6,
        "real_time_factor_at_1kHz": 10.0 / run.wall_time_s,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=20000, help="MPC steps per model")
    p.add_argument("--out", type=Path, default=REPO / "out" / "bench_control.json")
    args = p.parse_args()
    sysid, design = bench_sysid()
    result = {
        "sysid": sysid,
        "mpc_solve": bench_mpc(design, args.steps),
        "fopid": bench_fopid(100_000),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print("identification (finger, 12,000 samples):")
    for m in METHODS:
        s = sysid[m]
        print(f"  {m.upper():6s} {s['time_s']:6.2f} s  fit {s['fit_percent']:.1f} %")
    print("MPC solve per step (median / p99 / max):")
    for k, s in result["mpc_solve"].items():
        print(f"  {k:16s} {s['median_us']:7.1f} / {s['p99_us']:7.1f} / {s['max_us']:7.1f} µs")
    f = result["fopid"]
    print(
        f"FOPID ({f['states']} states): lti_update {f['lti_update_us']:.2f} µs; Drake loop step "
        f"{f['drake_closed_loop_step_us']:.1f} µs ({f['real_time_factor_at_1kHz']:.0f}x real time at 1 kHz)"
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
