"""Plan, then track the planned path through the arm Diagram (SPEC §8.5).

Flow: load the scene, refuse invalid starts/goals (exit 2) and scenes with no
path (exit 1) *before* simulating; resample the planned path to waypoints;
run the Diagram with a :class:`~softarm_drake.tracking.waypoints.
WaypointSource` as the controller's target, the obstacles in the station's
SceneGraph and a body/obstacle distance monitor; stop once the goal has been
held (or at ``max_duration_s``).
"""

import dataclasses as dc
import time
from pathlib import Path

import numpy as np

from softarm_drake.errors import InputError, NoSolutionError
from softarm_drake.tracking.distances import (
    box_signed_distance,
    nearest_box_distance,
    polyline_distance,
    resample,
)


def resolve_scene(scenario, scenario_file: Path | None, override: Path | None = None):
    """The tracking scene (InputError if missing or invalid)."""
    from softarm_drake.plan import load_checked_scene

    repo = Path(__file__).resolve().parents[2]
    name = Path(override) if override is not None else Path(scenario.tracking.scene)
    candidates = [name] if name.is_absolute() else [Path.cwd() / name, repo / name]
    if scenario_file is not None and not name.is_absolute():
        candidates.append(Path(scenario_file).parent / name)
    for c in candidates:
        if c.is_file():
            scene, _ = load_checked_scene(c)
            return scene, c
    raise InputError(f"scene file not found: {name}")


def plan_for_tracking(scene, cfg):
    """Plan with the configured planner; NoSolutionError if there is no path."""
    from softarm_drake.planning.api import plan_path

    rec = plan_path(
        scene,
        cfg.planner,
        spacing=cfg.spacing_m,
        connectivity=cfg.connectivity,
        smooth=cfg.smooth,
        time_limit=cfg.planner_time_limit_s,
        seed=cfg.planner_seed,
    )
    if not rec.get("success"):
        raise NoSolutionError(f"{cfg.planner} found no path on scene {scene.name!r}: {rec['message']}")
    return rec


@dc.dataclass
class TrackingResult:
    t: np.ndarray
    true_tip: np.ndarray
    measured_tip: np.ndarray
    target: np.ndarray
    command: np.ndarray
    chamber_pressure: np.ndarray
    configuration: np.ndarray
    body_t: np.ndarray
    body_clearance: np.ndarray
    done: bool
    vented: bool
    vent_reason: int
    wall_time_s: float
    simulated_time_s: float


def tracking_scenario(scenario, scene):
    """The scenario with the task set to the scene's start and goal."""
    task = dc.replace(scenario.task, start_m=list(scene.start), target_m=list(scene.goal), trials=1)
    return dc.replace(scenario, task=task)


def run_tracking(scenario, scene, path, *, meshcat=None, progress=None) -> TrackingResult:
    """Drive ``path`` (the planned polyline) through the Diagram."""
    from pydrake.systems.analysis import Simulator

    from softarm_drake.simulation.diagram import build_diagram
    from softarm_drake.simulation.trials import rehome
    from softarm_drake.stations.station import station_logs
    from softarm_drake.tracking.monitor import add_obstacles
    from softarm_drake.tracking.waypoints import WaypointSource

    cfg = scenario.tracking
    scenario = tracking_scenario(scenario, scene)
    waypoints = resample(path, cfg.waypoint_spacing_m)
    amin, amax = scene.expanded_boxes()
    source = WaypointSource(
        waypoints=waypoints,
        period_s=scenario.controller.period_s,
        offset_s=scenario.controller.offset_s,
        reach_tolerance_m=cfg.reach_tolerance_m,
        goal_tolerance_m=cfg.goal_tolerance_m,
        hold_time_s=cfg.hold_time_s,
        alert_mins=amin,
        alert_maxs=amax,
        repulsion_gain=cfg.repulsion_gain if cfg.repulsion else 0.0,
        repulsion_band_m=cfg.repulsion_band_m,
    )

    def setup(builder, scene_graph, geometry):
        add_obstacles(builder, scene_graph, geometry, scene, log_period_s=scenario.simulation.log_period_s)

    ad = build_diagram(scenario, meshcat=meshcat, scene_setup=setup, target_source=source)
    simulator = Simulator(ad.diagram)
    simulator.set_target_realtime_rate(scenario.simulation.realtime_rate)
    context = simulator.get_mutable_context()
    rehome(ad, context, scene.start)
    simulator.Initialize()
    src_ctx = source.GetMyContextFromRoot(context)
    t0 = time.perf_counter()
    t = 0.0
    while t < cfg.max_duration_s and not source.is_done(src_ctx):
        t = min(t + 1.0, cfg.max_duration_s)
        simulator.AdvanceTo(t)
        if progress is not None:
            progress(t, int(source.GetOutputPort("waypoint_index").Eval(src_ctx)[0]), len(waypoints))
    wall = time.perf_counter() - t0
    truth = station_logs(ad.station, context)
    tt, tip = truth["true_tip_log"]

    def log(name, system=None):
        logger = (system or ad.diagram).GetSubsystemByName(name) if system else ad.loggers[name]
        data = logger.FindLog(context)
        return data.sample_times().copy(), data.data().T.copy()

    _, meas = log("measured_tip_log")
    _, target = log("target_log")
    _, cmd = log("command_log")
    body_t, body = log("body_clearance_log", ad.station)
    fb = ad.controller.feedback_state(ad.controller.GetMyContextFromRoot(context))
    n = min(len(tt), len(meas), len(target), len(cmd))
    return TrackingResult(
        t=tt[:n],
        true_tip=tip[:n],
        measured_tip=meas[:n],
        target=target[:n],
        command=cmd[:n],
        chamber_pressure=truth["chamber_pressure_log"][1][:n],
        configuration=truth["configuration_log"][1][:n],
        body_t=body_t,
        body_clearance=body[:, 0],
        done=source.is_done(src_ctx),
        vented=bool(fb.vented[0] > 0),
        vent_reason=int(fb.reason[0]),
        wall_time_s=wall,
        simulated_time_s=t,
    )


def tracking_metrics(scene, path, result: TrackingResult, goal_tolerance: float) -> dict:
    """The SPEC §8.5 figures of a tracking run."""
    tip = result.true_tip
    goal = np.asarray(scene.goal)
    deviation = polyline_distance(tip, path)
    amin, amax = scene.expanded_boxes()
    rmin, rmax = scene.real_boxes()
    dt = float(np.median(np.diff(result.t))) if len(result.t) > 1 else 0.0
    inside_alert = np.zeros(len(tip), bool)
    if len(amin):
        sd, _ = box_signed_distance(tip, amin, amax)
        inside_alert = np.any(sd < 0, axis=1)
    final_error = float(np.linalg.norm(tip[-1] - goal))
    body_min = float(np.min(result.body_clearance)) if len(result.body_clearance) else float("inf")
    return {
        "reached_goal": bool(final_error <= goal_tolerance + 1e-12),
        "final_error_m": final_error,
        "max_path_deviation_m": float(deviation.max()),
        "rms_path_deviation_m": float(np.sqrt(np.mean(deviation**2))),
        "min_body_obstacle_distance_m": body_min,
        "contact": bool(body_min <= 0),
        "time_in_alert_region_s": float(inside_alert.sum() * dt),
        "min_tip_obstacle_distance_m": float(nearest_box_distance(tip, rmin, rmax).min())
        if len(rmin)
        else None,
        "duration_s": float(result.t[-1]) if len(result.t) else 0.0,
        "goal_held": bool(result.done),
    }
