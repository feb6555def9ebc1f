"""Validity checkers for tip points and motions (``docs/planning.md``).

:class:`AnalyticChecker` is the fast, compiled, vectorised implementation
(:mod:`softarm_drake.planning.kernel`). :class:`DrakeChecker` answers the
geometric part with Drake's SceneGraph: the alert regions as anchored
``Box`` geometries and PEA1's and PEA2's central axes as chains of capsules
of negligible radius (SceneGraph shapes have fixed sizes, so each axis is
``segments`` overlapping capsules that together cover exactly [0, l] for any
l in the planning box), queried for point-pair penetrations. Alert regions
are open (touching the border is allowed): an axis collides only if it is
inside deeper than the capsule radius plus ``kernel.BORDER_TOLERANCE_M``.
The reachable workspace is not geometry: both checkers use the same function
for it. A test runs 10,000 random points per scene through both.
"""

import math

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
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

from softarm_drake.arm.params import derive_model
from softarm_drake.planning import kernel
from softarm_drake.planning.scene import Scene


class AnalyticChecker:
    """Compiled checker; counts the point checks it performs."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.model = derive_model(scene.arm)
        self.bmin, self.bmax = (np.ascontiguousarray(b) for b in scene.expanded_boxes())
        self.reach = kernel.reach_parameters(self.model, scene.max_pressure_pa)
        self.resolution = float(scene.motion_resolution_m)
        self.lo = np.asarray(scene.bounds_min, dtype=float)
        self.hi = np.asarray(scene.bounds_max, dtype=float)
        self.checks = 0

    def status(self, points) -> np.ndarray:
        """Validity codes (N,) of tip points (N, 3); see kernel.REASONS."""
        pts = np.ascontiguousarray(np.atleast_2d(np.asarray(points, dtype=float)))
        self.checks += len(pts)
        codes = kernel.points_status(pts, self.bmin, self.bmax, self.reach)
        outside = np.any((pts < self.lo - 1e-12) | (pts > self.hi + 1e-12), axis=1)
        return np.where((codes == kernel.VALID) & outside, kernel.OUT_OF_BOUNDS, codes)

    def collision_status(self, points) -> np.ndarray:
        """Geometric codes only (0, IN_OBSTACLE, PEA1_HIT, PEA2_HIT; -1 if z <= 0)."""
        pts = np.ascontiguousarray(np.atleast_2d(np.asarray(points, dtype=float)))
        return kernel.collisions_status(pts, self.bmin, self.bmax)

    def is_valid(self, point) -> bool:
        return bool(self.status(point)[0] == kernel.VALID)

    def motion_status(self, a, b) -> int:
        """Validity code of the straight tip motion a -> b."""
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        if np.any(self.status(np.array([a, b])) == kernel.OUT_OF_BOUNDS):
            return kernel.OUT_OF_BOUNDS
        code, n = kernel.motion_status(*a, *b, self.resolution, self.bmin, self.bmax, self.reach)
        self.checks += n
        return int(code)

    def path_status(self, waypoints) -> tuple[int, int]:
        """(code, index of the first bad segment or -1) for a polyline."""
        w = np.asarray(waypoints, dtype=float)
        for i in range(len(w) - 1):
            code = self.motion_status(w[i], w[i + 1])
            if code != kernel.VALID:
                return code, i
        if len(w) == 1:
            code = int(self.status(w)[0])
            return code, (-1 if code == kernel.VALID else 0)
        return kernel.VALID, -1


def _axis_chain(scene_graph, source, label, segments, seg_len, radius):
    frames = []
    for i in range(segments):
        frame = scene_graph.RegisterFrame(source, GeometryFrame(f"{label}_{i}"))
        gid = scene_graph.RegisterGeometry(
            source,
            frame,
            GeometryInstance(RigidTransform(), Capsule(radius, seg_len), f"{label}_{i}"),
        )
        scene_graph.AssignRole(source, gid, ProximityProperties())
        frames.append((frame, gid))
    return frames


class DrakeChecker:
    """Geometric validity with SceneGraph queries (see module docstring)."""

    def __init__(self, scene: Scene, *, segments: int = 4, radius: float = 1e-7):
        self.scene = scene
        self.segments = segments
        # The chains cover PEA lengths up to l_max, a little past full
        # extension: longer axes belong to unreachable tips (refused by the
        # shared workspace test in either checker). seg_len <= the shortest
        # PEA in the planning box keeps the chain inside [0, l].
        self.l_max = 1.05 * scene.arm.full_length_m
        self.seg_len = self.l_max / segments
        self.l_min = self.seg_len
        self.radius = radius
        sg = SceneGraph()
        source = sg.RegisterSource("planning")
        self._sg, self._source = sg, source
        mins, maxs = scene.expanded_boxes()
        for k, (mn, mx) in enumerate(zip(mins, maxs, strict=True)):
            gid = sg.RegisterAnchoredGeometry(
                source,
                GeometryInstance(RigidTransform((mn + mx) / 2), Box(*(mx - mn)), f"alert_{k}"),
            )
            sg.AssignRole(source, gid, ProximityProperties())
        self._pea1 = _axis_chain(sg, source, "pea1_axis", segments, self.seg_len, radius)
        self._pea2 = _axis_chain(sg, source, "pea2_axis", segments, self.seg_len, radius)
        arm_ids = [gid for _, gid in self._pea1 + self._pea2]
        sg.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(GeometrySet(arm_ids)))
        self._context = sg.CreateDefaultContext()
        self._query_port = sg.get_query_output_port()
        self._frames = [frame for frame, _ in self._pea1 + self._pea2]
        fixed = sg.get_source_pose_port(source).FixValue(self._context, AbstractValue.Make(FramePoseVector()))
        self._fixed = fixed
        self.checks = 0

    def _set_tip(self, tip) -> None:
        x, y, z = (float(v) for v in tip)
        l = (x * x + y * y + z * z) / (2 * z)
        dx, dy, dz = x / l, y / l, (z - l) / l  # unit vector PBA -> tip
        sin = math.hypot(dx, dy)  # |z x d|
        if sin < 1e-12:
            rot = RotationMatrix()
        else:
            rot = RotationMatrix(AngleAxis(math.atan2(sin, dz), [-dy / sin, dx / sin, 0.0]))
        seg = self.seg_len
        step = (max(l, seg) - seg) / (self.segments - 1)
        fpv = self._fixed.GetMutableData().get_mutable_value()  # marks dependents out of date
        n = self.segments
        for i in range(n):
            s = seg / 2 + i * step
            fpv.set_value(self._frames[i], RigidTransform([0.0, 0.0, s]))
            fpv.set_value(self._frames[n + i], RigidTransform(rot, [s * dx, s * dy, l + s * dz]))

    def collides(self, tip) -> bool:
        """Do PEA1's or PEA2's axes (tip included) enter an alert region?"""
        self.checks += 1
        self._set_tip(tip)
        query = self._query_port.Eval(self._context)
        if not query.HasCollisions():
            return False
        depth = self.radius + kernel.BORDER_TOLERANCE_M
        return any(p.depth > depth for p in query.ComputePointPairPenetration())

    def collision_status(self, points) -> np.ndarray:
        """1 where :meth:`collides`, 0 where not, -1 where the chains do not
        apply (z <= 0, or a PEA length outside [l_min, l_max]: unreachable)."""
        out = np.empty(len(points), dtype=np.int8)
        for i, p in enumerate(np.asarray(points, dtype=float)):
            l = (p[0] ** 2 + p[1] ** 2 + p[2] ** 2) / (2 * p[2]) if p[2] > 0 else np.inf
            if not self.l_min <= l <= self.l_max:
                out[i] = -1
            else:
                out[i] = 1 if self.collides(p) else 0
        return out


def random_points(scene: Scene, n: int, seed: int = 0) -> np.ndarray:
    """Uniform random tips in the scene's planning box."""
    rng = np.random.default_rng(seed)
    lo = np.asarray(scene.bounds_min, dtype=float)
    hi = np.asarray(scene.bounds_max, dtype=float)
    return lo + rng.random((n, 3)) * (hi - lo)
