"""The paper's A* and an optimal A* on a grid (``docs/planning.md``).

Grid nodes sit at integer multiples of the spacing in frame A, inside the
scene's planning box; 6-, 18- or 26-connected. A start or goal off the grid
joins its nearest valid node through a checked straight segment. Two cost
modes (``mode``):

* ``optimal``: standard A* (cost so far + admissible Euclidean heuristic):
  the shortest path on the grid graph; its length equals Dijkstra's (tested
  against scipy.sparse.csgraph on the graph :func:`grid_graph` builds);
* ``paper``: [XU22 eq. 7] exactly, P = f + g with f the Manhattan distance
  start -> node and g the Euclidean distance node -> goal.

With the analytic checker the search itself is compiled
(:func:`softarm_drake.planning.kernel.astar`); with any other checker (the
Drake checker) :func:`astar_batched` runs the same search in Python and asks
the checker once per expansion for every new neighbour node and edge (one
batch of queries). Node and edge validity are evaluated lazily in both. Optional smoothing (greedy
shortcutting with checked straight motions) is reported separately from the
raw grid path.
"""

import dataclasses as dc
import heapq
import itertools
import math
import time

import numpy as np

from softarm_drake.planning import kernel
from softarm_drake.planning.checkers import AnalyticChecker, make_checker

MODES = ("optimal", "paper")


def neighbour_offsets(connectivity: int) -> np.ndarray:
    """Grid steps for 6- (faces), 18- (+ edges) or 26- (+ corners) connectivity."""
    if connectivity not in (6, 18, 26):
        raise ValueError(f"connectivity must be 6, 18 or 26, got {connectivity}")
    steps = [d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)]
    keep = {6: 1, 18: 2, 26: 3}[connectivity]
    return np.array([d for d in steps if sum(map(abs, d)) <= keep], dtype=np.int64)


@dc.dataclass
class PlanResult:
    """Outcome of one planner run (SI units)."""

    planner: str
    success: bool
    waypoints: np.ndarray  # final path (smoothed if asked)
    raw_waypoints: np.ndarray  # before smoothing
    length_m: float
    raw_length_m: float
    planning_time_s: float
    validity_checks: int
    message: str
    details: dict = dc.field(default_factory=dict)
    search: dict = dc.field(default_factory=dict, repr=False)  # A*: expansion order, parents


def path_length(waypoints) -> float:
    w = np.asarray(waypoints, dtype=float)
    return float(np.sum(np.linalg.norm(np.diff(w, axis=0), axis=1))) if len(w) > 1 else 0.0


def grid_limits(scene, spacing: float):
    """(lo index (3,), shape (3,)) of the grid inside the planning box."""
    lo = np.ceil(np.asarray(scene.bounds_min) / spacing - 1e-9).astype(np.int64)
    hi = np.floor(np.asarray(scene.bounds_max) / spacing + 1e-9).astype(np.int64)
    return lo, hi - lo + 1


def connect_to_grid(checker, point, spacing: float, lo, shape, towards: bool):
    """Nearest grid node joined to ``point`` by a valid straight motion
    (``towards``: motion point -> node, else node -> point). None if none
    within two grid diagonals."""
    p = np.asarray(point, dtype=float)
    base = np.round(p / spacing).astype(np.int64)
    if np.allclose(base * spacing, p, atol=1e-9):
        return base
    rng = range(-2, 3)
    cands = np.array([base + d for d in itertools.product(rng, rng, rng)])
    inside = np.all((cands >= lo) & (cands < lo + shape), axis=1)
    cands = cands[inside]
    order = np.argsort(np.linalg.norm(cands * spacing - p, axis=1), kind="stable")
    for c in cands[order]:
        q = c * spacing
        a, b = (p, q) if towards else (q, p)
        if checker.is_valid(q) and checker.motion_status(a, b) == kernel.VALID:
            return c
    return None


def _greedy_shortcut(checker, w: np.ndarray):
    """Greedy pass; None if some piece of ``w`` itself fails the check (the
    axes are checked at sampled tip steps, so a sub-segment of a valid
    motion can catch what the original samples straddled)."""
    out = [w[0]]
    i = 0
    while i < len(w) - 1:
        j = len(w) - 1
        while j > i and checker.motion_status(w[i], w[j]) != kernel.VALID:
            j -= 1
        if j == i:
            return None
        out.append(w[j])
        i = j
    return np.array(out)


def densify(waypoints, step: float) -> np.ndarray:
    """Insert points so no segment is longer than ``step``."""
    w = np.asarray(waypoints, dtype=float)
    out = [w[0]]
    for a, b in zip(w[:-1], w[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        out.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
    return np.array(out)


def shortcut(checker, waypoints, rounds: int = 4, step: float = 0.005) -> np.ndarray:
    """Smoothing: greedy shortcutting (from each kept point jump to the
    farthest later point reachable by a valid straight motion), alternated
    with densifying the path to ``step`` so later rounds can cut corners
    between vertices too (close to any-angle). Every segment is checked."""
    w = np.asarray(waypoints, dtype=float)
    if len(w) <= 2:
        return w.copy()
    best = _greedy_shortcut(checker, w)
    if best is None:
        return w.copy()
    for _ in range(rounds - 1):
        cand = _greedy_shortcut(checker, densify(best, step))
        if cand is None or path_length(cand) >= path_length(best) - 1e-9:
            break
        best = cand
    return best


def plan_astar(
    scene,
    *,
    spacing=0.01,
    connectivity=26,
    mode="optimal",
    smooth=True,
    checker=None,
) -> PlanResult:
    """Plan from ``scene.start`` to ``scene.goal`` (both must be valid)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}")
    if not (np.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing must be > 0, got {spacing}")
    checker = checker or make_checker(scene)
    name = "astar" if mode == "optimal" else "astar-paper"
    t0 = time.perf_counter()
    checks0 = checker.checks
    lo, shape = grid_limits(scene, spacing)
    start = connect_to_grid(checker, scene.start, spacing, lo, shape, towards=True)
    goal = connect_to_grid(checker, scene.goal, spacing, lo, shape, towards=False)
    empty = np.zeros((0, 3))
    if start is None or goal is None:
        which = "start" if start is None else "goal"
        msg = f"no valid grid node joins the {which} by a valid straight motion (spacing {spacing} m)"
        return PlanResult(
            name,
            False,
            empty,
            empty,
            np.inf,
            np.inf,
            time.perf_counter() - t0,
            checker.checks - checks0,
            msg,
        )
    offsets = neighbour_offsets(connectivity)
    if isinstance(checker, AnalyticChecker):
        path, expansions, checks, cost, order, parent = kernel.astar(
            start,
            goal,
            lo,
            shape,
            float(spacing),
            offsets,
            mode == "paper",
            checker.bmin,
            checker.bmax,
            checker.caps,
            checker.reach,
            checker.resolution,
        )
        checker.checks += int(checks)
    else:
        path, expansions, cost, order, parent = astar_batched(
            checker, start, goal, lo, shape, float(spacing), offsets, mode == "paper"
        )
    details = {
        "checker": checker.kind,
        "expansions": int(expansions),
        "grid_shape": shape.tolist(),
        "spacing_m": spacing,
        "connectivity": connectivity,
        "mode": mode,
        "grid_cost_m": float(cost),
        "grid_lo": lo.tolist(),
        "start_node": start.tolist(),
        "goal_node": goal.tolist(),
    }
    if len(path) == 0:
        elapsed = time.perf_counter() - t0
        msg = (
            f"no path: the open set emptied after {expansions} expansions; the grid "
            f"(spacing {spacing} m, {connectivity}-connected) has no valid route from start to goal"
        )
        result = PlanResult(
            name,
            False,
            empty,
            empty,
            np.inf,
            np.inf,
            elapsed,
            checker.checks - checks0,
            msg,
            details,
        )
        result.search = {"order": order, "parent": parent}
        return result
    nodes = path * spacing
    raw = np.vstack([np.asarray(scene.start)[None], nodes, np.asarray(scene.goal)[None]])
    keep = np.concatenate([[True], np.linalg.norm(np.diff(raw, axis=0), axis=1) > 1e-12])
    raw = raw[keep]
    t_smooth = time.perf_counter()
    final = shortcut(checker, raw) if smooth else raw
    details["smoothing_time_s"] = time.perf_counter() - t_smooth
    details["search_time_s"] = t_smooth - t0
    elapsed = time.perf_counter() - t0
    result = PlanResult(
        name,
        True,
        final,
        raw,
        path_length(final),
        path_length(raw),
        elapsed,
        checker.checks - checks0,
        f"path found ({len(raw)} raw waypoints, {expansions} expansions)",
        details,
    )
    result.search = {"order": order, "parent": parent}  # for verification, not serialised
    return result


def astar_batched(checker, start, goal, lo, shape, spacing, offsets, paper_mode):
    """:func:`kernel.astar` for any checker (same search, same keys, same
    results up to ties): each expansion asks the checker once for its
    unknown neighbour nodes and once for the candidate edges, so a Drake
    checker answers them in batches. Returns (path, expansions, cost,
    expansion order, parent) like the kernel (checks are counted by the
    checker)."""
    nx, ny, nz = (int(v) for v in shape)
    lo = np.asarray(lo, dtype=np.int64)
    n_nodes = nx * ny * nz
    g = np.full(n_nodes, np.inf)
    parent = np.full(n_nodes, -1, dtype=np.int64)
    state = np.zeros(n_nodes, dtype=np.uint8)  # 0 unknown, 1 valid, 2 invalid
    closed = np.zeros(n_nodes, dtype=bool)
    step_len = spacing * np.linalg.norm(offsets, axis=1)

    def rel(v):
        return int(((v[0] - lo[0]) * ny + (v[1] - lo[1])) * nz + (v[2] - lo[2]))

    s_id, g_id = rel(start), rel(goal)
    goal_p = np.asarray(goal, dtype=float) * spacing
    start_p = np.asarray(start, dtype=float) * spacing
    g[s_id] = 0.0
    state[s_id] = 1
    heap = [(float(np.linalg.norm(start_p - goal_p)), 0, s_id)]
    counter = 1
    order = []
    found = False
    while heap:
        _, _, cur = heapq.heappop(heap)
        if closed[cur]:
            continue
        closed[cur] = True
        order.append(cur)
        if cur == g_id:
            found = True
            break
        c = np.array([cur // (ny * nz) + lo[0], (cur // nz) % ny + lo[1], cur % nz + lo[2]])
        nb = c + offsets
        inside = np.all((nb >= lo) & (nb < lo + [nx, ny, nz]), axis=1)
        ids = np.where(inside, ((nb[:, 0] - lo[0]) * ny + (nb[:, 1] - lo[1])) * nz + (nb[:, 2] - lo[2]), 0)
        keep = inside & ~closed[ids]
        if paper_mode:
            keep &= parent[ids] == -1
        unknown = keep & (state[ids] == 0)
        if unknown.any():
            codes = checker.status(nb[unknown] * spacing)
            state[ids[unknown]] = np.where(codes == kernel.VALID, 1, 2)
        keep &= state[ids] == 1
        ng = g[cur] + step_len
        if not paper_mode:
            keep &= ng < g[ids]
        cand = np.flatnonzero(keep)
        if len(cand) == 0:
            continue
        a = np.repeat((c * spacing)[None], len(cand), axis=0)
        ok = checker.motions_status(a, nb[cand] * spacing) == kernel.VALID
        for o in cand[ok]:
            nid = int(ids[o])
            g[nid] = ng[o]
            parent[nid] = cur
            p = nb[o] * spacing
            h = math.sqrt(float(np.sum((p - goal_p) ** 2)))
            key = float(np.sum(np.abs(p - start_p))) + h if paper_mode else ng[o] + h
            heapq.heappush(heap, (key, counter, nid))
            counter += 1
    order = np.array(order, dtype=np.int64)
    if not found:
        return np.zeros((0, 3), dtype=np.int64), len(order), np.inf, order, parent
    chain = []
    node = g_id
    while node != -1:
        chain.append([node // (ny * nz) + lo[0], (node // nz) % ny + lo[1], node % nz + lo[2]])
        node = parent[node]
    return np.array(chain[::-1], dtype=np.int64), len(order), float(g[g_id]), order, parent


def grid_graph(scene, spacing: float, connectivity: int = 26, checker=None):
    """The valid grid graph as a scipy CSR matrix (for verification), with
    any checker (the analytic one through the compiled batch functions).

    Returns (graph, node_indices (N, 3), index_of: dict)."""
    from scipy.sparse import csr_matrix

    checker = checker or make_checker(scene)
    lo, shape = grid_limits(scene, spacing)
    idx = np.array(list(itertools.product(*(range(lo[i], lo[i] + shape[i]) for i in range(3)))))
    pts = idx * spacing
    valid = checker.status(pts) == kernel.VALID
    idx, pts = idx[valid], pts[valid]
    index_of = {tuple(v): i for i, v in enumerate(idx)}
    rows, cols, weights = [], [], []
    for off in neighbour_offsets(connectivity):
        nb = idx + off
        j = np.array([index_of.get(tuple(v), -1) for v in nb])
        has = j >= 0
        a, b = np.ascontiguousarray(pts[has]), np.ascontiguousarray(pts[j[has]])
        if isinstance(checker, AnalyticChecker):
            args = (checker.resolution, checker.bmin, checker.bmax, checker.caps, checker.reach)
            ok = kernel.motions_status(a, b, *args) == kernel.VALID
        else:
            ok = checker.motions_status(a, b) == kernel.VALID
        src = np.nonzero(has)[0][ok]
        rows.append(src)
        cols.append(j[has][ok])
        weights.append(np.full(ok.sum(), spacing * np.linalg.norm(off)))
    rows, cols, weights = (np.concatenate(v) for v in (rows, cols, weights))
    graph = csr_matrix((weights, (rows, cols)), shape=(len(idx), len(idx)))
    return graph, idx, index_of
