"""The arm's controllers on one table: the paper's control test run with PID
+ ILC (trial 1 = PID alone, trial 30 = learnt), and with the ``pid``,
``fopid`` and ``mpc`` controller kinds (``docs/identification.md`` on the arm).

Per-axis tuning (``tune_arm_axes``) uses the station's control-period model
linearised midway between start and target
(:func:`softarm_drake.controllers.lifted_model.period_model`), one SISO
plant per axis (axis output -> coordinate along its actuation direction),
and the same ISE/IAE/ITAE tuner as the finger.
"""

import dataclasses as dc

import control as ct
import numpy as np

from softarm_drake.analysis.metrics import step_metrics
from softarm_drake.arm.params import derive_model
from softarm_drake.controllers import lifted_model, tuning
from softarm_drake.controllers.settings import axis_config
from softarm_drake.io.tables import fmt, markdown_table


def axis_plants(scenario) -> list[ct.StateSpace]:
    """SISO discrete plants (Ts = controller period), one per axis."""
    model = derive_model(scenario.arm)
    c = scenario.controller
    h = scenario.simulation.time_step_s or 0.025
    pm = lifted_model.period_model(
        model, scenario.valves, c, h, scenario.task.start_m, scenario.task.target_m
    )
    phi, g0, g1, cm, sel, direction = (
        pm.phi[0],
        pm.gamma0[0],
        pm.gamma1[0],
        pm.c[0],
        pm.selection[0],
        pm.direction[0],
    )
    nz = phi.shape[0]
    plants = []
    for i in range(3):
        s_i = sel[:, i : i + 1]
        a = np.block([[phi, g0 @ s_i], [np.zeros((1, nz)), np.zeros((1, 1))]])
        b = np.vstack([g1 @ s_i, np.ones((1, 1))])
        cc = direction[i] * np.hstack([cm[i : i + 1], np.zeros((1, 1))])
        a, b, cc, _ = lifted_model.drop_inert_states(a, b, cc)
        plants.append(ct.ss(a, b, cc, np.zeros((1, 1)), c.period_s))
    return plants


def tune_arm_axes(scenario, kind: str, criterion: str = "ITAE", duration_s: float = 20.0) -> dict:
    """Tuned per-axis gains for ``kind`` ('pid' or 'fopid')."""
    c = scenario.controller
    steps = np.abs(np.asarray(scenario.task.target_m) - np.asarray(scenario.task.start_m))
    out = {}
    for i, plant in enumerate(axis_plants(scenario)):
        res = tuning.tune(
            kind,
            plant,
            dt=c.period_s,
            reference=float(steps[i]),
            duration_s=duration_s,
            criterion=criterion,
            u_limit=c.pressure_limit_pa[0],
            band=axis_config(scenario.control_law).oustaloup,
            n_filter=axis_config(scenario.control_law).pid.n_filter,
            max_evaluations=600,
        )
        out["xyz"[i]] = res.params
    return out


def with_gains(law, gains: dict):
    """``law`` (a :class:`~softarm_drake.controllers.settings.Pid` or
    ``Fopid``) with the per-axis ``gains``."""
    from softarm_drake.controllers.settings import FopidAxis, Pid

    axes = [gains[a] for a in "xyz"]
    if isinstance(law, Pid):
        return dc.replace(
            law, kp=[g["kp"] for g in axes], ki=[g["ki"] for g in axes], kd=[g["kd"] for g in axes]
        )
    return dc.replace(law, axes=[FopidAxis(**g) for g in axes])


def run_arm_comparison(entries, log, duration=None, tune_criterion=None):
    """Run each (name, built-in scenario, trial to report) and tabulate.
    ``tune_criterion``: retune the ``pid`` and ``fopid`` scenarios' gains
    first (reported in ``info['tuned_gains']``) and run with them."""
    from softarm_drake.config.scenario import load_scenario
    from softarm_drake.resources import builtin_path
    from softarm_drake.simulation.diagram import build_diagram
    from softarm_drake.simulation.trials import run_trials

    cache = {}
    tuned = {}
    rows, runs = [], {}
    target = None
    for name, file, which in entries:
        if file not in cache:
            sc = load_scenario(builtin_path("scenario", file))
            if tune_criterion and sc.controller_kind in ("pid", "fopid"):
                log(f"arm: tuning {sc.controller_kind.upper()} by {tune_criterion} ...")
                gains = tune_arm_axes(sc, sc.controller_kind, tune_criterion)
                tuned[sc.controller_kind] = gains
                sc = dc.replace(sc, control_law=with_gains(sc.control_law, gains))
            if duration is not None:
                sc = dc.replace(sc, task=dc.replace(sc.task, trial_duration_s=duration))
            log(f"arm: {file} ({sc.task.trials} trials) ...")
            ad = build_diagram(sc)
            ctrl = ad.controller

            def solve_times(root, ctrl=ctrl):
                get = getattr(ctrl, "solve_times", None)
                return {"solve_times_s": [] if get is None else list(get(ctrl.GetMyContextFromRoot(root)))}

            res = run_trials(ad, sc, collect=solve_times)
            solve = [v for tr in res.trials for v in tr.extra["solve_times_s"]]
            cache[file] = (sc, res, solve)
        sc, res, solve = cache[file]
        tr = res.trials[(which or len(res.trials)) - 1]
        target = sc.task.target_m
        start = np.asarray(sc.task.start_m)
        axes = []
        for k in range(3):
            m = step_metrics(tr.t, tr.true_tip[:, k], target[k], y0=start[k])
            axes.append(m)
        row = {"name": name, "scenario": file, "trial": tr.trial}
        for key in ("ISE", "IAE", "ITAE", "RMSE", "rise_time_s", "settling_time_s", "overshoot_percent"):
            row[key] = [a[key] for a in axes]
        row["reach_time_s"] = [None if not np.isfinite(v) else float(v) for v in tr.metrics["reach_time_s"]]
        row["settle_2mm_time_s"] = [
            None if not np.isfinite(v) else float(v) for v in tr.metrics["settle_time_s"]
        ]
        row["final_error_m"] = [float(v) for v in tr.metrics["final_error_m"]]
        row["vented"] = tr.vented
        if solve:
            row["mpc_solve_time_median_s"] = float(np.median(solve))
            row["mpc_solve_time_p99_s"] = float(np.percentile(solve, 99))
        rows.append(row)
        runs[name] = {"t": tr.t, "tip": tr.true_tip}
    info = {"target_m": list(target), "table_md": arm_table(rows)}
    if tuned:
        info["tuned_gains"] = tuned
    return rows, runs, info, {}


ARM_COLUMNS = (
    "controller",
    "RMSE x/y/z (mm)",
    "IAE x/y/z (mm s)",
    "ITAE x/y/z (mm s²)",
    "rise 10–90 % (s)",
    "reaches 2 mm (s)",
    "stays within 2 mm from (s)",
    "overshoot (%)",
)


def arm_table(rows) -> str:
    def trip(v, scale=1.0, digits=1):
        return " / ".join(fmt(x, scale=scale, digits=digits, missing="—") for x in v)

    return markdown_table(
        ARM_COLUMNS,
        [
            [
                r["name"],
                trip(r["RMSE"], 1e3),
                trip(r["IAE"], 1e3),
                trip(r["ITAE"], 1e3, 0),
                trip(r["rise_time_s"]),
                trip(r["reach_time_s"]),
                trip(r["settle_2mm_time_s"]),
                trip(r["overshoot_percent"]),
            ]
            for r in rows
        ],
    )
