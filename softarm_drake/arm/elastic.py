"""The elastic laws of the reduced arm, written once (numba-compiled).

Called with numpy arrays by the dynamics and statics, and with scalars from
the compiled planning kernel (:mod:`softarm_drake.planning.kernel`), so the
plant, the inverse static map and the planner's workspace test can never
disagree. Equations: :mod:`softarm_drake.arm.params`.
"""

import numpy as np
from numba import njit


@njit(cache=True)
def elongation_load(e, p_pre, eps, k1, k3):
    """F_e(e): elastic restoring pressure of one PEA at elongation e (Pa)."""
    return p_pre * np.tanh(e / eps) + e * (k1 + k3 * e * e)


@njit(cache=True)
def bending_load_coefficient(theta2, l, k1, k3, gb_per_length):
    """c with (F_b + G_b)(beta) = c * beta: elastic plus gravity bending load
    per radian, for theta^2 = |beta|^2 and PEA length l (Pa/rad)."""
    theta = np.maximum(np.sqrt(theta2), 1e-12)
    return k1 + k3 * theta2 + gb_per_length * l * (np.sin(theta) / theta)
