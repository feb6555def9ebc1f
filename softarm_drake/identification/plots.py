"""Figures of an identification run: validation fit and residual tests
(Bode and pole-zero maps come from :mod:`softarm_drake.analysis.stability`)."""

import numpy as np

from softarm_drake.io.figures import save_figure, subplots

#: units shown in a friendlier scale (the data keep theirs)
DISPLAY = {"m": (1e3, "mm"), "Pa": (1e-3, "kPa")}


def display(units: dict, column: str) -> tuple[float, str]:
    """(scale, axis label) of a column in its declared units."""
    unit = units.get(column)
    if unit in DISPLAY:
        scale, shown = DISPLAY[unit]
        return scale, f"{column} [{shown}]"
    return 1.0, f"{column} [{unit}]" if unit else f"{column} (units not declared)"


def plot_fit(exp, results, path) -> None:
    """Measured vs simulated output on the validation data."""
    val = exp.val
    ys, ylabel = display(val.units, "y")
    us, ulabel = display(val.units, "u")
    fig, (ax, au) = subplots(2, 1, figsize=(11, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax.plot(val.t, val.y * ys, color="0.6", lw=1.0, label="measured")
    for r in results:
        ax.plot(val.t, r.y_val * ys, lw=1.1, label=f"{r.label} (fit {r.fit_percent:.1f} %)")
    where = (
        "validation part: simulated on from the estimation part"
        if exp.joined
        else "validation record: simulated from its input, initial state from its first "
        f"{exp.init_samples} outputs"
    )
    ax.set(ylabel=ylabel, title=where)
    ax.legend(fontsize=8, ncol=3)
    ax.grid(alpha=0.3)
    au.plot(val.t, val.u * us, color="C7", lw=0.9)
    au.set(xlabel="time (s)", ylabel=ulabel)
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


def plot_static_map(rec, results, path) -> None:
    """Hammerstein input maps (the output's change at constant input) with
    the record's samples behind them, and each linear model's static line."""
    ys, ylabel = display(rec.units, "y")
    us, ulabel = display(rec.units, "u")
    fig, ax = subplots(1, 1, figsize=(8, 5.5))
    ax.plot(rec.u * us, rec.y * ys, ".", color="0.75", ms=2, label="samples (u, y)")
    u = np.linspace(float(np.min(rec.u)), float(np.max(rec.u)), 200)
    for r in results:
        nl = r.input_nonlinearity
        if nl is not None and nl.get("kind") == "piecewise_linear":
            knots, values = np.asarray(nl["knots_u"]), np.asarray(nl["values_y"])
            level = r.y_mean - float(np.interp(r.u_mean, knots, values))
            ax.plot(
                knots * us,
                (values + level) * ys,
                "o-",
                lw=1.6,
                label=f"{r.method} map (fit {r.fit_percent:.1f} %)",
            )
        elif nl is None and r.status != "failed" and np.sum(r.den) != 0:
            g = float(np.sum(r.num) / np.sum(r.den))
            ax.plot(
                u * us,
                (r.y_mean + g * (u - r.u_mean)) * ys,
                lw=0.9,
                ls="--",
                label=f"{r.method.upper()} static gain",
            )
    ax.set(xlabel=ulabel, ylabel=ylabel, title="static maps: Hammerstein input map and linear gains")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
