"""The control test as a :class:`~softarm_drake.simulation.task.Task`:
repeated trials from home to a fixed target [XU22 §3.3], optionally seeded
from the knowledge database (``docs/control.md``, ``docs/knowledge.md``).

Outputs: ``trajectory.csv`` (first and last trial), ``trials.png`` (the
paper's Fig. 7), ``rmse.png`` (Fig. 8), ``pressures.png``; the summary has
per trial RMSE, reach and settle times, final error, pressure extremes and
whether (and why) the controller vented.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from softarm_drake.arm import statics
from softarm_drake.arm.params import derive_model
from softarm_drake.errors import InputError
from softarm_drake.io.tables import fmt
from softarm_drake.reaching import plots
from softarm_drake.simulation.reports import pressure_summary, vent_reason, write_trajectory_csv
from softarm_drake.simulation.task import Task
from softarm_drake.timeline import make_timeline

#: the positive-pressure workspace's bounding box, for messages (docs/model.md)
WORKSPACE_TEXT = (
    "The positive-pressure workspace lies within x, y in [-0.202, 0.202] m and "
    "z in [0.574, 0.990] m (a curved shell inside that box)."
)


def check_reachable(scenario, points: dict) -> dict:
    """Refuse unreachable points (InputError saying why); returns the static
    pressures that hold each one."""
    model = derive_model(scenario.arm)
    out = {}
    for name, point in points.items():
        r = statics.reachability(model, np.array(point))
        if not bool(r.reachable):
            if bool(r.needs_vacuum):
                why = "it would need vacuum (it lies above the rest pose)"
            elif bool(r.over_pressure):
                why = f"it would need more than {scenario.arm.rated_pressure_pa / 1e3:g} kPa on a channel"
            else:
                why = "no arm configuration reaches it"
            raise InputError(
                f"{name} {list(point)} m is outside the reachable workspace: {why}. {WORKSPACE_TEXT}"
            )
        out[name] = r.pressures
    return out


def check_timeline(scenario) -> None:
    """Camera, control and log events must sit on the plant's time grid."""
    try:
        make_timeline(
            scenario.simulation.time_step_s or 0.025,
            scenario.camera,
            scenario.controller.period_s,
            scenario.controller.offset_s,
            scenario.simulation.log_period_s,
        )
    except ValueError as exc:
        raise InputError(str(exc)) from exc


def resolve_trials(wanted, n: int) -> list[int]:
    """1-based trial numbers from a list that may use -1 for the last."""
    return sorted({k if k > 0 else n + k + 1 for k in wanted if k != 0 and -n <= k <= n})


def open_knowledge(scenario, scenario_file: Path, override: Path | None):
    """The knowledge database the run asks for (None if none): its file, the
    knowledge point used and a function giving the seeded memory."""
    name = (
        override
        if override is not None
        else (Path(scenario.knowledge_file) if scenario.knowledge_file else None)
    )
    if name is None:
        return None
    candidates = [name] if name.is_absolute() or override is not None else [name, scenario_file.parent / name]
    path = next((c for c in candidates if c.exists()), candidates[0])
    from softarm_drake.knowledgebase.build import BuildSpec
    from softarm_drake.knowledgebase.seed import memory_from_outputs
    from softarm_drake.knowledgebase.store import KnowledgeStore

    store = KnowledgeStore(path)
    match = store.header.get("params_hash") == BuildSpec.from_scenario(scenario).params_hash()
    if not match:
        print(
            f"warning: {path} was built with other plant/controller parameters than this scenario "
            "(parameter hashes differ); its feedforward may fit less well",
            file=sys.stderr,
        )
    target = np.asarray(scenario.task.target_m, dtype=float)
    bias = scenario.controller.antagonistic_bias_pa
    # a measured entry where there is one, the model's corrected by nearby ones, else the model's
    outputs, point, source = store.outputs_for(target)
    return {
        "file": str(path),
        "knowledge_point_m": point,
        "params_hash_match": match,
        "source": source["source"],
        "measured_entries": [
            {k: e[k] for k in ("target_m", "distance_m", "weight", "run", "station") if k in e}
            for e in source["entries"]
        ],
        "memory": lambda n: memory_from_outputs(outputs, target, n, bias),
    }


def trial_summary(tr) -> dict:
    m = tr.metrics
    return {
        "trial": tr.trial,
        "rmse_m": m["rmse_m"],
        "measured_rmse_m": m["measured_rmse_m"],
        "reach_time_s": np.round(m["reach_time_s"], 6),
        "settle_time_s": np.round(m["settle_time_s"], 6),
        "final_error_m": m["final_error_m"],
        "duration_s": tr.duration_s,  # the trial's length: shorter where a station fault ended it
        **pressure_summary(tr),
        "vented": tr.vented,
        "vent_reason": vent_reason(tr),
        "learning": tr.learning,
        "link": tr.link,
    }


class ReachingTask(Task):
    """The paper's control test (module docstring)."""

    name = "control test"
    options = ("trials", "target", "knowledge", "lcm_url", "lcm_log", "no_lcm_log")

    def __init__(self, scenario, scenario_file, *, knowledge: Path | None = None):
        super().__init__(scenario, scenario_file)
        check_reachable(scenario, {"start": scenario.task.start_m, "target": scenario.task.target_m})
        check_timeline(scenario)
        self.knowledge = open_knowledge(scenario, self.scenario_file, knowledge)
        if self.knowledge is not None and scenario.controller_kind != "pid_ilc":
            raise InputError(
                "a knowledge database seeds the learning memory: it needs controller_kind pid_ilc"
            )
        self._rmse_mm = []

    def draw(self, meshcat) -> None:
        from softarm_drake.viz.meshcat_viz import draw_target

        draw_target(meshcat, self.scenario.task.target_m)

    def before_trial(self, ad, trial, root_context) -> None:
        if trial == 1 and self.knowledge is not None:
            ctrl = ad.controller
            ctrl.set_memory(
                ctrl.GetMyMutableContextFromRoot(root_context), self.knowledge["memory"](ctrl.steps_per_trial)
            )

    def on_trial(self, result, meshcat) -> None:
        r = result.metrics["rmse_m"] * 1e3
        self._rmse_mm.append(r)
        if meshcat is not None and self.scenario.meshcat.trail:
            from softarm_drake.viz.meshcat_viz import TRAIL_COLORS, draw_trail

            draw_trail(
                meshcat, result.true_tip, f"trial_{result.trial}", TRAIL_COLORS[(result.trial - 1) % 4]
            )

    def progress_note(self, ad, trial, root_context) -> str:
        note = f"trial {trial}/{self.scenario.task.trials}"
        if self._rmse_mm:
            r = self._rmse_mm[-1]
            note += f", last RMSE mm x {r[0]:.1f} y {r[1]:.1f} z {r[2]:.1f}"
        return note

    def recording(self, run) -> dict:
        trials = run.trials
        keep = resolve_trials(self.scenario.meshcat.record_trials, len(trials))
        segments = [
            (f"trial_{k}", trials[k - 1].t, trials[k - 1].configuration, trials[k - 1].true_tip) for k in keep
        ]
        return {"segments": segments, "target": self.scenario.task.target_m, "trials": keep}

    def write(self, out, run, ad) -> dict:
        s = self.scenario
        trials = run.trials
        first, last = trials[0], trials[-1]
        write_trajectory_csv(out / "trajectory.csv", [first] if last is first else [first, last])
        plots.plot_trials(out / "trials.png", first, last, s.task.target_m, s.task.tolerance_m)
        truth = first.truth_source != "none"  # without it, what needs it is omitted, never made up
        key = "rmse_m" if truth else "measured_rmse_m"
        plots.plot_rmse(out / "rmse.png", [t.metrics[key] for t in trials], camera=not truth)
        plots.plot_pressures(out / "pressures.png", first, last, s.controller.pressure_limit_pa)
        return {
            "task": "control_test",
            "start_m": s.task.start_m,
            "target_m": s.task.target_m,
            "control_period_s": s.controller.period_s,
            "trial_duration_s": s.task.trial_duration_s,
            "controller_kind": s.controller_kind,
            "ilc_law": s.controller.ilc.law if s.controller_kind == "pid_ilc" else "none",
            "pressure_limit_pa": max(s.controller.pressure_limit_pa),
            "pressure_limit_per_channel_pa": s.controller.pressure_limit_pa,
            "gravity_m_s2": s.arm.gravity_m_s2,
            "ilc_lifted_contraction": run.contraction,
            "trials": [trial_summary(t) for t in trials],
            "rmse_per_trial_m": [t.metrics["rmse_m"] for t in trials],
            "any_vented": any(t.vented for t in trials),
            "learning_events": [t.learning["event"] for t in trials if t.learning and t.learning["event"]],
            "trajectory_file": "trajectory.csv",
            "trajectory_trials": sorted({first.trial, last.trial}),
            "plots": ["trials.png", "rmse.png", "pressures.png"],
            "knowledge": None
            if self.knowledge is None
            else {k: v for k, v in self.knowledge.items() if k != "memory"},
        }

    def report(self, summary) -> list[str]:
        first, last = summary["trials"][0], summary["trials"][-1]

        def mm(v):
            return " / ".join(fmt(float(x), digits=1, scale=1e3) for x in v)

        if summary.get("ground_truth") == "none":
            key, what = "measured_rmse_m", "camera RMSE (no ground truth)"
        else:
            key, what = "rmse_m", "RMSE"
        a, b = mm(first[key]), mm(last[key])
        return [f"{what} x / y / z (mm): trial {first['trial']} {a}, trial {last['trial']} {b}"] + list(
            summary.get("learning_events", [])
        )

    def fault(self, run) -> str:
        bad = [t for t in run.trials if t.vented]
        if not bad:
            return ""
        return f"the controller vented all channels in trial {bad[0].trial}: {vent_reason(bad[0])}"
