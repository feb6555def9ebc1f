"""Drake's rendering for the tip camera (``docs/camera.md``): a VTK render
engine (headless, no GPU needed), ``RgbdSensor``s placed and shaped by
camera files, and the perception properties the arm and any obstacle need
to be seen.

Conventions bridged here:

- Drake's ``CameraInfo`` puts the centre of the top-left pixel at (0.5,
  0.5), OpenCV and ROS at (0, 0): the principal point given to Drake is the
  camera file's plus half a pixel. A test renders balls at known places and
  finds them within 0.1 px of OpenCV's projection.
- Each camera carries a ring light (a point light at its lens, as
  motion-capture cameras have). Shading is then symmetric about every line
  of sight, so the ball's outline is not pulled towards its dark side; with
  Drake's default light along the optical axis, balls off the axis were
  found 0.3 px off (std), with the ring light 0.03 px.
- Drake renders pinhole images; a camera file with lens distortion gets
  its images warped by the plumb_bob model afterwards (:func:`distort`),
  so the tracker sees what such a lens would give.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    LightParameter,
    MakeRenderEngineVtk,
    PerceptionProperties,
    RenderCameraCore,
    RenderEngineVtkParams,
    RenderLabel,
    Rgba,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from softarm_drake.vision.camera_file import CameraCalibration

RENDERER = "vtk"
BACKGROUND = [0.80, 0.90, 1.0]  # the lab's wall


def add_renderer(scene_graph, *, cameras: int = 1) -> str:
    """A VTK render engine with one ring light per camera (each light is in
    the frame of the camera that renders; ``frame="camera"``)."""
    if not scene_graph.HasRenderer(RENDERER):
        light = LightParameter(
            type="point", frame="camera", position=[0.0, 0.0, 0.0], attenuation_values=[1, 0, 0]
        )
        params = RenderEngineVtkParams(default_clear_color=BACKGROUND, lights=[light])
        scene_graph.AddRenderer(RENDERER, MakeRenderEngineVtk(params))
    return RENDERER


_RENDER_CHECK: list[str] = []


def rendering_problem() -> str:
    """'' if Drake's VTK engine renders on this machine, else why not (one
    tiny render, the first time it is asked; cached)."""
    if not _RENDER_CHECK:
        try:
            from pydrake.geometry import SceneGraph
            from pydrake.systems.framework import DiagramBuilder

            from softarm_drake.vision.camera_file import look_at

            b = DiagramBuilder()
            sg = b.AddSystem(SceneGraph())
            cal = look_at(
                "probe", eye=[0, 0, -1], target=[0, 0, 0], width=8, height=6, fov_x_deg=40, up=[0, -1, 0]
            )
            (sensor,) = add_cameras(b, sg, [cal])
            d = b.Build()
            sensor.color_image_output_port().Eval(sensor.GetMyContextFromRoot(d.CreateDefaultContext()))
            _RENDER_CHECK.append("")
        except RuntimeError as exc:
            _RENDER_CHECK.append(
                f"Drake's VTK renderer does not work on this machine ({exc}); it renders headless through "
                "EGL: on Debian/Ubuntu, apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0"
            )
    return _RENDER_CHECK[0]


def require_rendering(camera_params) -> None:
    """Refuse (InputError, exit 2) a rendered camera on a machine that cannot
    render, before a command writes anything; nothing for a kinematic one."""
    if camera_params.kind == "rendered" and rendering_problem():
        from softarm_drake.errors import InputError

        raise InputError(f"camera: !Rendered: {rendering_problem()}")


def perception_properties(rgba, label: int = 1) -> PerceptionProperties:
    props = PerceptionProperties()
    props.AddProperty("phong", "diffuse", Rgba(*rgba) if not isinstance(rgba, Rgba) else rgba)
    props.AddProperty("label", "id", RenderLabel(label))
    return props


def camera_info(cal: CameraCalibration) -> CameraInfo:
    return CameraInfo(cal.width, cal.height, cal.fx, cal.fy, cal.cx + 0.5, cal.cy + 0.5)


def make_rgbd_sensor(scene_graph, cal: CameraCalibration) -> RgbdSensor:
    """An ``RgbdSensor`` at ``cal``'s pose in the world (frame A)."""
    core = RenderCameraCore(RENDERER, camera_info(cal), ClippingRange(0.02, 10.0), RigidTransform())
    return RgbdSensor(
        parent_id=scene_graph.world_frame_id(),
        X_PB=RigidTransform(RotationMatrix(cal.R_AC), cal.p_AC),
        color_camera=ColorRenderCamera(core, False),
        depth_camera=DepthRenderCamera(core, DepthRange(0.02, 10.0)),
    )


def add_cameras(builder, scene_graph, cals: list[CameraCalibration]) -> list[RgbdSensor]:
    """One ``RgbdSensor`` per camera, named ``camera_<name>``, on ``scene_graph``'s queries."""
    add_renderer(scene_graph, cameras=len(cals))
    sensors = []
    for cal in cals:
        sensor = builder.AddNamedSystem(f"camera_{cal.name}", make_rgbd_sensor(scene_graph, cal))
        builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
        sensors.append(sensor)
    return sensors


def distortion_maps(cal: CameraCalibration):
    """``cv2.remap`` maps taking a pinhole image (``cal.K`` without skew) to what
    ``cal``'s lens gives: for every distorted pixel, where its ray meets
    the pinhole image. None for a distortion-free camera."""
    if not cal.distorted:
        return None
    import cv2

    u, v = np.meshgrid(np.arange(cal.width, dtype=np.float64), np.arange(cal.height, dtype=np.float64))
    px = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
    xy = cv2.undistortPoints(px, cal.K, cal.dist, None, None, None, crit).reshape(-1, 2)
    mx = (cal.fx * xy[:, 0] + cal.cx).reshape(cal.height, cal.width)
    my = (cal.fy * xy[:, 1] + cal.cy).reshape(cal.height, cal.width)
    return mx.astype(np.float32), my.astype(np.float32)


def distort(rgb: np.ndarray, maps) -> np.ndarray:
    if maps is None:
        return rgb
    import cv2

    return cv2.remap(rgb, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
