"""Clearance of a planned path with Drake geometry queries.

``min_clearance_m`` of a path is the least distance, over the path sampled
at the scene's motion resolution, between the arm's central axes (PEA1 and
PEA2, the tip included) and the *real* (unexpanded) obstacles; a valid path
keeps it at least ``alert_margin``. The arm body's own clearance is that
minus half its width. Queries: SceneGraph signed distances between capsules
of negligible radius (the axes) and the obstacles' shapes (every part of
:mod:`softarm_drake.planning.obstacles`).
"""

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Capsule,
    CollisionFilterDeclaration,
    FramePoseVector,
    GeometryFrame,
    GeometryInstance,
    GeometrySet,
    ProximityProperties,
    SceneGraph,
)
from pydrake.math import RigidTransform, RotationMatrix

from softarm_drake.planning.grid_astar import densify


class ClearanceQuery:
    """Distances from the arm's axes to the real obstacles of a scene."""

    def __init__(self, scene, radius: float = 1e-7):
        self.scene = scene
        sg = SceneGraph()
        src = sg.RegisterSource("clearance")
        self._obstacle_ids = []
        for k, part in enumerate(scene.parts()):
            gid = sg.RegisterAnchoredGeometry(src, GeometryInstance(part.X_AG, part.shape, f"obstacle_{k}"))
            sg.AssignRole(src, gid, ProximityProperties())
            self._obstacle_ids.append(gid)
        self._frames, arm_ids = [], []
        for label in ("pea1_axis", "pea2_axis"):
            frame = sg.RegisterFrame(src, GeometryFrame(label))
            gid = sg.RegisterGeometry(
                src, frame, GeometryInstance(RigidTransform(), Capsule(radius, 1.0), label)
            )
            sg.AssignRole(src, gid, ProximityProperties())
            self._frames.append(frame)
            arm_ids.append(gid)
        sg.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(arm_ids)))
        self._sg = sg
        self._context = sg.CreateDefaultContext()
        self._fixed = sg.get_source_pose_port(src).FixValue(
            self._context, AbstractValue.Make(FramePoseVector())
        )
        self._capsule_ids = arm_ids
        self._obstacle_set = set(self._obstacle_ids)
        self._src = src

    def _pose(self, tip):
        """Reshape the two axis capsules to the configuration of ``tip``."""
        x, y, z = (float(v) for v in tip)
        l = (x * x + y * y + z * z) / (2 * z)
        pba = np.array([0.0, 0.0, l])
        d = (np.array([x, y, z]) - pba) / l
        sin = float(np.hypot(d[0], d[1]))
        rot = (
            RotationMatrix()
            if sin < 1e-12
            else RotationMatrix(AngleAxis(float(np.arctan2(sin, d[2])), [-d[1] / sin, d[0] / sin, 0.0]))
        )
        for gid, length in zip(self._capsule_ids, (l, l), strict=True):
            self._sg.ChangeShape(self._context, self._src, gid, Capsule(1e-7, length))
        fpv = self._fixed.GetMutableData().get_mutable_value()
        fpv.set_value(self._frames[0], RigidTransform([0.0, 0.0, l / 2]))
        fpv.set_value(self._frames[1], RigidTransform(rot, pba + d * l / 2))

    def clearance(self, tip) -> float:
        """Least distance from the axes at ``tip`` to any obstacle (inf if none)."""
        if not self._obstacle_ids:
            return float("inf")
        self._pose(tip)
        query = self._sg.get_query_output_port().Eval(self._context)
        pairs = query.ComputeSignedDistancePairwiseClosestPoints(max_distance=10.0)
        # ChangeShape re-registers the capsules, so rely on ids, not filters.
        obstacles = self._obstacle_set
        return min(
            (p.distance for p in pairs if (p.id_A in obstacles) != (p.id_B in obstacles)),
            default=float("inf"),
        )

    def path_clearance(self, waypoints) -> float:
        """Least clearance along the polyline, sampled at the motion resolution."""
        w = np.asarray(waypoints, dtype=float)
        if len(w) == 0:
            return float("nan")
        pts = densify(w, self.scene.motion_resolution_m) if len(w) > 1 else w
        return min(self.clearance(p) for p in pts)
