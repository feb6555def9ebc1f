"""Point-to-polyline distances and resampling (vectorised numpy); distances to
obstacles of any shape are in :mod:`softarm_drake.planning.obstacle_distance`."""

import numpy as np


def polyline_closest(points, polyline) -> np.ndarray:
    """The polyline's (M, 3) nearest point (N, 3) to each point (N, 3)."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    w = np.asarray(polyline, dtype=float)
    if len(w) == 1:
        return np.repeat(w[:1], len(p), axis=0)
    a, b = w[:-1][None], w[1:][None]
    ab = b - a
    t = np.clip(
        np.einsum("nki,nki->nk", p[:, None] - a, ab) / np.maximum(np.einsum("nki,nki->nk", ab, ab), 1e-18),
        0,
        1,
    )
    closest = a + t[..., None] * ab  # (N, segments, 3)
    nearest = np.argmin(np.linalg.norm(p[:, None] - closest, axis=-1), axis=1)
    return closest[np.arange(len(p)), nearest]


def polyline_distance(points, polyline) -> np.ndarray:
    """Distance (N,) from each point to the polyline (M, 3)."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    return np.linalg.norm(p - polyline_closest(p, polyline), axis=1)


def resample(polyline, spacing: float) -> np.ndarray:
    """Points along the polyline at most ``spacing`` apart, vertices kept."""
    w = np.asarray(polyline, dtype=float)
    out = [w[0]]
    for a, b in zip(w[:-1], w[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing - 1e-9)))
        out.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
    return np.array(out)
