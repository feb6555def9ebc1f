"""Figures of an identification run: validation fit and residual tests
(Bode and pole-zero maps come from :mod:`softarm_drake.analysis.stability`)."""

import numpy as np

from softarm_drake.io.figures import save_figure, subplots


def plot_fit(rec, results, n_est: int, path, y_label="deformation (mm)", y_scale=1e3) -> None:
    """Measured vs simulated output on the validation half."""
    fig, (ax, au) = subplots(2, 1, figsize=(11, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    t = rec.t[n_est:]
    ax.plot(t, rec.y[n_est:] * y_scale, color="0.6", lw=1.0, label="measured")
    for r in results:
        ax.plot(t, r.y_sim[n_est:] * y_scale, lw=1.1, label=f"{r.method.upper()} (fit {r.fit_percent:.1f} %)")
    ax.set(ylabel=y_label, title="validation half: simulated from the input alone")
    ax.legend(fontsize=8, ncol=3)
    ax.grid(alpha=0.3)
    au.plot(t, rec.u[n_est:] / 1e3, color="C7", lw=0.9)
    au.set(xlabel="time (s)", ylabel="input (kPa)")
    au.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def plot_residuals(results, path) -> None:
    """Per method: residual autocorrelation and input cross-correlation with
    the per-lag 99 % band; pass/FAIL is the joint χ² test (residuals.py)."""
    fig, axes = subplots(len(results), 2, figsize=(11, 2.4 * len(results) + 0.6), squeeze=False)
    for row, r in zip(axes, results, strict=True):
        res = r.residuals
        b = res["bound_99"]
        for ax, lags, vals, what, ok in (
            (row[0], res["auto_lags"], res["auto"], "autocorrelation of e", res["whiteness_ok"]),
            (row[1], res["cross_lags"], res["cross"], "cross-correlation e-u", res["independence_ok"]),
        ):
            out = np.abs(vals) > b
            ax.vlines(lags, 0, vals, color="C0")
            ax.plot(lags[out], vals[out], "o", color="C3", ms=4)
            ax.axhspan(-b, b, color="C2", alpha=0.15, label="99 % band")
            ax.axhline(0, color="k", lw=0.6)
            where = res.get("data", "")
            ax.set_title(f"{r.method.upper()}: {what}, {where} ({'pass' if ok else 'FAIL'})", fontsize=9)
            ax.set_xlabel("lag (samples)", fontsize=8)
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def plot_static_map(rec, results, path, y_label="deformation (mm)", y_scale=1e3) -> None:
    """Hammerstein input maps (the output's change at constant input) with
    the record's samples behind them, and each linear model's static line."""
    fig, ax = subplots(1, 1, figsize=(8, 5.5))
    ax.plot(rec.u / 1e3, rec.y * y_scale, ".", color="0.75", ms=2, label="samples (u, y)")
    u = np.linspace(float(np.min(rec.u)), float(np.max(rec.u)), 200)
    for r in results:
        nl = r.input_nonlinearity
        if nl is not None:
            knots, values = np.asarray(nl["knots_u"]), np.asarray(nl["values_y"])
            level = r.y_mean - float(np.interp(r.u_mean, knots, values))
            ax.plot(
                knots / 1e3,
                (values + level) * y_scale,
                "o-",
                lw=1.6,
                label=f"{r.method} map (fit {r.fit_percent:.1f} %)",
            )
        elif r.status != "failed" and np.sum(r.den) != 0:
            g = float(np.sum(r.num) / np.sum(r.den))
            ax.plot(
                u / 1e3,
                (r.y_mean + g * (u - r.u_mean)) * y_scale,
                lw=0.9,
                ls="--",
                label=f"{r.method.upper()} static gain",
            )
    ax.set(xlabel="input (kPa)", ylabel=y_label, title="static maps: Hammerstein input map and linear gains")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
