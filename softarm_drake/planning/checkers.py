"""Validity checkers for tip points and motions (``docs/planning.md``).

Both answer the same question with the same codes (:data:`kernel.REASONS`):
is the tip, PEA1's central axis and PEA2's central axis (mount -> (0, 0, l)
-> tip) clear of every alert region, is the tip in the reachable workspace
and in the planning box, and is a straight motion valid at tip steps of at
most ``motion_resolution_m``.

* :class:`AnalyticChecker`: the compiled kernel
  (:mod:`softarm_drake.planning.kernel`): expanded boxes, spheres and
  capsules, exact, millions of points per second.
* :class:`DrakeChecker`: SceneGraph signed-distance queries against every
  shape Drake knows (boxes posed anyhow, cylinders, ellipsoids, convex
  meshes, models' collision geometry). SceneGraph shapes have fixed sizes,
  so each axis is a chain of ``n`` capsules of negligible radius and length
  ``l_lo`` (the shortest PEA in the workspace): the first starts at the
  axis's start, the last ends at its end, the rest are spread evenly, so for
  any l in [l_lo, l_hi] they cover exactly [0, l]. PEA1's first capsule
  is the same for every tip and is queried once. A sphere of negligible
  radius at the tip gives ``IN_OBSTACLE``.

  Speed: tips are checked in batches. ``batch`` copies of the arm's moving
  capsules are registered once; a batch poses them all and answers with one
  ``QueryObject`` and one ``ComputeSignedDistancePairwiseClosestPoints``
  (bounded by the largest margin, so the broad phase culls far pairs).
  Before that, a compiled test skips tips whose axes stay outside every
  alert region's bounding sphere (exact culling). Tips whose PEA length is
  outside [l_lo, l_hi] are outside the workspace (the shared workspace test
  says why) and need no geometry.

:func:`make_checker` picks one: ``auto`` is analytic when every part is a
box, sphere or capsule the kernel covers, Drake otherwise. A test runs
10,000 random points per scene through both.
"""

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Capsule,
    FramePoseVector,
    GeometryFrame,
    GeometryInstance,
    ProximityProperties,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix

from softarm_drake.arm import correction, kinematics
from softarm_drake.arm.params import derive_model
from softarm_drake.errors import InputError
from softarm_drake.planning import kernel
from softarm_drake.planning.obstacles import analytic_arrays, analytic_uncovered
from softarm_drake.planning.scene import Scene

CHECKERS = ("auto", "analytic", "drake")
_NO_BOX = np.zeros((0, 3))
_NO_CAPSULE = np.zeros((0, kernel.SHAPE_COLUMNS))


class _Checker:
    """What both checkers share: the workspace, the planning box, motions."""

    kind = ""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.model = derive_model(scene.arm)
        self.reach = kernel.reach_parameters(self.model, scene.max_pressure_pa)
        self.resolution = float(scene.motion_resolution_m)
        self.lo = np.asarray(scene.bounds_min, dtype=float)
        self.hi = np.asarray(scene.bounds_max, dtype=float)
        self.checks = 0

    def _bounded(self, pts, codes) -> np.ndarray:
        outside = np.any((pts < self.lo - 1e-12) | (pts > self.hi + 1e-12), axis=1)
        return np.where((codes == kernel.VALID) & outside, kernel.OUT_OF_BOUNDS, codes).astype(np.int8)

    def is_valid(self, point) -> bool:
        return bool(self.status(point)[0] == kernel.VALID)

    def motion_samples(self, a, b) -> np.ndarray:
        """The tip points a motion is checked at (a and b included)."""
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        steps = max(1, int(math.ceil(float(np.linalg.norm(b - a)) / self.resolution - 1e-9)))
        t = np.arange(steps + 1) / steps
        return a + t[:, None] * (b - a)

    def motions_status(self, a, b) -> np.ndarray:
        """Codes (M,) of the motions a[i] -> b[i], all sampled points in one call."""
        samples = [self.motion_samples(p, q) for p, q in zip(a, b, strict=True)]
        if not samples:
            return np.zeros(0, dtype=np.int8)
        codes = self.status(np.vstack(samples))
        out = np.empty(len(samples), dtype=np.int8)
        start = 0
        for i, s in enumerate(samples):
            c = codes[start : start + len(s)]
            bad = np.flatnonzero(c != kernel.VALID)
            out[i] = c[bad[0]] if len(bad) else kernel.VALID
            start += len(s)
        return out

    def motion_status(self, a, b) -> int:
        """Validity code of the straight tip motion a -> b."""
        return int(self.motions_status([a], [b])[0])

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


class AnalyticChecker(_Checker):
    """Compiled checker; counts the point checks it performs. Covers
    ``{min, max}`` boxes, spheres and capsules (ValueError otherwise)."""

    kind = "analytic"

    def __init__(self, scene: Scene):
        super().__init__(scene)
        self.bmin, self.bmax, self.caps = analytic_arrays(scene.parts())

    def status(self, points) -> np.ndarray:
        """Validity codes (N,) of tip points (N, 3); see kernel.REASONS."""
        pts = np.ascontiguousarray(np.atleast_2d(np.asarray(points, dtype=float)))
        self.checks += len(pts)
        return self._bounded(pts, kernel.points_status(pts, self.bmin, self.bmax, self.caps, self.reach))

    def collision_status(self, points) -> np.ndarray:
        """Geometric codes only (0, IN_OBSTACLE, PEA1_HIT, PEA2_HIT; -1 if z <= 0)."""
        pts = np.ascontiguousarray(np.atleast_2d(np.asarray(points, dtype=float)))
        return kernel.collisions_status(pts, self.bmin, self.bmax, self.caps)

    def motion_status(self, a, b) -> int:
        """Validity code of the straight tip motion a -> b (the tip segment exactly)."""
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        if np.any(self.status(np.array([a, b])) == kernel.OUT_OF_BOUNDS):
            return kernel.OUT_OF_BOUNDS
        code, n = kernel.motion_status(*a, *b, self.resolution, self.bmin, self.bmax, self.caps, self.reach)
        self.checks += n
        return int(code)

    def motions_status(self, a, b) -> np.ndarray:
        return np.array([self.motion_status(p, q) for p, q in zip(a, b, strict=True)], dtype=np.int8)


def pea_length_range(reach) -> tuple[float, float]:
    """(shortest, longest) PEA length of a reachable configuration. The
    elongation load depends on l alone, so the on-axis tips (0, 0, l) bound
    it; found by bisection on the shared workspace test."""

    def ok(l):  # straight: tip at z = 2 l (the reduced model's own tip: no correction)
        return kernel.physical_reach_status(0.0, 0.0, 2.0 * l, reach) == kernel.VALID

    ls = np.linspace(1e-3, 5.0, 5000)
    axis = np.column_stack([np.zeros((len(ls), 2)), 2.0 * ls])
    good = np.flatnonzero(kernel.physical_points_status(axis, reach) == kernel.VALID)
    if len(good) == 0:
        raise InputError("the arm reaches no tip on its own axis: check the arm parameters")

    def edge(inside, outside):
        for _ in range(60):
            mid = 0.5 * (inside + outside)
            inside, outside = (mid, outside) if ok(mid) else (inside, mid)
        return inside

    lo = edge(ls[good[0]], ls[good[0] - 1]) if good[0] > 0 else ls[0]
    hi = edge(ls[good[-1]], ls[good[-1] + 1]) if good[-1] + 1 < len(ls) else ls[-1]
    return float(lo), float(hi)


def axis_length_bounds(lo, hi) -> tuple[float, float]:
    """(least, greatest) eq. 6 PEA length |p|² / 2 z of a tip p in the
    planning box [lo, hi] (z > 0): at least z_min / 2 (the minimum over z of
    (r² + z²) / 2 z, r = |(x, y)|, is at z = r), at most the largest over
    the box's corners (convex in z, growing with r)."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return 0.5 * float(lo[2]), float(np.max(np.sum(corners**2, axis=1) / (2 * corners[:, 2])))


def corrected_axis_lengths(c, l_lo: float, l_hi: float, reach, box_lo, box_hi) -> tuple[float, float]:
    """The range of the eq. 6 PEA lengths (|tip|² / 2 z) of the corrected
    tips of every *reachable* configuration (PEA length in [l_lo, l_hi], a
    bend up to what the pressure limits allow: the workspace test of
    ``reach`` on the configuration's own tip; a 200 x 901 grid of length
    and bend up to 90°, the correction being axisymmetric, each length's
    reachable bends extended by one grid step past their edge), together
    with [l_lo, l_hi], within :func:`axis_length_bounds` of the planning
    box [box_lo, box_hi] (a tip outside it is never checked for
    collisions: it is out of bounds): the axes the checkers draw through a
    reachable tip of an arm with a learnt correction have these lengths.
    Beyond the bends it was fitted on, a correction's polynomial grows
    without bound (the Cosserat rod's, on the paper's arm at 90°, to axes
    2 km long, and a Drake checker of thousands of capsules a tip)."""
    l = np.linspace(l_lo, l_hi, 200)
    theta = np.linspace(0.0, np.pi / 2, 901)
    ll, tt = np.meshgrid(l, theta, indexing="ij")
    own = kinematics.tip_from_config(ll.ravel(), np.stack([tt.ravel(), np.zeros(tt.size)], axis=-1))
    ok = (kernel.physical_points_status(np.ascontiguousarray(own), reach) == kernel.VALID).reshape(ll.shape)
    ok |= np.c_[np.zeros((len(l), 1), bool), ok[:, :-1]]  # one step past each length's edge
    tip = correction.tip(c, ll[ok], np.stack([tt[ok], np.zeros(int(ok.sum()))], axis=-1))
    tip = tip[tip[:, 2] > 0]
    axis = np.sum(tip**2, axis=1) / (2 * tip[:, 2])
    least, greatest = axis_length_bounds(box_lo, box_hi)
    lo = min(l_lo, float(axis.min())) if len(axis) else l_lo
    hi = max(l_hi, float(axis.max())) if len(axis) else l_hi
    # within the box's range, but never inside the physics' own [l_lo, l_hi]
    return float(max(lo, min(least, l_lo))), float(min(hi, max(greatest, l_hi)))


def _rotations_z_to(d) -> np.ndarray:
    """Rotation matrices (N, 3, 3) taking +z to the unit vectors d (N, 3)
    about z x d (Rodrigues)."""
    n = len(d)
    c = d[:, 2]
    vx, vy = -d[:, 1], d[:, 0]
    k = 1.0 / np.maximum(1.0 + c, 1e-12)
    R = np.empty((n, 3, 3))
    R[:, 0, 0] = 1 - k * vy * vy
    R[:, 0, 1] = k * vx * vy
    R[:, 0, 2] = vy
    R[:, 1, 0] = k * vx * vy
    R[:, 1, 1] = 1 - k * vx * vx
    R[:, 1, 2] = -vx
    R[:, 2, 0] = -vy
    R[:, 2, 1] = vx
    R[:, 2, 2] = 1 - k * (vx * vx + vy * vy)
    flip = c < -1 + 1e-9
    R[flip] = np.diag([1.0, -1.0, -1.0])
    return R


class DrakeChecker(_Checker):
    """Geometric validity with batched SceneGraph queries (module docstring)."""

    kind = "drake"

    def __init__(self, scene: Scene, *, batch: int = 128, radius: float = 1e-7):
        super().__init__(scene)
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        self.parts = scene.parts()
        self.radius = radius
        l_lo, l_hi = pea_length_range(self.reach)
        if correction.active(scene.arm.tip_correction):  # the axes run through the corrected tip
            l_lo, l_hi = corrected_axis_lengths(
                scene.arm.tip_correction, l_lo, l_hi, self.reach, scene.bounds_min, scene.bounds_max
            )
        self.l_lo, self.l_hi = 0.999 * l_lo, 1.001 * l_hi
        self.seg = self.l_lo
        self.n_caps = max(2, math.ceil(self.l_hi / self.seg - 1e-12))
        self.batch = batch
        sg = SceneGraph()
        source = sg.RegisterSource("planning")
        self._part_ids, spheres = [], []
        self._part_threshold = []  # a piece hits when its distance is below this
        for k, part in enumerate(self.parts):
            shape = part.alert_shape if part.alert_shape is not None else part.shape
            gid = sg.RegisterAnchoredGeometry(source, GeometryInstance(part.X_AG, shape, f"alert_{k}"))
            sg.AssignRole(source, gid, ProximityProperties())
            self._part_ids.append(gid)
            self._part_threshold.append(part.margin - radius - kernel.BORDER_TOLERANCE_M)
            spheres.append([*part.centre, *part.centre, part.alert_radius])
        self._spheres = np.ascontiguousarray(np.reshape(spheres, (-1, 7)), dtype=float)

        def add(label, shape, frame=None, X_FG=None):
            if frame is None:
                frame = sg.RegisterFrame(source, GeometryFrame(label))
            gid = sg.RegisterGeometry(source, frame, GeometryInstance(X_FG or RigidTransform(), shape, label))
            sg.AssignRole(source, gid, ProximityProperties())
            return frame, gid

        capsule = Capsule(radius, self.seg)
        self._base_frame, base_id = add("pea1_base", capsule)
        # per slot: pieces [tip, PEA1 capsules 1.., PEA2 capsules 0..] (kernel.near_pairs)
        self._piece_code = [kernel.IN_OBSTACLE] + [kernel.PEA1_HIT] * (self.n_caps - 1)
        self._piece_code += [kernel.PEA2_HIT] * self.n_caps
        self._pea1, self._pea2, self._pieces = [], [], []
        for j in range(batch):
            pea1 = [add(f"pea1_{j}_{i}", capsule) for i in range(1, self.n_caps)]
            pea2 = [add(f"pea2_{j}_{i}", capsule) for i in range(self.n_caps)]
            _, tip_id = add(f"tip_{j}", Sphere(radius), pea2[-1][0], RigidTransform([0.0, 0.0, self.seg / 2]))
            self._pea1.append([f for f, _ in pea1])
            self._pea2.append([f for f, _ in pea2])
            self._pieces.append([tip_id] + [g for _, g in pea1] + [g for _, g in pea2])
        self._sg = sg
        self._context = sg.CreateDefaultContext()
        self._query_port = sg.get_query_output_port()
        self._fixed = sg.get_source_pose_port(source).FixValue(
            self._context, AbstractValue.Make(FramePoseVector())
        )
        fpv = self._poses()
        for frames in self._pea1 + self._pea2:
            for f in frames:
                fpv.set_value(f, RigidTransform())
        fpv.set_value(self._base_frame, RigidTransform([0.0, 0.0, self.seg / 2]))
        self.queries = 0  # QueryObject evaluations
        self.culled = 0  # tips answered without a query
        query = self._query_port.Eval(self._context)
        self._base_code = kernel.VALID  # PEA1's first capsule: the same for every tip
        for gid, thr in zip(self._part_ids, self._part_threshold, strict=True):
            if query.ComputeSignedDistancePairClosestPoints(base_id, gid).distance < thr:
                self._base_code = kernel.PEA1_HIT

    def _poses(self) -> FramePoseVector:
        return self._fixed.GetMutableData().get_mutable_value()  # marks dependents out of date

    def _query_batch(self, tips: np.ndarray) -> np.ndarray:
        """Geometric codes of up to ``batch`` tips that need a query: pose
        their pieces, then one QueryObject answers every (piece, part) pair
        the compiled culling left, in precedence order (the first hit of a
        tip is its code)."""
        n = len(tips)
        pairs = kernel.near_pairs(tips, self._spheres, self.seg, self.n_caps)
        codes = np.zeros(n, dtype=np.int8)
        if len(pairs) == 0:
            return codes
        x, y, z = tips[:, 0], tips[:, 1], tips[:, 2]
        l = (x * x + y * y + z * z) / (2 * z)
        d = (tips - np.column_stack([np.zeros(n), np.zeros(n), l])) / l[:, None]
        R = _rotations_z_to(d)
        seg, m = self.seg, self.n_caps
        s = seg / 2 + np.arange(m)[None, :] * ((l - seg) / (m - 1))[:, None]  # (n, m) capsule centres
        # capsule centres in A: PEA1 along z, PEA2 from (0, 0, l) along d (numpy rows: the
        # fastest argument for RigidTransform)
        p1 = np.zeros((n, m, 3))
        p1[:, :, 2] = s
        p2 = s[:, :, None] * d[:, None, :]
        p2[:, :, 2] += l[:, None]
        fpv, identity = self._poses(), RotationMatrix()
        for j in dict.fromkeys(pairs[:, 0].tolist()):  # the tips with pairs, in order
            p1j, p2j = p1[j], p2[j]
            for i, frame in enumerate(self._pea1[j], start=1):
                fpv.set_value(frame, RigidTransform(identity, p1j[i]))
            rot = RotationMatrix(R[j])
            for i, frame in enumerate(self._pea2[j]):
                fpv.set_value(frame, RigidTransform(rot, p2j[i]))
        self.queries += 1
        query = self._query_port.Eval(self._context)
        pieces, parts, code_of, thr = self._pieces, self._part_ids, self._piece_code, self._part_threshold
        hit = [0] * n
        for j, piece, k in pairs.tolist():
            if hit[j]:
                continue  # a hit of higher precedence already
            if query.ComputeSignedDistancePairClosestPoints(pieces[j][piece], parts[k]).distance < thr[k]:
                hit[j] = code_of[piece]
        codes[:] = hit
        return codes

    def collision_status(self, points) -> np.ndarray:
        """Geometric codes (0, IN_OBSTACLE, PEA1_HIT, PEA2_HIT), -1 where the
        axes are not modelled (z <= 0 or a PEA length outside the workspace's)."""
        pts = np.ascontiguousarray(np.atleast_2d(np.asarray(points, dtype=float)))
        need = kernel.cull_points(pts, self._spheres, self.l_lo, self.l_hi)
        out = np.where(need < 0, -1, 0).astype(np.int8)
        idx = np.flatnonzero(need == 1)
        self.culled += int(np.count_nonzero(need == 0))
        for start in range(0, len(idx), self.batch):
            chunk = idx[start : start + self.batch]
            out[chunk] = self._query_batch(pts[chunk])
        if self._base_code != kernel.VALID:  # the mount's axis is blocked: every tip, bar a tip inside
            out[(need >= 0) & (out != kernel.IN_OBSTACLE)] = self._base_code
        return out

    def status(self, points) -> np.ndarray:
        """Validity codes (N,) of tip points (N, 3); see kernel.REASONS."""
        pts = np.ascontiguousarray(np.atleast_2d(np.asarray(points, dtype=float)))
        self.checks += len(pts)
        geo = self.collision_status(pts)
        reach = kernel.points_status(pts, _NO_BOX, _NO_BOX, _NO_CAPSULE, self.reach)  # workspace only
        return self._bounded(pts, np.where(geo > 0, geo, reach))


def make_checker(scene: Scene, kind: str = "auto", *, batch: int = 128):
    """The checker ``kind`` (auto | analytic | drake) for ``scene``; auto is
    analytic when the kernel covers every obstacle. InputError when analytic
    is asked for a shape it does not cover. ``batch``: the Drake checker's
    batch size. Every query re-poses all of its slots' geometry, so callers
    that check one state or one motion at a time (OMPL) do better with a
    small batch (32: 70 us a state instead of 140), A* and bulk checks with
    a large one."""
    if kind not in CHECKERS:
        raise InputError(f"unknown checker {kind!r}; choose from {', '.join(CHECKERS)}")
    uncovered = analytic_uncovered(scene.parts())
    if kind == "analytic" and uncovered:
        raise InputError(
            "the analytic checker covers boxes, spheres, capsules and cylinders only; "
            f"use --checker drake (or auto) for {', '.join(uncovered)}"
        )
    if kind == "drake" or (kind == "auto" and uncovered):
        return DrakeChecker(scene, batch=batch)
    return AnalyticChecker(scene)


def random_points(scene: Scene, n: int, seed: int = 0) -> np.ndarray:
    """Uniform random tips in the scene's planning box."""
    rng = np.random.default_rng(seed)
    lo = np.asarray(scene.bounds_min, dtype=float)
    hi = np.asarray(scene.bounds_max, dtype=float)
    return lo + rng.random((n, 3)) * (hi - lo)
