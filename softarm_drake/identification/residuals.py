"""Residual analysis (MATLAB ``resid``): autocorrelation of the prediction
errors and their cross-correlation with the input, with 99 % bounds.

For N samples of white residuals independent of u, each normalised
correlation is approximately N(0, 1/N), so the 99 % band is ±2.576/√N.
With 25 autocorrelation lags (51 cross-correlation lags), a white record
exceeds the band at one lag or more about a fifth of the time (a third for
51 lags) by chance, so a test passes when *at most one* lag lies outside
(a false alarm then has a probability of about 2.6 % and 9 %), and no lag
exceeds the Bonferroni bound of the family (z = Φ⁻¹(1 - 0.005/L) for L
lags, about 3.5/√N): one strongly correlated lag is a real dependence, not
chance.
"""

import numpy as np
from scipy.stats import norm

Z99 = 2.5758293035489


def normalised_xcorr(a, b, max_lag: int) -> tuple[np.ndarray, np.ndarray]:
    """(lags, r) with r(τ) = Σ_k a[k+τ] b[k] / sqrt(Σa² Σb²), τ in [-max_lag, max_lag]."""
    a = np.asarray(a, dtype=float) - np.mean(a)
    b = np.asarray(b, dtype=float) - np.mean(b)
    n = len(a)
    scale = np.sqrt(np.sum(a * a) * np.sum(b * b))
    lags = np.arange(-max_lag, max_lag + 1)
    r = np.empty(len(lags))
    for i, tau in enumerate(lags):
        if tau >= 0:
            r[i] = np.dot(a[tau:], b[: n - tau])
        else:
            r[i] = np.dot(a[: n + tau], b[-tau:])
    return lags, (r / scale if scale > 0 else np.zeros_like(r))


def residual_tests(e, u, max_lag: int = 25) -> dict:
    """Whiteness of ``e`` and its independence from ``u`` (see module)."""
    n = len(e)
    bound = Z99 / np.sqrt(n)
    lags, auto = normalised_xcorr(e, e, max_lag)
    keep = lags >= 1
    auto_lags, auto = lags[keep], auto[keep]
    cross_lags, cross = normalised_xcorr(e, u, max_lag)
    auto_out = int(np.sum(np.abs(auto) > bound))
    cross_out = int(np.sum(np.abs(cross) > bound))
    auto_family = norm.ppf(1 - 0.005 / len(auto)) / np.sqrt(n)
    cross_family = norm.ppf(1 - 0.005 / len(cross)) / np.sqrt(n)
    auto_ok = auto_out <= 1 and float(np.max(np.abs(auto))) <= auto_family
    cross_ok = cross_out <= 1 and float(np.max(np.abs(cross))) <= cross_family
    return {
        "samples": n,
        "bound_99": float(bound),
        "max_lag": max_lag,
        "autocorrelation_lags_outside": auto_out,
        "cross_correlation_lags_outside": cross_out,
        "family_bound_auto": float(auto_family),
        "family_bound_cross": float(cross_family),
        "whiteness_ok": bool(auto_ok),
        "independence_ok": bool(cross_ok),
        "residual_rms": float(np.sqrt(np.mean(np.asarray(e) ** 2))),
        "auto_lags": auto_lags,
        "auto": auto,
        "cross_lags": cross_lags,
        "cross": cross,
    }
