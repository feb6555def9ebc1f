"""The learnt tip correction's compiled part (``docs/model_fit.md``,
"Learnt correction"): the offset of one configuration from
:func:`softarm_drake.arm.correction.packed` and the corrected inverse map,
for the statics (:func:`softarm_drake.arm.correction.config_for_tip`) and
the planner's kernel alike. Its own module so that loading a scenario
(which reads :class:`~softarm_drake.arm.correction.TipCorrection`) does not
import numba."""

import math

import numpy as np
from numba import njit

#: the packed layout's head (``correction.packed``): degrees, length centre
#: and scale, bend scale, the coordinates' bounds (u_lo, u_hi, v_hi); then the coefficients
PACKED_HEAD = 8
#: the inverse map's Newton iterations, and the tip mismatch (m) it must reach
INVERSE_ITERATIONS = 60
INVERSE_TOLERANCE_M = 1e-7
#: the forward-difference step (m or rad) of the inverse map's Jacobian
_JACOBIAN_STEP = 1e-7


@njit(cache=True)
def _series(p, start, degree, u, v2):
    """sum_k p[start + k] u**i_k v2**j_k over :func:`terms` (degree), and the next index."""
    total = 0.0
    k = start
    ui = 1.0
    for i in range(degree + 1):
        vj = 1.0
        for _ in range(degree + 1 - i):
            total += p[k] * ui * vj
            vj *= v2
            k += 1
        ui *= u
    return total, k


@njit(cache=True)
def offset_packed(p, l, bx, by):
    """:func:`~softarm_drake.arm.correction.offset` of one configuration
    (l, (bx, by)) from :func:`~softarm_drake.arm.correction.packed` (tested
    against it)."""
    radial_degree, axial_degree = int(p[0]), int(p[1])
    if radial_degree == 0 and axial_degree == 0:
        return 0.0, 0.0, 0.0
    theta = math.hypot(bx, by)
    u = min(max((l - p[2]) / p[3], p[5]), p[6])
    v = min(max(theta / p[4], 0.0), p[7])
    radial, k = _series(p, PACKED_HEAD, radial_degree, u, v * v) if radial_degree else (0.0, PACKED_HEAD)
    axial = _series(p, k, axial_degree, u, v * v)[0] if axial_degree else 0.0
    if theta > 0.0:
        return v * radial * bx / theta, v * radial * by / theta, axial
    return 0.0, 0.0, axial


@njit(cache=True)
def eq6_polar(x, y, z):
    """(l, r, theta) of a tip by eq. 6: the PEA length, the tip's distance
    from the z axis and the bend angle (z > 0); the planner's workspace test
    uses them as they are."""
    l = (x * x + y * y + z * z) / (2.0 * z)
    r = math.hypot(x, y)
    return l, r, math.atan2(r, z - l)


@njit(cache=True)
def eq6_inverse(x, y, z):
    """(l, beta_x, beta_y) of a tip by eq. 6 (``kinematics.config_from_tip``; z > 0)."""
    l, r, theta = eq6_polar(x, y, z)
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
#: the homotopy's intermediate steps need only land near the path (m); the last one meets the tolerance
HOMOTOPY_TOLERANCE_M = 1e-3


@njit(cache=True)
def _corrected_miss(p, scale, l, bx, by, x, y, z):
    ex, ey, ez = eq6_tip(l, bx, by)
    dx, dy, dz = offset_packed(p, l, bx, by)
    return ex + scale * dx - x, ey + scale * dy - y, ez + scale * dz - z


@njit(cache=True)
def _solve3(a, b, out) -> bool:
    """``out`` = a⁻¹ b for a 3 × 3 ``a`` by Cramer's rule (False where ``a``
    is singular). By hand: LAPACK's solve through numba costs more than the
    rest of a Newton iteration on three unknowns."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    if not abs(det) > 1e-300:  # NaN too
        return False
    c10 = a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]
    c11 = a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]
    c12 = a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]
    c20 = a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]
    c21 = a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]
    c22 = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    out[0] = (c00 * b[0] + c10 * b[1] + c20 * b[2]) / det
    out[1] = (c01 * b[0] + c11 * b[1] + c21 * b[2]) / det
    out[2] = (c02 * b[0] + c12 * b[1] + c22 * b[2]) / det
    return True


@njit(cache=True)
def _newton(p, scale, q, x, y, z, tolerance):
    """Newton's method on ``q`` (in place) for the tip with the correction
    scaled by ``scale``, its step halved until the mismatch falls; returns
    the mismatch reached."""
    f = np.empty(3)
    f[0], f[1], f[2] = _corrected_miss(p, scale, q[0], q[1], q[2], x, y, z)
    miss = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2)
    jac = np.empty((3, 3))
    qs = np.empty(3)
    step = np.empty(3)
    for _ in range(INVERSE_ITERATIONS):
        if miss < tolerance:
            break
        for j in range(3):
            qs[:] = q
            qs[j] += _JACOBIAN_STEP
            gx, gy, gz = _corrected_miss(p, scale, qs[0], qs[1], qs[2], x, y, z)
            jac[0, j] = (gx - f[0]) / _JACOBIAN_STEP
            jac[1, j] = (gy - f[1]) / _JACOBIAN_STEP
            jac[2, j] = (gz - f[2]) / _JACOBIAN_STEP
        if not _solve3(jac, f, step) or not (
            math.isfinite(step[0]) and math.isfinite(step[1]) and math.isfinite(step[2])
        ):
            break
        # at most 5 cm of length and 0.1 rad of bend a step: Newton's full step
        # from far off can leave the lengths a polynomial correction holds for
        size = min(1.0, 0.05 / (abs(step[0]) + 1e-300), 0.1 / (math.hypot(step[1], step[2]) + 1e-300))
        improved = False
        for _ in range(40):  # halve the step until the mismatch falls
            t0, t1, t2 = q[0] - size * step[0], q[1] - size * step[1], q[2] - size * step[2]
            if t0 > 0.0:
                g0, g1, g2 = _corrected_miss(p, scale, t0, t1, t2, x, y, z)
                new = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
                if new < miss:
                    q[0], q[1], q[2] = t0, t1, t2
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
    """(l, beta_x, beta_y) whose corrected tip (``correction.tip``) is (x, y, z);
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
        tolerance = INVERSE_TOLERANCE_M if k == HOMOTOPY_STEPS else HOMOTOPY_TOLERANCE_M
        miss = _newton(p, k / HOMOTOPY_STEPS, q, x, y, z, tolerance)
        if not np.all(np.isfinite(q)):
            return nan, nan, nan
    if miss < 1e3 * INVERSE_TOLERANCE_M:
        return q[0], q[1], q[2]
    return nan, nan, nan


@njit(cache=True)
def invert_all(p, targets):
    """:func:`invert_packed` of every row of ``targets`` (n, 3): (n, 3) of (l, beta)."""
    out = np.empty((targets.shape[0], 3))
    for i in range(targets.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = invert_packed(p, targets[i, 0], targets[i, 1], targets[i, 2])
    return out
