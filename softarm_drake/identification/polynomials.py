"""Polynomials in the backward shift q⁻¹ (ascending powers, ``[1, a1, a2, ...]``
for a monic one) and the stable parametrisation the prediction-error fits use.

A monic polynomial of degree n has all its roots strictly inside the unit
circle if and only if its reflection (partial-correlation) coefficients
k_1 … k_n all lie in (-1, 1) (the Schur–Cohn / Levinson step-up recursion).
With k_i = tanh(θ_i) every real θ gives a stable polynomial and every stable
polynomial has one θ, so an unconstrained optimiser over θ cannot leave the
stable set: the "stability-constrained iterations" of a prediction-error fit
without projections or penalties.
"""

import numpy as np

#: reflection coefficients are clipped to this when mapped back to θ
K_MAX = 0.9995


def step_up(k) -> np.ndarray:
    """Monic polynomial ``[1, a1..an]`` from reflection coefficients ``k``
    (works for complex ``k`` too, so derivatives can be taken by complex step)."""
    k = np.atleast_1d(k)
    a = np.zeros(len(k) + 1, dtype=np.result_type(k, float))
    a[0] = 1.0
    for m in range(1, len(k) + 1):
        prev = a[:m].copy()
        a[1 : m + 1] += k[m - 1] * prev[::-1]
    return a


def step_down(a) -> np.ndarray:
    """Reflection coefficients of a monic polynomial (inverse of :func:`step_up`);
    |k| ≥ 1 somewhere means a root on or outside the unit circle."""
    a = np.asarray(a, dtype=float).copy()
    n = len(a) - 1
    k = np.zeros(n)
    for m in range(n, 0, -1):
        km = a[m]
        k[m - 1] = km
        if abs(km) >= 1.0:
            return k  # a root on or outside the unit circle: stop here
        a = (a[: m + 1] - km * a[m::-1]) / (1.0 - km * km)
        a = a[:m]
    return k


def stabilise(a, radius: float = 0.999) -> np.ndarray:
    """``a`` with every root outside ``radius`` reflected inside (1/conj, then
    shrunk to ``radius``): same magnitude response up to a constant, stable."""
    a = np.asarray(a, dtype=float)
    if len(a) <= 1:
        return a.copy()
    roots = np.roots(a)
    mag = np.abs(roots)
    if np.all(mag < radius):
        return a.copy()
    big = mag >= 1.0
    roots = np.where(big, 1.0 / np.conj(roots), roots)
    mag = np.abs(roots)
    roots = np.where(mag > radius, roots * (radius / np.maximum(mag, 1e-300)), roots)
    return np.real(np.poly(roots))


def to_theta(a) -> np.ndarray:
    """θ with ``step_up(tanh(θ)) == a`` (``a`` made stable first)."""
    k = step_down(stabilise(a))
    return np.arctanh(np.clip(k, -K_MAX, K_MAX))


def from_theta(theta) -> np.ndarray:
    """Monic stable polynomial from θ (see module)."""
    return step_up(np.tanh(theta))


def q_to_z(b, a) -> tuple[np.ndarray, np.ndarray]:
    """B(q⁻¹)/A(q⁻¹) in ascending powers of q⁻¹ → (num, den) in descending
    powers of z, both of one length (multiply through by z^(L-1))."""
    b, a = np.atleast_1d(np.asarray(b, float)), np.atleast_1d(np.asarray(a, float))
    n = max(len(b), len(a))
    return np.r_[b, np.zeros(n - len(b))], np.r_[a, np.zeros(n - len(a))]


def shifted(x, k: int) -> np.ndarray:
    """x(t - k) with zero prehistory (``x`` along axis 0)."""
    if k == 0:
        return x
    out = np.zeros_like(x)
    out[k:] = x[:-k]
    return out
