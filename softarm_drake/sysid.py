"""Identify a soft actuator from input/output data (``docs/identification.md``).

python -m softarm_drake.sysid [--data FILE.csv | --generate] [--methods arx,armax,oe,bj]
                              [--orders METHOD:key=value,...] [--out DIR]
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


CSV: a header naming t,u,y (s, Pa, m; other columns ignored), uniformly sampled.
Orders (MATLAB's convention, nk = input delay in samples, 0 = feedthrough):
  arx: na nb nk   armax: na nb nc nk   oe: nb nf nk   bj: nb nc nd nf nk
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
    p.add_argument("--methods", default="arx,armax,oe,bj", help="comma-separated subset of arx,armax,oe,bj")
    p.add_argument("--orders", action="append", metavar="METHOD:k=v,...", help="override orders (repeatable)")
    p.add_argument("--split", type=float, default=0.5, help="estimation fraction (default 0.5)")
    cli.add_outputs(p, "out/sysid")
    return p


@cli.command(build_parser)
def main(args) -> int:
    import control as ct

    from softarm_drake.analysis.stability import plot_bode, plot_pole_zero
    from softarm_drake.identification import data as sd
    from softarm_drake.identification.methods import METHODS, identify, parse_orders
    from softarm_drake.identification.plots import plot_fit, plot_residuals

    methods = [m.strip().lower() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise InputError(f"--methods: unknown {unknown or 'empty list'}; choose from {', '.join(METHODS)}")
    orders = parse_orders(args.orders)
    t0 = time.perf_counter()
    if args.data is not None:
        rec = sd.read_csv(args.data)
        source = {"kind": "csv", "file": str(args.data)}
    else:
        from softarm_drake.finger.scenario import load_finger_scenario
        from softarm_drake.finger.station import generate_identification_data

        scenario_file = cli.resolve_file("scenario", args.scenario)
        scenario = load_finger_scenario(scenario_file)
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
    for m in methods:
        if not args.quiet:
            print(f"identifying {m.upper()} {orders[m]} ...", file=sys.stderr)
        results.append(identify(rec, m, orders[m], args.split))
    best = max(results, key=lambda r: r.fit_percent)
    with atomic_output_dir(args.out) as out:
        if args.data is None:
            sd.write_csv(out / "data.csv", rec)
        systems = {r.method.upper(): ct.tf(r.num, r.den, r.dt) for r in results}
        plot_fit(rec, results, n_est, out / "fit.png")
        plot_residuals(results, out / "residuals.png")
        plot_bode(systems, out / "bode.png", title="identified G = B/F (discrete)")
        plot_pole_zero(systems, out / "pzmap.png", title="identified G: poles (x), zeros (o)")
        summary = {
            "source": source,
            "samples": len(rec.t),
            "sample_time_s": rec.dt,
            "estimation_samples": n_est,
            "validation_samples": len(rec.t) - n_est,
            "units": {"t": "s", "u": "Pa", "y": "m"},
            "methods": [r.to_json() for r in results],
            "best": best.method,
            "plots": ["fit.png", "residuals.png", "bode.png", "pzmap.png"],
            "wall_time_s": time.perf_counter() - t0,
        }
        if args.data is None:
            summary["data_file"] = "data.csv"
        write_json(out / "sysid.json", summary)
    if not args.quiet:
        for r in results:
            w = "white" if r.residuals["whiteness_ok"] else "not white"
            print(
                f"  {r.method.upper():6s} fit {r.fit_percent:6.2f} %  residuals {w:9s}  "
                f"{r.wall_time_s:5.2f} s"
            )
    print(f"best: {best.method.upper()} ({best.fit_percent:.2f} %); wrote {args.out}/sysid.json and plots")
    return EXIT_OK


if __name__ == "__main__":
    cli.run(main)
