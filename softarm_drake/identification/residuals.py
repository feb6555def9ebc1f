"""Residual analysis as in Ljung (*System Identification*, 2nd ed., §16.6;
MATLAB ``resid``): is the one-step prediction error white, and is it
independent of the input?

* **Whiteness.** With r(τ) the normalised autocorrelation of N residuals,
  the Ljung–Box statistic Q = N (N + 2) Σ_{τ=1}^{M} r(τ)² / (N − τ) is χ²(M)
  for a white sequence. The test passes when Q is below the χ² quantile of
  the confidence level (99 %): a white residual passes 99 % of the time.
* **Independence.** With r_εu(τ) the normalised cross-correlation at lags
  −M … M, √N r_εu is, for white ε independent of u, Gaussian with covariance
  R_u, the Toeplitz matrix of u's normalised autocorrelation, whatever the
  input's colour. So N r_εuᵀ R_u⁻¹ r_εu is χ² with 2M + 1 degrees of freedom.
  Inputs held over several samples (PRBS, multilevel steps) make R_u nearly
  singular; directions with eigenvalue below 5 % of the average carry almost
  no input and are left out (their count reduces the degrees of freedom).
  Testing each lag against its own band, then counting, ignores that the
  lags of a coloured input are strongly correlated; that is what the joint
  statistic fixes.

When the residuals come from the data the model was fitted on, the fit
itself has whitened them a little: as in Box–Jenkins diagnostic checking
and Ljung §16.6, the degrees of freedom are reduced by the number of
noise-model parameters (whiteness) and of plant parameters (independence),
so a correct model passes at the nominal rate. :func:`residual_tests`
takes those counts; 0 for independent (validation) data.

The per-lag 99 % band ±2.576/√N is still reported, for the plots.
"""

import numpy as np
from scipy.linalg import toeplitz
from scipy.stats import chi2

Z99 = 2.5758293035489
#: eigenvalues of R_u below this fraction of the mean are left out (see module)
EIGEN_FLOOR = 0.05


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


def ljung_box(e, max_lag: int) -> float:
    n = len(e)
    _, r = normalised_xcorr(e, e, max_lag)
    r = r[max_lag + 1 :]
    tau = np.arange(1, max_lag + 1)
    return float(n * (n + 2) * np.sum(r * r / (n - tau)))


def cross_statistic(e, u, max_lag: int) -> tuple[float, int]:
    """(N r_εuᵀ R_u⁺ r_εu, degrees of freedom) over lags −M … M (see module)."""
    n = len(e)
    _, r = normalised_xcorr(e, u, max_lag)
    _, ru = normalised_xcorr(u, u, 2 * max_lag)
    ru = ru[2 * max_lag :]  # lags 0 … 2M
    w, v = np.linalg.eigh(toeplitz(ru))
    keep = w > EIGEN_FLOOR * np.mean(w)
    proj = v[:, keep].T @ r
    return float(n * np.sum(proj * proj / w[keep])), int(np.sum(keep))


def residual_tests(
    e, u, max_lag: int = 25, confidence: float = 0.99, noise_parameters: int = 0, plant_parameters: int = 0
) -> dict:
    """Whiteness of ``e`` and its independence from ``u`` (see module; the
    parameter counts reduce the degrees of freedom for estimation data)."""
    e = np.asarray(e, dtype=float)
    n = len(e)
    bound = Z99 / np.sqrt(n)
    lags, auto = normalised_xcorr(e, e, max_lag)
    keep = lags >= 1
    auto_lags, auto = lags[keep], auto[keep]
    cross_lags, cross = normalised_xcorr(e, u, max_lag)
    q = ljung_box(e, max_lag)
    q_dof = max(1, max_lag - noise_parameters)
    q_limit = float(chi2.ppf(confidence, q_dof))
    x_stat, x_rank = cross_statistic(e, u, max_lag)
    x_dof = max(1, x_rank - plant_parameters)
    x_limit = float(chi2.ppf(confidence, x_dof))
    finite = bool(np.all(np.isfinite(e)))
    return {
        "samples": n,
        "confidence": confidence,
        "max_lag": max_lag,
        "whiteness_statistic": q,
        "whiteness_limit": q_limit,
        "whiteness_dof": q_dof,
        "whiteness_p_value": float(chi2.sf(q, q_dof)),
        "independence_statistic": x_stat,
        "independence_limit": x_limit,
        "independence_dof": x_dof,
        "independence_p_value": float(chi2.sf(x_stat, x_dof)),
        "whiteness_ok": bool(finite and q <= q_limit),
        "independence_ok": bool(finite and x_stat <= x_limit),
        "bound_99": float(bound),
        "autocorrelation_lags_outside": int(np.sum(np.abs(auto) > bound)),
        "cross_correlation_lags_outside": int(np.sum(np.abs(cross) > bound)),
        "residual_rms": float(np.sqrt(np.mean(e**2))),
        "auto_lags": auto_lags,
        "auto": auto,
        "cross_lags": cross_lags,
        "cross": cross,
    }
