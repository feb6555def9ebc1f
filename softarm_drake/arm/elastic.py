"""The elastic laws of the reduced arm, written once (numba-compiled).

Called with numpy arrays by the dynamics and statics, and with scalars from
the compiled planning kernel (:mod:`softarm_drake.planning.kernel`), so the
plant, the inverse static map and the planner's workspace test can never
disagree. Equations: :mod:`softarm_drake.arm.params`.
"""

import numpy as np
from numba import njit


@njit(cache=True)
def elongation_load(e, p_pre, eps, k1, k3, n, e_ref):
    """F_e(e): elastic restoring pressure of one PEA at elongation e (Pa);
    the spring's first term is ``k1 e`` for ``n = 1`` and
    ``k1 e_ref sign(e) |e / e_ref|^n`` otherwise (``e_ref``: full extension)."""
    if n == 1.0:
        return p_pre * np.tanh(e / eps) + e * (k1 + k3 * e * e)
    spring = k1 * e_ref * np.sign(e) * np.abs(e / e_ref) ** n
    return p_pre * np.tanh(e / eps) + spring + k3 * e * e * e


@njit(cache=True)
def bending_elastic_coefficient(theta2, k1, k3):
    """c with F_b(beta) = c * beta: the elastic bending load per radian at
    theta^2 = |beta|^2 (Pa/rad), unpressurised."""
    return k1 + k3 * theta2


@njit(cache=True)
def bending_gravity_coefficient(theta2, l, gb_per_length):
    """c with G_b(beta) = c * beta: the restoring gravity moment per radian
    at theta^2 = |beta|^2 and PEA length l (Pa/rad)."""
    theta = np.maximum(np.sqrt(theta2), 1e-12)
    return gb_per_length * l * (np.sin(theta) / theta)


@njit(cache=True)
def bending_load_coefficient(theta2, l, k1, k3, gb_per_length):
    """c with (F_b + G_b)(beta) = c * beta: elastic plus gravity bending load
    per radian of an arm without pressure stiffening (Pa/rad)."""
    return bending_elastic_coefficient(theta2, k1, k3) + bending_gravity_coefficient(theta2, l, gb_per_length)


@njit(cache=True)
def stiffened_demand(elastic, load, k):
    """The actuation a (Pa) that holds a pose against its ``elastic`` load
    and an external ``load`` (gravity, Pa) on a structure whose stiffness
    grows with the pressure that actuates it, ``s = 1 + k max(a, 0)``:
    the root of ``s (a - elastic) = load``, i.e. ``a = elastic + load / s``
    (``k`` in 1/Pa, 0: no stiffening, ``a = elastic + load``).

    Written by hand because it is a closed form (the positive root of
    ``k a^2 + (1 - k elastic) a - (elastic + load) = 0``, in the form that
    stays exact as ``k`` -> 0) that the compiled dynamics, statics and
    planner kernel all call per point."""
    total = elastic + load
    if total <= 0.0 or k <= 0.0:
        return total
    b = 1.0 - k * elastic
    return 2.0 * total / (b + np.sqrt(b * b + 4.0 * k * total))


@njit(cache=True)
def past_onset(load, k, onset):
    """(load, k) for :func:`stiffened_demand` of a PEA whose actuation
    starts at ``onset`` (Pa): its stiffening ``1 + k p`` counts the
    pressure ``p = a + onset``, which is ``(1 + k onset)(1 + k' a)`` in the
    actuation with ``k' = k / (1 + k onset)``: the same closed form with
    ``k'`` and the load divided by ``1 + k onset`` (both unchanged at 0)."""
    base = 1.0 + k * onset
    return load / base, k / base


@njit(cache=True)
def bending_demand(theta, l, k1, k3, gb_per_length, k):
    """|a| (Pa): the bending actuation that holds the bend angle ``theta``
    at PEA length l against the elastic and gravity loads, the PBA
    stiffening by ``k`` per Pa of that demand (``sigma_b / p_rated`` times
    the bellows' total per unit demand, ``|u_x| + |u_y|`` of the bend's
    direction u under the least-pressure choice; 0: no stiffening)."""
    th2 = theta * theta
    elastic = bending_elastic_coefficient(th2, k1, k3) * theta
    return stiffened_demand(elastic, bending_gravity_coefficient(th2, l, gb_per_length) * theta, k)
