"""``camera calibrate`` on images Drake renders of boards with known
intrinsics and pose (``docs/camera.md``): intrinsics from checkerboard and
ChArUco views, the pose in frame A from ChArUco views at known poses, the
camera file written, and bad input refused with nothing written."""

import json
import shutil

import cv2
import numpy as np
import pytest
import yaml

from softarm_drake import camera
from softarm_drake.resources import builtin_camera_dir
from softarm_drake.vision.camera_file import read_camera_file

from .conftest import needs_rendering

pytestmark = needs_rendering  # every test here renders with Drake's VTK engine

TRUTH = read_camera_file(builtin_camera_dir() / "cam_x.yaml")
BOARD = ["--squares", "9x7", "--square-m", "0.03", "--marker-m", "0.022"]


def render(tmp_path, kind, views, seed):
    out = tmp_path / f"{kind}_{seed}"
    args = ["render-board", "--calibration", builtin_camera_dir(), "--name", "cam_x", "--board", kind]
    assert camera.main([*args, *BOARD, "--views", views, "--seed", seed, "--out", out, "--quiet"]) == 0
    return out


def rotation_error_deg(R_a, R_b) -> float:
    dR = R_a.T @ R_b
    return float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))))


def check_intrinsics(cal, pp_px=2.0):
    assert cal.fx == pytest.approx(TRUTH.fx, rel=0.005) and cal.fy == pytest.approx(TRUTH.fy, rel=0.005)
    assert np.hypot(cal.cx - TRUTH.cx, cal.cy - TRUTH.cy) <= pp_px


def test_calibration_recovers_the_rendered_camera(tmp_path):
    """Intrinsics from 20 checkerboard views, then the pose from 3 ChArUco
    views at known poses: focal length within 0.5 %, principal point within
    2 px, position within 2 mm, rotation within 0.2°."""
    cal_dir = tmp_path / "cal"
    shots = render(tmp_path, "checkerboard", 20, 1)
    args = ["calibrate", "--name", "cam_x", "--board", "checkerboard", *BOARD, "--out", cal_dir, "--quiet"]
    assert camera.main([*args, "--images", shots]) == 0
    check_intrinsics(read_camera_file(cal_dir / "cam_x.yaml"))
    rig = render(tmp_path, "charuco", 3, 7)
    ext = []
    for k in range(3):
        ext += ["--extrinsics", rig / f"view_{k:03d}.png", "--board-pose", rig / f"view_{k:03d}_pose.yaml"]
    assert (
        camera.main(["calibrate", "--name", "cam_x", "--board", "charuco", *BOARD, *ext, "--out", cal_dir])
        == 0
    )
    cal = read_camera_file(cal_dir / "cam_x.yaml")
    check_intrinsics(cal)  # kept from the first run
    assert np.linalg.norm(cal.p_AC - TRUTH.p_AC) <= 2e-3
    assert rotation_error_deg(cal.R_AC, TRUTH.R_AC) <= 0.2
    report = json.loads((cal_dir / "cam_x.fit.json").read_text())
    assert report["intrinsics"]["reprojection_rms_px"] < 0.3 and len(report["intrinsics"]["used"]) == 20
    assert report["extrinsics"]["reprojection_rms_px"] < 0.5 and (cal_dir / "cam_x_calibration.png").is_file()
    # a simulated camera set-up from the calibrated directory
    shutil.copy(builtin_camera_dir() / "cam_y.yaml", cal_dir / "cam_y.yaml")
    from softarm_drake.vision.camera_file import load_calibration_dir

    assert [c.name for c in load_calibration_dir(cal_dir, min_cameras=2)] == ["cam_x", "cam_y"]


def test_charuco_views_give_the_intrinsics_too(tmp_path):
    """ChArUco corners are three times noisier than the checkerboard's
    (0.17 against 0.05 px): 25 views pin the principal point to about 3 px."""
    shots = render(tmp_path, "charuco", 25, 2)
    cal_dir = tmp_path / "cal"
    assert (
        camera.main(
            ["calibrate", "--name", "c", "--board", "charuco", *BOARD, "--images", shots, "--out", cal_dir]
        )
        == 0
    )
    check_intrinsics(read_camera_file(cal_dir / "c.yaml"), pp_px=3.5)


def test_bad_calibration_input_exits_2_and_writes_nothing(tmp_path, capsys):
    shots = render(tmp_path, "checkerboard", 4, 3)
    out = tmp_path / "cal"
    base = ["calibrate", "--name", "cam_x", *BOARD, "--out", out]

    def refused(*extra, says):
        assert camera.main([*base, *extra]) == 2
        assert says in capsys.readouterr().err
        assert not (out / "cam_x.yaml").exists()

    refused("--board", "checkerboard", says="give --images")
    refused(
        "--board", "checkerboard", "--extrinsics", shots / "view_000.png", "--images", shots, says="in pairs"
    )
    pose = shots / "view_000_pose.yaml"
    refused(
        "--board",
        "checkerboard",
        "--images",
        shots,
        "--extrinsics",
        shots / "view_000.png",
        "--board-pose",
        pose,
        says="needs a ChArUco board",
    )
    bad_pose = tmp_path / "pose.yaml"
    bad_pose.write_text(yaml.safe_dump({"X_AB": {"translation": [0, 0]}}))
    refused(
        "--board",
        "charuco",
        "--images",
        shots,
        "--extrinsics",
        shots / "view_000.png",
        "--board-pose",
        bad_pose,
        says="X_AB",
    )
    mixed = tmp_path / "mixed"
    shutil.copytree(shots, mixed)
    cv2.imwrite(str(mixed / "view_009.png"), np.zeros((240, 320, 3), np.uint8))
    refused("--board", "checkerboard", "--images", mixed, says="images differ in size")
    blank = tmp_path / "blank"
    blank.mkdir()
    for k in range(5):
        cv2.imwrite(str(blank / f"{k}.png"), np.full((480, 640, 3), 200, np.uint8))
    refused("--board", "checkerboard", "--images", blank, says="found in 0 of 5 images")
    refused("--board", "charuco", "--images", shots, "--marker-m", "0.05", says="--marker-m")
    refused("--board", "checkerboard", "--images", tmp_path / "nowhere", says="--images folder not found")
