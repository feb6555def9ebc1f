"""Drake renderings of a calibration board (``docs/camera.md``): a
textured quad with the board's image, seen by an ``RgbdSensor`` shaped by a
camera file. ``python -m softarm_drake.camera render-board`` and the
calibration tests and benchmark use it to make views whose truth is known."""

from __future__ import annotations

import tempfile
from pathlib import Path

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    FramePoseVector,
    GeometryFrame,
    GeometryInstance,
    Mesh,
    PerceptionProperties,
    RenderLabel,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder

from softarm_drake.sensors.rendering import add_cameras, distort, distortion_maps
from softarm_drake.vision.boards import BoardSpec
from softarm_drake.vision.camera_file import CameraCalibration


def _write_board_mesh(folder: Path, board: BoardSpec, *, margin_squares: float = 0.5) -> Path:
    """An OBJ quad in frame B (z = 0, normal -z, towards a camera facing the
    board) textured with the board's image and a white margin."""
    pps = 100
    image = board.image(pps)
    m = int(round(margin_squares * pps))
    image = cv2.copyMakeBorder(image, m, m, m, m, cv2.BORDER_CONSTANT, value=255)
    png = folder / "board.png"
    cv2.imwrite(str(png), image)
    W, H = board.size_m
    d = margin_squares * board.square_m
    x0, y0, x1, y1 = -d, -d, W + d, H + d
    obj = folder / "board.obj"
    obj.write_text(
        f"mtllib board.mtl\nusemtl board\n"
        f"v {x0} {y0} 0\nv {x1} {y0} 0\nv {x1} {y1} 0\nv {x0} {y1} 0\n"
        "vt 0 1\nvt 1 1\nvt 1 0\nvt 0 0\nvn 0 0 -1\n"
        "f 1/1/1 4/4/1 3/3/1\nf 1/1/1 3/3/1 2/2/1\n"
    )
    (folder / "board.mtl").write_text("newmtl board\nKd 1 1 1\nmap_Kd board.png\n")
    return obj


def render_board_views(cal: CameraCalibration, board: BoardSpec, poses_AB) -> list[np.ndarray]:
    """RGB images (uint8) of ``board`` at each pose ``X_AB`` (RigidTransform)
    as camera ``cal`` sees it (with its lens distortion, if any)."""
    images = []
    with tempfile.TemporaryDirectory() as tmp:
        obj = _write_board_mesh(Path(tmp), board)
        builder = DiagramBuilder()
        sg = builder.AddSystem(SceneGraph())
        source = sg.RegisterSource("board")
        frame = sg.RegisterFrame(source, GeometryFrame("board"))
        gid = sg.RegisterGeometry(source, frame, GeometryInstance(RigidTransform(), Mesh(str(obj)), "board"))
        props = PerceptionProperties()  # the texture comes with the mesh's material
        props.AddProperty("label", "id", RenderLabel(1))
        sg.AssignRole(source, gid, props)
        (sensor,) = add_cameras(builder, sg, [cal])
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        sg_context = sg.GetMyContextFromRoot(context)
        sensor_context = sensor.GetMyContextFromRoot(context)
        maps = distortion_maps(cal)
        for X_AB in poses_AB:
            poses = FramePoseVector()
            poses.set_value(frame, X_AB)
            sg.get_source_pose_port(source).FixValue(sg_context, AbstractValue.Make(poses))
            rgba = sensor.color_image_output_port().Eval(sensor_context).data
            images.append(distort(np.array(rgba[..., :3]), maps))
    return images


def board_poses_in_view(
    cal: CameraCalibration, board: BoardSpec, n: int, *, seed: int = 0, distance_m=(0.45, 0.8)
):
    """``n`` random board poses (frame A) that ``cal`` sees whole: the board
    faces the camera, tilted by up to 35°, at the given distances."""
    from pydrake.math import RollPitchYaw, RotationMatrix

    rng = np.random.default_rng(seed)
    W, H = board.size_m
    centre_B = np.array([W / 2, H / 2, 0.0])
    poses = []
    while len(poses) < n:
        dist = rng.uniform(*distance_m)
        tilt = RollPitchYaw(np.radians(rng.uniform(-35, 35, 3) * [1, 1, 0.5]))
        R_CB = tilt.ToRotationMatrix()  # board axes near the camera's (B's z away from the camera)
        off = rng.uniform(-0.25, 0.25, 2) * dist * np.array([cal.width / cal.fx, cal.height / cal.fy])
        p_C_centre = np.array([off[0], off[1], dist])
        p_CB = p_C_centre - R_CB.matrix() @ centre_B
        X_CB = RigidTransform(R_CB, p_CB)
        corners_B = np.array([[0, 0, 0], [W, 0, 0], [W, H, 0], [0, H, 0]])
        corners_C = (X_CB.rotation().matrix() @ corners_B.T).T + p_CB
        uv = corners_C[:, :2] / corners_C[:, 2:3] * [cal.fx, cal.fy] + [cal.cx, cal.cy]
        margin = 0.04 * cal.width
        if np.all(corners_C[:, 2] > 0.1) and np.all(
            (uv[:, 0] > margin)
            & (uv[:, 0] < cal.width - margin)
            & (uv[:, 1] > margin)
            & (uv[:, 1] < cal.height - margin)
        ):
            X_AC = RigidTransform(RotationMatrix(cal.R_AC), cal.p_AC)
            poses.append(X_AC @ X_CB)
    return poses
