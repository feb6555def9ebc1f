"""Plan, then track the planned path through the arm Diagram
(``docs/tracking.md``), as a :class:`~softarm_drake.simulation.task.Task` on
the shared trial runner.

Flow: load the scene, refuse invalid starts/goals (exit 2) and scenes with no
path (exit 1) *before* simulating; resample the planned path to waypoints;
run one trial with a :class:`~softarm_drake.tracking.waypoints.WaypointSource`
as the controller's target, the obstacles in the station's SceneGraph and a
body/obstacle distance monitor; the trial ends once the goal has been held
(the source's termination) or at ``tracking.max_duration_s``.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from softarm_drake.config.scenario import timing_name
from softarm_drake.errors import NoSolutionError
from softarm_drake.planning.api import check_planner, load_checked_scene, plan_path
from softarm_drake.planning.obstacle_distance import ObstacleDistance
from softarm_drake.resources import resolve
from softarm_drake.simulation.reports import pressure_summary, vent_reason, write_trajectory_csv
from softarm_drake.simulation.task import Task
from softarm_drake.tracking.distances import polyline_distance, resample

BODY_LOG = "body_clearance_log"


def plan_for_tracking(scene, cfg, checker=None) -> dict:
    """Plan with the configured planner (and ``checker``, default auto);
    NoSolutionError if there is no path."""
    rec = plan_path(
        scene,
        cfg.planner,
        spacing=cfg.spacing_m,
        connectivity=cfg.connectivity,
        smooth=cfg.smooth,
        time_limit=cfg.planner_time_limit_s,
        seed=cfg.planner_seed,
        checker=checker,
    )
    if not rec.get("success"):
        raise NoSolutionError(f"{cfg.planner} found no path on scene {scene.name!r}: {rec['message']}")
    return rec


def tracking_metrics(scene, path, tip, t, body_clearance, goal_tolerance: float, goal_held: bool) -> dict:
    """The figures of a tracking run (true tip against the planned polyline
    and the obstacles; ``docs/tracking.md``)."""
    goal = np.asarray(scene.goal)
    deviation = polyline_distance(tip, path)
    field = ObstacleDistance(scene)
    real, alert, _ = field.distances(tip)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    inside_alert = np.any(alert < 0, axis=1) if len(field) else np.zeros(len(tip), bool)
    final_error = float(np.linalg.norm(tip[-1] - goal))
    body_min = float(np.min(body_clearance)) if len(body_clearance) else float("inf")
    return {
        "reached_goal": bool(final_error <= goal_tolerance + 1e-12),
        "final_error_m": final_error,
        "max_path_deviation_m": float(deviation.max()),
        "rms_path_deviation_m": float(np.sqrt(np.mean(deviation**2))),
        "min_body_obstacle_distance_m": body_min,
        "contact": bool(body_min <= 0),
        "time_in_alert_region_s": float(inside_alert.sum() * dt),
        "min_tip_obstacle_distance_m": float(real.min()) if len(field) else None,
        "duration_s": float(t[-1]) if len(t) else 0.0,
        "goal_held": bool(goal_held),
    }


class TrackingTask(Task):
    """Plan on the scene, then track the path once (module docstring)."""

    name = "tracking"
    options = ("scene", "planner")

    def __init__(self, scenario, scenario_file, *, scene=None, planner=None, duration_s=None):
        cfg = scenario.tracking
        if planner is not None:
            check_planner(planner)
            cfg = dc.replace(cfg, planner=planner)
        else:
            check_planner(cfg.planner)
        if duration_s is not None:
            cfg = dc.replace(cfg, max_duration_s=duration_s)
        self.scene_file = resolve(
            "scene",
            scene if scene is not None else cfg.scene,
            relative_to=() if scene else [scenario_file.parent],
        )
        self.scene, checker = load_checked_scene(self.scene_file)
        self.checker_kind = checker.kind
        self.cfg = cfg
        self.plan = plan_for_tracking(self.scene, cfg, checker)  # NoSolutionError: exit 1, pre-simulation
        self.path = np.asarray(self.plan["waypoints"] if cfg.smooth else self.plan["raw_waypoints"])
        self.waypoints = resample(self.path, cfg.waypoint_spacing_m)
        # the one trial: from the scene's start to its goal, at most max_duration_s
        task = dc.replace(
            scenario.task,
            start_m=list(self.scene.start),
            target_m=list(self.scene.goal),
            trials=1,
            trial_duration_s=cfg.max_duration_s,
        )
        super().__init__(dc.replace(scenario, task=task, tracking=cfg), scenario_file)

    def target_source(self):
        from softarm_drake.tracking.waypoints import TimedPathSource, WaypointSource

        c, cfg = self.scenario.controller, self.cfg
        timing = dc.asdict(cfg.timing)  # !Timed: its speed profile; !Waypoints: nothing
        return (TimedPathSource if timing else WaypointSource)(
            **timing,
            waypoints=self.waypoints,
            period_s=c.period_s,
            offset_s=c.offset_s,
            reach_tolerance_m=cfg.reach_tolerance_m,
            goal_tolerance_m=cfg.goal_tolerance_m,
            hold_time_s=cfg.hold_time_s,
            alert_distance=ObstacleDistance(self.scene),
            repulsion_gain=cfg.repulsion_gain if cfg.repulsion else 0.0,
            repulsion_band_m=cfg.repulsion_band_m,
            goal_trim_gain_per_s=cfg.goal_trim_gain_per_s,
            goal_trim_limit_m=cfg.goal_trim_limit_m,
        )

    def scene_setup(self):
        from softarm_drake.tracking.monitor import add_obstacles

        scene, period = self.scene, self.scenario.simulation.log_period_s

        def setup(builder, scene_graph, geometry):
            add_obstacles(builder, scene_graph, geometry, scene, log_period_s=period, log_name=BODY_LOG)

        return setup

    def draw(self, meshcat) -> None:
        from softarm_drake.planning.viz import show_in_meshcat

        show_in_meshcat(meshcat, self.scene, {"planned": self.path})

    def collect(self, ad, root_context) -> dict:
        log = ad.station.diagram.GetSubsystemByName(BODY_LOG).FindLog(root_context)
        return {"body_t": log.sample_times().copy(), "body_clearance": log.data()[0].copy()}

    def progress_note(self, ad, trial, root_context) -> str:
        src = ad.target
        index = int(src.GetOutputPort("waypoint_index").Eval(src.GetMyContextFromRoot(root_context))[0])
        return f"waypoint {index + 1}/{len(self.waypoints)}"

    def recording(self, run) -> dict:
        tr = run.trials[0]
        return {
            "segments": [("executed", tr.t, tr.configuration, tr.true_tip)],
            "target": self.scene.goal,
            "scene": self.scene,
            "planned": self.path,
        }

    def metrics(self, run) -> dict:
        tr = run.trials[0]
        return tracking_metrics(
            self.scene,
            self.path,
            tr.true_tip,
            tr.t,
            tr.extra["body_clearance"],
            self.cfg.goal_tolerance_m,
            goal_held=bool(tr.terminated),
        )

    def write(self, out, run, ad) -> dict:
        from softarm_drake.tracking import plots

        tr = run.trials[0]
        cfg, scene = self.cfg, self.scene
        metrics = self.metrics(run)
        write_trajectory_csv(out / "trajectory.csv", [tr])
        plots.plot_paths(
            out / "tracking_paths.png",
            scene,
            self.path,
            tr.true_tip,
            f"{scene.name}: planned ({cfg.planner}) vs executed (cf. XU22 Fig. 11)",
        )
        plots.plot_obstacle_distance(out / "obstacle_distance.png", scene, tr.t, tr.true_tip, tr.target)
        plots.plot_tracking_xyz(
            out / "tracking_xyz.png",
            tr.t,
            tr.true_tip,
            tr.target,
            tr.extra["body_t"],
            tr.extra["body_clearance"],
        )
        return {
            "task": "tracking",
            "scene": scene.name,
            "scene_file": str(self.scene_file),
            "planner": cfg.planner,
            "checker": self.checker_kind,
            "timing": timing_name(cfg.timing),
            **dc.asdict(cfg.timing),
            **metrics,
            "repulsion": cfg.repulsion,
            "antagonistic_bias_pa": self.scenario.controller.antagonistic_bias_pa,
            "feedforward": self.scenario.controller.feedforward,
            "vented": tr.vented,
            "vent_reason": vent_reason(tr),
            **pressure_summary(tr),
            "planned_length_m": self.plan["length_m"],
            "planned_waypoints_m": self.path,
            "tracked_waypoint_count": int(len(self.waypoints)),
            "executed": np.column_stack([tr.t, tr.true_tip]),
            "trajectory_file": "trajectory.csv",
            "plots": ["tracking_paths.png", "obstacle_distance.png", "tracking_xyz.png"],
        }

    def report(self, summary) -> list[str]:
        return [
            f"{summary['scene']} with {summary['planner']}: goal "
            f"{'reached' if summary['reached_goal'] else 'NOT reached'} "
            f"(final error {summary['final_error_m'] * 1e3:.2f} mm), max path deviation "
            f"{summary['max_path_deviation_m'] * 1e3:.2f} mm, min body clearance "
            f"{summary['min_body_obstacle_distance_m'] * 1e3:.1f} mm, contact {summary['contact']}, "
            f"{summary['time_in_alert_region_s']:.1f} s in the alert region"
        ]

    def fault(self, run) -> str:
        tr = run.trials[0]
        return f"the controller vented: {vent_reason(tr)}" if tr.vented else ""
