"""The controller comparisons behind ``python -m softarm_drake.compare_controllers``
(``docs/identification.md``): run PID, FOPID and MPC on one plant, tabulate
their step-response metrics and margins, and write the report.

* ``finger``: the finger actuator rig (Drake Diagram: PWM solenoid pair,
  nonlinear plant, noisy sensor). The design model is identified first
  (the scenario's experiment, OE); PID and FOPID are tuned on it by the
  scenario's criterion, MPC uses it as its prediction model. Each
  controller then drives the *nonlinear* rig.
* ``identified``: the same designs on a model from ``sysid.json``, the model
  itself being the plant (a Drake LinearSystem).
* ``paper``: the paper's G(s) and gains, tables beside the paper's.
* ``arm``: the soft arm's control test with each arm controller scenario
  (PID + ILC, PID, FOPID, MPC), per-axis step metrics of the true tip.

``options`` is the command's parsed arguments: ``reference``, ``criterion``,
``duration``, ``model``, ``method``, ``tune`` (None where not given).
"""

import dataclasses as dc
import math
import time
from pathlib import Path

import numpy as np

from softarm_drake.errors import InputError
from softarm_drake.io.outputs import write_json
from softarm_drake.io.tables import markdown_table, sig

METRIC_KEYS = ("ISE", "IAE", "ITAE", "RMSE", "rise_time_s", "settling_time_s", "overshoot_percent")


def _row(name, metrics, **extra):
    row = {"name": name}
    row.update({k: metrics[k] for k in METRIC_KEYS})
    row.update(extra)
    return row


def metrics_table(rows, keys=METRIC_KEYS) -> str:
    return markdown_table(["controller", *keys], [[r["name"], *(sig(r.get(k)) for k in keys)] for r in rows])


# --- finger / identified ----------------------------------------------------------
def _design(plant_kind, scenario, options, log):
    from softarm_drake.comparison.designs import from_identified, load_sysid

    if plant_kind == "identified":
        return load_sysid(options.model, options.method)
    from softarm_drake.finger.station import generate_identification_data
    from softarm_drake.identification.data import validate_record
    from softarm_drake.identification.methods import DEFAULT_ORDERS, identify

    log(f"identification experiment ({scenario.identification.duration_s:g} s) and OE fit ...")
    g = generate_identification_data(scenario)
    rec = validate_record(g.t, g.u, g.y, "identification experiment")
    res = identify(rec, "oe", DEFAULT_ORDERS["oe"])
    return from_identified(res, "finger identification experiment (OE)")


def compare_on_model(plant_kind, scenario, options, log):
    """finger or identified."""
    import control as ct

    from softarm_drake.analysis.metrics import step_metrics
    from softarm_drake.analysis.stability import analyze
    from softarm_drake.comparison import loops
    from softarm_drake.controllers import tuning
    from softarm_drake.finger import model as fm

    c = scenario.control
    criterion = options.criterion or c.tuning_criterion
    duration = options.duration or c.duration_s
    ref_pa = c.reference_pa if options.reference is None else options.reference
    u_max = scenario.plant.max_pressure_pa
    if not (math.isfinite(ref_pa) and 0 < ref_pa <= u_max):
        raise InputError(f"--reference must be a pressure in (0, {u_max:g}] Pa, got {ref_pa}")
    design = _design(plant_kind, scenario, options, log)
    if plant_kind == "finger":
        reference = float(fm.static_deformation(ref_pa))
        dt_lti = c.sample_time_s
    else:
        reference = design.dc_gain() * ref_pa
        dt_lti = design.dt
    dt_mpc = design.dt
    rows, runs, loops_l = [], {}, {}
    tuned = {}
    for kind in ("pid", "fopid"):
        given = dc.asdict(c.pid if kind == "pid" else c.fopid)
        given.pop("n", None)
        vec = [given[k] for k in (("kp", "ki", "kd") if kind == "pid" else ("kp", "ki", "kd", "lam", "mu"))]
        if not c.tune_gains:
            tuned[kind] = tuning.TuningResult(kind, "given", given, float("nan"), {}, 0)
            tuned[kind].tuning_time_s = 0.0
            continue
        log(f"tuning {kind.upper()} by {criterion} on the design model ...")
        t0 = time.perf_counter()
        starts = [vec if all(v > 0 for v in vec[:3]) else None]
        if kind == "fopid":
            p = tuned["pid"].params
            starts.append([p["kp"], p["ki"], p["kd"], 0.98, 0.6])
        best = None
        for x0 in starts:
            res = tuning.tune(
                kind,
                design.at(dt_lti),
                dt=dt_lti,
                reference=reference,
                duration_s=duration,
                criterion=criterion,
                u_limit=u_max,
                band=c.oustaloup,
                n_filter=c.pid.n,
                x0=x0,
                max_evaluations=600,
            )
            if best is None or res.cost < best.cost:
                best = res
        best.tuning_time_s = time.perf_counter() - t0
        tuned[kind] = best
    systems = {
        "pid": loops.pid_system(tuned["pid"].params, c.pid.n, dt_lti, 0.0, u_max),
        "fopid": loops.fopid_system(tuned["fopid"].params, c.oustaloup, dt_lti, 0.0, u_max),
        "mpc": loops.mpc_system(design.at(dt_mpc), c.mpc),
    }
    for name, ctrl in systems.items():
        log(f"running {name.upper()} on the {plant_kind} plant ...")
        if plant_kind == "finger":
            from softarm_drake.finger.station import run_closed_loop

            run = run_closed_loop(
                dc.replace(scenario, control=dc.replace(c, duration_s=duration)), ctrl, reference
            )
            t, y, u = run.t, run.y, run.u
            wall = run.wall_time_s
            extra_series = {"pressure": run.pressure}
        else:
            run = loops.run_linear_plant(design.discrete(), ctrl, reference, duration, design.dt)
            t, y, u, wall = run.t, run.y, run.u, run.wall_time_s
            extra_series = {}
        m = step_metrics(t, y, reference, y0=0.0)
        # loop transfer function for margins (linear design model at the controller's rate)
        if name == "mpc":
            margins = None
        else:
            law = ctrl.law
            cd = ct.ss(law.a, law.b, law.c.reshape(1, -1), [[law.d]], law.dt)
            loop = ct.series(cd, design.at(law.dt))
            margins = analyze(loop)
            margins["closed_loop_stable"] = bool(np.all(np.abs(ct.poles(ct.feedback(loop, 1))) < 1))
            loops_l[name] = loop
        gains = tuned[name].params if name in tuned else dc.asdict(c.mpc)
        solve = run.solve_times_s
        rows.append(
            _row(
                name,
                m,
                gains=gains,
                max_command_pa=float(np.max(u)),
                min_command_pa=float(np.min(u)),
                simulation_wall_time_s=wall,
                tuning_time_s=getattr(tuned.get(name), "tuning_time_s", None),
                loop_margins=None
                if margins is None
                else {
                    k: margins[k]
                    for k in (
                        "gain_margin_db",
                        "phase_margin_deg",
                        "gain_crossover_rad_s",
                        "closed_loop_stable",
                    )
                },
                mpc_solve_time_median_s=float(np.median(solve)) if solve else None,
                mpc_solve_time_p99_s=float(np.percentile(solve, 99)) if solve else None,
            )
        )
        runs[name] = {"t": t, "y": y, "u": u, **extra_series}
    info = {
        "reference_m": reference,
        "reference_pa": ref_pa,
        "duration_s": duration,
        "tuning_criterion": criterion,
        "design_model": dc.asdict(design),
        "controller_sample_time_s": {"pid": dt_lti, "fopid": dt_lti, "mpc": dt_mpc},
    }
    return rows, runs, info, loops_l


# --- paper ----------------------------------------------------------------------
def compare_paper(options, log):
    import control as ct

    from softarm_drake.analysis.metrics import step_metrics
    from softarm_drake.analysis.stability import analyze
    from softarm_drake.comparison import loops
    from softarm_drake.comparison import paper as pp

    r = 1.0 if options.reference is None else options.reference
    if not (math.isfinite(r) and r != 0):
        raise InputError(f"--reference must be a finite, non-zero step amplitude for --plant paper, got {r}")
    duration = options.duration or 10.0
    dt = pp.PAPER_MPC_DT
    t = np.arange(int(round(duration / dt)) + 1) * dt
    rows, runs, loops_l = [], {}, {}
    g = pp.paper_plant()
    for name, ctrl in pp.paper_controllers().items():
        log(f"paper {name.upper()}: continuous loop ...")
        t0 = time.perf_counter()
        y, u, _ = pp.continuous_loop(ctrl, t, r)
        wall = time.perf_counter() - t0
        m = step_metrics(t, y, r, y0=0.0)
        loops_l[name] = ct.series(ct.ss(ctrl), ct.ss(g))
        a = analyze(loops_l[name])
        rows.append(
            _row(
                name,
                m,
                closed_loop_stability=pp.loop_stability(ctrl),
                least_damped_pole=[pp.least_damped_pole(ctrl).real, pp.least_damped_pole(ctrl).imag],
                loop_margins={
                    k: a[k] for k in ("gain_margin_db", "phase_margin_deg", "gain_crossover_rad_s")
                },
                simulation_wall_time_s=wall,
                implementation="continuous (python-control)",
            )
        )
        runs[name] = {"t": t, "y": y, "u": u}
    log("paper MPC: 1 ms, Drake Diagram ...")
    model_d = ct.sample_system(ct.ss(g), dt, method="zoh")
    ctrl = loops.mpc_system(model_d, pp.PAPER_MPC)
    run = loops.run_linear_plant(ct.ss(g), ctrl, r, duration, dt)
    m = step_metrics(run.t, run.y, r, y0=0.0)
    solve = run.solve_times_s
    rows.append(
        _row(
            "mpc",
            m,
            simulation_wall_time_s=run.wall_time_s,
            implementation="sampled 1 ms, MpcController LeafSystem + Drake LinearSystem",
            mpc_solve_time_median_s=float(np.median(solve)) if solve else None,
            mpc_solve_time_p99_s=float(np.percentile(solve, 99)) if solve else None,
            max_command=float(np.max(run.u)),
        )
    )
    runs["mpc"] = {"t": run.t, "y": run.y, "u": run.u}
    info = {
        "reference": r,
        "duration_s": duration,
        "G": {"num": pp.PAPER_G_NUM, "den": pp.PAPER_G_DEN},
        "plant_analysis": analyze(ct.ss(g)),
        "paper_tables": pp.PAPER_TABLE,
        "gains": {"pid": pp.PAPER_PID, "fopid": dc.asdict(pp.PAPER_FOPID), "mpc": dc.asdict(pp.PAPER_MPC)},
        "differences": pp.explain_differences({r_["name"]: r_ for r_ in rows}),
    }
    return rows, runs, info, loops_l


# --- arm --------------------------------------------------------------------------
ARM_SCENARIOS = (
    ("pid_ilc (trial 30)", "paper_control_test", None),
    ("pid_ilc (trial 1)", "paper_control_test", 1),
    ("pid", "arm_pid", None),
    ("fopid", "arm_fopid", None),
    ("mpc", "arm_mpc", None),
)


def compare_arm(options, log):
    from softarm_drake.comparison.arm import run_arm_comparison

    return run_arm_comparison(
        ARM_SCENARIOS,
        log,
        duration=options.duration,
        tune_criterion=options.criterion if options.tune else None,
    )


# --- report -----------------------------------------------------------------------
def write_report(out: Path, plant: str, rows, runs, info, loops_l):
    from softarm_drake.comparison.plots import plot_loops, plot_steps

    plots = plot_steps(out, plant, runs, info)
    if loops_l:
        plots += plot_loops(out, loops_l)
    summary = {"plant": plant, "controllers": rows, **info, "plots": plots}
    write_json(out / "compare.json", summary)
    md = [f"# Controller comparison: plant `{plant}`", ""]
    if plant == "arm":
        md += [info["table_md"], ""]
    else:
        md += [metrics_table(rows), ""]
    if plant == "paper":
        md += ["## The paper's tables (as printed)", ""]
        paper_rows = [{"name": k, **v} for k, v in info["paper_tables"].items()]
        md += [metrics_table(paper_rows), "", "## Where and why ours differ", ""]
        md += [f"- {n}" for n in info["differences"]]
        md.append("")
    if plant in ("finger", "identified"):
        d = info["design_model"]
        md += [
            "## Design",
            "",
            f"- design model: {d['source']}, validation fit {d['fit_percent']:.1f} %, dt {d['dt']:g} s",
            f"- tuning: PID and FOPID minimise {info['tuning_criterion']} of the linear step response, "
            "with the command kept within the actuator's range",
            f"- reference: {info['reference_m'] * 1e3:.1f} mm (steady deformation at "
            f"{info['reference_pa']:g} Pa)",
            "",
        ]
    md.append("Plots: " + ", ".join(f"`{p}`" for p in plots))
    (out / "compare.md").write_text("\n".join(md) + "\n")
    return summary
