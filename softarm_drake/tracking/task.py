"""Plan, then track the planned path through the arm Diagram
(``docs/tracking.md``), as a :class:`~softarm_drake.simulation.task.Task` on
the shared trial runner.

Flow: load the scene, refuse invalid starts/goals (exit 2) and scenes with no
path (exit 1) *before* simulating; against a rig, compare the scene the bench
declares with the planned one (a different set of obstacles: exit 2; displaced
obstacles: reported and guarded); resample the planned path to waypoints;
run one trial with a :class:`~softarm_drake.tracking.waypoints.WaypointSource`
as the controller's target, the geofence between controller and station and,
in the simulation, the obstacles in the station's SceneGraph with a
body/obstacle distance monitor (an emulator holds its own); the trial ends
once the goal has been held (the source's termination), the geofence has
vented, or at ``tracking.max_duration_s``.

The figures use the ground truth where the station has it (the simulation,
an emulator) and the measurement otherwise (a real rig), and say which.
"""

from __future__ import annotations

import dataclasses as dc
import sys

import numpy as np

from softarm_drake.config.scenario import timing_name
from softarm_drake.errors import InputError, NoSolutionError
from softarm_drake.planning.api import check_planner, load_checked_scene, plan_path
from softarm_drake.planning.obstacle_distance import ObstacleDistance
from softarm_drake.planning.scene import compare_scenes, obstacles_digest, scene_yaml
from softarm_drake.resources import resolve
from softarm_drake.simulation.reports import pressure_summary, vent_reason, write_trajectory_csv
from softarm_drake.simulation.task import Task
from softarm_drake.tracking.distances import polyline_distance, resample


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
    """The figures of a tracking run (the tip against the planned polyline
    and the obstacles; ``docs/tracking.md``). NaN samples (a lost frame, a
    sample the rig never sent) are left out."""
    keep = np.all(np.isfinite(tip), axis=1)
    tip, t = tip[keep], t[keep]
    body_clearance = np.asarray(body_clearance, dtype=float)
    body_clearance = body_clearance[np.isfinite(body_clearance)]
    if not len(tip):
        raise InputError("the tracking run has no tip sample to report (no ground truth and no measurement)")
    goal = np.asarray(scene.goal)
    deviation = polyline_distance(tip, path)
    field = ObstacleDistance(scene)
    real, alert, _ = field.distances(tip)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    inside_alert = np.any(alert < 0, axis=1) if len(field) else np.zeros(len(tip), bool)
    final_error = float(np.linalg.norm(tip[-1] - goal))
    body_min = float(np.min(body_clearance)) if len(body_clearance) else float("inf")  # inf: no obstacle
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
    """Plan on the scene, then track the path once (module docstring).

    Args:
        scenario, scenario_file: as every task.
        scene, planner, duration_s: ``simulate``'s ``--scene``,
            ``--planner``, ``--duration`` (None: the scenario's).
        bench: the scene the bench declared (``station: rig``; None: it
            declared none, or the station is simulated).
        logged: a replayed run's tracking record (the run log's header:
            the scene as YAML and the planned path): nothing is planned, the
            logged plan is tracked.
    """

    name = "tracking"
    options = ("scene", "planner", "lcm_url", "lcm_log", "no_lcm_log")

    def __init__(
        self, scenario, scenario_file, *, scene=None, planner=None, duration_s=None, bench=None, logged=None
    ):
        cfg = scenario.tracking
        if planner is not None:
            check_planner(planner)
            cfg = dc.replace(cfg, planner=planner)
        else:
            check_planner(cfg.planner)
        if duration_s is not None:
            cfg = dc.replace(cfg, max_duration_s=duration_s)
        self.cfg = cfg
        if logged is not None:
            from softarm_drake.planning.scene import scene_from_yaml

            self.scene_file = logged.get("scene_file", "")
            self.scene = scene_from_yaml(logged["scene_yaml"], "the run log's scene")
            self.checker_kind = logged.get("checker", "")
            self.plan = {"length_m": logged["planned_length_m"], "message": "from the run log"}
            self.path = np.asarray(logged["planned_path_m"], dtype=float)
        else:
            self.scene_file = resolve(
                "scene",
                scene if scene is not None else cfg.scene,
                relative_to=() if scene else [scenario_file.parent],
            )
            self.scene, checker = load_checked_scene(self.scene_file)
            self.checker_kind = checker.kind
            self.plan = plan_for_tracking(self.scene, cfg, checker)  # NoSolutionError: exit 1, pre-simulation
            self.path = np.asarray(self.plan["waypoints"] if cfg.smooth else self.plan["raw_waypoints"])
        self.digest = obstacles_digest(self.scene)  # the planned obstacles' (planning/scene.py)
        self.bench = bench
        self.scene_check = self._check_bench(scenario)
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

    def _check_bench(self, scenario) -> dict:
        """The planned scene against the one the bench declared: ``match``,
        ``displaced`` (reported; the geofence guards the bench's obstacles
        too), ``undeclared``, ``not applicable`` (the simulation); a
        different set of obstacles is refused (InputError, exit 2)."""
        if scenario.station != "rig":
            return {"status": "not applicable", "planned": {"name": self.scene.name, "digest": self.digest}}
        if self.bench is None:
            return {
                "status": "undeclared",
                "planned": {"name": self.scene.name, "digest": self.digest},
                "note": "the rig declared no scene: the plan's obstacles are unverified",
            }
        check = compare_scenes(self.scene, self.bench)
        if check["status"] == "different":
            raise InputError(
                f"scene mismatch: planned on {self.scene.name!r}, but the rig holds {self.bench.name!r}"
                + (f"; missing on the rig: {', '.join(check['missing'])}" if check["missing"] else "")
                + (f"; not planned for: {', '.join(check['extra'])}" if check["extra"] else "")
                + " (plan on the scene the rig holds, e.g. --scene, or load the planned scene on the rig)"
            )
        if check["status"] == "displaced":
            from softarm_drake.planning import kernel
            from softarm_drake.planning.checkers import make_checker

            code, segment = make_checker(self.bench).path_status(self.path)
            check["plan_clear_of_the_rigs_obstacles"] = code == kernel.VALID
            if code != kernel.VALID:
                check["first_blocked_segment"] = {"index": segment, "reason": kernel.REASONS[code]}
            print(
                f"warning: the rig's obstacles {', '.join(check['moved'])} are not where the plan has them "
                f"(scene {self.scene.name!r}); the geofence guards both places"
                + (
                    ""
                    if code == kernel.VALID
                    else f"; the plan is not valid among the rig's obstacles (segment {segment}: "
                    f"{kernel.REASONS[code]}): plan on the rig's scene, or move the obstacle back"
                ),
                file=sys.stderr,
            )
        return check

    def log_header(self) -> dict:
        """What a run log keeps of the plan, so that ``replay`` needs no file."""
        return {
            "tracking": {
                "scene_file": str(self.scene_file),
                "scene_yaml": scene_yaml(self.scene),
                "scene_digest": self.digest,
                "checker": self.checker_kind,
                "planned_length_m": float(self.plan["length_m"]),
                "planned_path_m": self.path.tolist(),
                "scene_check": self.scene_check,
                "bench_scene_yaml": scene_yaml(self.bench) if self.bench is not None else "",
            }
        }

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
        """The simulated station holds the obstacles (a rig holds its own)."""
        if self.scenario.station != "sim":
            return None
        from softarm_drake.simulation.obstacles import scene_setup_for

        return scene_setup_for(self.scene)

    def safety(self):
        """The geofence (None when ``tracking.geofence.enabled`` is false)."""
        if not self.cfg.geofence.enabled:
            return None
        from softarm_drake.tracking.geofence import MakeGeofence

        guarded = [("planned", self.scene, False)]
        if self.scene_check.get("status") == "displaced":
            guarded.append(("as the rig declares it", self.bench, True))
        c = self.scenario.controller
        return MakeGeofence(
            cfg=self.cfg.geofence,
            scenes=guarded,
            path=self.path,
            arm_params=self.scenario.arm,
            period_s=c.period_s,
            offset_s=c.offset_s,
        )

    def draw(self, meshcat) -> None:
        from softarm_drake.planning.viz import show_in_meshcat

        show_in_meshcat(meshcat, self.scene, {"planned": self.path})

    def progress_note(self, ad, trial, root_context) -> str:
        src = ad.target
        index = int(src.GetOutputPort("waypoint_index").Eval(src.GetMyContextFromRoot(root_context))[0])
        return f"waypoint {index + 1}/{len(self.waypoints)}"

    @staticmethod
    def _tip(tr) -> tuple[np.ndarray, str]:
        """The tip the figures use: the truth where there is one, else the measurement."""
        if tr.truth_source != "none" and np.any(np.isfinite(tr.true_tip)):
            return tr.true_tip, "true tip"
        return tr.measured_tip, "measured tip"

    @staticmethod
    def _clearance(tr) -> tuple[np.ndarray, str]:
        """The body clearance the figures use: the truth where the station
        holds the scene, else the geofence's prediction from the measured tip."""
        if np.any(np.isfinite(tr.body_clearance)):
            return tr.body_clearance, "truth"
        if len(tr.geofence):
            return tr.geofence[:, 3], "predicted from the measured tip"
        return np.full(len(tr.t), np.nan), "none"

    def static_scene(self) -> dict:
        return {"scene": self.scene, "planned": self.path}

    def recording(self, run) -> dict:
        tr = run.trials[0]
        return {
            "segments": [("executed", tr.t, tr.configuration, self._tip(tr)[0])],
            "target": self.scene.goal,
            "scene": self.scene,
            "planned": self.path,
        }

    def metrics(self, run) -> dict:
        tr = run.trials[0]
        tip, _ = self._tip(tr)
        return tracking_metrics(
            self.scene,
            self.path,
            tip,
            tr.t,
            self._clearance(tr)[0],
            self.cfg.goal_tolerance_m,
            goal_held=bool(tr.terminated) and not tr.safety_trip,
        )

    def geofence_summary(self, tr) -> dict:
        g = self.cfg.geofence
        out = {
            "enabled": g.enabled,
            "body_margin_m": g.body_margin_m,
            "declared_margin_m": g.declared_margin_m,
            "lookahead_s": g.lookahead_s,
            "max_deviation_m": g.max_deviation_m,
            "tripped": bool(tr.safety_trip),
            "reason": tr.safety_trip or None,
        }
        if len(tr.geofence):
            clear, dev = tr.geofence[:, 3], tr.geofence[:, 4]
            out["min_predicted_body_clearance_m"] = (
                float(np.nanmin(clear)) if np.any(np.isfinite(clear)) else None
            )
            out["max_measured_deviation_m"] = float(np.nanmax(dev)) if np.any(np.isfinite(dev)) else None
        return out

    def write(self, out, run, ad) -> dict:
        from softarm_drake.tracking import plots

        tr = run.trials[0]
        cfg, scene = self.cfg, self.scene
        metrics = self.metrics(run)
        tip, tip_label = self._tip(tr)
        clearance, clearance_source = self._clearance(tr)
        write_trajectory_csv(out / "trajectory.csv", [tr])
        plots.plot_paths(
            out / "tracking_paths.png",
            scene,
            self.path,
            tip[np.all(np.isfinite(tip), axis=1)],
            f"{scene.name}: planned ({cfg.planner}) vs executed (cf. XU22 Fig. 11)",
            tip_label,
        )
        plots.plot_obstacle_distance(out / "obstacle_distance.png", scene, tr.t, tip, tr.target, tip_label)
        plots.plot_tracking_xyz(
            out / "tracking_xyz.png",
            tr.t,
            tip,
            tr.target,
            tr.t,
            clearance,
            tip_label,
            f"body clearance ({clearance_source})",
        )
        return {
            "task": "tracking",
            "scene": scene.name,
            "scene_file": str(self.scene_file),
            "scene_digest": self.digest,
            "scene_check": self.scene_check,
            "planner": cfg.planner,
            "checker": self.checker_kind,
            "timing": timing_name(cfg.timing),
            **dc.asdict(cfg.timing),
            **metrics,
            "tip_source": tip_label,
            "clearance_source": clearance_source,
            "geofence": self.geofence_summary(tr),
            "repulsion": cfg.repulsion,
            "antagonistic_bias_pa": self.scenario.controller.antagonistic_bias_pa,
            "feedforward": self.scenario.controller.feedforward,
            "vented": tr.vented,
            "vent_reason": vent_reason(tr),
            **pressure_summary(tr),
            "planned_length_m": self.plan["length_m"],
            "planned_waypoints_m": self.path,
            "tracked_waypoint_count": int(len(self.waypoints)),
            "executed": np.column_stack([tr.t, tip]),
            "trajectory_file": "trajectory.csv",
            "plots": ["tracking_paths.png", "obstacle_distance.png", "tracking_xyz.png"],
        }

    def report(self, summary) -> list[str]:
        lines = [
            f"{summary['scene']} with {summary['planner']}: goal "
            f"{'reached' if summary['reached_goal'] else 'NOT reached'} "
            f"(final error {summary['final_error_m'] * 1e3:.2f} mm), max path deviation "
            f"{summary['max_path_deviation_m'] * 1e3:.2f} mm, min body clearance "
            f"{summary['min_body_obstacle_distance_m'] * 1e3:.1f} mm ({summary['clearance_source']}), "
            f"contact {summary['contact']}, {summary['time_in_alert_region_s']:.1f} s in the alert region"
        ]
        if summary["geofence"]["tripped"]:
            lines.append(summary["geofence"]["reason"])
        check = summary["scene_check"]
        if check["status"] not in ("match", "not applicable"):
            lines.append(
                f"scene check: {check['status']}" + (f" ({check['note']})" if "note" in check else "")
            )
        return lines

    def fault(self, run) -> str:
        tr = run.trials[0]
        return f"the controller vented: {vent_reason(tr)}" if tr.vented else ""
