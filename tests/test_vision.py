"""The tip tracker's vision (``docs/camera.md``): camera files, the ball fit,
triangulation and ``camera locate``, on images OpenCV draws from a known
projection and on images Drake renders."""

import json

import cv2
import numpy as np
import pytest
import yaml

from softarm_drake import camera
from softarm_drake.errors import InputError
from softarm_drake.resources import builtin_camera_dir
from softarm_drake.vision.ball import find_balls
from softarm_drake.vision.camera_file import (
    calibration_from_dict,
    load_calibration_dir,
    read_camera_file,
    write_camera_file,
)
from softarm_drake.vision.locate import locate_tip
from softarm_drake.vision.settings import TrackerParams
from softarm_drake.vision.synthetic import scene_image

from .conftest import needs_rendering

CAMS = load_calibration_dir(builtin_camera_dir())
R = 0.01  # the tip ball's radius


def test_camera_file_round_trips_and_follows_ros_camera_info(tmp_path):
    cal = CAMS[0]
    write_camera_file(tmp_path / "c.yaml", cal)
    raw = yaml.safe_load((tmp_path / "c.yaml").read_text())
    for key in ("image_width", "image_height", "camera_name", "camera_matrix", "distortion_model"):
        assert key in raw
    assert raw["camera_matrix"]["rows"] == 3 and len(raw["projection_matrix"]["data"]) == 12
    back = read_camera_file(tmp_path / "c.yaml")
    np.testing.assert_allclose(back.K, cal.K)
    np.testing.assert_allclose(back.R_AC, cal.R_AC, atol=1e-12)
    np.testing.assert_allclose(back.p_AC, cal.p_AC)
    # frame C: +z along the optical axis, towards the workspace
    assert (cal.R_AC[:, 2] @ (np.array([0.05, 0.05, 0.64]) - cal.p_AC)) > 0.8


def _raw():
    return yaml.safe_load((builtin_camera_dir() / "cam_x.yaml").read_text())


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda r: r.pop("camera_matrix"), "missing field(s) camera_matrix"),
        (lambda r: r.pop("X_AC"), "missing field(s) X_AC"),
        (lambda r: r["camera_matrix"]["data"].__setitem__(0, 0.0), "fx (data[0]) must be > 0"),
        (lambda r: r["camera_matrix"]["data"].__setitem__(4, -5.0), "fy (data[4]) must be > 0"),
        (
            lambda r: r["rectification_matrix"]["data"].__setitem__(0, 1.2),
            "rectification_matrix is not a rotation",
        ),
        (
            lambda r: (
                r["X_AC"].update(rotation={"rows": 3, "cols": 3, "data": [1, 0, 0, 0, 1, 0, 0, 0.1, 1]})
                or r["X_AC"].pop("rpy_deg")
            ),
            "X_AC.rotation is not a rotation",
        ),
        (lambda r: r["X_AC"].update(translation=[0, 0]), "X_AC.translation must be 3 finite numbers"),
        (lambda r: r.update(distortion_model="fisheye"), "distortion_model must be plumb_bob"),
        (lambda r: r.update(image_width=0), "image_width must be an integer"),
    ],
)
def test_bad_camera_files_name_the_field(tmp_path, edit, message):
    raw = _raw()
    edit(raw)
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        calibration_from_dict(raw, "cam.yaml")
    # and a command given such a directory exits 2 naming it
    (tmp_path / "cal").mkdir()
    (tmp_path / "cal" / "a.yaml").write_text(yaml.safe_dump(raw))
    (tmp_path / "cal" / "b.yaml").write_text(yaml.safe_dump({**_raw(), "camera_name": "b"}))
    img = tmp_path / "i.png"
    cv2.imwrite(str(img), np.zeros((480, 640, 3), np.uint8))
    assert camera.main(["locate", "--calibration", tmp_path / "cal", img, img]) == 2


def _ball_image(cal, centre, **kw):
    return scene_image(cal, [(centre, R)], **kw)


@pytest.mark.parametrize("seed", range(6))
def test_ball_centre_is_exact_under_perspective(seed):
    """Balls drawn from the exact silhouette anywhere in the image, with noise
    and blur: the fitted centre is the projection of the ball's centre."""
    rng = np.random.default_rng(seed)
    cal = CAMS[seed % 2]
    p = np.array([0.05, 0.05, 0.66]) + rng.uniform(-0.18, 0.18, 3)
    balls = find_balls(_ball_image(cal, p, seed=seed), cal, TrackerParams())
    assert len(balls) == 1 and balls[0].fitted
    err = np.linalg.norm(balls[0].centre_px - cal.project(p)[0])
    assert err < 0.15
    # (OpenCV's anti-aliased fill grows shapes by about half a pixel: the radius, not the centre)
    assert balls[0].radius_px == pytest.approx(cal.fx * R / np.linalg.norm(cal.to_camera(p)), abs=1.0)


def test_partly_hidden_ball_is_fitted_on_its_visible_outline():
    """A grey bar covers a third of the ball: the RANSAC drops the hidden
    edge, and the centre stays within half a pixel (the outline points next
    to the bar, blurred into it, pull it by about 0.4 px)."""
    cal = CAMS[0]
    p = np.array([0.08, 0.1, 0.68])
    u, v = cal.project(p)[0]
    r = cal.fx * R / np.linalg.norm(cal.to_camera(p))
    bar = [(u - 30, v + 0.3 * r), (u + 30, v + 0.3 * r), (u + 30, v + 40), (u - 30, v + 40)]
    img = scene_image(cal, [(p, R)], occluder=bar)
    (ball,) = find_balls(img, cal, TrackerParams())
    assert ball.inliers < 0.85 * ball.outline_points  # the hidden part was refused
    assert np.linalg.norm(ball.centre_px - [u, v]) < 0.5


def _pair(tip, *, distractor=None, seed=0, **kw):
    balls = [(tip, R)] + ([(distractor, R)] if distractor is not None else [])
    return [scene_image(c, balls, seed=seed + j, **kw) for j, c in enumerate(CAMS)]


@pytest.mark.parametrize("seed", range(5))
def test_locate_on_drawn_images_with_a_distractor_outside_the_workspace(seed):
    rng = np.random.default_rng(10 + seed)
    tip = np.array([0.05, 0.05, 0.66]) + rng.uniform(-0.15, 0.15, 3)
    distractor = np.array([-0.36, -0.36, 0.70])  # a yellow thing on the bench, outside the workspace box
    images = _pair(tip, distractor=distractor, seed=seed, noise=4.0, blur=1.2)
    fix = locate_tip(images, CAMS, TrackerParams(), ball_radius_m=R)
    assert fix.valid, fix.cause
    assert [v["candidates"] for v in fix.views] == [2, 2]
    assert np.linalg.norm(fix.tip_m - tip) < 1e-3
    assert all(v["reprojection_error_px"] < 0.5 for v in fix.views)


def test_frames_that_cannot_be_trusted_are_not_valid():
    tip = np.array([0.1, 0.11, 0.67])
    p = TrackerParams()
    # no ball in one view
    images = _pair(tip)
    images[1] = scene_image(CAMS[1], [])
    fix = locate_tip(images, CAMS, p, ball_radius_m=R)
    assert not fix.valid and fix.cause == "no_ball" and np.all(np.isnan(fix.tip_m))
    # two balls, both inside the workspace: which one is the tip?
    fix = locate_tip(_pair(tip, distractor=tip + [0.0, -0.08, 0.05]), CAMS, p, ball_radius_m=R)
    assert not fix.valid and fix.cause == "several_candidates"
    # a ball outside the workspace only
    fix = locate_tip(_pair(np.array([-0.36, -0.36, 0.70])), CAMS, p, ball_radius_m=R)
    assert not fix.valid and fix.cause == "outside_workspace"
    # views that disagree (a second camera moved since its calibration)
    moved = [CAMS[0], type(CAMS[1])(**{**CAMS[1].__dict__, "p_AC": CAMS[1].p_AC + [0.0, 0.0, 0.03]})]
    fix = locate_tip(_pair(tip), moved, p, ball_radius_m=R)
    assert not fix.valid and fix.cause == "reprojection"


def test_locate_command_prints_writes_json_and_draws(tmp_path):
    tip = np.array([0.09, 0.07, 0.70])
    paths = []
    for cal, img in zip(CAMS, _pair(tip, distractor=np.array([-0.36, -0.36, 0.70])), strict=True):
        path = tmp_path / f"{cal.name}.png"
        cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        paths.append(path)
    # named, in reverse order
    args = ["locate", "--calibration", builtin_camera_dir(), f"cam_y={paths[1]}", f"cam_x={paths[0]}"]
    assert camera.main([*args, "--json", tmp_path / "tip.json", "--out", tmp_path / "drawn"]) == 0
    res = json.loads((tmp_path / "tip.json").read_text())
    assert res["valid"] is True and np.linalg.norm(np.array(res["tip_m"]) - tip) < 1e-3
    assert [v["camera"] for v in res["views"]] == ["cam_x", "cam_y"]
    assert all(set(v) >= {"camera", "pixel", "reprojection_error_px"} for v in res["views"])
    assert len(list((tmp_path / "drawn").glob("*_detection.png"))) == 2
    # bad input: wrong number of images, unknown camera, wrong image size
    assert camera.main(["locate", "--calibration", builtin_camera_dir(), paths[0]]) == 2
    assert (
        camera.main(
            ["locate", "--calibration", builtin_camera_dir(), f"cam_z={paths[0]}", f"cam_x={paths[1]}"]
        )
        == 2
    )
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((240, 320, 3), np.uint8))
    assert camera.main(["locate", "--calibration", builtin_camera_dir(), small, paths[1]]) == 2
    # no tip: exit 1, and the JSON says why
    empty = tmp_path / "empty.png"
    cv2.imwrite(str(empty), cv2.cvtColor(scene_image(CAMS[0], []), cv2.COLOR_RGB2BGR))
    assert (
        camera.main(
            ["locate", "--calibration", builtin_camera_dir(), empty, paths[1], "--json", tmp_path / "n.json"]
        )
        == 1
    )
    assert json.loads((tmp_path / "n.json").read_text()) == {
        "valid": False,
        "tip_m": None,
        "cause": "no_ball",
        "views": json.loads((tmp_path / "n.json").read_text())["views"],
        "images": [str(empty), str(paths[1])],
    }


@needs_rendering
def test_drake_renders_balls_where_opencv_projects_them():
    """The half-pixel between Drake's CameraInfo and OpenCV's pixel centres,
    and the ring light: rendered balls are found within 0.1 px."""
    from pydrake.common.value import AbstractValue
    from pydrake.geometry import FramePoseVector, GeometryFrame, GeometryInstance, SceneGraph, Sphere
    from pydrake.math import RigidTransform
    from pydrake.systems.framework import DiagramBuilder

    from softarm_drake.sensors.rendering import add_cameras, perception_properties

    b = DiagramBuilder()
    sg = b.AddSystem(SceneGraph())
    src = sg.RegisterSource("ball")
    frame = sg.RegisterFrame(src, GeometryFrame("ball"))
    gid = sg.RegisterGeometry(src, frame, GeometryInstance(RigidTransform(), Sphere(R), "ball"))
    sg.AssignRole(src, gid, perception_properties([1.0, 0.85, 0.0, 1.0]))
    sensors = add_cameras(b, sg, CAMS)
    d = b.Build()
    ctx = d.CreateDefaultContext()
    rng = np.random.default_rng(3)
    for _ in range(8):
        p = np.array([0.05, 0.05, 0.66]) + rng.uniform(-0.18, 0.18, 3)
        poses = FramePoseVector()
        poses.set_value(frame, RigidTransform(p))
        sg.get_source_pose_port(src).FixValue(sg.GetMyContextFromRoot(ctx), AbstractValue.Make(poses))
        for cal, sensor in zip(CAMS, sensors, strict=True):
            img = sensor.color_image_output_port().Eval(sensor.GetMyContextFromRoot(ctx)).data
            (ball,) = find_balls(np.array(img[..., :3]), cal, TrackerParams())
            assert np.linalg.norm(ball.centre_px - cal.project(p)[0]) < 0.1
            # the shaded rim reads as background: the apparent radius is short, the centre is not moved
            assert ball.radius_px == pytest.approx(cal.fx * R / np.linalg.norm(cal.to_camera(p)), abs=1.0)


def test_a_lens_with_distortion_is_simulated_and_undone():
    """A camera file with plumb_bob distortion: the rendered image is warped
    as that lens would (``sensors.rendering.distort``), and the tracker,
    undistorting its outline, still finds the ball where OpenCV projects it."""
    from softarm_drake.sensors.rendering import distort, distortion_maps

    cal = type(CAMS[0])(**{**CAMS[0].__dict__, "dist": np.array([-0.25, 0.08, 0.001, -0.0005, 0.0])})
    pinhole = type(CAMS[0])(**{**CAMS[0].__dict__, "dist": np.zeros(5)})
    p = np.array([0.18, 0.2, 0.78])  # off-axis, where distortion shifts it by pixels
    img = scene_image(pinhole, [(p, R)], noise=0.0, blur=0.0)
    warped = distort(img, distortion_maps(cal))
    (ball,) = find_balls(warped, cal, TrackerParams())
    assert np.linalg.norm(cal.project(p)[0] - pinhole.project(p)[0]) > 3.0
    assert np.linalg.norm(ball.centre_px - cal.project(p)[0]) < 0.3


def test_the_balls_size_tells_a_mismatched_pair_from_the_tip():
    """The distractor lies on the tip's epipolar line: with two views the
    cross pair (tip in one, distractor in the other) reprojects as well as
    the true pair, and only the ball's apparent size, compared with a ball of
    the tip's radius at the triangulated distance, refuses it."""
    tip = np.array([0.159, 0.194, 0.797])
    images = _pair(tip, distractor=np.array([-0.36, -0.36, 0.70]))
    blind = locate_tip(images, CAMS, TrackerParams(), ball_radius_m=None)
    assert not blind.valid and blind.cause == "several_candidates"
    fix = locate_tip(images, CAMS, TrackerParams(), ball_radius_m=R)
    assert fix.valid and np.linalg.norm(fix.tip_m - tip) < 1e-3
    # a ball twice the tip's size where the tip should be: refused by its size
    big = locate_tip(_pair(tip), CAMS, TrackerParams(), ball_radius_m=2 * R)
    assert not big.valid and big.cause == "wrong_size"


def test_with_three_cameras_a_second_ball_is_still_ambiguous():
    """Three views, ``min_views: 2``: the tip partly hidden in one view, a
    second yellow ball seen whole in all three. The whole ball must not win
    just because it is whole: two balls in the workspace are ambiguous."""
    from softarm_drake.vision.camera_file import look_at

    third = look_at(
        "cam_z", eye=[-0.62, -0.52, 0.85], target=[0.05, 0.05, 0.64], width=640, height=480, fov_x_deg=45
    )
    cams = [*CAMS, third]
    tip, other = np.array([0.1, 0.11, 0.67]), np.array([-0.05, 0.02, 0.75])
    images = [scene_image(c, [(tip, R), (other, R)], seed=j) for j, c in enumerate(cams)]
    u, v = third.project(tip)[0]
    r = third.fx * R / np.linalg.norm(third.to_camera(tip))
    bar = [(u - 30, v + 0.2 * r), (u + 30, v + 0.2 * r), (u + 30, v + 40), (u - 30, v + 40)]
    images[2] = scene_image(third, [(tip, R), (other, R)], seed=2, occluder=bar)
    params = TrackerParams(min_views=2)
    fix = locate_tip(images, cams, params, ball_radius_m=R)
    assert not fix.valid and fix.cause == "several_candidates"
    # the tip alone, partly hidden in one view: found from the views that see it whole
    alone = [scene_image(c, [(tip, R)], seed=j) for j, c in enumerate(cams)]
    alone[2] = scene_image(third, [(tip, R)], seed=2, occluder=bar)
    fix = locate_tip(alone, cams, params, ball_radius_m=R)
    assert fix.valid and np.linalg.norm(fix.tip_m - tip) < 1e-3
    assert fix.views[2]["pixel"] is None  # the partly hidden view was left out
