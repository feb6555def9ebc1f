"""Discrete -> continuous transfer functions (MATLAB ``d2c``).

Pure delays (poles at z = 0 not cancelled by zeros) are split off as a dead
time. The rest is converted by inverting the zero-order hold: with the
state-space realisation (A_d, B_d, C, D), A = log(A_d)/T and
B = Γ⁻¹ B_d, Γ = ∫₀ᵀ e^{Aτ} dτ (from the matrix exponential of
[[A, I], [0, 0]] T, valid also when A is singular). A real logarithm needs
no pole on the negative real axis or at 0; if the model has one, the
bilinear (Tustin) inverse is used instead and ``method`` says so.
"""

import warnings

import control as ct
import numpy as np
from scipy import signal
from scipy.linalg import expm, logm


def discrete_to_continuous(num, den, dt: float) -> dict:
    with warnings.catch_warnings():  # finely sampled models have tiny leading numerator terms
        warnings.simplefilter("ignore", signal.BadCoefficients)
        return _d2c(num, den, dt)


def _d2c(num, den, dt: float) -> dict:
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    delay = 0
    while len(den) > 1 and abs(den[-1]) < 1e-12:  # z^k factor of the denominator
        den = den[:-1]
        delay += 1
    if len(num) > len(den):  # cannot happen for a proper model; keep it safe
        num = num[-len(den) :]
    poles = np.roots(den) if len(den) > 1 else np.zeros(0)
    bad = any(abs(p) < 1e-9 or (abs(p.imag) < 1e-12 and p.real < 0) for p in poles)
    method = "zoh"
    try:
        if bad:
            raise ValueError("pole on the negative real axis")
        sysd = ct.ss(ct.tf(num, den, dt))
        n = sysd.nstates
        if n == 0:
            sysc = ct.ss([], [], [], sysd.D)
        else:
            a_c = logm(sysd.A) / dt
            if np.max(np.abs(np.imag(a_c))) > 1e-8 * max(1.0, np.max(np.abs(a_c))):
                raise ValueError("complex logarithm")
            a_c = np.real(a_c)
            blk = np.zeros((2 * n, 2 * n))
            blk[:n, :n] = a_c
            blk[:n, n:] = np.eye(n)
            gamma = expm(blk * dt)[:n, n:]
            b_c = np.linalg.solve(gamma, sysd.B)
            sysc = ct.ss(a_c, b_c, sysd.C, sysd.D)
    except (ValueError, np.linalg.LinAlgError):
        method = "tustin"
        sysc = _tustin_inverse(num, den, dt)
    tf = ct.tf(sysc)
    cnum = np.atleast_1d(np.squeeze(tf.num[0][0])).astype(float)
    cden = np.atleast_1d(np.squeeze(tf.den[0][0])).astype(float)
    cnum, cden = cnum / cden[0], cden / cden[0]
    cnum = np.where(np.abs(cnum) < 1e-12 * max(1.0, np.max(np.abs(cnum))), 0.0, cnum)
    cnum = np.trim_zeros(cnum, "f") if np.any(cnum) else np.zeros(1)
    return {
        "num": cnum.tolist(),
        "den": cden.tolist(),
        "delay_s": delay * dt,
        "method": method,
        "poles": [[float(p.real), float(p.imag)] for p in (np.roots(cden) if len(cden) > 1 else [])],
    }


def _tustin_inverse(num, den, dt):
    """Continuous system whose Tustin discretisation is num/den: substitute
    z = (1 + sT/2) / (1 - sT/2)."""
    n = len(den) - 1
    num = np.r_[np.zeros(n + 1 - len(num)), num]
    p_plus = np.array([dt / 2, 1.0])  # 1 + sT/2 as polynomial in s (highest first)
    p_minus = np.array([-dt / 2, 1.0])

    def subst(c):
        out = np.zeros(1)
        for k, ck in enumerate(c):  # c[k] multiplies z^(n-k)
            term = np.array([ck])
            for _ in range(n - k):
                term = np.polymul(term, p_plus)
            for _ in range(k):
                term = np.polymul(term, p_minus)
            out = np.polyadd(out, term)
        return out

    return ct.ss(ct.tf(subst(num), subst(den)))
