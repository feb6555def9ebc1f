"""The arm's body in SceneGraph: PEA1, PBA, PEA2 and the tip ball (``docs/model.md``).

SceneGraph shapes have fixed sizes, but the PEAs change length. Each PEA is
therefore ``segments`` overlapping cylinders of length ``full_length / K``
spread so that together they cover exactly [0, l] along the axis for any l
between rest and full extension: the union is a cylinder of the arm's width
and current length, so Meshcat shows it and proximity queries see it as one.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Cylinder,
    FramePoseVector,
    GeometryFrame,
    GeometryInstance,
    IllustrationProperties,
    MakePhongIllustrationProperties,
    PerceptionProperties,
    ProximityProperties,
    RenderLabel,
    Rgba,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from softarm_drake.arm import kinematics
from softarm_drake.arm.params import ArmParams

PEA_COLOR = Rgba(0.85, 0.85, 0.82, 1.0)
PBA_COLOR = Rgba(0.2, 0.45, 0.85, 1.0)
TIP_COLOR = Rgba(1.0, 0.85, 0.0, 1.0)


def segment_centres(l: float, full_length: float, segments: int) -> np.ndarray:
    """Distances along a PEA's axis of its cylinders' centres."""
    seg = full_length / segments
    return seg / 2 + np.arange(segments) * (max(l, seg) - seg) / max(segments - 1, 1)


def pea2_rotation(beta) -> RotationMatrix:
    """Rotation taking +z (a cylinder's axis) to PEA2's direction."""
    bx, by = float(beta[0]), float(beta[1])
    theta = np.hypot(bx, by)
    if theta < 1e-12:
        return RotationMatrix()
    from pydrake.common.eigen_geometry import AngleAxis

    return RotationMatrix(AngleAxis(theta, [-by / theta, bx / theta, 0.0]))


def body_poses(config, params: ArmParams, segments: int):
    """World poses of every body geometry for configuration (l, bx, by).

    PEA2's cylinders stop one ball radius short of the tip: the yellow ball
    (centred on the tip) is PEA2's end cap, as on the real arm."""
    l, bx, by = (float(v) for v in config)
    poses = []
    for s in segment_centres(l, params.full_length_m, segments):
        poses.append(RigidTransform([0.0, 0.0, s]))
    rot = pea2_rotation([bx, by])
    d = kinematics.pea2_direction(np.array([bx, by]))
    pba = np.array([0.0, 0.0, l])
    for s in segment_centres(l - params.tip_ball_radius_m, params.full_length_m, segments):
        poses.append(RigidTransform(rot, pba + s * d))
    poses.append(RigidTransform(pba))
    poses.append(RigidTransform(pba + l * d))
    return poses


class ArmGeometry(LeafSystem):
    """Poses the arm's body in SceneGraph from its configuration.

    .. pydrake_system::

        name: ArmGeometry
        input_ports:
        - configuration
        output_ports:
        - geometry_pose

    - ``configuration`` (3): PEA length l (m), bending beta_x, beta_y (rad).
    - ``geometry_pose``: FramePoseVector for the registered frames; connect to
      ``scene_graph.get_source_pose_port(source_id)``.

    Geometry names: ``pea1_k``, ``pea2_k`` (cylinders), ``pba`` (sphere),
    ``tip_ball`` (sphere); all with proximity, illustration and
    perception roles (a rendered camera sees the arm and its yellow ball).
    """

    def __init__(self, *, params: ArmParams, scene_graph, segments: int = 10, name="arm"):
        super().__init__()
        self._params = params
        self._k = int(segments)
        self._sg = scene_graph
        self._source = scene_graph.RegisterSource(name)
        self._frames = []
        self.geometry_ids = {}
        radius = params.outer_width_m / 2
        seg_len = params.full_length_m / self._k

        def add(label, shape, color):
            frame = scene_graph.RegisterFrame(self._source, GeometryFrame(label))
            gid = scene_graph.RegisterGeometry(
                self._source, frame, GeometryInstance(RigidTransform(), shape, label)
            )
            scene_graph.AssignRole(self._source, gid, ProximityProperties())
            props: IllustrationProperties = MakePhongIllustrationProperties(color.rgba)
            scene_graph.AssignRole(self._source, gid, props)
            seen = PerceptionProperties()  # what a rendering camera sees
            seen.AddProperty("phong", "diffuse", color)
            seen.AddProperty("label", "id", RenderLabel(len(self._frames) + 1))
            scene_graph.AssignRole(self._source, gid, seen)
            self._frames.append(frame)
            self.geometry_ids[label] = gid

        for i in range(self._k):
            add(f"pea1_{i}", Cylinder(radius, seg_len), PEA_COLOR)
        for i in range(self._k):
            add(f"pea2_{i}", Cylinder(radius, seg_len), PEA_COLOR)
        add("pba", Sphere(params.pba_radius_m), PBA_COLOR)
        add("tip_ball", Sphere(params.tip_ball_radius_m), TIP_COLOR)
        self._config = self.DeclareVectorInputPort("configuration", 3)
        self.DeclareAbstractOutputPort(
            "geometry_pose", lambda: AbstractValue.Make(FramePoseVector()), self._calc_poses
        )

    @property
    def source_id(self):
        return self._source

    def _calc_poses(self, context, output):
        poses = body_poses(self._config.Eval(context), self._params, self._k)
        fpv = output.get_mutable_value()
        fpv.clear()
        for frame, pose in zip(self._frames, poses, strict=True):
            fpv.set_value(frame, pose)


def add_arm_geometry(builder, *, params: ArmParams, scene_graph, segments: int = 10) -> ArmGeometry:
    """Add an :class:`ArmGeometry` named ``arm_geometry`` and connect it to SceneGraph."""
    geom = builder.AddNamedSystem(
        "arm_geometry", ArmGeometry(params=params, scene_graph=scene_graph, segments=segments)
    )
    builder.Connect(geom.get_output_port(), scene_graph.get_source_pose_port(geom.source_id))
    return geom
