"""Plan and track around obstacles over LCM (``docs/tracking.md``, *On the
rig*): the tracking Diagram against the emulator, obstacles on both sides of
the wire, the bench's scene checked against the plan, the geofence, tracking
logs replayed and re-run, and the bad inputs."""

import json
import time

import numpy as np
import pytest

from softarm_drake.errors import EXIT_FAULT, EXIT_INPUT

from .conftest import DIAGRAMS, REPO, run_module
from .test_rig import _emulator, _free_url, needs_multicast

SCENES = REPO / "tests" / "data" / "scenes"
MOVED = SCENES / "paper_scene_box_moved.yaml"

#: a loaded CI machine can stall a process for a second (these tests are not about the
#: watchdog), and the controller waits for the bench's scene as long as the emulator needs
LENIENT = "{rig: {link_timeout_s: 10.0, scene_wait_s: 60.0}}"
#: the same, for a rig that declares nothing: the controller listens 3 s for it
LENIENT_SHORT = "{rig: {link_timeout_s: 10.0, scene_wait_s: 3.0}}"

#: the tracking figures the live run, the pure simulation and a replay must share
FIGURES = (
    "final_error_m",
    "max_path_deviation_m",
    "rms_path_deviation_m",
    "min_body_obstacle_distance_m",
    "min_tip_obstacle_distance_m",
    "time_in_alert_region_s",
    "duration_s",
    "planned_length_m",
)


def _wait_serving(emu, timeout_s: float = 180.0) -> None:
    """Until the emulator says it is serving (it then declares its scene): a
    condition, never a fixed sleep."""
    deadline = time.monotonic() + timeout_s
    while "waiting for a controller" not in open(emu.log_path).read():
        assert emu.poll() is None, open(emu.log_path).read()
        assert time.monotonic() < deadline, "the emulator did not start"
        time.sleep(0.05)


def _with_emulator(emu_args, command, *, scenario=DIAGRAMS / "rig_tracking.yaml", text=LENIENT, serves=True):
    """Start the emulator (``emu_args``, on ``scenario`` with ``text``), wait
    until it serves, run ``command(url)`` and return its result; then wait
    for the emulator's own exit (``serves``: it served its trials) or stop it."""
    url = _free_url()
    emu = _emulator(url, *emu_args, scenario=scenario, text=text)
    try:
        _wait_serving(emu)
        result = command(url)
        if serves and getattr(result, "returncode", 0) in (0, EXIT_FAULT):
            assert emu.wait(timeout=120) == 0, open(emu.log_path).read()
        else:
            emu.terminate()
            emu.wait(timeout=60)
        return result
    finally:
        emu.kill()


def _simulate(url, scenario, out, *args, text=LENIENT):
    return run_module(
        "softarm_drake.simulate",
        *("--scenario", scenario, "--scenario-text", text, "--lcm-url", url, "--out", out, "--quiet", *args),
        timeout=600,
    )


def _pair(tmp, *, scene="paper_scene", emulator_scene=None, text=LENIENT, out="rig", extra=()):
    """The emulator (holding ``emulator_scene``, default ``scene``) and the
    controller tracking on ``scene``, lockstep; returns the controller's
    CompletedProcess (the emulator has exited)."""
    emu_args = (
        "--scene",
        emulator_scene or scene,
        "--trials",
        1,
        "--idle-timeout",
        120,
        "--out",
        tmp / f"{out}_emu",
    )
    return _with_emulator(
        emu_args,
        lambda url: _simulate(
            url, DIAGRAMS / "rig_tracking.yaml", tmp / out, "--scene", scene, *extra, text=text
        ),
        text=text,
    )


def _summary(path):
    return json.loads((path / "summary.json").read_text())


def _same_figures(a: dict, b: dict, tol: float = 1e-9) -> None:
    for key in FIGURES:
        assert a[key] == pytest.approx(b[key], abs=tol, rel=0), key
    for key in ("reached_goal", "contact", "goal_held", "vented"):
        assert a[key] == b[key], key
    np.testing.assert_allclose(np.array(a["executed"]), np.array(b["executed"]), atol=tol, rtol=0)


@pytest.fixture(scope="module")
def paper_pair(tmp_path_factory):
    """One lockstep tracking run on paper_scene (the controller's and the
    emulator's outputs), shared by the tests that read it."""
    tmp = tmp_path_factory.mktemp("rig_tracking")
    if needs_multicast.args[0]:  # the tests using it are skipped too: say why
        pytest.skip(needs_multicast.kwargs["reason"])
    rig = _pair(tmp)
    assert rig.returncode == 0, rig.stderr
    return tmp


@needs_multicast
@pytest.mark.slow
@pytest.mark.parametrize("scene", ["paper_scene", "sphere_post_tilted"])
def test_tracking_over_lcm_equals_the_pure_simulation(tmp_path, scene, paper_pair):
    """Lockstep over LCM against the emulator holding the same scene: the
    tracking summary equals the pure simulation's (1e-9 m); the emulator's
    truth (body clearance included) is the simulation's; the bench's scene
    matched the plan and the geofence never tripped."""
    if scene == "paper_scene":
        live_dir = paper_pair / "rig"
        emu_dir = paper_pair / "rig_emu"
    else:
        rig = _pair(tmp_path, scene=scene)
        assert rig.returncode == 0, rig.stderr
        live_dir, emu_dir = tmp_path / "rig", tmp_path / "rig_emu"
    sim = run_module(
        "softarm_drake.simulate",
        *("--scenario", "paper_obstacle_tracking", "--scene", scene, "--out", tmp_path / "sim", "--quiet"),
    )
    assert sim.returncode == 0, sim.stderr
    live, pure = _summary(live_dir), _summary(tmp_path / "sim")
    assert (
        live["station"] == "rig"
        and live["ground_truth"] == "emulator"
        and live["clearance_source"] == "truth"
    )
    assert live["reached_goal"] and not live["contact"] and live["max_path_deviation_m"] < 0.005
    _same_figures(live, pure)
    assert live["scene_check"]["status"] == "match"
    assert live["geofence"]["enabled"] and not live["geofence"]["tripped"]
    emu = json.loads((emu_dir / "emulator.json").read_text())
    assert emu["scene"]["digest"] == live["scene_digest"] and emu["commands_rejected"] == 0
    # both logs say which scene: the controller's plan, the emulator's bench
    from softarm_drake.rig.runlog import read_log

    planned = read_log(live_dir / "run.lcmlog").header["tracking"]
    held = read_log(emu_dir / "run.lcmlog").header["bench_scene"]
    assert planned["scene_digest"] == held["digest"] == live["scene_digest"]
    assert planned["scene_check"]["status"] == "match"


@needs_multicast
@pytest.mark.slow
def test_a_tracking_log_replays_to_the_live_summary_and_reruns_identically(tmp_path, paper_pair):
    """``replay LOG`` of a tracking run rebuilds the live summary from the
    log alone (the scene, plan and scene check are in its header); ``--rerun``
    with the same controller computes the logged commands exactly."""
    log = paper_pair / "rig" / "run.lcmlog"
    p = run_module("softarm_drake.replay", log, "--out", tmp_path / "replay", "--quiet")
    assert p.returncode == 0, p.stderr
    live, replayed = _summary(paper_pair / "rig"), _summary(tmp_path / "replay")
    _same_figures(live, replayed, tol=0.0)
    assert replayed["scene_check"] == live["scene_check"] and replayed["clearance_source"] == "truth"
    assert (tmp_path / "replay" / "tracking_paths.png").stat().st_size > 0
    r = run_module("softarm_drake.replay", log, "--rerun", "--out", tmp_path / "rerun", "--quiet")
    assert r.returncode == 0, r.stdout + r.stderr
    rerun = _summary(tmp_path / "rerun")["rerun"]
    assert rerun["identical"] and rerun["commands_compared"] > 100 and rerun["commands_differing"] == 0


@needs_multicast
@pytest.mark.slow
def test_the_geofence_vents_before_a_displaced_obstacle_is_touched(tmp_path):
    """The bench's box sits 25 mm nearer the path than the plan has it: the
    controller is told (scene check ``displaced``), tracks, and the geofence
    vents before the body touches it (the emulator's truth), with its reason
    in the summary and on the controller status channel in the log. The same
    run without the geofence touches the box: the test can fail."""
    rig = _pair(tmp_path, emulator_scene=MOVED)
    assert rig.returncode == EXIT_FAULT, rig.stdout + rig.stderr
    s = _summary(tmp_path / "rig")
    assert s["scene_check"]["status"] == "displaced" and s["scene_check"]["moved"] == ["box1"]
    assert s["geofence"]["tripped"] and s["vent_reason"].startswith("geofence:")
    assert "as the rig declares it" in s["vent_reason"]
    assert not s["contact"] and s["min_body_obstacle_distance_m"] > 0  # truth, over the whole trial
    assert s["clearance_source"] == "truth" and not s["reached_goal"]
    assert "geofence:" in rig.stderr
    from softarm_drake.rig import messages as m
    from softarm_drake.rig.runlog import read_log

    contents = read_log(tmp_path / "rig" / "run.lcmlog")
    finals = [
        msg
        for ev in contents.events
        if ev.channel == "SOFTARM_CONTROLLER_STATUS"
        and (msg := m.decode(m.status_t, ev.data)) is not None
        and msg.final
    ]
    assert finals and finals[-1].state == m.STATE_VENTED and finals[-1].reason.startswith("geofence:")

    off = "{rig: {link_timeout_s: 10.0, scene_wait_s: 60.0}, tracking: {geofence: {enabled: false}}}"
    unguarded = _pair(tmp_path, emulator_scene=MOVED, text=off, out="unguarded")
    assert unguarded.returncode == 0, unguarded.stderr
    assert _summary(tmp_path / "unguarded")["contact"]


# --- bad input ------------------------------------------------------------------------


@needs_multicast
def test_a_rig_holding_other_obstacles_is_refused_before_anything_moves(tmp_path):
    """The emulator holds two_obstacles, the controller plans on paper_scene:
    exit 2 naming both, no trial started, nothing written."""
    p = _with_emulator(
        ("--scene", "two_obstacles", "--idle-timeout", 60, "--out", tmp_path / "emu"),
        lambda url: _simulate(url, DIAGRAMS / "rig_tracking.yaml", tmp_path / "out"),
        serves=False,
    )
    assert p.returncode == EXIT_INPUT, p.stderr
    assert "scene mismatch" in p.stderr and "'paper_scene'" in p.stderr and "'two_obstacles'" in p.stderr
    assert not (tmp_path / "out").exists()
    assert json.loads((tmp_path / "emu" / "emulator.json").read_text())["trials_served"] == 0


def test_an_emulator_scene_it_cannot_load_is_bad_input(tmp_path):
    bad = tmp_path / "bad_scene.yaml"
    bad.write_text("name: bad\nobstacles:\n  - {name: a, sphere: {radius: -1}}\n")
    for scene, said in ((bad, "cannot load scene"), ("no_such_scene", "scene file not found")):
        p = run_module(
            "softarm_drake.rig_emulator", "--scene", scene, "--out", tmp_path / "emu", "--trials", 1
        )
        assert p.returncode == EXIT_INPUT and said in p.stderr, p.stderr
        assert not (tmp_path / "emu").exists()


def test_a_rig_tracking_scenario_without_a_scene_is_bad_input(tmp_path):
    p = run_module(
        "softarm_drake.simulate",
        *(
            "--scenario",
            "rig_tracking",
            "--scenario-text",
            "{tracking: {scene: ''}}",
            "--out",
            tmp_path / "o",
        ),
    )
    assert p.returncode == EXIT_INPUT and "tracking.scene is empty" in p.stderr, p.stderr
    assert not (tmp_path / "o").exists()


def test_scenes_compare_by_their_obstacles():
    """Same obstacles in another file: ``match``; one moved: ``displaced``
    naming it; other obstacles: ``different``, naming what is missing and extra."""
    import dataclasses as dc

    from softarm_drake.planning.scene import compare_scenes, load_scene, scene_from_yaml, scene_yaml
    from softarm_drake.resources import resolve

    paper = load_scene(resolve("scene", "paper_scene"))
    again = dc.replace(scene_from_yaml(scene_yaml(paper)), start=[0.0, 0.12, 0.71], description="other words")
    assert compare_scenes(paper, again)["status"] == "match"
    moved = compare_scenes(paper, load_scene(MOVED))
    assert moved["status"] == "displaced" and moved["moved"] == ["box1"]
    other = compare_scenes(paper, load_scene(resolve("scene", "two_obstacles")))
    assert other["status"] == "different" and other["missing"] == ["box1"] and other["extra"]


@needs_multicast
@pytest.mark.slow
def test_real_time_tracking_over_lcm_reaches_the_goal_without_contact(tmp_path):
    """``rig.lockstep: false``: both processes on the wall clock, as on a real
    rig. What holds on any machine: the run is paced by the wall clock (never
    faster than real time), the goal is reached, nothing touches (the
    emulator's truth), no frame is lost; the deviation bound holds when every
    command took effect within 3 of the emulator's 10 ms polls of its slot (a
    machine that stalls a process longer changes the command timing itself)."""
    text = "{rig: {link_timeout_s: 10.0, scene_wait_s: 60.0, lockstep: false}}"
    rig = _pair(tmp_path, text=text)
    assert rig.returncode == 0, rig.stderr
    s = _summary(tmp_path / "rig")
    assert s["rig"]["mode"] == "real time" and s["rig"]["link_fault"] is None
    assert 0 < s["performance"]["realtime_factor"] <= 1.05
    assert s["reached_goal"] and not s["contact"] and s["clearance_source"] == "truth"
    assert s["rig"]["tip_messages_missing"] == 0
    late = json.loads((tmp_path / "rig_emu" / "emulator.json").read_text())["max_command_lateness_s"]
    if late <= 0.03:
        assert s["max_path_deviation_m"] < 0.005


@needs_multicast
@pytest.mark.slow
def test_the_rendered_trio_over_lcm_sees_the_obstacle_hide_the_ball(tmp_path):
    """The emulator renders three cameras with the scene's box in its
    SceneGraph: the box hides the ball from some views (counted per camera
    in emulator.json), the tracker keeps every frame from the others, and the
    run completes at the goal without contact."""
    scenario = DIAGRAMS / "rig_tracking_rendered.yaml"
    rig = _with_emulator(
        ("--trials", 1, "--idle-timeout", 120, "--out", tmp_path / "emu"),
        lambda url: _simulate(url, scenario, tmp_path / "rig"),
        scenario=scenario,
    )
    assert rig.returncode == 0, rig.stderr
    s = _summary(tmp_path / "rig")
    assert s["reached_goal"] and not s["contact"] and s["scene_check"]["status"] == "match"
    cam = json.loads((tmp_path / "emu" / "emulator.json").read_text())["camera"]
    frames = cam["tracker_frames"]
    assert cam["kind"] == "rendered" and frames["valid"] == sum(frames.values()) > 100
    missed = cam["views_without_ball"]
    assert set(missed) == {"cam_x", "cam_y", "cam_z"}
    assert (
        missed["cam_x"]["hidden"] + missed["cam_y"]["hidden"] > 0
    )  # the ball in the picture, behind the box


@needs_multicast
@pytest.mark.slow
def test_tracking_with_an_arm_fitted_over_lcm_to_a_different_arm(tmp_path):
    """The emulator runs an arm the controller's model is not (natural
    frequencies halved, gas time constants doubled, a 7 kPa preload);
    ``fit_arm experiment`` + ``fit_arm fit`` over LCM fit the model to it,
    and a rig tracking scenario with ``arm_file:`` plans and tracks on
    paper_scene with the fitted arm: the goal, no contact (truth), max
    deviation < 5 mm."""
    arm = (
        "{elongation_natural_frequency_rad_s: 3.5, bending_natural_frequency_rad_s: 4.5, "
        "pea_gas_time_constant_s: 0.3, bellows_gas_time_constant_s: 0.4, elongation_preload_pa: 7000.0}"
    )
    (tmp_path / "emu.yaml").write_text(f"base: rig_tracking\nname: emulated_slow_arm\narm: {arm}\n")
    emulated = tmp_path / "emu.yaml"

    def experiment(url):
        return run_module(
            "softarm_drake.fit_arm",
            *("experiment", "--scenario", "rig_tracking", "--scenario-text", LENIENT),
            *("--lcm-url", url, "--out", tmp_path / "excitation", "--quiet"),
        )

    e = _with_emulator(
        ("--idle-timeout", 60, "--out", tmp_path / "emu_fit"), experiment, scenario=emulated, serves=False
    )
    assert e.returncode == 0, e.stderr
    f = run_module(
        "softarm_drake.fit_arm",
        *("fit", "--data", tmp_path / "excitation" / "excitation.csv", "--scenario", "rig_tracking"),
        *("--out", tmp_path / "fit", "--quiet"),
    )
    assert f.returncode == 0, f.stderr
    (tmp_path / "fitted.yaml").write_text("base: rig_tracking\nname: fitted\narm_file: fit/arm_fitted.yaml\n")
    rig = _with_emulator(
        ("--trials", 1, "--out", tmp_path / "emu"),
        lambda url: _simulate(url, tmp_path / "fitted.yaml", tmp_path / "rig"),
        scenario=emulated,
    )
    assert rig.returncode == 0, rig.stderr
    s = _summary(tmp_path / "rig")
    assert s["reached_goal"] and not s["contact"] and s["clearance_source"] == "truth"
    assert s["max_path_deviation_m"] < 0.005 and not s["geofence"]["tripped"]


@needs_multicast
@pytest.mark.slow
def test_a_rig_that_declares_no_scene_is_tracked_on_the_measurement(tmp_path):
    """An emulator holding no scene (as a real rig that declares none): the
    scene check says ``undeclared`` and the run goes on; with no true body
    clearance the figures use the body predicted from the measured tip, and
    say so."""
    homed = "{task: {start_m: [0.0, 0.13, 0.71]}, controller: {antagonistic_bias_pa: 4500.0}}"
    rig = _with_emulator(
        ("--trials", 1, "--idle-timeout", 120, "--out", tmp_path / "emu"),
        lambda url: _simulate(url, DIAGRAMS / "rig_tracking.yaml", tmp_path / "rig", text=LENIENT_SHORT),
        scenario=DIAGRAMS / "rig_emulator.yaml",
        text=homed,
    )
    assert rig.returncode == 0, rig.stderr
    s = _summary(tmp_path / "rig")
    assert s["scene_check"]["status"] == "undeclared" and "unverified" in s["scene_check"]["note"]
    assert s["clearance_source"] == "predicted from the measured tip" and s["tip_source"] == "true tip"
    assert s["reached_goal"] and s["min_body_obstacle_distance_m"] == pytest.approx(
        s["geofence"]["min_predicted_body_clearance_m"]
    )
