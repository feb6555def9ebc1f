"""Trajectory tracking: acceptance on the scenes, the waypoint
source, the body monitor and the antagonistic actuation."""

import base64
import dataclasses as dc
import json
import re

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from softarm_drake.config.scenario import load_scenario
from softarm_drake.controllers import quadrant
from softarm_drake.planning.scene import load_scene
from softarm_drake.tracking.distances import polyline_distance, resample
from softarm_drake.tracking.waypoints import TimedPathSource, WaypointSource, speed_profile

from .conftest import DIAGRAMS, REPO, run_module

TRACKING = DIAGRAMS / "paper_obstacle_tracking.yaml"


def track(tmp_path, *args, scenario=TRACKING):
    out = tmp_path / "t"
    proc = run_module("softarm_drake.simulate", "--scenario", scenario, *args, "--out", out, "--quiet")
    return proc, out


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["paper_scene", "two_obstacles", "narrow_passage", "sphere_post_tilted"])
def test_tracking_reaches_the_goal_close_to_the_plan_without_contact(tmp_path, scene):
    """At the paper's pace: the whole path, goal held included, within 40 s
    (the paper's tip passed the obstacle's edge 20-25 s into its run)."""
    proc, out = track(tmp_path, "--scene", REPO / "planning" / f"{scene}.yaml")
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["scene"] == scene and s["planner"] == "astar" and s["timing"] == "timed"
    assert s["reached_goal"] and s["final_error_m"] <= 0.002
    assert s["max_path_deviation_m"] < 0.005
    assert s["rms_path_deviation_m"] < s["max_path_deviation_m"]
    assert not s["contact"] and s["min_body_obstacle_distance_m"] > 0
    # the true tip may graze the alert band (the plan hugs its border) by less than its deviation
    margin = load_scene(REPO / "planning" / f"{scene}.yaml").alert_margin
    assert s["min_tip_obstacle_distance_m"] > margin - 0.005
    assert s["goal_held"] and s["duration_s"] <= 40.0  # ended by holding the goal
    executed = np.array(s["executed"])
    assert executed.shape[1] == 4 and np.all(np.diff(executed[:, 0]) > 0)
    scene_file = load_scene(REPO / "planning" / f"{scene}.yaml")
    planned = np.array(s["planned_waypoints_m"])
    np.testing.assert_allclose(planned[0], scene_file.start)  # the plan joins start and goal
    np.testing.assert_allclose(planned[-1], scene_file.goal)
    np.testing.assert_allclose(executed[0, 1:], scene_file.start, atol=1e-9)  # the run starts at rest there
    for name in ("tracking_paths.png", "obstacle_distance.png", "tracking_xyz.png"):
        assert (out / name).stat().st_size > 10_000


@pytest.mark.slow
def test_tracking_without_repulsion_completes(tmp_path):
    proc, out = track(tmp_path, scenario=DIAGRAMS / "paper_obstacle_tracking_no_repulsion.yaml")
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["repulsion"] is False and s["reached_goal"]


def test_infeasible_scene_fails_before_simulating(tmp_path):
    proc, out = track(tmp_path, "--scene", REPO / "planning" / "infeasible.yaml")
    assert proc.returncode == 1
    assert "found no path" in proc.stderr and "open set emptied" in proc.stderr
    assert not out.exists()


def test_invalid_tracking_inputs_exit_2(tmp_path):
    proc, _ = track(tmp_path, "--planner", "dijkstra")
    assert proc.returncode == 2 and "unknown planner 'dijkstra'" in proc.stderr
    proc, _ = track(tmp_path, "--scene", tmp_path / "missing.yaml")
    assert proc.returncode == 2 and "scene file not found" in proc.stderr
    proc, _ = track(tmp_path, "--scenario-text", "{tracking: {reach_tolerence_m: 0.003}}")
    assert proc.returncode == 2 and "unknown scenario key 'tracking.reach_tolerence_m'" in proc.stderr
    assert "did you mean 'reach_tolerance_m'" in proc.stderr


def test_tracking_a_short_run_with_a_recording(tmp_path):
    html = tmp_path / "t.html"
    proc, out = track(tmp_path, "--duration", "6", "--record", html)
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["duration_s"] <= 6.0 + 1e-9 and not s["reached_goal"]
    assert html.stat().st_size > 100_000
    commands = b"".join(
        base64.b64decode(chunk)
        for chunk in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html.read_text())
    )
    assert b"/drake/obstacles/box1" in commands and b"/drake/alert/box1" in commands
    assert b"/drake/planned" in commands


# --- pieces ---------------------------------------------------------------------


def waypoint_sim(tip, waypoints, source=WaypointSource, **kw):
    builder = DiagramBuilder()
    meas = builder.AddSystem(ConstantVectorSource(np.asarray(tip, dtype=float)))
    valid = builder.AddSystem(ConstantVectorSource([1.0]))
    src = builder.AddNamedSystem("wp", source(waypoints=waypoints, period_s=0.2, offset_s=0.05, **kw))
    builder.Connect(meas.get_output_port(), src.GetInputPort("tip_measurement"))
    builder.Connect(valid.get_output_port(), src.GetInputPort("tip_valid"))
    sim = Simulator(builder.Build())
    sim.Initialize()
    return sim, src


def test_waypoints_advance_when_reached_and_the_goal_is_held():
    w = np.array([[0.0, 0.0, 0.6], [0.0, 0.0, 0.602], [0.0, 0.0, 0.65]])
    sim, src = waypoint_sim([0.0, 0.0, 0.6005], w, reach_tolerance_m=0.003, hold_time_s=1.0)
    sim.AdvanceTo(1.0)
    ctx = src.GetMyContextFromRoot(sim.get_context())
    assert src.GetOutputPort("waypoint_index").Eval(ctx)[0] == 2  # both near points taken
    np.testing.assert_allclose(src.GetOutputPort("target").Eval(ctx), w[2])
    assert not src.is_done(ctx)  # far from the goal
    sim2, src2 = waypoint_sim([0.0, 0.0, 0.6495], w[2:], hold_time_s=1.0)
    sim2.AdvanceTo(1.3)
    assert src2.is_done(src2.GetMyContextFromRoot(sim2.get_context()))


def test_speed_profile_is_a_trapezoid_that_ends_at_rest_at_the_end():
    s, total = speed_profile(0.25, 0.012, 0.0025)
    t = np.linspace(0, total, 20001)
    v = np.diff([s(x) for x in t]) / np.diff(t)
    assert s(0.0) == 0.0 and s(total) == pytest.approx(0.25) and s(total + 5) == 0.25
    assert v.max() == pytest.approx(0.012, rel=1e-3) and v.min() >= -1e-12
    assert np.max(np.abs(np.diff(v) / np.diff(t)[1:])) <= 0.0025 * 1.01  # never more than the acceleration
    assert total == pytest.approx(0.25 / 0.012 + 0.012 / 0.0025)
    s_short, t_short = speed_profile(0.004, 0.012, 0.0025)  # too short to reach the speed: a triangle
    assert s_short(t_short) == pytest.approx(0.004) and t_short == pytest.approx(2 * (0.004 / 0.0025) ** 0.5)


def test_the_timed_target_runs_ahead_of_the_clock_along_the_path():
    w = np.array([[0.0, 0.0, 0.6], [0.05, 0.0, 0.6], [0.05, 0.05, 0.6]])
    kw = {"speed_m_s": 0.01, "accel_m_s2": 1.0, "lead_s": 1.0, "source": TimedPathSource}
    sim, src = waypoint_sim([0.0, 0.0, 0.6], w, **kw)
    sim.AdvanceTo(2.0)  # last update at 1.85 s: the target is at s(2.85 s)
    ctx = src.GetMyContextFromRoot(sim.get_context())
    s_expected = src._s(2.85)
    np.testing.assert_allclose(src.GetOutputPort("target").Eval(ctx), [s_expected, 0.0, 0.6], atol=1e-12)
    assert src.GetOutputPort("waypoint_index").Eval(ctx)[0] == 0
    sim.AdvanceTo(src.duration_s + 1.0)  # the target waits at the goal
    np.testing.assert_allclose(src.GetOutputPort("target").Eval(ctx), w[-1], atol=1e-12)
    assert src.GetOutputPort("waypoint_index").Eval(ctx)[0] == 2


def test_the_trim_integrates_the_cross_track_error_and_then_the_goal_error():
    w = np.array([[0.0, 0.0, 0.6], [0.1, 0.0, 0.6]])
    kw = {"speed_m_s": 0.01, "accel_m_s2": 1.0, "source": TimedPathSource, "goal_trim_gain_per_s": 0.5}
    # a tip 2 mm to the side of the path: the target moves 0.5 x 2 mm per second the other way
    sim, src = waypoint_sim([0.02, 0.002, 0.6], w, **kw)
    sim.AdvanceTo(2.0)  # 10 updates
    ctx = src.GetMyContextFromRoot(sim.get_context())
    target = src.GetOutputPort("target").Eval(ctx)
    assert target[1] == pytest.approx(-10 * 0.2 * 0.5 * 0.002)
    assert target[2] == pytest.approx(0.6)  # along z the tip is on the path: nothing
    # at the goal after the schedule: the goal error itself
    sim2, src2 = waypoint_sim([0.099, 0.0, 0.6], w, goal_trim_limit_m=0.0003, **kw)
    sim2.AdvanceTo(src2.duration_s + 10.0)
    target2 = src2.GetOutputPort("target").Eval(src2.GetMyContextFromRoot(sim2.get_context()))
    np.testing.assert_allclose(target2, [0.1003, 0.0, 0.6], atol=1e-12)  # bounded by the limit


def test_repulsion_pushes_the_target_out_of_the_alert_region():
    from softarm_drake.planning.obstacle_distance import ObstacleDistance
    from softarm_drake.planning.scene import Obstacle, Scene

    # a box whose alert region (10 mm margin) is (0, 0, 0.6) .. (0.1, 0.1, 0.8)
    box = Obstacle(name="b", min=[0.01, 0.01, 0.61], max=[0.09, 0.09, 0.79])
    field = ObstacleDistance(Scene(obstacles=[box], alert_margin=0.01))
    src = WaypointSource(
        waypoints=[[0.0, 0.0, 0.7]],
        period_s=0.2,
        offset_s=0.05,
        alert_distance=field,
        repulsion_gain=2.0,
    )
    off = src.repulsion(np.array([0.004, 0.05, 0.7]))  # 4 mm inside the -x face
    np.testing.assert_allclose(off, [-0.008, 0.0, 0.0], atol=1e-12)
    assert np.all(src.repulsion(np.array([-0.01, 0.05, 0.7])) == 0)  # outside: nothing
    off_src = WaypointSource(waypoints=[[0.0, 0.0, 0.7]], period_s=0.2, offset_s=0.05)
    assert np.all(off_src.repulsion(np.array([0.004, 0.05, 0.7])) == 0)


def test_distances():
    from softarm_drake.planning.obstacle_distance import ObstacleDistance
    from softarm_drake.planning.scene import Obstacle, Scene

    field = ObstacleDistance(Scene(obstacles=[Obstacle("b", [0, 0, 0], [1, 1, 1])], alert_margin=0.1))
    real, alert, n = field.distances([[0.5, 0.5, 2.0], [0.5, 0.5, 0.9]])
    np.testing.assert_allclose(real.ravel(), [1.0, -0.1], atol=1e-12)
    np.testing.assert_allclose(alert.ravel(), [0.9, -0.2], atol=1e-12)  # the expanded box
    np.testing.assert_allclose(n[:, 0], [[0, 0, 1], [0, 0, 1]], atol=1e-12)
    assert polyline_distance([[0.5, 1.0, 0.0]], [[0, 0, 0], [1, 0, 0]])[0] == pytest.approx(1.0)
    r = resample([[0, 0, 0], [0.012, 0, 0]], 0.005)
    assert len(r) == 4 and np.allclose(r[-1], [0.012, 0, 0])


def test_body_monitor_measures_the_arm_body_against_real_obstacles():
    """A straight arm at rest and a box 100 mm to its side: clearance = 100 mm
    minus the arm's radius (25 mm)."""
    from softarm_drake.planning.scene import Obstacle, Scene
    from softarm_drake.simulation.diagram import build_diagram
    from softarm_drake.simulation.obstacles import scene_setup_for

    sc = load_scenario(DIAGRAMS / "paper_control_test.yaml")
    scene = Scene(
        obstacles=[Obstacle("b", [0.1, -0.05, 0.2], [0.2, 0.05, 0.5])], start=[0, 0, 0.574], goal=[0, 0, 0.6]
    )
    ad = build_diagram(sc, scene_setup=scene_setup_for(scene))
    ctx = ad.diagram.CreateDefaultContext()
    ad.station.set_home(ctx, [0.0, 0.0, 0.574])
    ad.diagram.ExecuteInitializationEvents(ctx)  # the arm homes there
    monitor = ad.station.diagram.GetSubsystemByName("body_monitor")
    mctx = monitor.GetMyContextFromRoot(ctx)
    assert monitor.GetOutputPort("body_clearance").Eval(mctx)[0] == pytest.approx(0.1 - 0.025, abs=1e-6)
    assert monitor.GetOutputPort("contact").Eval(mctx)[0] == 0


def test_antagonistic_channels_keep_both_bellows_above_the_dead_zone():
    u = np.array([[300.0, -2000.0, 7000.0]])
    ch = quadrant.channels_from_axes(u, np.array([[0.1, 0.1, 0.7]]), 4500.0)[0]
    assert ch[0] == 7000.0
    assert ch[2] - ch[4] == pytest.approx(300.0) and ch[1] - ch[3] == pytest.approx(-2000.0)
    assert ch[1:].min() >= 4500.0


@pytest.mark.parametrize("bias, holds", [(0.0, False), (4500.0, True)])
def test_small_bends_need_the_antagonistic_bias(bias, holds):
    """A target 10 mm off the axis: with one bellows (paper rule) the dead zone
    makes it unholdable; with the bias the tip holds it."""
    from softarm_drake.simulation.diagram import build_diagram
    from softarm_drake.simulation.trials import run_trials

    sc = load_scenario(DIAGRAMS / "paper_control_test.yaml")
    ctrl = dc.replace(
        sc.controller,
        antagonistic_bias_pa=bias,
        feedforward="static_map",
        kp=[800.0, 800.0, 300.0],
        ilc=dc.replace(sc.controller.ilc, law="none"),
    )
    task = dc.replace(
        sc.task, trials=1, trial_duration_s=25.0, target_m=[0.010, 0.0, 0.620], start_m=[0.0, 0.0, 0.620]
    )
    sc = dc.replace(sc, controller=ctrl, task=task)
    tr = run_trials(build_diagram(sc), sc).trials[0]
    error = np.abs(tr.true_tip[-40:, 0] - 0.010).max()
    assert (error < 0.002) == holds


def test_the_geofence_vents_on_a_body_near_an_obstacle_and_off_its_corridor():
    """Driven by hand (no clock, no LCM): a tip whose model body is 0.5 mm
    from a box (margin 1 mm) trips BODY_NEAR at the first fresh frame and zeroes the command; a
    tip 20 mm off the path trips OFF_CORRIDOR; a tip on the path, clear of
    the box, passes the command through; a stale frame is not checked."""
    from softarm_drake.arm import kinematics
    from softarm_drake.arm.params import ArmParams
    from softarm_drake.config.scenario import GeofenceConfig
    from softarm_drake.planning.scene import Obstacle, Scene
    from softarm_drake.tracking import geofence as gf

    tip = kinematics.tip_from_config(0.30, np.zeros(2))  # the straight arm: its body is a 25 mm cylinder
    path = [tip - [0, 0.05, 0], tip + [0, 0.05, 0]]

    def run(obstacles, measured, cfg=None):
        fence = gf.MakeGeofence(
            cfg=cfg or GeofenceConfig(),
            scenes=[("planned", Scene(obstacles=obstacles), False)],
            path=np.asarray(path),
            arm_params=ArmParams(),
            period_s=0.2,
            offset_s=0.05,
        )
        d = fence.diagram
        ctx = d.CreateDefaultContext()
        d.GetInputPort("pressure_command").FixValue(ctx, np.full(5, 5000.0))
        d.GetInputPort("tip_measurement").FixValue(ctx, np.asarray(measured, float))
        d.GetInputPort("tip_valid").FixValue(ctx, [1.0])
        d.GetInputPort("tip_timestamp").FixValue(ctx, [0.05])
        d.ExecuteInitializationEvents(ctx)
        guard_ctx = fence.guard.GetMyMutableContextFromRoot(ctx)
        state = fence.guard.EvalUniquePeriodicDiscreteUpdate(guard_ctx)
        guard_ctx.SetDiscreteState(state)
        ctx.SetTime(0.05)
        return fence, ctx

    radius = max(ArmParams().outer_width_m / 2, ArmParams().tip_ball_radius_m)
    near = Obstacle("wall", [radius + 0.0005, -0.2, 0.3], [0.2, 0.2, 0.9])  # 0.5 mm beyond the body
    fence, ctx = run([near], tip)
    assert fence.tripped(ctx) and "'wall'" in fence.reason(ctx) and "0.5 mm" in fence.reason(ctx)
    out = fence.diagram.GetOutputPort("pressure_command").Eval(ctx)
    assert np.all(out == 0)
    assert fence.diagram.GetOutputPort("geofence").Eval(ctx)[2] == gf.BODY_NEAR
    assert fence.termination(ctx) == ""  # the trial runs on hold_after_trip_s after the trip
    ctx.SetTime(0.05 + GeofenceConfig().hold_after_trip_s)
    assert fence.termination(ctx).startswith("geofence:")

    far = Obstacle("wall", [radius + 0.05, -0.2, 0.3], [0.2, 0.2, 0.9])
    fence, ctx = run([far], tip)
    assert not fence.tripped(ctx)
    assert np.all(fence.diagram.GetOutputPort("pressure_command").Eval(ctx) == 5000.0)
    g = fence.diagram.GetOutputPort("geofence").Eval(ctx)
    assert g[3] == pytest.approx(0.05, abs=2e-3) and g[4] == pytest.approx(0.0, abs=1e-12)

    fence, ctx = run([far], tip + [-0.02, 0, 0])  # 20 mm off the path (corridor 12 mm), away from the wall
    assert fence.tripped(ctx) and "20.0 mm from the planned path" in fence.reason(ctx)
    assert fence.diagram.GetOutputPort("geofence").Eval(ctx)[2] == gf.OFF_CORRIDOR


def test_a_corner_limit_slows_the_profile_there_and_nowhere_else():
    """A limit mid-path: the speed at it is the limit, the acceleration never
    exceeds its bound, the profile still ends at rest at the end, takes longer
    than the trapezoid, and equals the trapezoid with a limit it never meets."""
    s, total = speed_profile(0.25, 0.012, 0.0025, limits=[(0.1, 0.004)])
    t = np.linspace(0, total, 40001)
    pos = np.array([s(x) for x in t])
    v = np.diff(pos) / np.diff(t)
    at = np.argmin(np.abs(pos[:-1] - 0.1))
    assert v[at] == pytest.approx(0.004, abs=2e-5)
    assert np.max(np.abs(np.diff(v) / np.diff(t)[1:])) <= 0.0025 * 1.01
    assert pos[-1] == pytest.approx(0.25) and v.min() >= -1e-12 and v.max() == pytest.approx(0.012, rel=1e-3)
    s0, total0 = speed_profile(0.25, 0.012, 0.0025)
    assert total > total0
    s1, total1 = speed_profile(0.25, 0.012, 0.0025, limits=[(0.1, 0.05)])  # above the cruise speed
    assert total1 == pytest.approx(total0) and all(s1(x) == pytest.approx(s0(x), abs=1e-12) for x in t[::400])


def test_the_timed_target_slows_at_a_right_angle_only():
    from softarm_drake.tracking.waypoints import corner_limits

    w = np.array([[0, 0, 0.6], [0.05, 0, 0.6], [0.05, 0.05, 0.6], [0.10, 0.10, 0.6]])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(w, axis=0), axis=1))])
    limits = corner_limits(w, arc, 0.012, 0.004)
    assert limits[0] == (pytest.approx(0.05), pytest.approx(0.004))  # 90 degrees: the corner speed
    assert limits[1][1] == pytest.approx(0.004 + 0.008 * np.cos(np.pi / 4))  # 45 degrees: blended
    assert corner_limits(w[[0, 1]], arc[:2], 0.012, 0.004) == []
