"""Identify a soft actuator from input/output data (``docs/identification.md``).

python -m softarm_drake.sysid [--data FILE.csv | --generate] [--methods arx,armax,oe,bj,hammerstein]
                              [--orders METHOD:key=value,... | METHOD:auto | auto] [--criterion bic]
                              [--out DIR]
"""

import sys
import time
from pathlib import Path

from softarm_drake import cli
from softarm_drake.errors import EXIT_OK, InputError
from softarm_drake.io.outputs import atomic_output_dir, write_json

DEFAULT_SCENARIO = "finger_actuator"

EXAMPLES = """\
  python -m softarm_drake.sysid --generate                 # the finger rig's experiment, all four methods
  python -m softarm_drake.sysid --data rig_log.csv --methods bj,oe
  python -m softarm_drake.sysid --generate --orders bj:nb=3,nc=3,nd=1,nf=2,nk=0   # the paper's BJ orders
  python -m softarm_drake.sysid --generate --orders arx:na=4,nb=4 --out out/sysid_arx4
  python -m softarm_drake.sysid --data rig_log.csv --orders auto            # orders and delay by BIC
  python -m softarm_drake.sysid --generate --methods oe,hammerstein --orders hammerstein:segments=8


CSV: a header naming t,u,y (s, Pa, m; other columns ignored), uniformly sampled.
Orders (MATLAB's convention, nk = input delay in samples, 0 = feedthrough):
  arx: na nb nk   armax: na nb nc nk   oe: nb nf nk   bj: nb nc nd nf nk
  hammerstein: nb nc nd nf nk segments (piecewise-linear input map, then B/F, C/D)
"""


def build_parser():
    p = cli.parser(
        "sysid",
        "ARX, ARMAX, OE and Box-Jenkins identification with validation fit, residual "
        "analysis, continuous transfer function, poles, Bode and pole-zero plots.",
        EXAMPLES,
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--data", type=Path, help="CSV file with columns t,u,y")
    src.add_argument(
        "--generate",
        action="store_true",
        help="run the finger actuator's identification experiment (default)",
    )
    cli.add_scenario(p, DEFAULT_SCENARIO, help="finger scenario for --generate: a file or built-in name")
    p.add_argument(
        "--methods",
        default="arx,armax,oe,bj,hammerstein",
        help="comma-separated subset of arx,armax,oe,bj,hammerstein",
    )
    p.add_argument(
        "--orders",
        action="append",
        metavar="METHOD:k=v,...|METHOD:auto|auto",
        help="override orders (repeatable); auto searches orders and delay",
    )
    p.add_argument(
        "--criterion",
        choices=("bic", "aic", "fpe"),
        default="bic",
        help="information criterion of the order search (default bic)",
    )
    p.add_argument("--split", type=float, default=0.5, help="estimation fraction (default 0.5)")
    cli.add_outputs(p, "out/sysid")
    return p


@cli.command(build_parser)
def main(args) -> int:
    import control as ct

    from softarm_drake.analysis.stability import plot_bode, plot_pole_zero
    from softarm_drake.identification import data as sd
    from softarm_drake.identification.methods import (
        LINEAR_METHODS,
        METHODS,
        assess,
        best_of,
        identify,
        parse_orders,
        reference_fit,
    )
    from softarm_drake.identification.plots import plot_fit, plot_residuals, plot_static_map
    from softarm_drake.identification.selection import select_orders

    methods = [m.strip().lower() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise InputError(f"--methods: unknown {unknown or 'empty list'}; choose from {', '.join(METHODS)}")
    if not 0.1 <= args.split <= 0.9:
        raise InputError(f"--split: the estimation fraction must be in [0.1, 0.9], got {args.split}")
    orders = parse_orders(args.orders, methods)
    t0 = time.perf_counter()
    if args.data is not None:
        rec = sd.read_csv(args.data)
        source = {"kind": "csv", "file": str(args.data)}
    else:
        from softarm_drake.finger.scenario import load_finger_scenario
        from softarm_drake.finger.station import generate_identification_data

        scenario_file = cli.resolve_file("scenario", args.scenario)
        scenario = load_finger_scenario(scenario_file, cli.scenario_text(args))
        if not args.quiet:
            e = scenario.identification
            print(f"simulating the identification experiment ({e.duration_s:g} s) ...", file=sys.stderr)
        g = generate_identification_data(scenario)
        rec = sd.validate_record(g.t, g.u, g.y, "generated data")
        source = {
            "kind": "generated",
            "scenario": str(scenario_file),
            "experiment": vars(scenario.identification),
        }
    n_est = int(len(rec.t) * args.split)
    results = []
    search_cache = {}  # the order search's delay and plant stages, shared between methods
    for m in methods:
        if not args.quiet:
            print(f"identifying {m.upper()} {orders[m]} ...", file=sys.stderr)
        if orders[m] == "auto":
            results.append(select_orders(rec, m, args.split, args.criterion, search_cache))
        else:
            results.append(identify(rec, m, orders[m], args.split))
    nk = next((r.orders["nk"] for r in results if r.method == "bj"), results[0].orders["nk"])
    reference = reference_fit(rec, args.split, nk, known=results)
    for r in results:
        assess(r, reference)
    failed = [r for r in results if r.status == "failed"]
    best = best_of(results)
    best_linear = best_of(results, LINEAR_METHODS)
    with atomic_output_dir(args.out) as out:
        if args.data is None:
            sd.write_csv(out / "data.csv", rec)
        systems = {r.method.upper(): ct.tf(r.num, r.den, r.dt) for r in results}
        plot_fit(rec, results, n_est, out / "fit.png")
        plot_residuals(results, out / "residuals.png")
        plot_bode(systems, out / "bode.png", title="identified G = B/F (discrete)")
        plot_pole_zero(systems, out / "pzmap.png", title="identified G: poles (x), zeros (o)")
        plots = ["fit.png", "residuals.png", "bode.png", "pzmap.png"]
        if any(r.input_nonlinearity for r in results):
            plot_static_map(rec, results, out / "static_map.png")
            plots.append("static_map.png")
        summary = {
            "source": source,
            "samples": len(rec.t),
            "sample_time_s": rec.dt,
            "estimation_samples": n_est,
            "validation_samples": len(rec.t) - n_est,
            "units": {"t": "s", "u": "Pa", "y": "m"},
            "methods": [r.to_json() for r in results],
            "best": best.method if best else None,
            "best_linear": best_linear.method if best_linear else None,
            "failed": [{"method": r.method, "reason": r.failure_reason} for r in failed],
            "reference": {
                "method": reference.method,
                "orders": reference.orders,
                "fit_percent": reference.fit_percent,
            },
            "plots": plots,
            "wall_time_s": time.perf_counter() - t0,
        }
        if args.data is None:
            summary["data_file"] = "data.csv"
        write_json(out / "sysid.json", summary)
    if not args.quiet:
        for r in results:
            w = "white" if r.residuals["whiteness_ok"] else "not white"
            conv = "" if r.converged else "  (did not converge)"
            print(
                f"  {r.method.upper():11s} {_orders_text(r.orders):38s} fit {r.fit_percent:6.2f} %  "
                f"residuals {w:9s}  {r.wall_time_s:5.2f} s{conv}"
            )
        for r in results:
            if r.selection is not None:
                _print_selection(r)
    for r in failed:
        print(f"FAILED {r.method.upper()}: {r.failure_reason}", file=sys.stderr)
    where = f"wrote {args.out}/sysid.json and plots"
    if best is None:
        print(f"best: none (every method failed); {where}")
    else:
        print(f"best: {best.method.upper()} ({best.fit_percent:.2f} %); {where}")
    return EXIT_OK


def _print_selection(r, top: int = 5) -> None:
    sel = r.selection
    crit = sel["criterion"]
    rows = sorted(
        (c for c in sel["candidates"] if c.get(crit) is not None),
        key=lambda c: c[crit],
    )[:top]
    print(f"  {r.method.upper()} order search ({crit.upper()}, delay estimate {sel['estimated_delay']}):")
    for c in rows:
        print(
            f"    {c['stage']:26s} {_orders_text(c['orders']):38s} {crit} {c[crit]:9.4f}  "
            f"validation fit {c['validation_fit_percent']:6.2f} %"
        )


def _orders_text(orders: dict) -> str:
    return " ".join(f"{k} {v}" for k, v in orders.items())


if __name__ == "__main__":
    cli.run(main)
