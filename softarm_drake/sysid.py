"""Identify a soft actuator from input/output data (``docs/identification.md``).

python -m softarm_drake.sysid [--data FILE.csv [--validation FILE.csv] | --generate]
                              [--methods arx,armax,oe,bj,hammerstein,nlss] [--units u=V,y=mm]
                              [--orders METHOD:key=value,... | METHOD:auto | auto]
                              [--criterion bic|aic|fpe|validation] [--out DIR]
"""

import sys
import time
from pathlib import Path

from softarm_drake import cli
from softarm_drake.errors import EXIT_OK, InputError
from softarm_drake.identification.data import INIT_SAMPLES
from softarm_drake.io.outputs import atomic_output_dir, write_json

DEFAULT_SCENARIO = "finger_actuator"
DEFAULT_METHODS = ("arx", "armax", "oe", "bj", "hammerstein", "nlss")

EXAMPLES = """\
  python -m softarm_drake.sysid --generate                 # the finger rig's experiment, all six structures
  python -m softarm_drake.sysid --data rig_log.csv --methods bj,oe
  python -m softarm_drake.sysid --generate --orders bj:nb=3,nc=3,nd=1,nf=2,nk=0   # the paper's BJ orders
  python -m softarm_drake.sysid --generate --orders arx:na=4,nb=4 --out out/sysid_arx4
  python -m softarm_drake.sysid --data rig_log.csv --orders auto            # orders and delay by BIC
  python -m softarm_drake.sysid --generate --methods oe,hammerstein --orders hammerstein:segments=8
  python -m softarm_drake.sysid --data est.csv --validation val.csv   # two experiments
  python -m softarm_drake.sysid --data log.csv --units u=V,y=mm

CSV: a header naming t,u,y (other columns ignored), uniformly sampled; a cell may
declare its unit, u[V], y[mm], t[ms] (t is converted to s; u and y keep theirs;
undeclared units are reported as unknown).
Orders (MATLAB's convention, nk = input delay in samples, 0 = feedthrough):
  arx: na nb nk   armax: na nb nc nk   oe: nb nf nk   bj: nb nc nd nf nk
  hammerstein: nb nc nd nf nk segments (piecewise-linear input map, then B/F, C/D)
  nlss: nx nh (nonlinear state space: nx states, a tanh layer of nh units)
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
    p.add_argument(
        "--validation",
        type=Path,
        help="validate on this CSV (another experiment; its initial state is fitted to its first "
        "--init-samples outputs) instead of splitting --data",
    )
    p.add_argument(
        "--init-samples",
        type=int,
        default=INIT_SAMPLES,
        help=f"validation outputs the initial state is fitted to, with --validation (default {INIT_SAMPLES})",
    )
    p.add_argument("--units", help="units of u and y, e.g. u=V,y=mm (over the CSV header's)")
    cli.add_scenario(p, DEFAULT_SCENARIO, help="finger scenario for --generate: a file or built-in name")
    p.add_argument(
        "--methods",
        default=",".join(DEFAULT_METHODS),
        help="comma-separated subset of arx,armax,oe,bj,hammerstein,nlss",
    )
    p.add_argument(
        "--orders",
        action="append",
        metavar="METHOD:k=v,...|METHOD:auto|auto",
        help="override orders (repeatable); auto searches orders and delay",
    )
    p.add_argument(
        "--criterion",
        choices=("bic", "aic", "fpe", "validation"),
        default="bic",
        help="criterion of the order search: an information criterion on the estimation data, or "
        "the validation fit (default bic)",
    )
    p.add_argument(
        "--split",
        type=float,
        default=0.5,
        help="estimation fraction of --data without --validation (default 0.5)",
    )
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
        Experiment,
        assess,
        best_of,
        every_model,
        fit_key,
        identify,
        parse_orders,
        references,
    )
    from softarm_drake.identification.plots import plot_fit, plot_residuals, plot_static_map
    from softarm_drake.identification.selection import select_orders

    methods = [m.strip().lower() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise InputError(f"--methods: unknown {unknown or 'empty list'}; choose from {', '.join(METHODS)}")
    if not 0.1 <= args.split <= 0.9:
        raise InputError(f"--split: the estimation fraction must be in [0.1, 0.9], got {args.split}")
    if args.validation is not None and args.data is None:
        raise InputError("--validation needs --data (the estimation record)")
    if args.init_samples < 1:
        raise InputError(f"--init-samples must be at least 1, got {args.init_samples}")
    units = sd.parse_units(args.units)
    orders = parse_orders(args.orders, methods)
    t0 = time.perf_counter()
    validation = None
    if args.data is not None:
        rec = sd.read_csv(args.data, units)
        source = {"kind": "csv", "file": str(args.data)}
        if args.validation is not None:
            validation = sd.read_csv(args.validation, units)
            source["validation_file"] = str(args.validation)
            if validation.units != rec.units:
                raise InputError(
                    f"--validation {args.validation}: its units {validation.units} differ from "
                    f"--data's {rec.units}"
                )
    else:
        from softarm_drake.finger.scenario import load_finger_scenario
        from softarm_drake.finger.station import generate_identification_data

        scenario_file = cli.resolve_file("scenario", args.scenario)
        scenario = load_finger_scenario(scenario_file, cli.scenario_text(args))
        if not args.quiet:
            e = scenario.identification
            print(f"simulating the identification experiment ({e.duration_s:g} s) ...", file=sys.stderr)
        g = generate_identification_data(scenario)
        rec = sd.validate_record(g.t, g.u, g.y, "generated data", {**sd.RIG_UNITS, **units})
        source = {
            "kind": "generated",
            "scenario": str(scenario_file),
            "experiment": vars(scenario.identification),
        }
    experiment = {"validation": validation, "init_samples": args.init_samples}
    exp = Experiment.of(rec, args.split, validation, args.init_samples)
    results = []
    search_cache = {}  # the order search's delay, shared between methods
    for m in methods:
        if not args.quiet:
            print(f"identifying {m.upper()} {orders[m]} ...", file=sys.stderr)
        if orders[m] == "auto":
            results.append(select_orders(rec, m, args.split, args.criterion, search_cache, **experiment))
        else:
            results.append(identify(rec, m, orders[m], args.split, **experiment))
    nk = next((r.orders["nk"] for r in results if r.method == "bj"), None)
    nk = next((r.orders["nk"] for r in results if "nk" in r.orders), 1) if nk is None else nk
    refs = references(rec, args.split, nk, known=results, **experiment)
    reference = max(refs, key=fit_key)
    models = every_model(results, refs)
    for r in models:
        assess(r, reference)
    failed = [r for r in results if r.status == "failed"]
    best = best_of(models)
    if best is not None and best not in results:
        results.append(best)  # a reference or a search candidate beat every method's choice
    best_linear = best_of(models, LINEAR_METHODS)
    if best_linear is not None and best_linear not in results:
        results.append(best_linear)
    with atomic_output_dir(args.out) as out:
        if args.data is None:
            sd.write_csv(out / "data.csv", rec)
        systems = {r.label: ct.tf(r.num, r.den, r.dt) for r in results}
        plot_fit(exp, results, out / "fit.png")
        plot_residuals(results, out / "residuals.png")
        plot_bode(systems, out / "bode.png", title="identified G = B/F (discrete; NLSS: linearised)")
        plot_pole_zero(systems, out / "pzmap.png", title="identified G: poles (x), zeros (o)")
        plots = ["fit.png", "residuals.png", "bode.png", "pzmap.png"]
        if any(r.input_nonlinearity and r.method == "hammerstein" for r in results):
            plot_static_map(rec, results, out / "static_map.png")
            plots.append("static_map.png")
        summary = {
            "source": source,
            "samples": len(rec.t),
            "sample_time_s": rec.dt,
            "validation": {
                "kind": "split" if exp.joined else "separate record",
                "estimation_samples": len(exp.est.t),
                "validation_samples": len(exp.val.t),
                "initial_state": "simulated on from the estimation part"
                if exp.joined
                else f"fitted to the validation record's first {args.init_samples} outputs",
            },
            "estimation_samples": len(exp.est.t),
            "validation_samples": len(exp.val.t),
            "units": rec.units,
            "units_note": "None: the data did not declare the unit (CSV header u[V] or --units)",
            "criterion": args.criterion,
            "methods": [r.to_json() for r in results],
            "table": [_table_row(r) for r in models],
            "best": best.method if best else None,
            "best_model": _table_row(best) if best else None,
            "best_linear": best_linear.method if best_linear else None,
            "best_linear_model": _table_row(best_linear) if best_linear else None,
            "best_rule": "the highest validation fit among every model in the table that did not fail "
            "(each method's result, the ARX and OE references, the order search's candidates)",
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
            unit = r.units.get("y") or "y units"
            print(
                f"  {r.label:22s} {_orders_text(r.orders):38s} fit {r.fit_percent:6.2f} %  "
                f"RMSE {r.rmse['validation']:.4g} {unit}  residuals {w:9s}  {r.wall_time_s:5.2f} s{conv}"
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
        print(f"best: {best.label} ({best.fit_percent:.2f} %); {where}")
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


def _table_row(r) -> dict:
    return {
        "method": r.method,
        "role": r.role,
        "orders": r.orders,
        "status": r.status,
        "fit_percent": r.fit_percent,
        "estimation_fit_percent": r.estimation_fit_percent,
        "rmse": r.rmse,
        "n_parameters": r.n_parameters,
        "criteria": r.criteria,
    }


def _orders_text(orders: dict) -> str:
    return " ".join(f"{k} {v}" for k, v in orders.items())


if __name__ == "__main__":
    cli.run(main)
