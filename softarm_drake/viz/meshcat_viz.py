"""Meshcat helpers (``docs/architecture.md``): the arm hanging down, target, tip trails and
self-contained HTML recordings.

Frame A has z pointing down; Meshcat's up is +z. We turn the Meshcat root
``/drake`` by pi about x for display only, so the arm hangs down on screen
while every number stays in frame A.

Meshcat listens on localhost unless asked otherwise: Drake's default
(``host='*'``) would expose the viewer on every interface.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import (
    Meshcat,
    MeshcatParams,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Rgba,
    Role,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from softarm_drake.arm.geometry import add_arm_geometry
from softarm_drake.arm.params import ArmParams

TRAIL_COLORS = (
    Rgba(0.1, 0.4, 0.9, 1),
    Rgba(0.9, 0.2, 0.1, 1),
    Rgba(0.1, 0.7, 0.2, 1),
    Rgba(0.6, 0.2, 0.8, 1),
)


def make_meshcat(host: str = "localhost", port: int | None = None, quiet: bool = False) -> Meshcat:
    """A Meshcat server bound to ``host`` (default localhost only). ``quiet``
    skips Drake's "listening" message (for servers that only export HTML)."""
    import logging

    drake_log = logging.getLogger("drake")  # pydrake routes its C++ log here
    previous = drake_log.level
    if quiet:
        drake_log.setLevel(logging.WARNING)
    try:
        meshcat = Meshcat(MeshcatParams(host=host, port=port, show_stats_plot=False))
    finally:
        drake_log.setLevel(previous)
    orient(meshcat)
    return meshcat


def orient(meshcat: Meshcat) -> None:
    """Arm hanging down on screen, the workspace in view."""
    look_at(meshcat, [0.0, 0.0, 0.5], zoom=2.5)


def look_at(meshcat: Meshcat, point_a, zoom: float = 4.0) -> None:
    """Display-only transform of the root ``/drake``: turn frame A by pi about
    x (the arm hangs down), move ``point_a`` to the origin (where Meshcat's
    orbit camera looks) and magnify by ``zoom``. A saved HTML page ignores
    camera commands, so framing is done on the scene; everything under
    ``/drake`` stays in frame A. The view is turned 40 deg about the vertical
    for a three-quarter view."""
    rot = (RotationMatrix.MakeZRotation(np.radians(-40)) @ RotationMatrix.MakeXRotation(np.pi)).matrix()
    m = np.eye(4)
    m[:3, :3] = zoom * rot
    m[:3, 3] = -zoom * rot @ np.asarray(point_a, dtype=float)
    meshcat.SetTransform("/drake", m)
    # The grid and axes would sit at the shifted origin, inside the scene.
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)


def draw_target(meshcat: Meshcat, target, name: str = "target") -> None:
    """A translucent green sphere at the target."""
    meshcat.SetObject(f"/drake/{name}", Sphere(0.012), Rgba(0.1, 0.8, 0.2, 0.5))
    meshcat.SetTransform(f"/drake/{name}", RigidTransform(np.asarray(target, dtype=float)))


def draw_trail(meshcat: Meshcat, points, name: str, color: Rgba, width: float = 4.0) -> None:
    """A polyline through ``points`` (n, 3) in frame A."""
    pts = np.asarray(points, dtype=float)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) >= 2:
        meshcat.SetLine(f"/drake/trails/{name}", pts.T, width, color)


def draw_camera_frusta(meshcat: Meshcat, cameras, depth_m: float = 0.3) -> None:
    """Each camera (:class:`~softarm_drake.vision.camera_file.CameraCalibration`)
    as its view frustum out to ``depth_m`` (the image's corners), a triad
    (C's x red, y green, z blue) and its name's colour, under ``/drake/cameras``."""
    for k, cal in enumerate(cameras):
        corners_px = np.array(
            [[0, 0], [cal.width - 1, 0], [cal.width - 1, cal.height - 1], [0, cal.height - 1]]
        )
        rays = cal.rays(corners_px)
        far = cal.p_AC + depth_m * (rays / rays[:, 2:3]) @ cal.R_AC.T
        starts = np.vstack([np.tile(cal.p_AC, (4, 1)), far])
        ends = np.vstack([far, np.roll(far, -1, axis=0)])
        color = TRAIL_COLORS[k % len(TRAIL_COLORS)]
        path = f"/drake/cameras/{cal.name}"
        meshcat.SetLineSegments(f"{path}/frustum", starts.T, ends.T, 2.0, color)
        triad = (Rgba(1, 0, 0, 1), Rgba(0, 0.7, 0, 1), Rgba(0, 0, 1, 1))
        for name, axis, rgba in zip("xyz", 0.05 * cal.R_AC.T, triad, strict=True):
            meshcat.SetLine(f"{path}/axis_{name}", np.column_stack([cal.p_AC, cal.p_AC + axis]), 3.0, rgba)


def record_html(
    params: ArmParams,
    segments,
    path,
    *,
    target=None,
    publish_period=0.05,
    scene=None,
    planned=None,
    cameras=None,
) -> int:
    """Replay ``segments`` [(label, t (n,), configuration (n, 3), tip (n, 3))]
    back to back and write a self-contained Meshcat HTML to ``path``; a
    planning ``scene`` adds its obstacles and alert regions, ``planned`` the
    planned path, ``cameras`` the cameras' frusta. Returns the file size in bytes."""
    meshcat = make_meshcat("localhost", quiet=True)
    builder = DiagramBuilder()
    scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
    geometry = add_arm_geometry(builder, params=params, scene_graph=scene_graph)
    times, configs = [], []
    offset = 0.0
    for i, (label, t, config, tip) in enumerate(segments):
        times.append(np.asarray(t) + offset)
        configs.append(np.asarray(config))
        draw_trail(meshcat, tip, label, TRAIL_COLORS[i % len(TRAIL_COLORS)])
        offset = times[-1][-1] + 0.5
    t_all = np.concatenate(times)
    c_all = np.concatenate(configs)
    keep = np.concatenate([[True], np.diff(t_all) > 1e-9])
    traj = PiecewisePolynomial.FirstOrderHold(t_all[keep], c_all[keep].T)
    source = builder.AddNamedSystem("replay", TrajectorySource(traj))
    builder.Connect(source.get_output_port(), geometry.GetInputPort("configuration"))
    vis = MeshcatVisualizer.AddToBuilder(
        builder,
        scene_graph,
        meshcat,
        MeshcatVisualizerParams(role=Role.kIllustration, publish_period=publish_period, prefix="arm"),
    )
    if target is not None:
        draw_target(meshcat, target)
    if scene is not None:
        from softarm_drake.planning.viz import show_obstacles

        show_obstacles(meshcat, scene)
    if cameras:
        draw_camera_frusta(meshcat, cameras)
    if planned is not None:
        meshcat.SetLine("/drake/planned", np.asarray(planned, dtype=float).T, 3.0, Rgba(0, 0, 0, 1))
    look_at(
        meshcat,
        [0.0, 0.0, 0.45] if target is None else 0.5 * (np.asarray(target) + [0.0, 0.0, 0.3]),
        zoom=3.0,
    )
    diagram = builder.Build()
    simulator = Simulator(diagram)
    vis.StartRecording()
    simulator.AdvanceTo(float(t_all[-1]))
    vis.StopRecording()
    vis.PublishRecording()
    html = meshcat.StaticHtml()
    from softarm_drake.io.outputs import atomic_write_file

    atomic_write_file(path, html)
    return len(html.encode())
