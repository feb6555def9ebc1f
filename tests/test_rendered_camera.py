"""The rendered camera in the station (``docs/camera.md``): Drake's
RgbdSensors and the TipTracker in place of the kinematic camera, with the
same ports, timing and summary; the 30-trial control test through it; the
pictures and videos a run writes; scenario files naming camera directories."""

import dataclasses as dc
import json
import shutil

import cv2
import numpy as np
import pytest
import yaml

from softarm_drake import simulate
from softarm_drake.config.scenario import load_scenario
from softarm_drake.resources import builtin_camera_dir
from softarm_drake.simulation.camera_report import frame_errors
from softarm_drake.simulation.diagram import build_diagram
from softarm_drake.simulation.trials import run_trials
from softarm_drake.vision.video import SUFFIX

from .conftest import DIAGRAMS, needs_rendering

pytestmark = needs_rendering  # every test here renders with Drake's VTK engine

RENDERED = DIAGRAMS / "paper_control_test_rendered.yaml"


def run(tmp_path, *args):
    out = tmp_path / "out"
    code = simulate.main([*map(str, args), "--out", str(out), "--quiet"])
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    return code, summary, out


@pytest.mark.slow
def test_rendered_control_test_meets_the_acceptance_of_the_kinematic_camera():
    """30 trials through rendered 640x480 pairs: every frame tracked, the tip
    error (measured minus true at the capture time) RMS <= 0.5 mm and max
    <= 2 mm per axis; trial 30 reaches x and z within 5 s, y within 8 s.

    The trials are 9 s here, not 30 s: the acceptance concerns the first 8 s,
    and trial 30 of 9 s trials reaches at 0.9 / 1.0 / 0.7 s and has settled
    by 6.7 s (measured), in 30 % of the time. The 30 s test is measured by
    ``benchmarks/bench_camera.py`` (docs/camera.md)."""
    scenario = load_scenario(RENDERED)
    assert scenario.camera.kind == "rendered" and scenario.task.trials == 30
    scenario = dc.replace(scenario, task=dc.replace(scenario.task, trial_duration_s=9.0))
    ad = build_diagram(scenario)
    result = run_trials(ad, scenario)
    errors = np.vstack([frame_errors(tr)[:, 1:] for tr in result.trials])
    assert len(errors) == 30 * 45
    assert np.all(np.sqrt(np.mean(errors**2, axis=0)) <= 0.5e-3)
    assert np.all(np.abs(errors).max(axis=0) <= 2e-3)
    assert all(tr.camera["counts"]["valid"] == 45 for tr in result.trials)
    last = result.trials[-1]
    reach = last.metrics["reach_time_s"]
    assert reach[0] <= 5.0 and reach[2] <= 5.0 and reach[1] <= 8.0
    assert np.all(np.isfinite(last.metrics["settle_time_s"]))
    assert np.all(np.abs(last.metrics["final_error_m"]) <= 2e-3)


@pytest.mark.slow
def test_rendered_run_reports_the_camera_and_draws_it(tmp_path):
    code, s, out = run(tmp_path, "--scenario", RENDERED, "--trials", 2, "--duration", 4, "--camera-video")
    assert code == 0
    cam = s["camera"]
    assert cam["kind"] == "rendered" and cam["frames_shown"] == 2 * 20 and cam["frames_invalid"] == 0
    assert cam["tracker_frames"]["valid"] == 40 and cam["tip_error_frames"] == 40
    assert max(cam["tip_error_rms_m"].values()) <= 0.5e-3 and max(cam["tip_error_max_m"].values()) <= 2e-3
    for name in ("camera_error.png", "camera_trial01.png", "camera_trial02.png"):
        assert name in s["plots"] and (out / name).stat().st_size > 10_000
    # every camera's frames, per trial, at the camera rate, losslessly
    videos = cam["videos"]
    assert videos["fps"] == pytest.approx(5.0)
    assert sorted(videos["files"]) == sorted(
        f"{c}_trial{t:02d}{SUFFIX}" for c in ("cam_x", "cam_y") for t in (1, 2)
    )
    cap = cv2.VideoCapture(str(out / "camera_video" / f"cam_x_trial01{SUFFIX}"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 20 and cap.get(cv2.CAP_PROP_FPS) == pytest.approx(5.0)
    cap.release()
    # the kinematic camera reports its error too (no tracker, no pictures of it)
    code, s, out = run(tmp_path, "--trials", 1, "--duration", 4)
    assert code == 0 and s["camera"]["kind"] == "kinematic" and "tracker_frames" not in s["camera"]
    assert 0.2e-3 < s["camera"]["tip_error_rms_m"]["x"] < 0.9e-3  # sigma 0.5 mm
    assert "camera_error.png" in s["plots"] and "camera_trial01.png" not in s["plots"]
    # --camera-video needs the rendered camera
    assert simulate.main(["--trials", "1", "--camera-video", "--out", str(tmp_path / "x"), "--quiet"]) == 2
    assert not (tmp_path / "x").exists()


def test_dropped_frames_are_counted_and_never_filled_in(tmp_path):
    dropout = (
        "{camera: {dropout_windows_s: [[1.0, 1.9]]}, task: {trials: 1, trial_duration_s: 4.0},"
        " controller: {measurement_timeout_s: 1.5}}"  # the controller rides through the 1 s gap
    )
    code, s, _ = run(tmp_path, "--scenario", RENDERED, "--scenario-text", dropout)
    assert code == 0
    counts = s["camera"]["tracker_frames"]
    assert counts["dropped"] == 5 and counts["valid"] == 15  # frames at 1.0, 1.2, ..., 1.8 s
    assert s["camera"]["frames_invalid"] == 5


def test_a_scenario_names_its_camera_directory(tmp_path):
    """``camera: !Rendered {calibration_dir}`` relative to the scenario file: a lab's
    own cameras. Bad directories exit 2 naming the problem."""
    cams = tmp_path / "lab" / "cams"
    shutil.copytree(builtin_camera_dir(), cams)
    raw = yaml.safe_load((cams / "cam_y.yaml").read_text())
    raw["X_AC"]["translation"] = [0.05, 0.95, 0.80]  # moved back and up a little
    (cams / "cam_y.yaml").write_text(yaml.safe_dump(raw))
    path = tmp_path / "lab" / "scenario.yaml"  # a lab's own scenario beside its cameras
    path.write_text("name: lab\ncamera: !Rendered {calibration_dir: cams}\n")
    scenario = load_scenario(path)
    assert scenario.camera.calibration_dir == str(cams.resolve())
    code, s, _ = run(tmp_path, "--scenario", path, "--trials", 1, "--duration", 2)
    assert code == 0 and s["camera"]["tracker_frames"]["valid"] == 10
    assert max(s["camera"]["tip_error_max_m"].values()) <= 2e-3
    # a missing directory, one camera only, a broken file
    for setup, message in (
        (lambda: shutil.rmtree(cams), "calibration_dir not found: cams"),
        (lambda: (cams / "cam_y.yaml").unlink(), "at least 2"),
        (lambda: (cams / "cam_y.yaml").write_text("image_width: 640\n"), "missing field"),
    ):
        shutil.rmtree(cams, ignore_errors=True)
        shutil.copytree(builtin_camera_dir(), cams)
        setup()
        with pytest.raises(Exception, match=message):
            load_scenario(path)
        assert simulate.main(["--scenario", str(path), "--out", str(tmp_path / "bad"), "--quiet"]) == 2


def test_the_rendered_station_has_the_kinematic_stations_ports():
    kin = build_diagram(load_scenario(DIAGRAMS / "paper_control_test.yaml")).station.diagram
    ren = build_diagram(load_scenario(RENDERED)).station.diagram

    def ports(d):
        return (
            sorted(
                (d.get_input_port(i).get_name(), d.get_input_port(i).size())
                for i in range(d.num_input_ports())
            ),
            sorted(
                (d.get_output_port(i).get_name(), d.get_output_port(i).size())
                for i in range(d.num_output_ports())
            ),
        )

    assert ports(kin) == ports(ren)
    names = {ren.GetSystems()[i].get_name() for i in range(len(ren.GetSystems()))}
    assert {"camera", "camera_cam_x", "camera_cam_y"} <= names
    assert type(ren.GetSubsystemByName("camera")).__name__ == "TipTracker"


def test_arm_hides_the_ball_from_a_camera_above_it(tmp_path):
    """A camera looking down the arm sees the PEA's end face, not the ball:
    its frames are refused (no_ball), never guessed."""
    from softarm_drake.vision.camera_file import look_at, write_camera_file

    cams = tmp_path / "cams"
    cams.mkdir()
    write_camera_file(
        cams / "a.yaml",
        look_at(
            "above",
            eye=[0.0, 0.0, 0.2],
            target=[0.0, 0.0, 0.6],
            width=320,
            height=240,
            fov_x_deg=40,
            up=[1.0, 0.0, 0.0],
        ),
    )
    shutil.copy(builtin_camera_dir() / "cam_x.yaml", cams / "b.yaml")
    scenario = load_scenario(RENDERED)
    cam = dc.replace(scenario.camera, calibration_dir=str(cams))
    scenario = dc.replace(
        scenario, camera=cam, task=dc.replace(scenario.task, trials=1, trial_duration_s=1.0)
    )
    result = run_trials(build_diagram(scenario), scenario)
    counts = result.trials[0].camera["counts"]
    assert counts["valid"] == 0 and counts["no_ball"] == 5
    assert np.all(np.isnan(result.trials[0].frames[:, 1:4]))


def test_meshcat_shows_each_cameras_frustum():
    from softarm_drake.vision.camera_file import load_calibration_dir
    from softarm_drake.viz.meshcat_viz import draw_camera_frusta, make_meshcat

    meshcat = make_meshcat(quiet=True)
    draw_camera_frusta(meshcat, load_calibration_dir(builtin_camera_dir()))
    for name in ("cam_x", "cam_y"):
        for part in ("frustum", "axis_x", "axis_y", "axis_z"):
            assert meshcat.HasPath(f"/drake/cameras/{name}/{part}")


@pytest.mark.slow
def test_tracking_through_three_cameras_around_the_obstacle(tmp_path):
    """The paper's scene through the trio: the obstacle hides the tip from
    cam_x at the start and the tracker keeps it from the two cameras that
    see it; the run reaches the goal without contact, every frame valid."""
    from softarm_drake.planning.scene import load_scene
    from softarm_drake.resources import builtin_path

    code, s, out = run(tmp_path, "--scenario", DIAGRAMS / "paper_obstacle_tracking_rendered.yaml")
    assert code == 0
    assert s["reached_goal"] and s["final_error_m"] <= 0.002 and not s["contact"]
    assert s["max_path_deviation_m"] < 0.005
    margin = load_scene(builtin_path("scene", "paper_scene")).alert_margin
    assert s["min_tip_obstacle_distance_m"] > margin - 0.5e-3
    cam = s["camera"]
    assert cam["frames_invalid"] == 0 and cam["tracker_frames"]["valid"] == cam["frames_shown"]
    assert max(cam["tip_error_max_m"].values()) <= 2e-3 and max(cam["tip_error_rms_m"].values()) <= 0.5e-3
    assert (out / "camera_trial01.png").is_file()
