"""Settings of the tip tracker (scenario section ``camera.tracker``), as a
plain dataclass so that a scenario loads without OpenCV (``docs/camera.md``)."""

import dataclasses as dc
import math

from softarm_drake.errors import require_positive


@dc.dataclass
class TrackerParams:
    """How the yellow tip ball is found in the images and accepted."""

    hue_deg: list[float] = dc.field(default_factory=lambda: [35.0, 75.0])
    """Hue range of the ball (degrees, 0-360, low <= high; yellow is about 50)."""

    min_saturation: float = 0.45
    """Minimum HSV saturation (0-1) of a ball pixel."""

    min_value: float = 0.30
    """Minimum HSV value (brightness, 0-1) of a ball pixel."""

    min_area_px: int = 12
    """Smallest blob (pixels) that counts as a candidate."""

    max_candidates: int = 4
    """Largest blobs per view kept as candidates (the rest are ignored)."""

    max_reprojection_error_px: float = 2.0
    """A triangulated ball whose projection misses a view's detection by more
    than this is refused (``valid = 0``, cause ``reprojection``)."""

    outline_tolerance_px: float = 0.75
    """Outline points farther than this from the fitted ball outline are
    treated as occluded (RANSAC inlier threshold)."""

    min_views: int = 0
    """Views that must see the ball (0 = all of them; at least 2)."""

    workspace_min_m: list[float] = dc.field(default_factory=lambda: [-0.30, -0.30, 0.45])
    """Candidates that triangulate outside [workspace_min_m, workspace_max_m]
    (frame A) are rejected (e.g. a yellow object elsewhere in the room)."""

    workspace_max_m: list[float] = dc.field(default_factory=lambda: [0.30, 0.30, 1.10])
    """See workspace_min_m."""

    duplicate_distance_m: float = 0.003
    """Accepted hypotheses closer than this are the same ball seen twice."""

    size_tolerance: float = 0.35
    """A combination whose ball looks more than this fraction bigger or
    smaller in a view than a ball of the tip's radius at the triangulated
    distance would is refused (cause ``wrong_size``): two cameras alone
    cannot tell a mismatched pair on an epipolar line from the tip."""


def validate_tracker_params(t: TrackerParams, prefix: str = "camera.tracker") -> None:
    """Raise ``ValueError`` naming the first bad field."""
    if (
        len(t.hue_deg) != 2
        or not all(math.isfinite(v) and 0 <= v <= 360 for v in t.hue_deg)
        or t.hue_deg[0] > t.hue_deg[1]
    ):
        raise ValueError(
            f"{prefix}.hue_deg must be [low, high] with 0 <= low <= high <= 360, got {t.hue_deg!r}"
        )
    for name in ("min_saturation", "min_value"):
        v = getattr(t, name)
        if not (math.isfinite(v) and 0 <= v <= 1):
            raise ValueError(f"{prefix}.{name} must be in [0, 1], got {v!r}")
    if t.min_area_px < 1:
        raise ValueError(f"{prefix}.min_area_px must be >= 1, got {t.min_area_px}")
    if not 1 <= t.max_candidates <= 16:
        raise ValueError(f"{prefix}.max_candidates must be in 1..16, got {t.max_candidates}")
    require_positive(
        t,
        ("max_reprojection_error_px", "outline_tolerance_px", "duplicate_distance_m", "size_tolerance"),
        prefix,
    )
    if t.min_views < 0 or t.min_views == 1:
        raise ValueError(f"{prefix}.min_views must be 0 (all views) or >= 2, got {t.min_views}")
    for name in ("workspace_min_m", "workspace_max_m"):
        v = getattr(t, name)
        if len(v) != 3 or not all(math.isfinite(x) for x in v):
            raise ValueError(f"{prefix}.{name} must be 3 finite numbers, got {v!r}")
    if any(lo >= hi for lo, hi in zip(t.workspace_min_m, t.workspace_max_m, strict=True)):
        raise ValueError(f"{prefix}.workspace_min_m must be below workspace_max_m on every axis")
