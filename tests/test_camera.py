"""The kinematic camera: 5 Hz, latency, noise, quantisation, dropouts."""

import re

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from softarm_drake.sensors.camera import KinematicCamera
from softarm_drake.sensors.camera_model import Kinematic, capture

TIP = np.array([0.1, 0.05, 0.7])


def camera_sim(params, seed=0):
    builder = DiagramBuilder()
    src = builder.AddSystem(ConstantVectorSource(TIP))
    cam = builder.AddNamedSystem("camera", KinematicCamera(params=params, seed=seed))
    builder.Connect(src.get_output_port(), cam.GetInputPort("tip_position"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.Initialize()
    return sim, cam


def read(sim, cam):
    ctx = cam.GetMyContextFromRoot(sim.get_context())
    return (
        cam.GetOutputPort("position").Eval(ctx).copy(),
        cam.GetOutputPort("valid").Eval(ctx)[0],
        cam.GetOutputPort("timestamp").Eval(ctx)[0],
    )


def test_frames_at_5_hz_shown_after_the_latency():
    sim, cam = camera_sim(Kinematic(noise_std_m=0.0))
    _, valid, _ = read(sim, cam)
    assert valid == 0  # nothing before the first frame has arrived
    sim.AdvanceTo(0.04)
    assert read(sim, cam)[1] == 0  # captured at 0, not visible until 0.05
    sim.AdvanceTo(0.06)
    pos, valid, stamp = read(sim, cam)
    assert valid == 1 and stamp == 0.0
    np.testing.assert_allclose(pos, TIP, atol=0.5e-4)
    sim.AdvanceTo(0.2 + 0.049)
    assert read(sim, cam)[2] == 0.0
    sim.AdvanceTo(0.2 + 0.051)
    assert read(sim, cam)[2] == pytest.approx(0.2)
    assert cam.frame_count(cam.GetMyContextFromRoot(sim.get_context())) == 2


def test_noise_has_the_configured_sigma_and_is_reproducible():
    params = Kinematic(noise_std_m=0.0005, resolution_m=0.0)
    frames = np.array([capture(params, TIP, k, 7, 0.0)[0] for k in range(4000)])
    assert np.std(frames - TIP, axis=0) == pytest.approx([0.0005] * 3, rel=0.06)
    again = capture(params, TIP, 123, 7, 0.0)[0]
    np.testing.assert_array_equal(again, frames[123])
    assert not np.array_equal(capture(params, TIP, 123, 8, 0.0)[0], frames[123])


def test_quantisation():
    meas, _ = capture(Kinematic(noise_std_m=0.0, resolution_m=0.001), TIP + 0.00026, 0, 0, 0.0)
    np.testing.assert_allclose(meas, np.round((TIP + 0.00026) * 1000) / 1000)


def test_lost_frames_are_flagged_never_faked():
    params = Kinematic(dropout_windows_s=[[0.3, 0.5]])
    sim, cam = camera_sim(params)
    sim.AdvanceTo(0.46)  # frame of 0.4 is in the window
    pos, valid, stamp = read(sim, cam)
    assert valid == 0 and np.all(np.isnan(pos)) and stamp == pytest.approx(0.4)
    sim.AdvanceTo(0.66)
    assert read(sim, cam)[1] == 1
    lossy = Kinematic(dropout_probability=0.3)
    valid = np.array([capture(lossy, TIP, k, 1, 0.0)[1] for k in range(3000)])
    assert np.mean(~valid) == pytest.approx(0.3, abs=0.03)


def test_reinitialising_clears_frames_but_keeps_the_noise_stream_moving():
    sim, cam = camera_sim(Kinematic())
    sim.AdvanceTo(1.0)
    ctx = cam.GetMyContextFromRoot(sim.get_context())
    count = cam.frame_count(ctx)
    sim.get_mutable_context().SetTime(0.0)
    sim.Initialize()
    assert read(sim, cam)[1] == 0
    assert cam.frame_count(ctx) == count


def test_latency_must_be_shorter_than_a_period():
    with pytest.raises(ValueError, match="camera.latency_s"):
        KinematicCamera(params=Kinematic(latency_s=0.3))


@pytest.mark.parametrize(
    "camera, says",
    [
        ("{kind: rendered}", "scenario key 'camera.kind' has moved: it is now 'camera, a tagged variant"),
        ("{rendered: {keep_images: false}}", "scenario key 'camera.rendered' has moved"),
        ("!Render {}", "unknown variant !Render (one of !Kinematic, !Rendered)"),
        ("rendered", "scenario key 'camera' is a tagged variant, one of !Kinematic, !Rendered"),
        ("!Rendered {noise_std_m: 0.001}", "unknown scenario key 'camera.noise_std_m'"),
        ("{calibration_dir: cams}", "unknown scenario key 'camera.calibration_dir'"),  # untagged: kinematic
        ("{tracker: {hue_deg: [80.0, 30.0]}}", "camera.tracker.hue_deg"),
        ("{tracker: {min_views: 1}}", "camera.tracker.min_views"),
        ("{tracker: {workspace_min_m: [0.0, 0.0, 2.0]}}", "camera.tracker.workspace_min_m must be below"),
        ("{tracker: {size_tolerance: 0.0}}", "camera.tracker.size_tolerance"),
        ("!Rendered {image_noise_std: -1.0}", "camera.image_noise_std"),
        ("{noise_std_m: -1.0}", "camera.noise_std_m must be finite and >= 0"),
        ("{tracker: {hue: [1, 2]}}", "unknown scenario key 'camera.tracker.hue'"),
        ("!Rendered {calibration_dir: no_such_dir}", "calibration_dir not found"),
    ],
)
def test_bad_camera_settings_are_refused_naming_the_field(tmp_path, camera, says):
    from softarm_drake import simulate
    from softarm_drake.config.scenario import load_scenario
    from softarm_drake.errors import InputError

    path = tmp_path / "s.yaml"
    path.write_text(f"camera: {camera}\n")
    with pytest.raises(InputError, match=re.escape(says)):
        load_scenario(path)
    assert simulate.main(["--scenario", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert not (tmp_path / "o").exists()


def test_a_machine_that_cannot_render_is_told_what_to_install(tmp_path, monkeypatch, capsys):
    """Every command that would render refuses, before writing anything,
    with the reason (here a stand-in for a missing EGL)."""
    from softarm_drake import fit_arm, rig_emulator, simulate
    from softarm_drake.sensors import rendering

    monkeypatch.setattr(rendering, "_RENDER_CHECK", ["no EGL here (apt-get install libegl1 ...)"])
    out = tmp_path / "o"
    for main, args in (
        (simulate.main, ["--scenario", "paper_control_test_rendered", "--out", out]),
        (fit_arm.main, ["experiment", "--scenario", "paper_control_test_rendered", "--out", out]),
        (rig_emulator.main, ["--scenario", "rig_emulator_rendered", "--out", out, "--no-lcm-log"]),
    ):
        assert main([*map(str, args), "--quiet"]) == 2
        assert "camera: !Rendered: no EGL here" in capsys.readouterr().err
        assert not out.exists()
