"""Planning: validity checkers, A* (both modes), OMPL isolation,
and the plan command's contract."""

import dataclasses as dc
import json
import math
import os
import signal
import sqlite3

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import dijkstra

from softarm_drake.planning import kernel, ompl_planners
from softarm_drake.planning.checkers import AnalyticChecker, DrakeChecker, make_checker, random_points
from softarm_drake.planning.grid_astar import densify, grid_graph, plan_astar
from softarm_drake.planning.obstacle_distance import ObstacleDistance
from softarm_drake.planning.obstacles import analytic_uncovered
from softarm_drake.planning.scene import Obstacle, Scene, load_scene

from .conftest import REPO, run_module
from .corrections import cosserat_rod_correction

SCENES = sorted((REPO / "planning").glob("*.yaml"))
FEASIBLE = [p for p in SCENES if p.stem != "infeasible"]


def scene_named(stem):
    return load_scene(REPO / "planning" / f"{stem}.yaml")


def analytic_covers(scene) -> bool:
    return not analytic_uncovered(scene.parts())


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
@pytest.mark.slow
def test_analytic_and_drake_checkers_agree_on_10000_random_points(path):
    """Every scene the kernel covers: the same code for every point. The
    Drake checker models the axes only for PEA lengths a reachable tip can
    have; where it does not, the point must be outside the workspace."""
    scene = load_scene(path)
    pts = random_points(scene, 10_000, seed=7)
    drake = DrakeChecker(scene)
    geo = drake.collision_status(pts)
    applies = geo >= 0
    assert applies.mean() > 0.7
    assert np.all(drake.status(pts[~applies]) != kernel.VALID)
    assert (geo > 0).sum() > 100  # the scene actually has obstacles in play
    if analytic_covers(scene):
        analytic = AnalyticChecker(scene)
        assert np.array_equal(analytic.collision_status(pts)[applies], geo[applies])
        assert np.array_equal(analytic.status(pts) == kernel.VALID, drake.status(pts) == kernel.VALID)
    else:  # the tip's own code against Drake's point queries (an independent query)
        _, alert, _ = ObstacleDistance(scene).distances(pts[applies])
        assert np.array_equal(geo[applies] == kernel.IN_OBSTACLE, np.any(alert < 0, axis=1))


def _mesh_box_scenes(tmp_path, X_AO):
    """The same posed box as a box and as a mesh file (its hull), in mm."""
    corners = [(x, y, z) for x in (-30, 30) for y in (-50, 50) for z in (-40, 40)]
    faces = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]
    obj = "".join(f"v {x} {y} {z}\n" for x, y, z in corners)
    obj += "".join(f"f {a} {b} {c}\nf {a} {c} {d}\n" for a, b, c, d in faces)
    (tmp_path / "crate.obj").write_text(obj)
    head = "start: [0.0, 0.130, 0.710]\ngoal: [0.130, 0.0, 0.730]\nobstacles:\n"
    (tmp_path / "box.yaml").write_text(
        head + f"  - {{name: c, box: {{size: [0.06, 0.1, 0.08]}}, X_AO: {X_AO}}}\n"
    )
    (tmp_path / "mesh.yaml").write_text(
        head + f"  - {{name: c, mesh: {{file: crate.obj, scale: 0.001}}, X_AO: {X_AO}}}\n"
    )
    return load_scene(tmp_path / "box.yaml"), load_scene(tmp_path / "mesh.yaml")


def test_a_mesh_obstacle_is_checked_as_its_convex_hull(tmp_path):
    """A box-shaped mesh file (mm, scaled, posed) through the Drake checker
    gives the analytic kernel's answer for the same box on 10,000 points."""
    box, mesh = _mesh_box_scenes(
        tmp_path, "{translation: [0.07, 0.07, 0.72], rotation: !Rpy {deg: [15, 0, -45]}}"
    )
    assert [p.kind for p in mesh.parts()] == ["convex"]
    assert make_checker(mesh).kind == "drake" and make_checker(box).kind == "analytic"
    pts = random_points(box, 10_000, seed=11)
    geo = DrakeChecker(mesh).collision_status(pts)
    applies = geo >= 0
    assert np.array_equal(AnalyticChecker(box).collision_status(pts)[applies], geo[applies])
    assert (geo > 0).sum() > 100


def test_an_ellipsoid_with_equal_radii_is_checked_as_the_sphere(tmp_path):
    pose = "{translation: [0.07, 0.07, 0.72], rotation: !Rpy {deg: [10, 20, 30]}}"
    head = "start: [0.0, 0.130, 0.710]\ngoal: [0.130, 0.0, 0.730]\nobstacles:\n"
    (tmp_path / "e.yaml").write_text(
        head + f"  - {{name: e, ellipsoid: {{radii: [0.04, 0.04, 0.04]}}, X_AO: {pose}}}\n"
    )
    (tmp_path / "s.yaml").write_text(head + f"  - {{name: s, sphere: {{radius: 0.04}}, X_AO: {pose}}}\n")
    egg, ball = load_scene(tmp_path / "e.yaml"), load_scene(tmp_path / "s.yaml")
    assert make_checker(egg).kind == "drake"
    pts = random_points(ball, 10_000, seed=13)
    geo = DrakeChecker(egg).collision_status(pts)
    applies = geo >= 0
    assert np.array_equal(AnalyticChecker(ball).collision_status(pts)[applies], geo[applies])
    assert (geo > 0).sum() > 100


def test_an_sdformat_model_contributes_its_collision_geometry():
    scene = scene_named("shapes_mixed")
    kinds = sorted(p.kind for p in scene.parts())
    assert kinds == ["aabb", "box", "convex", "cylinder", "sphere"]
    post = next(p for p in scene.parts() if p.kind == "cylinder")
    np.testing.assert_allclose(post.X_AG.translation(), [0.040, 0.045, 0.800], atol=1e-12)
    assert {p.obstacle for p in scene.parts()} == {"fixture", "shelf"}


def test_segment_box_test_is_exact_at_corners():
    """Alert regions are open: touching is allowed, entering (even by 1 µm) is not."""
    mn, mx = np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0])
    assert kernel.segment_hits_box(-1.0, 0.5, 0.5, 2.0, 0.5, 0.5, mn, mx)
    assert kernel.segment_hits_box(-0.5, 0.4, 0.5, 0.5, 1.4, 0.5, mn, mx)  # cuts the corner
    assert kernel.segment_hits_box(-0.5, 0.499999, 0.5, 0.5, 1.499999, 0.5, mn, mx)  # by 1 µm
    assert not kernel.segment_hits_box(-0.5, 0.5, 0.5, 0.5, 1.5, 0.5, mn, mx)  # touches the edge
    assert not kernel.segment_hits_box(-0.5, 0.6, 0.5, 0.4, 1.5, 0.5, mn, mx)  # passes the corner
    assert not kernel.segment_hits_box(1.0, 1.0, 1.0, 2.0, 2.0, 2.0, mn, mx)  # touches a vertex
    assert not kernel.segment_hits_box(-1.0, 1.0, 0.5, 2.0, 1.0, 0.5, mn, mx)  # slides along a face


@pytest.mark.parametrize(
    "variant", ["paper arm", "stiffened, power-law spring", "actuation onset, stiffened"]
)
def test_workspace_part_matches_the_statics_module(variant):
    """The planner's compiled workspace test and the statics' reachability
    agree point for point; with pressure stiffening (whose demand depends on
    the bend's direction) and a power-law PEA spring too, and with a PEA
    whose pressure acts only past an onset (its stiffening counted from the
    pressure, not the actuation)."""
    from softarm_drake.arm import statics

    scene = scene_named("paper_scene")
    extra = {}
    if variant != "paper arm":
        extra = dict(
            elongation_spring_exponent=1.3,
            elongation_pressure_stiffening=0.6,
            bending_pressure_stiffening=1.2,
        )
    if variant == "actuation onset, stiffened":
        extra |= dict(elongation_onset_pa=4000.0, elongation_preload_pa=300.0)
    scene = dc.replace(scene, arm=dc.replace(scene.arm, **extra))
    checker = AnalyticChecker(dc.replace(scene, obstacles=[]))
    pts = random_points(scene, 20_000, seed=3)
    reach = statics.reachability(checker.model, pts, scene.max_pressure_pa).reachable
    assert 0.05 < reach.mean() < 0.95  # both kinds of answer are tested
    assert np.array_equal(checker.status(pts) == kernel.VALID, reach)


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
@pytest.mark.slow
def test_optimal_astar_cost_equals_dijkstra_on_the_same_graph(path):
    scene = load_scene(path)
    if not analytic_covers(scene):  # the full graph through Drake: coarser motion steps keep it small
        scene = dc.replace(scene, motion_resolution_m=0.004)
    spacing = 0.02
    result = plan_astar(scene, spacing=spacing, smooth=False)
    graph, idx, index_of = grid_graph(scene, spacing)
    d = result.details
    if "start_node" not in d:
        pytest.skip("start or goal has no grid node at this spacing")
    s, g = index_of[tuple(d["start_node"])], index_of[tuple(d["goal_node"])]
    dist = dijkstra(graph, indices=s)[g]
    if result.success:
        assert result.details["grid_cost_m"] == pytest.approx(dist, rel=1e-12, abs=1e-12)
    else:
        assert math.isinf(dist)


def test_astar_grid_lengths_match_the_reference():
    """``docs/planning.md``: shortest 26-connected grid path 0.2615 m at 10 mm, 0.2581 m at 5 mm."""
    scene = scene_named("paper_scene")
    assert plan_astar(scene, spacing=0.01).raw_length_m == pytest.approx(0.2615, abs=1e-4)
    assert plan_astar(scene, spacing=0.005).raw_length_m == pytest.approx(0.2581, abs=1e-4)


def test_paper_mode_expands_by_eq7():
    """Replay the paper-mode search: every expanded node had the least
    P = Manhattan(start, node) + Euclid(node, goal) of the open set."""
    scene = scene_named("paper_scene")
    spacing = 0.01
    r = plan_astar(scene, spacing=spacing, mode="paper", smooth=False)
    assert r.success
    lo = np.array(r.details["grid_lo"])
    ny, nz = r.details["grid_shape"][1], r.details["grid_shape"][2]
    start, goal = (
        np.array(r.details["start_node"]) * spacing,
        np.array(r.details["goal_node"]) * spacing,
    )

    def coords(node):
        return (np.array([node // (ny * nz), (node // nz) % ny, node % nz]) + lo) * spacing

    def priority(node):
        p = coords(node)
        return np.abs(p - start).sum() + np.linalg.norm(p - goal)

    order, parent = r.search["order"], r.search["parent"]
    children = {}
    for node, par in enumerate(parent):
        if par >= 0:
            children.setdefault(int(par), []).append(node)
    open_set = {int(order[0])}
    for node in order:
        node = int(node)
        best = min(priority(n) for n in open_set)
        assert priority(node) <= best + 1e-12
        open_set.discard(node)
        open_set.update(children.get(node, []))


@pytest.mark.parametrize("path", FEASIBLE, ids=lambda p: p.stem)
@pytest.mark.parametrize("mode", ["optimal", "paper"])
@pytest.mark.slow
def test_astar_paths_are_valid_by_both_checkers(path, mode):
    scene = load_scene(path)
    r = plan_astar(scene, spacing=0.01, mode=mode)
    assert r.success, r.message
    check_path(scene, r.waypoints)
    check_path(scene, r.raw_waypoints)
    assert r.length_m <= r.raw_length_m + 1e-12


def check_path(scene, waypoints):
    """Valid by both checkers (the analytic one where it covers the scene),
    and the axes keep at least the margin from every shape's surface."""
    from softarm_drake.planning.clearance import ClearanceQuery

    w = np.asarray(waypoints)
    np.testing.assert_allclose(w[0], scene.start)
    np.testing.assert_allclose(w[-1], scene.goal)
    dense = densify(w, scene.motion_resolution_m)
    checkers = [DrakeChecker(scene)] + ([AnalyticChecker(scene)] if analytic_covers(scene) else [])
    for checker in checkers:
        assert checker.path_status(w) == (kernel.VALID, -1), checker.kind
        assert np.all(checker.status(dense) == kernel.VALID), checker.kind
    if not scene.has_only_boxes():
        assert ClearanceQuery(scene).path_clearance(w) >= scene.alert_margin - 1e-6


#: OMPL runs in tests end after this many validity checks (a time limit would make a
#: success depend on the machine's speed; the time limit only guards against a hang)
CHECK_BUDGET = 20_000


def test_astar_scales_to_2_mm():
    r = plan_astar(scene_named("paper_scene"), spacing=0.002)
    assert r.success and r.details["expansions"] > 10_000
    assert r.raw_length_m == pytest.approx(0.2587, abs=5e-4)


@pytest.mark.parametrize("planner", ["rrtconnect", "bitstar"])
@pytest.mark.parametrize("stem", ["paper_scene", "shapes_mixed"])
@pytest.mark.slow
def test_ompl_paths_are_valid_by_both_checkers(planner, stem):
    scene = scene_named(stem)
    # a budget of validity checks, not of seconds: the same work on any machine
    rec = ompl_planners.run_isolated(scene, planner, [0], 120.0, max_checks=CHECK_BUDGET)[0]
    assert rec["termination"] == f"{CHECK_BUDGET} validity checks"
    assert rec["success"] and not rec["crashed"]
    check_path(scene, rec["waypoints"])
    check_path(scene, rec["raw_waypoints"])


def test_a_crashing_planner_is_reported_and_the_rest_go_on(monkeypatch):
    real = ompl_planners.run_once

    def crashy(scene, planner, seed, time_limit, phase, checker="auto", max_checks=None):
        if seed == 1:
            os.kill(os.getpid(), signal.SIGSEGV)
        return real(scene, planner, seed, time_limit, phase, checker, max_checks)

    monkeypatch.setattr(ompl_planners, "run_once", crashy)  # inherited by the forked children
    recs = ompl_planners.run_isolated(
        scene_named("paper_scene"), "rrtconnect", [0, 1, 2], 120.0, max_checks=CHECK_BUDGET
    )
    assert [r["crashed"] for r in recs] == [False, True, False]
    assert "signal 11" in recs[1]["error"]
    assert recs[0]["success"] and recs[2]["success"]


@st.composite
def random_box_scene(draw):
    cx = draw(st.floats(-0.12, 0.12))
    cy = draw(st.floats(-0.12, 0.12))
    cz = draw(st.floats(0.62, 0.82))
    hx, hy, hz = (draw(st.floats(0.01, 0.05)) for _ in range(3))
    box = Obstacle("b", [cx - hx, cy - hy, cz - hz], [cx + hx, cy + hy, cz + hz])
    return Scene(name="random", start=[0.0, 0.13, 0.71], goal=[0.13, 0.0, 0.73], obstacles=[box])


@given(random_box_scene())
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@pytest.mark.slow
def test_paths_never_pass_through_obstacles(scene):
    checker = AnalyticChecker(scene)
    if checker.status(np.array([scene.start, scene.goal])).any():
        return
    r = plan_astar(scene, spacing=0.02, checker=checker)
    if not r.success:
        return
    dense = densify(r.waypoints, 0.001)
    assert np.all(ObstacleDistance(scene).nearest(dense) > 0)
    assert np.all(checker.status(dense) == kernel.VALID)
    assert np.all(DrakeChecker(scene).collision_status(dense) == 0)


# --- command line -------------------------------------------------------------


def test_plan_writes_its_outputs(tmp_path):
    out = tmp_path / "p"
    proc = run_module(
        "softarm_drake.plan", "--scene", REPO / "planning/paper_scene.yaml", "--out", out, "--quiet"
    )
    assert proc.returncode == 0, proc.stderr
    d = json.loads((out / "plan.json").read_text())
    for key in (
        "scene",
        "planner",
        "success",
        "waypoints_m",
        "raw_waypoints_m",
        "length_m",
        "min_clearance_m",
        "planning_time_s",
        "validity_checks",
        "message",
    ):
        assert key in d
    assert d["success"] and d["valid_analytic"] and d["valid_drake"]
    assert d["min_clearance_m"] >= 0.030 - 1e-6  # axes never inside the alert region
    assert (out / "plan.png").stat().st_size > 10_000 and (out / "plan.html").stat().st_size > 10_000


@pytest.mark.parametrize("planner", ["astar", "astar-paper"] + list(ompl_planners.REQUIRED))
@pytest.mark.slow
def test_infeasible_scene_exits_1_for_every_planner(tmp_path, planner):
    out = tmp_path / "p"
    proc = run_module(
        "softarm_drake.plan",
        "--scene",
        REPO / "planning/infeasible.yaml",
        "--planner",
        planner,
        "--time-limit",
        "0.3",
        "--out",
        out,
        "--quiet",
    )
    assert proc.returncode == 1, proc.stderr
    d = json.loads((out / "plan.json").read_text())
    assert d["success"] is False and "no path" in d["message"] and d["waypoints_m"] == []


BAD = {
    "start_in_obstacle": (
        "start: [0.08, 0.09, 0.70]\n",
        "start [0.08, 0.09, 0.7] m is invalid: inside an obstacle",
    ),
    "goal_arm_collides": ("goal: [0.15, 0.15, 0.90]\n", "goal"),
    "start_outside": ("start: [0.0, 0.0, 0.50]\n", "outside the workspace"),
    "unknown_key": (
        "alert_margn: 0.03\n",
        "unknown scene key 'alert_margn'; did you mean 'alert_margin'?",
    ),
    "nan": ("start: [.nan, 0.1, 0.7]\n", "start must be 3 finite numbers"),
    "bad_box": (
        "obstacles:\n  - {name: a, min: [0.1, 0.1, 0.8], max: [0.0, 0.2, 0.9]}\n",
        "min must be below max",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
@pytest.mark.slow
def test_bad_scenes_exit_2_saying_why(tmp_path, case):
    text, message = BAD[case]
    base = (REPO / "planning/paper_scene.yaml").read_text()
    lines = [ln for ln in base.splitlines() if not ln.startswith(text.split(":")[0] + ":")]
    if case == "bad_box":
        lines = [ln for ln in lines if not ln.startswith(("obstacles", "  -"))]
    path = tmp_path / "scene.yaml"
    path.write_text("\n".join(lines) + "\n" + text)
    out = tmp_path / "o"
    proc = run_module("softarm_drake.plan", "--scene", path, "--out", out)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr
    assert not out.exists()


def test_arm_collision_reasons_are_named():
    """Each way a tip point can be invalid gets its own code and words."""
    scene = scene_named("paper_scene")
    checker = AnalyticChecker(scene)

    def reason(*tip):
        return int(checker.status(np.array(tip))[0])

    assert reason(0.12, 0.0, 0.80) == kernel.VALID  # beside the box, axes clear
    assert reason(0.08, 0.09, 0.70) == kernel.IN_OBSTACLE  # the tip in the alert region
    assert reason(0.15, 0.15, 0.90) == kernel.PEA2_HIT  # tip clear, PEA2's axis through the box
    assert reason(0.0, 0.0, 0.50) == kernel.NEEDS_VACUUM  # above the rest pose
    # an obstacle on the mount's axis: PEA1's axis (mount to (0, 0, l)) crosses it for any tip
    blocked = dc.replace(scene, obstacles=[Obstacle("post", [-0.005, -0.005, 0.10], [0.005, 0.005, 0.15])])
    for checker in (AnalyticChecker(blocked), DrakeChecker(blocked)):
        assert int(checker.status(np.array([0.12, 0.0, 0.80]))[0]) == kernel.PEA1_HIT, checker.kind
    assert kernel.REASONS[kernel.PEA1_HIT].startswith("arm body collides: PEA1")
    assert kernel.REASONS[kernel.PEA2_HIT].startswith("arm body collides: PEA2")


def test_unknown_planner_exits_2(tmp_path):
    proc = run_module(
        "softarm_drake.plan",
        "--scene",
        REPO / "planning/paper_scene.yaml",
        "--planner",
        "dstar",
        "--out",
        tmp_path / "o",
    )
    assert proc.returncode == 2 and "unknown planner 'dstar'" in proc.stderr


@pytest.mark.slow
def test_compare_runs_every_planner_and_writes_a_planner_arena_db(tmp_path):
    out = tmp_path / "c"
    proc = run_module(
        "softarm_drake.plan",
        "compare",
        "--scene",
        REPO / "planning/paper_scene.yaml",
        "--runs",
        "1",
        "--time-limit",
        "0.3",
        "--out",
        out,
        "--quiet",
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    d = json.loads((out / "compare.json").read_text())
    names = [p["name"] for p in d["planners"]]
    assert set(["astar", "astar-paper", *ompl_planners.REQUIRED]) <= set(names)
    for p in d["planners"]:
        assert {"name", "runs", "success_rate", "crashed"} <= set(p) and p["runs"] == 1
    assert "| planner |" in (out / "compare.md").read_text()
    db = sqlite3.connect(out / "planner_arena.db")
    tables = {r[0] for r in db.execute("select name from sqlite_master")}
    assert {"experiments", "plannerConfigs", "runs", "bestPlannerConfigs"} <= tables
    assert db.execute("select count(*) from runs").fetchone()[0] == len(names)
    assert (out / "compare_boxplots.png").exists() and not (tmp_path / ".c.partial.jsonl").exists()


def _compare(out, *extra, planners="astar,astar-paper", spacing="0.01"):
    return run_module(
        "softarm_drake.plan",
        "compare",
        "--scene",
        "paper_scene",
        "--runs",
        "1",
        "--planners",
        planners,
        "--spacing",
        spacing,
        "--out",
        out,
        "--quiet",
        *extra,
    )


def _checkpoint(partial, scene_name="paper_scene", spacing=0.01):
    """A checkpoint file as an interrupted comparison leaves it: the header
    with the settings key, one finished run (marked), a line cut short."""
    from softarm_drake.planning.study import PlanningSettings, comparison_key

    settings = PlanningSettings(
        spacing_m=spacing, connectivity=26, time_limit_s=1.0, smooth=True, checker="auto"
    )
    key = comparison_key(scene_named(scene_name), settings)
    marker = {
        "planner": "astar",
        "seed": 0,
        "success": False,
        "crashed": False,
        "waypoints": [],
        "raw_waypoints": [],
        "message": "from an earlier, interrupted comparison",
    }
    partial.write_text(json.dumps({"settings_key": key}) + "\n" + json.dumps(marker) + "\n{truncated")
    return marker


def test_compare_resumes_finished_runs_of_the_same_settings(tmp_path):
    out = tmp_path / "c"
    partial = tmp_path / ".c.partial.jsonl"
    marker = _checkpoint(partial)
    proc = _compare(out, "--resume")
    assert proc.returncode == 0, proc.stderr
    runs = json.loads((out / "runs.json").read_text())
    assert runs["astar"][0]["message"] == marker["message"]  # reused, not re-run
    assert runs["astar-paper"][0]["success"]
    assert not partial.exists()


@pytest.mark.parametrize(
    "change, flag",
    [("spacing", ["--spacing", "0.005"]), ("scene content", []), ("time limit", ["--time-limit", "0.5"])],
)
@pytest.mark.slow
def test_compare_refuses_checkpoints_of_other_settings(tmp_path, change, flag):
    """Resuming with another scene, spacing or time limit would mix runs of
    different problems: exit 2, nothing written, the checkpoints kept."""
    out = tmp_path / "c"
    partial = tmp_path / ".c.partial.jsonl"
    if change == "scene content":
        # same file name, other content: the key follows the content, not the name
        scene = tmp_path / "paper_scene.yaml"
        data = yaml.safe_load((REPO / "planning/paper_scene.yaml").read_text())
        data["alert_margin"] += 0.002  # one number of the problem changed
        scene.write_text(yaml.safe_dump(data))
        _checkpoint(partial)
        proc = run_module(
            "softarm_drake.plan",
            "compare",
            "--scene",
            scene,
            "--runs",
            "1",
            "--planners",
            "astar",
            "--out",
            out,
            "--quiet",
            "--resume",
        )
    else:
        _checkpoint(partial)
        proc = _compare(out, "--resume", *flag)
    assert proc.returncode == 2, proc.stderr
    assert "other settings" in proc.stderr and "without --resume" in proc.stderr
    assert not out.exists() and partial.exists()


# --- shapes -------------------------------------------------------------------

SHAPE_HEAD = "start: [0.0, 0.130, 0.710]\ngoal: [0.130, 0.0, 0.730]\nobstacles:\n"
BAD_SHAPES = {
    "negative_radius": ("  - {name: ball, sphere: {radius: -0.01}}\n", "obstacles[0] (ball).sphere.radius"),
    "two_shapes": (
        "  - {name: both, sphere: {radius: 0.01}, min: [0, 0, 0.8], max: [0.1, 0.1, 0.9]}\n",
        "obstacles[0] (both) needs exactly one of min/max, sphere",
    ),
    "posed_aabb": (
        "  - {name: box, min: [0, 0, 0.8], max: [0.1, 0.1, 0.9], X_AO: {translation: [0.1, 0, 0]}}\n",
        "obstacles[0] (box): a min/max box is axis-aligned",
    ),
    "missing_mesh": ("  - {name: part, mesh: {file: nowhere.obj}}\n", "obstacles[0] (part): mesh file"),
    "bad_model": (
        "  - {name: fixture, model: {file: broken.sdf}}\n",
        "obstacles[0] (fixture): cannot load model",
    ),
    "bad_rotation": (
        "  - {name: post, cylinder: {radius: 0.01, length: 0.1}, X_AO: {rotation: !Rpy {degs: [0, 0, 1]}}}\n",
        "scene",
    ),
    "flat_box": ("  - {name: plate, box: {size: [0.1, 0.0, 0.1]}}\n", "obstacles[0] (plate).box.size"),
}


@pytest.mark.parametrize("case", sorted(BAD_SHAPES))
def test_bad_shapes_exit_2_naming_the_obstacle(tmp_path, case):
    text, message = BAD_SHAPES[case]
    (tmp_path / "broken.sdf").write_text("<sdf version='1.9'><model name='m'><link name='l'>")
    path = tmp_path / "scene.yaml"
    path.write_text(SHAPE_HEAD + text)
    out = tmp_path / "o"
    proc = run_module("softarm_drake.plan", "--scene", path, "--out", out)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr
    assert not out.exists()


def test_the_analytic_checker_refuses_shapes_it_does_not_cover(tmp_path):
    out = tmp_path / "o"
    proc = run_module("softarm_drake.plan", "--scene", "shapes_mesh", "--checker", "analytic", "--out", out)
    assert proc.returncode == 2 and "use --checker drake (or auto) for bracket (convex)" in proc.stderr
    assert not out.exists()


@pytest.mark.slow
def test_plan_on_an_sdformat_scene_with_drake_queries(tmp_path):
    out = tmp_path / "p"
    proc = run_module("softarm_drake.plan", "--scene", "shapes_mixed", "--out", out, "--quiet")
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "plan.json").read_text())
    assert s["checker"] == "drake" and s["valid"] and s["valid_drake"] and s["valid_analytic"] is None
    assert s["min_clearance_m"] >= 0.030 - 1e-6  # the axes keep the margin from every part
    import base64
    import re

    html = (out / "plan.html").read_text()
    commands = b"".join(
        base64.b64decode(chunk)
        for chunk in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    )
    for k in range(4):  # the fixture's four parts, each with its band; the shelf
        assert f"/drake/obstacles/fixture/{k}".encode() in commands
        assert f"/drake/alert/fixture/{k}".encode() in commands
    assert b"/drake/obstacles/shelf/4" in commands


def test_drake_and_analytic_astar_agree_on_a_shapes_scene():
    """The batched Python A* with Drake queries finds a path as short as the
    compiled A* with the analytic kernel (the same graph, up to ties)."""
    scene = scene_named("sphere_post_tilted")
    fast = plan_astar(scene, spacing=0.02, smooth=False, checker=AnalyticChecker(scene))
    slow = plan_astar(scene, spacing=0.02, smooth=False, checker=DrakeChecker(scene))
    assert fast.success and slow.success
    assert slow.details["checker"] == "drake" and fast.details["checker"] == "analytic"
    assert slow.details["grid_cost_m"] == pytest.approx(fast.details["grid_cost_m"], rel=1e-12)


def test_optimal_astar_with_drake_queries_equals_dijkstra_on_the_drake_graph():
    """Dijkstra on the graph the Drake checker builds (a cropped SDFormat
    scene, coarse motion steps to keep the full graph small)."""
    scene = dc.replace(
        scene_named("shapes_mixed"),
        bounds_min=[-0.04, -0.04, 0.62],
        bounds_max=[0.16, 0.16, 0.82],
        motion_resolution_m=0.005,
    )
    checker = DrakeChecker(scene)
    result = plan_astar(scene, spacing=0.02, smooth=False, checker=checker)
    graph, idx, index_of = grid_graph(scene, 0.02, checker=checker)
    d = result.details
    s, g = index_of[tuple(d["start_node"])], index_of[tuple(d["goal_node"])]
    assert result.success
    assert d["grid_cost_m"] == pytest.approx(dijkstra(graph, indices=s)[g], rel=1e-12)


def test_segment_distance_matches_dense_sampling():
    rng = np.random.default_rng(5)
    for _ in range(100):
        a, b, c, d = rng.normal(size=(4, 3))
        if rng.random() < 0.2:
            d = c.copy()  # a point
        row = np.concatenate([c, d, [0.0]])
        exact = kernel.segment_distance(*a, *b, row)
        t = np.linspace(0, 1, 401)
        p, q = a + t[:, None] * (b - a), c + t[:, None] * (d - c)
        sampled = np.min(np.linalg.norm(p[:, None] - q[None], axis=2))
        assert exact <= sampled + 1e-12 and sampled - exact < 1e-2


def test_alert_bands_are_drawn_rounded():
    """The displayed band of a posed box reaches margin beyond its faces and
    less beyond its corners (rounded), never inside the shape."""
    from softarm_drake.planning.obstacles import part_surface

    (part,) = scene_named("shapes_tilted_box").parts()
    v, tris = part_surface(part, alert=True)
    v = v[np.unique(tris)]  # the hull's vertices
    _, alert, _ = ObstacleDistance(scene_named("shapes_tilted_box")).distances(v)
    assert np.all(alert[:, 0] <= 1e-9) and np.all(alert[:, 0] > -2e-3)  # on the band's surface
    assert len(tris) > 100


def _with_correction(scene: Scene, dz_m: float = -0.03) -> Scene:
    """The scene's arm with a learnt tip correction that moves every tip by
    ``dz_m`` along z (a fitted arm of another family settles elsewhere for
    the same configuration)."""
    from softarm_drake.arm.correction import TipCorrection

    c = TipCorrection(axial_degree=1, axial_m=[dz_m, 0.0, 0.0])
    return dc.replace(scene, arm=dc.replace(scene.arm, tip_correction=c))


def test_the_planners_workspace_is_the_corrected_arms():
    """With a learnt tip correction, the planner's workspace is the one
    ``simulate`` refuses targets by (the statics through the corrected
    inverse map), not the reduced model's own: the compiled kernel's test
    (:func:`kernel.physical_tip`) on 20,000 random points, with and without
    obstacles and by both checkers; A* and OMPL plan paths on it that both
    checkers accept."""
    from softarm_drake.arm import statics
    from softarm_drake.arm.params import derive_model

    base = scene_named("paper_scene")
    scene = _with_correction(base)
    pts = random_points(scene, 20_000, seed=11)
    reach = statics.reachability(derive_model(scene.arm), pts, scene.max_pressure_pa).reachable
    free = AnalyticChecker(dc.replace(scene, obstacles=[]))
    assert np.array_equal(free.status(pts) == kernel.VALID, reach)
    own = AnalyticChecker(dc.replace(base, obstacles=[])).status(pts) == kernel.VALID
    assert np.mean(own != reach) > 0.02, np.mean(own != reach)  # the correction moves the workspace
    drake, analytic = DrakeChecker(scene), AnalyticChecker(scene)
    assert np.array_equal(drake.status(pts) == kernel.VALID, analytic.status(pts) == kernel.VALID)
    r = plan_astar(scene, spacing=0.01)
    assert r.success, r.message
    rec = ompl_planners.run_isolated(scene, "rrtconnect", [0], 120.0, max_checks=CHECK_BUDGET)[0]
    assert rec["success"] and not rec["crashed"]
    for path in (r.waypoints, rec["waypoints"]):
        for checker in (drake, analytic):
            assert checker.path_status(path) == (kernel.VALID, -1), checker.kind


def test_the_drake_checkers_axes_cover_the_corrected_arms_reachable_tips_only():
    """The correction fitted to the Cosserat rod (rounded) grows without
    bound beyond the bends it was fitted on: the Drake checker's capsule
    chain covers the axes of the corrected arm's *reachable* tips (it used
    to cover every bend up to 90°, axes metres long, hundreds of capsules a
    tip and a checker that took minutes to build), and still agrees with
    the analytic checker, which A* plans with."""
    rod = cosserat_rod_correction()
    base = scene_named("paper_scene")
    scene = dc.replace(base, arm=dc.replace(base.arm, tip_correction=rod))
    drake, analytic = DrakeChecker(scene, batch=16), AnalyticChecker(scene)
    assert drake.l_hi < 2.0 * DrakeChecker(base, batch=16).l_hi and drake.n_caps <= 3, (
        drake.l_hi,
        drake.n_caps,
    )
    pts = random_points(scene, 5000, seed=3)
    valid = analytic.status(pts) == kernel.VALID
    assert 0.05 < np.mean(valid) < 0.95
    assert np.array_equal(drake.status(pts) == kernel.VALID, valid)
    assert plan_astar(scene, spacing=0.01).success
