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
linear least-squares solution (:func:`fit_offsets`).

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
from numba import njit

from softarm_drake.arm import kinematics

#: highest degree a correction may have (a (degree+1)(degree+2)/2-term basis per part)
MAX_DEGREE = 4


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


def _coordinates(c: TipCorrection, l, theta):
    u = (np.asarray(l, dtype=float) - c.length_center_m) / c.length_scale_m
    v = np.asarray(theta, dtype=float) / c.bend_scale_rad
    return np.clip(u, -COORDINATE_BOUND, COORDINATE_BOUND), np.clip(v, 0.0, COORDINATE_BOUND)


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


#: the packed layout's head (:func:`packed`): degrees, length centre and scale, bend scale
PACKED_HEAD = 5


def packed(c: TipCorrection) -> np.ndarray:
    """``c`` as one float array for compiled code (:func:`offset_packed`):
    radial degree, axial degree, length centre, length scale, bend scale,
    then the radial and the axial coefficients in :func:`terms` order."""
    head = [c.radial_degree, c.axial_degree, c.length_center_m, c.length_scale_m, c.bend_scale_rad]
    return np.array(head + list(c.radial_m) + list(c.axial_m), dtype=np.float64)


@njit(cache=True)
def _series(p, start, degree, u, v2):
    """sum_k p[start + k] u**i_k v2**j_k over :func:`terms` (degree), and the next index."""
    total = 0.0
    k = start
    for i in range(degree + 1):
        for j in range(degree + 1 - i):
            total += p[k] * u**i * v2**j
            k += 1
    return total, k


@njit(cache=True)
def offset_packed(p, l, bx, by):
    """:func:`offset` of one configuration (l, (bx, by)) from :func:`packed`
    (compiled, for the planner's kernel; tested against :func:`offset`)."""
    radial_degree, axial_degree = int(p[0]), int(p[1])
    if radial_degree == 0 and axial_degree == 0:
        return 0.0, 0.0, 0.0
    theta = math.hypot(bx, by)
    u = min(max((l - p[2]) / p[3], -COORDINATE_BOUND), COORDINATE_BOUND)
    v = min(max(theta / p[4], 0.0), COORDINATE_BOUND)
    radial, k = _series(p, PACKED_HEAD, radial_degree, u, v * v) if radial_degree else (0.0, PACKED_HEAD)
    axial = _series(p, k, axial_degree, u, v * v)[0] if axial_degree else 0.0
    if theta > 0.0:
        return v * radial * bx / theta, v * radial * by / theta, axial
    return 0.0, 0.0, axial


def tip(c: TipCorrection, l, beta) -> np.ndarray:
    """The corrected forward map: eq. 6 plus :func:`offset`."""
    return kinematics.tip_from_config(l, beta) + offset(c, l, beta)


#: the inverse map's Newton iterations, and the tip mismatch (m) it must reach
INVERSE_ITERATIONS = 60
INVERSE_TOLERANCE_M = 1e-7
#: the forward-difference step (m or rad) of the inverse map's Jacobian
_JACOBIAN_STEP = 1e-7


def config_for_tip(c: TipCorrection, target) -> tuple[np.ndarray, np.ndarray]:
    """The corrected inverse map: (l, beta) whose corrected tip is ``target``
    (..., 3), by :func:`invert_packed` (compiled, one implementation for the
    statics and the planner's kernel). Points it cannot reach to
    :data:`INVERSE_TOLERANCE_M` get l = inf, beta = NaN, as eq. 6's inverse
    gives for points above the mount."""
    target = np.asarray(target, dtype=float)
    if not active(c):
        return kinematics.config_from_tip(target)
    flat = np.ascontiguousarray(target.reshape(-1, 3))
    q = _invert_all(packed(c), flat)
    bad = ~np.isfinite(q[:, 0])
    q[bad, 0] = np.inf
    q[bad, 1:] = np.nan
    return q[:, 0].reshape(target.shape[:-1]), q[:, 1:].reshape(target.shape[:-1] + (2,))


@njit(cache=True)
def eq6_inverse(x, y, z):
    """(l, beta_x, beta_y) of a tip by eq. 6 (``kinematics.config_from_tip``; z > 0)."""
    l = (x * x + y * y + z * z) / (2.0 * z)
    r = math.hypot(x, y)
    theta = math.atan2(r, z - l)
    scale = theta / r if r > 0.0 else 1.0 / l
    return l, x * scale, y * scale


@njit(cache=True)
def eq6_tip(l, bx, by):
    """Eq. 6's tip of (l, beta) (``kinematics.tip_from_config``), compiled."""
    theta = math.hypot(bx, by)
    s = l * (math.sin(theta) / theta if theta > 0.0 else 1.0)
    return s * bx, s * by, l * (1.0 + math.cos(theta))


#: the inverse map's homotopy: the correction scaled up to 1 in this many steps
HOMOTOPY_STEPS = 8


@njit(cache=True)
def _corrected_miss(p, scale, l, bx, by, x, y, z):
    ex, ey, ez = eq6_tip(l, bx, by)
    dx, dy, dz = offset_packed(p, l, bx, by)
    return ex + scale * dx - x, ey + scale * dy - y, ez + scale * dz - z


@njit(cache=True)
def _newton(p, scale, q, x, y, z, tolerance):
    """Newton's method on ``q`` (in place) for the tip with the correction
    scaled by ``scale``, its step halved until the mismatch falls; returns
    the mismatch reached."""
    f = np.empty(3)
    f[0], f[1], f[2] = _corrected_miss(p, scale, q[0], q[1], q[2], x, y, z)
    miss = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2)
    jac = np.empty((3, 3))
    for _ in range(INVERSE_ITERATIONS):
        if miss < tolerance:
            break
        for j in range(3):
            qs = q.copy()
            qs[j] += _JACOBIAN_STEP
            gx, gy, gz = _corrected_miss(p, scale, qs[0], qs[1], qs[2], x, y, z)
            jac[0, j] = (gx - f[0]) / _JACOBIAN_STEP
            jac[1, j] = (gy - f[1]) / _JACOBIAN_STEP
            jac[2, j] = (gz - f[2]) / _JACOBIAN_STEP
        if not np.all(np.isfinite(jac)) or abs(np.linalg.det(jac)) < 1e-300:
            break
        step = np.linalg.solve(jac, f)
        # at most 5 cm of length and 0.1 rad of bend a step: Newton's full step
        # from far off can leave the lengths a polynomial correction holds for
        size = min(1.0, 0.05 / (abs(step[0]) + 1e-300), 0.1 / (math.hypot(step[1], step[2]) + 1e-300))
        improved = False
        for _ in range(40):  # halve the step until the mismatch falls
            trial = q - size * step
            if trial[0] > 0.0:
                g0, g1, g2 = _corrected_miss(p, scale, trial[0], trial[1], trial[2], x, y, z)
                new = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
                if new < miss:
                    q[:] = trial
                    f[0], f[1], f[2] = g0, g1, g2
                    miss = new
                    improved = True
                    break
            size *= 0.5
        if not improved:
            break
    return miss


@njit(cache=True)
def invert_packed(p, x, y, z):
    """(l, beta_x, beta_y) whose corrected tip (:func:`tip`) is (x, y, z);
    NaN where none is found to :data:`INVERSE_TOLERANCE_M`. A homotopy from
    eq. 6's own inverse, brought inside the lengths and bends the correction
    was fitted on (within one length scale of the centre, the bend within
    its scale): Newton's method on the whole correction first, and where it
    fails the correction is scaled from 0 to 1 in
    :data:`HOMOTOPY_STEPS` steps, each solved by Newton's method (a Jacobian
    by forward differences, the step halved until the mismatch falls) from
    the last one's solution, each step at most 5 cm and 0.1 rad. Written by hand (three unknowns, called per
    point inside compiled loops, where scipy cannot go). The fixed point on
    eq. 6's inverse it replaced diverges where the correction bends the tip
    faster than eq. 6 does, and Newton's method from eq. 6's inverse alone
    misses a third of the tips of the correction fitted to the Cosserat rod
    (which bends 40 % further than the model); unclamped, the homotopy still
    missed 3 % within the fitted bends (its start lay where the polynomial
    explodes)."""
    nan = math.nan
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)) or z <= 0.0:
        return nan, nan, nan
    q = np.empty(3)
    q[0], q[1], q[2] = eq6_inverse(x, y, z)
    # start inside the configurations the correction was fitted on (eq. 6's
    # inverse of a tip the correction moved far lies where its polynomial
    # explodes): l within a length scale of the centre, the bend within its scale
    q[0] = min(max(q[0], p[2] - p[3]), p[2] + p[3])
    theta = math.hypot(q[1], q[2])
    if theta > p[4]:
        q[1] *= p[4] / theta
        q[2] *= p[4] / theta
    start = q.copy()
    if _newton(p, 1.0, q, x, y, z, INVERSE_TOLERANCE_M) < INVERSE_TOLERANCE_M:
        return q[0], q[1], q[2]  # Newton's method alone: most tips, a few iterations
    q[:] = start
    miss = math.inf
    for k in range(1, HOMOTOPY_STEPS + 1):
        last = k == HOMOTOPY_STEPS
        miss = _newton(p, k / HOMOTOPY_STEPS, q, x, y, z, INVERSE_TOLERANCE_M if last else 1e-9 + 1e-3)
        if not np.all(np.isfinite(q)):
            return nan, nan, nan
    if miss < 1e3 * INVERSE_TOLERANCE_M:
        return q[0], q[1], q[2]
    return nan, nan, nan


@njit(cache=True)
def _invert_all(p, targets):
    out = np.empty((targets.shape[0], 3))
    for i in range(targets.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = invert_packed(p, targets[i, 0], targets[i, 1], targets[i, 2])
    return out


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
    c = TipCorrection(
        radial_degree=int(radial_degree),
        axial_degree=int(axial_degree),
        length_center_m=float(np.mean(l[rows])),
        length_scale_m=float(max(np.percentile(np.abs(l[rows] - np.mean(l[rows])), 99.5), 1e-3)),
        bend_scale_rad=float(max(np.percentile(theta[rows], 99.5), 1e-2)),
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
