"""Stability of linear models with python-control (``docs/identification.md``): poles, zeros,
gain and phase margins, frequency responses, and their plots."""

import math
import warnings

import control as ct
import matplotlib
import numpy as np

from softarm_drake.io.figures import save_figure, subplots


def _clean(v):
    v = float(v)
    return v if math.isfinite(v) else None


def analyze(sys: ct.LTI) -> dict:
    """Poles, zeros, stability, DC gain and (for an open loop L) the margins
    of the unity-feedback loop it closes: gain margin (factor and dB),
    phase margin (deg), and the frequencies where they are read (rad/s)."""
    poles = ct.poles(sys)
    zeros = ct.zeros(sys)
    discrete = sys.isdtime(strict=True)
    stable = bool(np.all(np.abs(poles) < 1)) if discrete else bool(np.all(np.real(poles) < 0))
    # Margins from the frequency response on a dense grid, not from
    # python-control's polynomial method: for loops with many poles near
    # z = 1 (Oustaloup filters, integrators at 1 ms) the polynomial roots are
    # ill-conditioned and give spurious crossovers.
    w = _margin_grid(sys)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        gm, pm, _, wcg, wcp, _ = ct.stability_margins(ct.frd(sys, w), returnall=False)
    try:
        dcg = _clean(np.real(ct.dcgain(sys)))
    except (ValueError, ZeroDivisionError, np.linalg.LinAlgError):
        dcg = None
    return {
        "discrete": discrete,
        "poles": [[float(p.real), float(p.imag)] for p in poles],
        "zeros": [[float(z.real), float(z.imag)] for z in zeros],
        "stable": stable,
        "dc_gain": dcg,
        "gain_margin": _clean(gm),
        "gain_margin_db": _clean(20 * math.log10(gm)) if gm and math.isfinite(gm) and gm > 0 else None,
        "phase_margin_deg": _clean(pm),
        "phase_crossover_rad_s": _clean(wcg),
        "gain_crossover_rad_s": _clean(wcp),
    }


def _margin_grid(sys) -> np.ndarray:
    """A dense grid plus, around every lightly damped pole or zero (damping
    below 5 %), points at relative offsets 1e-12 .. 0.1 on both sides: a
    zero on the imaginary axis makes |L| dip through 1 in a band far
    narrower than any uniform grid resolves (the paper's G has two)."""
    w = [frequency_grid([sys], n=6000)]
    pts = np.r_[ct.poles(sys), ct.zeros(sys)]
    if sys.isdtime(strict=True):
        pts = np.log(pts[np.abs(pts) > 1e-12] + 0j) / sys.dt
    rel = np.logspace(-12, -1, 400)
    nyq = math.pi / sys.dt if sys.isdtime(strict=True) else np.inf
    for p in pts[np.isfinite(pts)]:
        w0 = abs(p)
        if w0 > 0 and abs(p.real) < 0.05 * w0 and w0 < nyq:
            w += [w0 * (1 - rel), w0 * (1 + rel)]
    w = np.unique(np.concatenate(w))
    return w[(w > 0) & (w < nyq)]


def frequency_grid(systems, n: int = 400) -> np.ndarray:
    """A common frequency grid covering every system's poles and zeros
    (below the Nyquist frequency of discrete ones)."""
    lo, hi = np.inf, 0.0
    nyq = np.inf
    for sys in systems:
        pts = np.r_[ct.poles(sys), ct.zeros(sys)]
        if sys.isdtime(strict=True):
            nyq = min(nyq, math.pi / sys.dt)
            pts = np.log(pts[np.abs(pts) > 1e-12] + 0j) / sys.dt
        mags = np.abs(pts[np.isfinite(pts)])
        mags = mags[mags > 0]
        if mags.size:
            lo, hi = min(lo, mags.min()), max(hi, mags.max())
    if not np.isfinite(lo):
        lo, hi = 1e-2, 1e2
    hi = min(hi * 10, 0.999 * nyq)
    lo = min(lo / 10, hi / 100)
    return np.logspace(np.log10(lo), np.log10(hi), n)


def plot_bode(systems: dict, path, title: str = "Bode") -> None:
    """Magnitude (dB) and phase (deg) of each named system on one figure."""

    w = frequency_grid(list(systems.values()))
    fig, (am, ap) = subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for name, sys in systems.items():
        resp = ct.frequency_response(sys, w)
        mag = np.squeeze(resp.magnitude)
        phase = np.degrees(np.unwrap(np.squeeze(resp.phase)))
        am.semilogx(w, 20 * np.log10(np.maximum(mag, 1e-300)), label=name)
        ap.semilogx(w, phase, label=name)
    am.set(ylabel="magnitude (dB)", title=title)
    ap.set(ylabel="phase (deg)", xlabel="frequency (rad/s)")
    for a in (am, ap):
        a.grid(True, which="both", alpha=0.3)
    am.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def plot_pole_zero(systems: dict, path, title: str = "poles (x) and zeros (o)") -> None:
    """Pole-zero map; the unit circle is drawn for discrete systems."""

    fig, ax = subplots(figsize=(6.5, 6))
    colors = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    any_discrete = False
    for i, (name, sys) in enumerate(systems.items()):
        c = colors[i % len(colors)]
        p, z = ct.poles(sys), ct.zeros(sys)
        ax.plot(p.real, p.imag, "x", color=c, ms=9, mew=2, label=f"{name} poles")
        if z.size:
            ax.plot(z.real, z.imag, "o", color=c, mfc="none", ms=8, label=f"{name} zeros")
        any_discrete |= sys.isdtime(strict=True)
    if any_discrete:
        th = np.linspace(0, 2 * np.pi, 400)
        ax.plot(np.cos(th), np.sin(th), "k--", lw=0.8, label="unit circle")
        ax.set_aspect("equal")
    else:
        ax.axvline(0, color="k", lw=0.8)
    ax.set(xlabel="real", ylabel="imaginary", title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
