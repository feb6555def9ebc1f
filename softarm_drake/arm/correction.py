"""A learnt correction of the reduced model's tip, where its physics stops
(``docs/model_fit.md``, "Learnt correction").

The reduced model maps its configuration (PEA length ``l``, bending vector
``beta``, angle ``theta = |beta|``) to the tip by eq. 6 [XU22]. An arm whose
structure differs (a PBA of finite length, segments that bend as well as
stretch, a rod that bends more when it is short) settles elsewhere for the
same configuration. The correction adds an offset that is a smooth function
of the configuration, in the arm's own symmetry: the arm is axisymmetric, so
the offset has a *radial* part along the bend direction and an *axial* part
along z, both functions of ``l`` and ``theta`` only::

    u = (l - length_center_m) / length_scale_m,   v = theta / bend_scale_rad
    radial = v  * sum_k radial_m[k] * u**i_k * v**(2 j_k)   (odd in theta: 0 unbent)
    axial  =      sum_k axial_m[k]  * u**i_k * v**(2 j_k)
    tip = eq6(l, beta) + radial * beta / theta + axial * e_z

over the terms ``i_k + j_k <= radial_degree`` (``axial_degree``); each part's
degree is chosen from the data on its own. Written by hand because its form is
the physics' symmetry (a generic regression of the tip on (l, beta_x, beta_y)
has no reason to extrapolate from single-bellows bends to diagonal ones, and
does not: ``docs/model_fit.md``); its coefficients are a ridge-regularised
linear least-squares solution (:func:`fit_offsets`). A fitted correction is
trusted over its data's lengths and bends and :data:`TRUST_MARGIN` beyond;
outside, the offset is held at the edge of that region (the coordinates are
clipped), never extrapolated further.

Because the offset is a function of the model's *state*, every user of the
model's tip map gets it with the model's own timing: the plant's
``tip_position`` output, the batch simulator behind the knowledge build, the
lifted learning model's and MPC's output matrices (by differentiation of the
same map), the inverse static map behind feedforward, the planner's
workspace and re-homing (:func:`config_for_tip`).
"""

# (no ``from __future__ import annotations``: Drake's YAML loader reads TipCorrection's field types)
import dataclasses as dc
import math

import numpy as np

from softarm_drake.arm import kinematics

#: highest degree a correction may have (a (degree+1)(degree+2)/2-term basis per part)
MAX_DEGREE = 4
#: how far beyond its data a fitted correction is trusted, as a fraction of the data's
#: span of lengths and of its largest bend: a polynomial of degree up to 4 in (u, v²) is
#: fine a little outside its data and can be anything far outside it, so the offset is held
#: at the trusted region's edge beyond it (a planner's or MPC's query at a pose the
#: experiment never reached gets the nearest offset the data back, not an extrapolation)
TRUST_MARGIN = 0.1


@dc.dataclass
class TipCorrection:
    """The learnt tip correction (module docstring). Both degrees 0 = none."""

    radial_degree: int = 0
    """Total degree of the radial part's basis in (u, v²); 0 = no radial part."""

    axial_degree: int = 0
    """Total degree of the axial part's basis in (u, v²); 0 = no axial part."""

    length_center_m: float = 0.4
    """PEA length the basis is centred on (the fit's data's mean)."""

    length_scale_m: float = 0.1
    """PEA length that counts as one unit of u."""

    bend_scale_rad: float = 0.3
    """Bend angle that counts as one unit of v."""

    radial_m: list[float] = dc.field(default_factory=list)
    """Coefficients of the radial offset (m), one per term (:func:`terms` of ``radial_degree``)."""

    axial_m: list[float] = dc.field(default_factory=list)
    """Coefficients of the axial (z) offset (m), one per term of ``axial_degree``."""

    trusted_length_m: list[float] = dc.field(default_factory=list)
    """PEA lengths [shortest, longest] the correction is trusted over (its data's, and
    :data:`TRUST_MARGIN` of their span beyond); outside, the offset is the one at the
    nearest trusted length. Empty: every length (a polynomial extrapolates)."""

    trusted_bend_rad: float = 0.0
    """Largest bend angle the correction is trusted to (its data's, and
    :data:`TRUST_MARGIN` beyond); beyond it, the offset of that bend. 0: every bend."""


def active(c: TipCorrection) -> bool:
    """Does ``c`` correct anything?"""
    return bool(c.radial_degree or c.axial_degree)


def terms(degree: int) -> list[tuple[int, int]]:
    """The basis's exponents (i, j) of u**i v**(2 j), i + j <= degree."""
    return [(i, j) for i in range(degree + 1) for j in range(degree + 1) if i + j <= degree]


def validate_correction(c: TipCorrection) -> None:
    """Raise ``ValueError`` naming the first bad field."""
    for name in ("radial_degree", "axial_degree"):
        d = getattr(c, name)
        if int(d) != d or not 0 <= d <= MAX_DEGREE:
            raise ValueError(f"arm.tip_correction.{name} must be an integer in [0, {MAX_DEGREE}], got {d!r}")
    for name in ("length_center_m", "length_scale_m", "bend_scale_rad"):
        v = getattr(c, name)
        if not math.isfinite(v) or (name != "length_center_m" and v <= 0):
            raise ValueError(
                f"arm.tip_correction.{name} must be finite{' and > 0' if name != 'length_center_m' else ''}"
            )
    lengths = c.trusted_length_m
    if lengths and (
        len(lengths) != 2 or not all(math.isfinite(x) for x in lengths) or lengths[0] > lengths[1]
    ):
        raise ValueError(
            "arm.tip_correction.trusted_length_m must be [shortest, longest] (finite, in order), "
            f"got {lengths!r}"
        )
    if not (math.isfinite(c.trusted_bend_rad) and c.trusted_bend_rad >= 0):
        raise ValueError(
            f"arm.tip_correction.trusted_bend_rad must be finite and >= 0, got {c.trusted_bend_rad!r}"
        )
    for name, degree in (("radial_m", c.radial_degree), ("axial_m", c.axial_degree)):
        n = len(terms(int(degree))) if degree else 0
        v = getattr(c, name)
        if len(v) != n or not all(math.isfinite(x) for x in v):
            raise ValueError(
                f"arm.tip_correction.{name} must be {n} finite coefficients for degree {degree}, got {len(v)}"
            )


def _basis(c: TipCorrection, degree: int, l, theta):
    """u**i v**(2 j) (..., terms) at (l, theta)."""
    u, v = _coordinates(c, l, theta)
    shape = np.broadcast(u, v).shape
    if not degree:
        return np.zeros(shape + (0,))
    return np.stack([np.broadcast_to(u**i * v ** (2 * j), shape) for i, j in terms(int(degree))], axis=-1)


#: the basis's coordinates are bounded to this many scales (a configuration
#: no arm reaches, but one a diverging trial parameter set can, must not overflow)
COORDINATE_BOUND = 1e3


def _bounds(c: TipCorrection) -> tuple[float, float, float]:
    """The coordinates' bounds (u_lo, u_hi, v_hi): the trusted region's, within
    :data:`COORDINATE_BOUND`."""
    u_lo, u_hi, v_hi = -COORDINATE_BOUND, COORDINATE_BOUND, COORDINATE_BOUND
    if c.trusted_length_m:
        lo, hi = ((x - c.length_center_m) / c.length_scale_m for x in c.trusted_length_m)
        u_lo, u_hi = max(u_lo, lo), min(u_hi, hi)
    if c.trusted_bend_rad > 0:
        v_hi = min(v_hi, c.trusted_bend_rad / c.bend_scale_rad)
    return u_lo, u_hi, v_hi


def _coordinates(c: TipCorrection, l, theta):
    u_lo, u_hi, v_hi = _bounds(c)
    u = (np.asarray(l, dtype=float) - c.length_center_m) / c.length_scale_m
    v = np.asarray(theta, dtype=float) / c.bend_scale_rad
    return np.clip(u, u_lo, u_hi), np.clip(v, 0.0, v_hi)


def _radial_basis(c: TipCorrection, l, theta):
    _, v = _coordinates(c, l, theta)
    return v[..., None] * _basis(c, c.radial_degree, l, theta)


def _unit(beta, theta):
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(theta[..., None] > 0, beta / np.where(theta > 0, theta, 1.0)[..., None], 0.0)


def offset(c: TipCorrection, l, beta) -> np.ndarray:
    """The correction's tip offset (..., 3) at configurations (l (...,), beta (..., 2))."""
    beta = np.asarray(beta, dtype=float)
    out = np.zeros(beta.shape[:-1] + (3,))
    if not active(c):
        return out
    theta = np.hypot(beta[..., 0], beta[..., 1])
    radial = _radial_basis(c, l, theta) @ np.asarray(c.radial_m, dtype=float)
    out[..., :2] = radial[..., None] * _unit(beta, theta)
    out[..., 2] = _basis(c, c.axial_degree, l, theta) @ np.asarray(c.axial_m, dtype=float)
    return out


def packed(c: TipCorrection) -> np.ndarray:
    """``c`` as one float array for compiled code
    (:func:`~softarm_drake.arm.correction_kernel.offset_packed`):
    radial degree, axial degree, length centre, length scale, bend scale,
    the coordinates' bounds (u_lo, u_hi, v_hi: the trusted region's, within
    :data:`COORDINATE_BOUND`), then the radial and the axial coefficients in
    :func:`terms` order."""
    head = [c.radial_degree, c.axial_degree, c.length_center_m, c.length_scale_m, c.bend_scale_rad]
    head.extend(_bounds(c))
    return np.array(head + list(c.radial_m) + list(c.axial_m), dtype=np.float64)


def tip(c: TipCorrection, l, beta) -> np.ndarray:
    """The corrected forward map: eq. 6 plus :func:`offset`."""
    return kinematics.tip_from_config(l, beta) + offset(c, l, beta)


def config_for_tip(c: TipCorrection, target) -> tuple[np.ndarray, np.ndarray]:
    """The corrected inverse map: (l, beta) whose corrected tip is ``target``
    (..., 3), by :func:`~softarm_drake.arm.correction_kernel.invert_packed`
    (compiled, one implementation for the statics and the planner's kernel;
    imported here on first use, so that loading a scenario stays free of
    numba). Points it cannot reach to its tolerance (0.1 µm) get l = inf,
    beta = NaN, as eq. 6's inverse gives for points above the mount."""
    target = np.asarray(target, dtype=float)
    if not active(c):
        return kinematics.config_from_tip(target)
    from softarm_drake.arm.correction_kernel import invert_all

    flat = np.ascontiguousarray(target.reshape(-1, 3))
    q = invert_all(packed(c), flat)
    bad = ~np.isfinite(q[:, 0])
    q[bad, 0] = np.inf
    q[bad, 1:] = np.nan
    return q[:, 0].reshape(target.shape[:-1]), q[:, 1:].reshape(target.shape[:-1] + (2,))


def fit_offsets(
    l, beta, residual, rows, radial_degree: int, axial_degree: int, *, ridge: float = 1e-6
) -> TipCorrection:
    """The correction of these degrees that best explains ``residual``
    (measured minus model tip, (n, 3)) at the model's configurations
    (l (n,), beta (n, 2)) over ``rows`` (bool (n,)), by linear least squares
    with a small ridge on the terms scaled to unit mean square (so a term the
    data barely see stays near 0 instead of exploding, and none is shrunk
    for its units). The radial residual
    is the residual's component along each row's bend direction."""
    l = np.asarray(l, dtype=float)
    beta = np.asarray(beta, dtype=float)
    theta = np.hypot(beta[..., 0], beta[..., 1])
    rows = np.asarray(rows, bool) & np.all(np.isfinite(residual), axis=1)
    span = float(np.ptp(l[rows]))
    c = TipCorrection(
        radial_degree=int(radial_degree),
        axial_degree=int(axial_degree),
        length_center_m=float(np.mean(l[rows])),
        length_scale_m=float(max(np.percentile(np.abs(l[rows] - np.mean(l[rows])), 99.5), 1e-3)),
        bend_scale_rad=float(max(np.percentile(theta[rows], 99.5), 1e-2)),
        trusted_length_m=[
            float(np.min(l[rows]) - TRUST_MARGIN * span),
            float(np.max(l[rows]) + TRUST_MARGIN * span),
        ],
        trusted_bend_rad=float(max(np.max(theta[rows]) * (1 + TRUST_MARGIN), 1e-2)),
    )  # u and v within about [-1, 1] on the data: a well-conditioned basis
    radial = np.einsum("ij,ij->i", np.nan_to_num(residual[:, :2]), _unit(beta, theta))

    def solve(a, b):
        if a.shape[-1] == 0:
            return []
        a, b = a[rows], b[rows]
        norm = np.sqrt(np.mean(a**2, axis=0)) + 1e-12  # each term's own scale: the ridge shrinks none more
        w = np.linalg.solve((a / norm).T @ (a / norm) + ridge * len(a) * np.eye(a.shape[1]), (a / norm).T @ b)
        return [float(x) for x in w / norm]

    c.radial_m = solve(_radial_basis(c, l, theta), radial)
    c.axial_m = solve(_basis(c, c.axial_degree, l, theta), np.nan_to_num(residual[:, 2]))
    return c
