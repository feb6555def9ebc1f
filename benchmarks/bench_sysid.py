"""Identification accuracy and speed on systems this project did not tune on
(``docs/identification.md``).

    .venv/bin/python benchmarks/bench_sysid.py [--seeds 100] [--auto-seeds 30] [--only tanks,finger,...]
                                               [--out out/bench_sysid.json]

* **Known family** (``tests/sysid_family.py``): random low-pass plants of
  order 1–4, delays 0–3, white / ARMA(1,1) / no noise at 10–40 dB, input
  scales 1–1e5, output scales 1e-3–1e3, 4,000 samples, 50/50 split. For
  each seed: BJ with the true orders, BJ with the default orders where they
  contain the true structure, BJ with ``auto`` orders (first
  ``--auto-seeds``), OE with the true plant orders where the noise is white
  or absent, and ARMAX with the true orders on ARMAX-structured data. The
  verdicts are the acceptance's: validation fit within 1 point of the true
  model's, plant poles within 2 %, noise-model coefficients within 0.05
  (SNR ≥ 20 dB, same orders), white residuals.
* **Whiteness at the nominal rate**: true-structure BJ fits on 200 BJ
  records; the 99 % test should pass about 99 % of the time.
* **Finger** (the Drake finger rig): each method's fit and time on the
  5–15 kPa experiment (12,000 samples) and on the full 0–30 kPa one, and the
  order search's time.
* **Cascaded tanks** (real laboratory data, ``tests/data/cascaded_tanks``):
  each method estimated on the estimation experiment and simulated on the
  validation experiment from its input and first 5 outputs: validation RMSE
  (V) against the published figures, time per method; and the order search
  (BIC) of OE and BJ.

Not a test: times depend on the machine.
"""

import argparse
import dataclasses as dc
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from softarm_drake.finger.scenario import load_finger_scenario  # noqa: E402
from softarm_drake.finger.station import generate_identification_data  # noqa: E402
from softarm_drake.identification.data import validate_record  # noqa: E402
from softarm_drake.identification.methods import DEFAULT_ORDERS, METHODS, identify  # noqa: E402
from softarm_drake.identification.selection import select_orders  # noqa: E402
from tests import sysid_family as family  # noqa: E402
from tests.sysid_family import BJ_ORDERS, bj_record  # noqa: E402


def _contains(default, true) -> bool:
    return (
        true["nk"] >= default["nk"]
        and true["nb"] + true["nk"] <= default["nb"] + default["nk"]
        and all(true[k] <= default[k] for k in ("nc", "nd", "nf"))
    )


def _rates(verdicts) -> dict:
    out = {}
    for key in ("fit", "poles", "white", "noise"):
        xs = [v[key] for v in verdicts if key in v]
        out[key] = {"passed": int(sum(xs)), "of": len(xs)}
    out["all"] = {"passed": int(sum(all(v.values()) for v in verdicts)), "of": len(verdicts)}
    return out


def bench_family(seeds: int, auto_seeds: int) -> dict:
    groups = {"bj_true": [], "bj_default": [], "bj_auto": [], "oe_true": [], "armax_true": []}
    by_order = {o: [] for o in range(1, 5)}
    times = {k: [] for k in groups}
    for seed in tqdm(range(seeds), desc="known family", unit="system"):
        k = family.make(seed)
        t0 = time.perf_counter()
        v = family.verdict(k, identify(k.rec, "bj", k.orders))
        times["bj_true"].append(time.perf_counter() - t0)
        groups["bj_true"].append(v)
        by_order[len(k.f) - 1].append(v)
        if _contains(DEFAULT_ORDERS["bj"], k.orders):
            groups["bj_default"].append(family.verdict(k, identify(k.rec, "bj", DEFAULT_ORDERS["bj"])))
        if seed < auto_seeds:
            t0 = time.perf_counter()
            groups["bj_auto"].append(family.verdict(k, select_orders(k.rec, "bj", 0.5)))
            times["bj_auto"].append(time.perf_counter() - t0)
        if k.noise in ("white", "none"):
            oe = {x: k.orders[x] for x in ("nb", "nf", "nk")}
            groups["oe_true"].append(family.verdict(k, identify(k.rec, "oe", oe)))
        ka = family.make(seed, noise="armax")
        groups["armax_true"].append(family.verdict(ka, identify(ka.rec, "armax", ka.armax_orders)))
    return {
        "seeds": seeds,
        "groups": {g: _rates(v) for g, v in groups.items()},
        "bj_true_by_plant_order": {o: _rates(v) for o, v in by_order.items()},
        "median_time_s": {g: float(np.median(t)) for g, t in times.items() if t},
    }


def bench_whiteness(n: int = 200) -> dict:
    white = independent = 0
    for seed in tqdm(range(n), desc="whiteness rate", unit="fit"):
        r = identify(bj_record(noise_std=0.15, n=2000, seed=1000 + seed), "bj", BJ_ORDERS)
        white += r.residuals["whiteness_ok"]
        independent += r.residuals["independence_ok"]
    return {
        "fits": n,
        "whiteness_pass_rate": white / n,
        "independence_pass_rate": independent / n,
        "nominal": 0.99,
    }


def bench_finger() -> dict:
    out = {}
    for name, lo, hi in (("5-15 kPa", 5e3, 15e3), ("0-30 kPa", 0.0, 30e3)):
        scenario = load_finger_scenario(REPO / "diagrams" / "finger_actuator.yaml")
        scenario.identification = dc.replace(scenario.identification, min_pressure_pa=lo, max_pressure_pa=hi)
        g = generate_identification_data(scenario)
        rec = validate_record(g.t, g.u, g.y, name)
        row = {}
        for m in METHODS:
            r = identify(rec, m, DEFAULT_ORDERS[m])
            row[m] = {"orders": r.orders, "fit_percent": r.fit_percent, "time_s": r.wall_time_s}
        t0 = time.perf_counter()
        cache = {}
        auto = {m: select_orders(rec, m, 0.5, cache=cache) for m in ("bj", "hammerstein")}
        row["auto_search_s"] = time.perf_counter() - t0
        for m, r in auto.items():
            row[f"{m}_auto"] = {"orders": r.orders, "fit_percent": r.fit_percent}
        # where the error comes from: the measured chamber pressure as the input
        prec = validate_record(g.t, g.pressure, g.y, name)
        row["hammerstein_from_chamber_pressure"] = identify(
            prec, "hammerstein", DEFAULT_ORDERS["hammerstein"]
        ).fit_percent
        lin = validate_record(g.t, g.u, g.pressure, name)
        row["oe_setpoint_to_pressure"] = identify(lin, "oe", DEFAULT_ORDERS["oe"]).fit_percent
        out[name] = row
    return out


TANKS = REPO / "tests" / "data" / "cascaded_tanks"
#: the published validation RMSEs (V) of the cascaded-tanks benchmark
TANKS_PUBLISHED = {"best linear approximation": 0.7574, "PNLSS": 0.4498, "NLSS2": 0.3433}


def bench_tanks() -> dict:
    from softarm_drake.identification.data import read_csv

    units = {"u": "V", "y": "V"}
    est = read_csv(TANKS / "cascaded_tanks_est.csv", units)
    val = read_csv(TANKS / "cascaded_tanks_val.csv", units)
    rows = {}
    t0 = time.perf_counter()
    for m in METHODS:
        r = identify(est, m, DEFAULT_ORDERS[m], validation=val)
        rows[m] = {
            "orders": r.orders,
            "validation_rmse_V": r.rmse["validation"],
            "estimation_rmse_V": r.rmse["estimation"],
            "fit_percent": r.fit_percent,
            "time_s": r.wall_time_s,
        }
    total = time.perf_counter() - t0
    cache = {}
    auto = {}
    for m in ("oe", "bj"):
        t = time.perf_counter()
        r = select_orders(est, m, cache=cache, validation=val)
        auto[m] = {
            "orders": r.orders,
            "validation_rmse_V": r.rmse["validation"],
            "time_s": time.perf_counter() - t,
        }
    return {"methods": rows, "all_methods_time_s": total, "auto": auto, "published_rmse_V": TANKS_PUBLISHED}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=100)
    p.add_argument("--auto-seeds", type=int, default=30)
    p.add_argument("--only", default="tanks,finger,whiteness,family", help="comma-separated parts to run")
    p.add_argument("--out", type=Path, default=REPO / "out" / "bench_sysid.json")
    args = p.parse_args()
    parts = {
        "tanks": bench_tanks,
        "finger": bench_finger,
        "whiteness": bench_whiteness,
        "family": lambda: bench_family(args.seeds, args.auto_seeds),
    }
    only = [x.strip() for x in args.only.split(",") if x.strip()]
    unknown = [x for x in only if x not in parts]
    if unknown:
        p.error(f"--only: unknown {unknown}; choose from {', '.join(parts)}")
    result = {name: parts[name]() for name in only}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    if "tanks" in result:
        t = result["tanks"]
        print("cascaded tanks (validation record, initial state from its first 5 outputs):")
        for m, r in t["methods"].items():
            print(f"  {m:11s} RMSE {r['validation_rmse_V']:.3f} V  ({r['time_s']:.1f} s)")
        print(f"  every method: {t['all_methods_time_s']:.1f} s; published: {t['published_rmse_V']}")
        for m, r in t["auto"].items():
            print(f"  {m} auto {r['orders']}: RMSE {r['validation_rmse_V']:.3f} V ({r['time_s']:.1f} s)")
    fam = result.get("family")
    if fam is not None:
        print(f"known family ({fam['seeds']} seeds): passed / of")
        for g, r in fam["groups"].items():
            print(f"  {g:11s} " + "  ".join(f"{k} {v['passed']}/{v['of']}" for k, v in r.items()))
        for o, r in fam["bj_true_by_plant_order"].items():
            print(f"  BJ true, order {o}: " + "  ".join(f"{k} {v['passed']}/{v['of']}" for k, v in r.items()))
        print(f"  median time per fit: {fam['median_time_s']}")
    w = result.get("whiteness")
    if w is not None:
        print(
            f"whiteness pass rate {w['whiteness_pass_rate']:.3f}, "
            f"independence {w['independence_pass_rate']:.3f} (nominal 0.99)"
        )
    _print_finger(result.get("finger", {}))
    print(f"wrote {args.out}")


def _print_finger(finger: dict) -> None:
    for name, row in finger.items():
        print(f"finger {name}:")
        for m in METHODS:
            print(f"  {m:11s} fit {row[m]['fit_percent']:6.2f} %  {row[m]['time_s']:.2f} s")
        print(
            f"  auto: BJ {row['bj_auto']['orders']} {row['bj_auto']['fit_percent']:.2f} %, Hammerstein "
            f"{row['hammerstein_auto']['fit_percent']:.2f} %, search {row['auto_search_s']:.1f} s"
        )
        print(
            f"  Hammerstein from the chamber pressure {row['hammerstein_from_chamber_pressure']:.2f} %; "
            f"set-point -> pressure OE {row['oe_setpoint_to_pressure']:.2f} %"
        )


if __name__ == "__main__":
    main()
