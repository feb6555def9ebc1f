"""Compiled (numba) validity of tip points and motions, and the grid A*.

This is the *analytic* checker of ``docs/planning.md``. A tip point is invalid when:

* it lies in an alert region, code ``IN_OBSTACLE``: an expanded box
  (``bmin``, ``bmax``) or the distance band of a sphere, capsule, posed box
  or cylinder (``caps`` rows, :data:`SHAPE_COLUMNS`);
* PEA1's central axis, mount -> (0, 0, l), crosses an alert region, ``PEA1_HIT``;
* PEA2's central axis, (0, 0, l) -> tip, crosses one, ``PEA2_HIT``;
  (l from eq. 6; the axes have no radius: the expansion stands for the width)
* it is outside the reachable workspace: no configuration (``NO_SOLUTION``),
  above the rest pose (``NEEDS_VACUUM``) or beyond the pressure bound
  (``OVER_PRESSURE``), with the same elastic laws as the plant
  (:mod:`softarm_drake.arm.elastic`).

Alert regions are open sets: touching the border is allowed (an optimal
path hugs it), entering is not. Numerically, a point or segment counts as
inside only if it is deeper than ``BORDER_TOLERANCE_M`` (1e-9 m), so float
rounding of box corners cannot flip the answer; segment/box tests use the
slab method on the box shrunk by that tolerance (exact).
A motion from a to b is valid when the tip segment misses every alert box
(exact) and the points at tip steps of at most ``resolution`` are valid.

:mod:`softarm_drake.planning.checkers` wraps this for Python callers, and the
Drake checker (SceneGraph queries) is tested to agree with it.
"""

import math

import numpy as np
from numba import njit

from softarm_drake.arm.correction import packed
from softarm_drake.arm.correction_kernel import eq6_polar, eq6_tip, invert_packed
from softarm_drake.arm.elastic import bending_demand, elongation_load, past_onset, stiffened_demand

#: how deep (m) a point must be inside an alert region to count as inside
BORDER_TOLERANCE_M = 1e-9

VALID = 0
NO_SOLUTION = 1
NEEDS_VACUUM = 2
OVER_PRESSURE = 3
IN_OBSTACLE = 4
PEA1_HIT = 5
PEA2_HIT = 6
OUT_OF_BOUNDS = 7

REASONS = {
    VALID: "valid",
    NO_SOLUTION: "outside the workspace: no arm configuration reaches it",
    NEEDS_VACUUM: "outside the workspace: above the rest pose (would need vacuum)",
    OVER_PRESSURE: "outside the workspace: needs more than the pressure bound",
    IN_OBSTACLE: "inside an obstacle's alert region",
    PEA1_HIT: "arm body collides: PEA1's axis crosses an obstacle's alert region",
    PEA2_HIT: "arm body collides: PEA2's axis crosses an obstacle's alert region",
    OUT_OF_BOUNDS: "outside the planning box",
}

#: a rounded-shape row of the kernel (17 numbers): a capsule or sphere
#: (kind 2: segment p0 = [0:3] -> p1 = [3:6]; a sphere has p0 = p1), a box
#: (kind 0) or a cylinder (kind 1, axis z) (R_AO row-major [0:9], centre
#: [9:12], half sizes [12:15]); [15] the kind, [16] the band's distance
#: (alert margin, plus the radius for capsules)
SHAPE_COLUMNS = 17
SHAPE_CAPSULE, SHAPE_BOX, SHAPE_CYLINDER = 2.0, 0.0, 1.0

#: reach parameter vector layout
REACH_FIELDS = (
    "l_fold",
    "p_pre",
    "eps",
    "k_e1",
    "k_e3",
    "g_load_e",
    "k_b1",
    "k_b3",
    "gb_per_length",
    "p_max",
    "neg_tol",
    "stiffening_e",
    "stiffening_b",
    "n_e",
    "e_full",
    "onset_e",
)


#: where the arm's learnt tip correction starts in the packed reach parameters
REACH_CORRECTION = len(REACH_FIELDS)


def reach_parameters(model, max_pressure_pa: float) -> np.ndarray:
    """Pack the arm model constants the kernel needs, its learnt tip
    correction last (``correction.packed``: degrees 0 when it has none)."""
    from softarm_drake.arm.statics import NEGATIVE_PRESSURE_TOLERANCE_PA

    head = np.array(
        [
            model.l_fold,
            model.p_pre,
            model.eps,
            model.k_e1,
            model.k_e3,
            model.g_load_e,
            model.k_b1,
            model.k_b3,
            model.gb_per_length,
            max_pressure_pa,
            NEGATIVE_PRESSURE_TOLERANCE_PA,
            model.stiffening_e,
            model.stiffening_b,
            model.n_e,
            model.e_full,
            model.onset_e,
        ],
        dtype=np.float64,
    )
    return np.concatenate([head, packed(model.params.tip_correction)])


@njit(cache=True)
def segment_hits_box(ax, ay, az, bx, by, bz, mn, mx):
    """Does the segment a-b enter the box (mn, mx) deeper than the border
    tolerance? (slab method on the shrunk box)"""
    a = (ax, ay, az)
    d = (bx - ax, by - ay, bz - az)
    tol = BORDER_TOLERANCE_M
    tmin = 0.0
    tmax = 1.0
    for i in range(3):
        lo = mn[i] + tol
        hi = mx[i] - tol
        if abs(d[i]) < 1e-15:
            if a[i] <= lo or a[i] >= hi:
                return False
        else:
            t1 = (lo - a[i]) / d[i]
            t2 = (hi - a[i]) / d[i]
            if t1 > t2:
                t1, t2 = t2, t1
            if t1 > tmin:
                tmin = t1
            if t2 < tmax:
                tmax = t2
            if tmin >= tmax:
                return False
    return True


@njit(cache=True)
def segment_distance(ax, ay, az, bx, by, bz, c):
    """Distance between the segments a-b and c[0:3]-c[3:6] (either may be a
    point), by the closest-point construction of Ericson, *Real-Time
    Collision Detection* §5.1.9: clamp the line-line parameters in turn."""
    d1x, d1y, d1z = bx - ax, by - ay, bz - az
    d2x, d2y, d2z = c[3] - c[0], c[4] - c[1], c[5] - c[2]
    rx, ry, rz = ax - c[0], ay - c[1], az - c[2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    eps = 1e-18
    if a <= eps and e <= eps:
        s = 0.0
        t = 0.0
    elif a <= eps:
        s = 0.0
        t = min(max(f / e, 0.0), 1.0)
    else:
        cc = d1x * rx + d1y * ry + d1z * rz
        if e <= eps:
            t = 0.0
            s = min(max(-cc / a, 0.0), 1.0)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = min(max((b * f - cc * e) / denom, 0.0), 1.0) if denom > eps * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-cc / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - cc) / a, 0.0), 1.0)
    px = ax + d1x * s - (c[0] + d2x * t)
    py = ay + d1y * s - (c[1] + d2y * t)
    pz = az + d1z * s - (c[2] + d2z * t)
    return math.sqrt(px * px + py * py + pz * pz)


@njit(cache=True)
def segment_hits_shape(ax, ay, az, bx, by, bz, row):
    """Does the segment a-b enter the distance band of a shape row (see
    :data:`SHAPE_COLUMNS`): nearer than row[16] (less the border tolerance)
    to a capsule's segment (row[15] == 2), or to a box or cylinder?"""
    if row[15] == 2.0:
        return segment_distance(ax, ay, az, bx, by, bz, row) < row[16] - BORDER_TOLERANCE_M
    return segment_hits_solid(ax, ay, az, bx, by, bz, row)


@njit(cache=True)
def solid_sdf(px, py, pz, o):
    """Signed distance of a point to a posed box (o[15] == 0) or cylinder
    (o[15] == 1; axis z, radius o[12], half-length o[14]): o[0:9] the
    rotation R_AO row-major, o[9:12] the centre, o[12:15] the half sizes."""
    dx, dy, dz = px - o[9], py - o[10], pz - o[11]
    qx = o[0] * dx + o[3] * dy + o[6] * dz  # R^T (p - c)
    qy = o[1] * dx + o[4] * dy + o[7] * dz
    qz = o[2] * dx + o[5] * dy + o[8] * dz
    if o[15] == 0.0:
        ex, ey, ez = abs(qx) - o[12], abs(qy) - o[13], abs(qz) - o[14]
        outside = math.sqrt(max(ex, 0.0) ** 2 + max(ey, 0.0) ** 2 + max(ez, 0.0) ** 2)
        return outside + min(max(ex, max(ey, ez)), 0.0)
    er = math.hypot(qx, qy) - o[12]
    ez = abs(qz) - o[14]
    return min(max(er, ez), 0.0) + math.hypot(max(er, 0.0), max(ez, 0.0))


@njit(cache=True)
def segment_hits_solid(ax, ay, az, bx, by, bz, o):
    """Does the segment a-b come nearer than o[16] (less the border
    tolerance) to the box or cylinder ``o`` (:func:`solid_sdf`)? The signed
    distance of a convex solid is convex along a line, so a golden-section
    search finds its least value on the segment (to 1e-13 of its length);
    a bounding-sphere test skips far segments first."""
    limit = o[16] - BORDER_TOLERANCE_M
    reach = math.sqrt(o[12] ** 2 + o[13] ** 2 + o[14] ** 2) + o[16]
    ux, uy, uz = bx - ax, by - ay, bz - az
    uu = ux * ux + uy * uy + uz * uz
    t = 0.0 if uu <= 1e-30 else ((o[9] - ax) * ux + (o[10] - ay) * uy + (o[11] - az) * uz) / uu
    t = min(max(t, 0.0), 1.0)
    if (
        math.sqrt((ax + t * ux - o[9]) ** 2 + (ay + t * uy - o[10]) ** 2 + (az + t * uz - o[11]) ** 2)
        >= reach
    ):
        return False
    if solid_sdf(ax, ay, az, o) < limit or solid_sdf(bx, by, bz, o) < limit:
        return True
    lo, hi = 0.0, 1.0
    g = 0.6180339887498949
    t1, t2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1 = solid_sdf(ax + t1 * ux, ay + t1 * uy, az + t1 * uz, o)
    f2 = solid_sdf(ax + t2 * ux, ay + t2 * uy, az + t2 * uz, o)
    for _ in range(64):
        if f1 < limit or f2 < limit:
            return True
        if f1 < f2:
            hi, t2, f2 = t2, t1, f1
            t1 = hi - g * (hi - lo)
            f1 = solid_sdf(ax + t1 * ux, ay + t1 * uy, az + t1 * uz, o)
        else:
            lo, t1, f1 = t1, t2, f2
            t2 = lo + g * (hi - lo)
            f2 = solid_sdf(ax + t2 * ux, ay + t2 * uy, az + t2 * uz, o)
    return f1 < limit or f2 < limit


@njit(cache=True)
def collision_status(x, y, z, bmin, bmax, caps):
    """Geometric part only: 0, IN_OBSTACLE, PEA1_HIT or PEA2_HIT (z > 0 assumed)."""
    l = (x * x + y * y + z * z) / (2.0 * z)
    n = bmin.shape[0]
    m = caps.shape[0]
    tol = BORDER_TOLERANCE_M
    for k in range(n):
        if (
            bmin[k, 0] + tol < x < bmax[k, 0] - tol
            and bmin[k, 1] + tol < y < bmax[k, 1] - tol
            and bmin[k, 2] + tol < z < bmax[k, 2] - tol
        ):
            return IN_OBSTACLE
    for k in range(m):
        if segment_hits_shape(x, y, z, x, y, z, caps[k]):
            return IN_OBSTACLE
    for k in range(n):
        if segment_hits_box(0.0, 0.0, 0.0, 0.0, 0.0, l, bmin[k], bmax[k]):
            return PEA1_HIT
    for k in range(m):
        if segment_hits_shape(0.0, 0.0, 0.0, 0.0, 0.0, l, caps[k]):
            return PEA1_HIT
    for k in range(n):
        if segment_hits_box(0.0, 0.0, l, x, y, z, bmin[k], bmax[k]):
            return PEA2_HIT
    for k in range(m):
        if segment_hits_shape(0.0, 0.0, l, x, y, z, caps[k]):
            return PEA2_HIT
    return VALID


@njit(cache=True)
def physical_tip(x, y, z, reach):
    """The tip eq. 6 gives for the configuration whose *corrected* tip is
    (x, y, z) (``correction_kernel.invert_packed``, what the statics' inverse map
    solves). (x, y, z) itself for an arm without a learnt correction; NaN
    where no configuration has that tip."""
    p = reach[REACH_CORRECTION:]
    if p[0] == 0.0 and p[1] == 0.0:
        return x, y, z
    l, bx, by = invert_packed(p, x, y, z)
    if not math.isfinite(l):
        return math.nan, math.nan, math.nan
    return eq6_tip(l, bx, by)


@njit(cache=True)
def reach_status(x, y, z, reach):
    """Workspace part only: 0, NO_SOLUTION, NEEDS_VACUUM or OVER_PRESSURE
    (through the arm's learnt tip correction, :func:`physical_tip`)."""
    x, y, z = physical_tip(x, y, z, reach)
    return physical_reach_status(x, y, z, reach)


@njit(cache=True)
def physical_reach_status(x, y, z, reach):
    """:func:`reach_status` of a tip of the reduced model's own map (eq. 6)."""
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)) or z <= 0.0:
        return NO_SOLUTION
    l, r, theta = eq6_polar(x, y, z)
    if theta > math.pi / 2:
        return NO_SOLUTION
    f_e = elongation_load(l - reach[0], reach[1], reach[2], reach[3], reach[4], reach[13], reach[14])
    load, k = past_onset(-reach[5], reach[11], reach[15])  # as statics.elongation_demand
    a_e = stiffened_demand(f_e, load, k)
    if a_e < -reach[10]:
        return NEEDS_VACUUM
    p_max = reach[9] * (1.0 + 1e-9)
    if a_e + (reach[15] if a_e > 0.0 else 0.0) > p_max:
        return OVER_PRESSURE
    if r > 0.0:
        # the bellows' total pressure |a_x| + |a_y| stiffens the PBA: per unit demand, (|x| + |y|) / r
        scale = bending_demand(theta, l, reach[6], reach[7], reach[8], reach[12] * (abs(x) + abs(y)) / r) / r
        if abs(scale * x) > p_max or abs(scale * y) > p_max:
            return OVER_PRESSURE
    return VALID


@njit(cache=True)
def physical_points_status(points, reach):
    """:func:`physical_reach_status` (N,) of tips (N, 3) of the reduced model's own map."""
    out = np.empty(points.shape[0], dtype=np.int8)
    for i in range(points.shape[0]):
        out[i] = physical_reach_status(points[i, 0], points[i, 1], points[i, 2], reach)
    return out


@njit(cache=True)
def point_status(x, y, z, bmin, bmax, caps, reach):
    """Validity code of one tip point (obstacle reasons take precedence)."""
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)) or z <= 0.0:
        return NO_SOLUTION
    c = collision_status(x, y, z, bmin, bmax, caps)
    if c != VALID:
        return c
    return reach_status(x, y, z, reach)


@njit(cache=True)
def points_status(points, bmin, bmax, caps, reach):
    """Codes (N,) for tip points (N, 3)."""
    n = points.shape[0]
    out = np.empty(n, dtype=np.int8)
    for i in range(n):
        out[i] = point_status(points[i, 0], points[i, 1], points[i, 2], bmin, bmax, caps, reach)
    return out


@njit(cache=True)
def collisions_status(points, bmin, bmax, caps):
    """Geometric codes only (N,) (the part the Drake checker reproduces)."""
    n = points.shape[0]
    out = np.empty(n, dtype=np.int8)
    for i in range(n):
        z = points[i, 2]
        out[i] = collision_status(points[i, 0], points[i, 1], z, bmin, bmax, caps) if z > 0 else -1
    return out


@njit(cache=True)
def motion_status(ax, ay, az, bx, by, bz, resolution, bmin, bmax, caps, reach):
    """(code, point checks) of the straight tip motion a -> b."""
    for k in range(bmin.shape[0]):
        if segment_hits_box(ax, ay, az, bx, by, bz, bmin[k], bmax[k]):
            return IN_OBSTACLE, 0
    for k in range(caps.shape[0]):
        if segment_hits_shape(ax, ay, az, bx, by, bz, caps[k]):
            return IN_OBSTACLE, 0
    length = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2)
    steps = max(1, int(math.ceil(length / resolution - 1e-9)))
    for i in range(steps + 1):
        t = i / steps
        code = point_status(
            ax + t * (bx - ax), ay + t * (by - ay), az + t * (bz - az), bmin, bmax, caps, reach
        )
        if code != VALID:
            return code, i + 1
    return VALID, steps + 1


# --- A* on the grid ----------------------------------------------------------


@njit(cache=True)
def _heap_push(keys, vals, size, key, val):
    if size >= keys.shape[0]:
        nk = np.empty(keys.shape[0] * 2, dtype=keys.dtype)
        nv = np.empty(vals.shape[0] * 2, dtype=vals.dtype)
        nk[:size] = keys[:size]
        nv[:size] = vals[:size]
        keys, vals = nk, nv
    i = size
    keys[i] = key
    vals[i] = val
    while i > 0:
        p = (i - 1) // 2
        if keys[p] <= keys[i]:
            break
        keys[p], keys[i] = keys[i], keys[p]
        vals[p], vals[i] = vals[i], vals[p]
        i = p
    return keys, vals, size + 1


@njit(cache=True)
def _heap_pop(keys, vals, size):
    key, val = keys[0], vals[0]
    size -= 1
    keys[0], vals[0] = keys[size], vals[size]
    i = 0
    while True:
        lft, rgt, m = 2 * i + 1, 2 * i + 2, i
        if lft < size and keys[lft] < keys[m]:
            m = lft
        if rgt < size and keys[rgt] < keys[m]:
            m = rgt
        if m == i:
            break
        keys[m], keys[i] = keys[i], keys[m]
        vals[m], vals[i] = vals[i], vals[m]
        i = m
    return key, val, size


@njit(cache=True)
def astar(start, goal, lo, shape, spacing, offsets, paper_mode, bmin, bmax, caps, reach, resolution):
    """A* from grid node ``start`` to ``goal`` (index triples, absolute:
    coordinate = index * spacing), on nodes lo .. lo + shape - 1.

    ``paper_mode`` False: standard A* (g = cost so far along the path, h =
    Euclidean to goal): the shortest grid path. True: [XU22 eq. 7], the open
    node with the least P = f + g, f the Manhattan distance start -> node and
    g the Euclidean distance node -> goal (no path-cost relaxation).
    Open set: a binary heap (lazy deletion); closed set: a flag per node.

    Returns (path (M, 3) absolute indices or empty, expansions, point checks,
    path cost in metres, expansion order (E,) relative node ids, parent (N,)).
    """
    nx, ny, nz = shape[0], shape[1], shape[2]
    n_nodes = nx * ny * nz
    g = np.full(n_nodes, np.inf)
    parent = np.full(n_nodes, -1, dtype=np.int64)
    state = np.zeros(n_nodes, dtype=np.uint8)  # 0 unknown, 1 valid, 2 invalid
    closed = np.zeros(n_nodes, dtype=np.bool_)
    keys = np.empty(1024, dtype=np.float64)
    vals = np.empty(1024, dtype=np.int64)
    size = 0
    checks = 0
    n_off = offsets.shape[0]
    step_len = np.empty(n_off)
    for o in range(n_off):
        step_len[o] = spacing * math.sqrt(offsets[o, 0] ** 2 + offsets[o, 1] ** 2 + offsets[o, 2] ** 2)

    def rel(i, j, k):
        return ((i - lo[0]) * ny + (j - lo[1])) * nz + (k - lo[2])

    s_id = rel(start[0], start[1], start[2])
    g_id = rel(goal[0], goal[1], goal[2])
    gx, gy, gz = goal[0] * spacing, goal[1] * spacing, goal[2] * spacing
    sx, sy, sz = start[0] * spacing, start[1] * spacing, start[2] * spacing
    g[s_id] = 0.0
    state[s_id] = 1
    h0 = math.sqrt((sx - gx) ** 2 + (sy - gy) ** 2 + (sz - gz) ** 2)
    keys, vals, size = _heap_push(keys, vals, size, h0, s_id)
    expansions = 0
    found = False
    order = np.empty(1024, dtype=np.int64)
    while size > 0:
        _, cur, size = _heap_pop(keys, vals, size)
        if closed[cur]:
            continue
        closed[cur] = True
        if expansions >= order.shape[0]:
            bigger = np.empty(order.shape[0] * 2, dtype=np.int64)
            bigger[:expansions] = order[:expansions]
            order = bigger
        order[expansions] = cur
        expansions += 1
        if cur == g_id:
            found = True
            break
        ci = cur // (ny * nz) + lo[0]
        cj = (cur // nz) % ny + lo[1]
        ck = cur % nz + lo[2]
        cx, cy, cz = ci * spacing, cj * spacing, ck * spacing
        for o in range(n_off):
            ni, nj, nk = ci + offsets[o, 0], cj + offsets[o, 1], ck + offsets[o, 2]
            if ni < lo[0] or nj < lo[1] or nk < lo[2]:
                continue
            if ni >= lo[0] + nx or nj >= lo[1] + ny or nk >= lo[2] + nz:
                continue
            nid = rel(ni, nj, nk)
            if closed[nid]:
                continue
            if paper_mode and parent[nid] != -1:
                continue  # already discovered: P does not depend on the path
            px, py, pz = ni * spacing, nj * spacing, nk * spacing
            if state[nid] == 0:
                checks += 1
                state[nid] = 1 if point_status(px, py, pz, bmin, bmax, caps, reach) == VALID else 2
            if state[nid] == 2:
                continue
            ng = g[cur] + step_len[o]
            if not paper_mode and ng >= g[nid]:
                continue
            code, n_checks = motion_status(cx, cy, cz, px, py, pz, resolution, bmin, bmax, caps, reach)
            checks += n_checks
            if code != VALID:
                continue
            g[nid] = ng
            parent[nid] = cur
            h = math.sqrt((px - gx) ** 2 + (py - gy) ** 2 + (pz - gz) ** 2)
            if paper_mode:
                manhattan = abs(px - sx) + abs(py - sy) + abs(pz - sz)
                key = manhattan + h
            else:
                key = ng + h
            keys, vals, size = _heap_push(keys, vals, size, key, nid)
    if not found:
        return (
            np.zeros((0, 3), dtype=np.int64),
            expansions,
            checks,
            np.inf,
            order[:expansions],
            parent,
        )
    count = 0
    node = g_id
    while node != -1:
        count += 1
        node = parent[node]
    path = np.empty((count, 3), dtype=np.int64)
    node = g_id
    for m in range(count - 1, -1, -1):
        path[m, 0] = node // (ny * nz) + lo[0]
        path[m, 1] = (node // nz) % ny + lo[1]
        path[m, 2] = node % nz + lo[2]
        node = parent[node]
    return path, expansions, checks, g[g_id], order[:expansions], parent


@njit(cache=True)
def motions_status(a, b, resolution, bmin, bmax, caps, reach):
    """Codes (M,) of the motions a[i] -> b[i] (for building grid graphs)."""
    m = a.shape[0]
    out = np.empty(m, dtype=np.int8)
    for i in range(m):
        code, _ = motion_status(
            a[i, 0], a[i, 1], a[i, 2], b[i, 0], b[i, 1], b[i, 2], resolution, bmin, bmax, caps, reach
        )
        out[i] = code
    return out


@njit(cache=True)
def cull_points(points, spheres, l_lo, l_hi):
    """For the Drake checker: per tip (N, 3), -1 where its axes are not
    modelled (z <= 0, or PEA length outside [l_lo, l_hi]: such tips are
    outside the workspace), 0 where both axes (tip included) stay farther
    than every bounding sphere (rows centre, radius) of the alert regions,
    1 where a geometry query is needed. Exact: culling only skips tips no
    alert region can reach."""
    n = points.shape[0]
    out = np.empty(n, dtype=np.int8)
    for i in range(n):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)) or z <= 0.0:
            out[i] = -1
            continue
        l = (x * x + y * y + z * z) / (2.0 * z)
        if not (l_lo <= l <= l_hi):
            out[i] = -1
            continue
        out[i] = 0
        for k in range(spheres.shape[0]):
            reach_k = spheres[k, 6] + 1e-9
            if segment_distance(0.0, 0.0, 0.0, 0.0, 0.0, l, spheres[k]) < reach_k:
                out[i] = 1
                break
            if segment_distance(0.0, 0.0, l, x, y, z, spheres[k]) < reach_k:
                out[i] = 1
                break
    return out


@njit(cache=True)
def near_pairs(points, spheres, seg, n_caps):
    """For the Drake checker: the (tip, arm piece, part) triples whose
    pieces come within a part's bounding sphere (rows centre, radius) of its
    alert region, in the kernel's precedence per tip: piece 0 is the tip,
    1 .. n_caps-1 PEA1's moving capsules, n_caps .. 2 n_caps - 1 PEA2's
    (each a segment of length ``seg``, laid out as the checker poses them).
    Returns (M, 3) int64 rows (tip index, piece, part)."""
    n = points.shape[0]
    k_parts = spheres.shape[0]
    out = np.empty((n * (2 * n_caps) * k_parts, 3), dtype=np.int64)
    m = 0
    half = seg / 2
    for i in range(n):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        l = (x * x + y * y + z * z) / (2.0 * z)
        dx, dy, dz = x / l, y / l, (z - l) / l
        step = (l - seg) / (n_caps - 1)
        for piece in range(2 * n_caps):
            if piece == 0:
                ax, ay, az, bx, by, bz = x, y, z, x, y, z
            elif piece < n_caps:
                s = half + piece * step
                ax, ay, az, bx, by, bz = 0.0, 0.0, s - half, 0.0, 0.0, s + half
            else:
                s = half + (piece - n_caps) * step
                s0, s1 = s - half, s + half
                ax, ay, az = s0 * dx, s0 * dy, l + s0 * dz
                bx, by, bz = s1 * dx, s1 * dy, l + s1 * dz
            for k in range(k_parts):
                if segment_distance(ax, ay, az, bx, by, bz, spheres[k]) < spheres[k, 6] + 1e-9:
                    out[m, 0] = i
                    out[m, 1] = piece
                    out[m, 2] = k
                    m += 1
    return out[:m]
