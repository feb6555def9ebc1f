"""Point-to-box and point-to-polyline distances (vectorised numpy)."""

import numpy as np


def box_signed_distance(points, mins, maxs):
    """Signed distance (N, K) from points (N, 3) to boxes (K, 3): positive
    outside, negative inside (depth to the nearest face), and the unit
    outward direction (N, K, 3) that increases it fastest."""
    p = np.atleast_2d(np.asarray(points, dtype=float))[:, None, :]
    mn = np.asarray(mins, dtype=float)[None]
    mx = np.asarray(maxs, dtype=float)[None]
    q = np.maximum(mn - p, p - mx)  # per-axis distance outside (negative inside)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    qmax = q.max(axis=-1)
    sd = np.where(qmax > 0, outside, qmax)
    closest = np.clip(p, mn, mx)
    with np.errstate(invalid="ignore", divide="ignore"):
        n_out = (p - closest) / outside[..., None]
    axis = np.argmax(q, axis=-1)
    side = np.where(
        np.take_along_axis(mn - p, axis[..., None], -1)[..., 0]
        > np.take_along_axis(p - mx, axis[..., None], -1)[..., 0],
        -1.0,
        1.0,
    )
    n_in = np.zeros_like(q)
    np.put_along_axis(n_in, axis[..., None], side[..., None], axis=-1)
    normal = np.where((qmax > 0)[..., None], np.nan_to_num(n_out), n_in)
    return sd, normal


def nearest_box_distance(points, mins, maxs) -> np.ndarray:
    """Distance (N,) from each point to the nearest box surface (negative inside)."""
    if len(mins) == 0:
        return np.full(len(np.atleast_2d(points)), np.inf)
    sd, _ = box_signed_distance(points, mins, maxs)
    return sd.min(axis=1)


def polyline_distance(points, polyline) -> np.ndarray:
    """Distance (N,) from each point to the polyline (M, 3)."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    w = np.asarray(polyline, dtype=float)
    if len(w) == 1:
        return np.linalg.norm(p - w[0], axis=1)
    a, b = w[:-1][None], w[1:][None]
    ab = b - a
    t = np.clip(
        np.einsum("nki,nki->nk", p[:, None] - a, ab) / np.maximum(np.einsum("nki,nki->nk", ab, ab), 1e-18),
        0,
        1,
    )
    closest = a + t[..., None] * ab
    return np.linalg.norm(p[:, None] - closest, axis=-1).min(axis=1)


def resample(polyline, spacing: float) -> np.ndarray:
    """Points along the polyline at most ``spacing`` apart, vertices kept."""
    w = np.asarray(polyline, dtype=float)
    out = [w[0]]
    for a, b in zip(w[:-1], w[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing - 1e-9)))
        out.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
    return np.array(out)
