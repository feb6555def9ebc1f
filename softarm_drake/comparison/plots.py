"""Figures of a controller comparison: step responses and commands, loop
Bode plots and closed-loop pole-zero maps."""

import control as ct
import numpy as np

from softarm_drake.io.figures import save_figure, subplots

UNITS = {
    "finger": ("deformation (mm)", 1e3, "pressure set-point (kPa)", 1e-3),
    "identified": ("deformation (mm)", 1e3, "pressure set-point (kPa)", 1e-3),
    "paper": ("y (G's units)", 1.0, "u (G's units)", 1.0),
}


def plot_steps(out, plant: str, runs: dict, info: dict) -> list[str]:
    if plant == "arm":
        return _plot_arm(out, runs, info)
    ylab, ys, ulab, us = UNITS[plant]
    ref = info.get("reference_m", info.get("reference", 1.0))
    fig, (ay, au) = subplots(2, 1, figsize=(10, 7), sharex=True)
    for name, r in runs.items():
        ay.plot(r["t"], np.asarray(r["y"]) * ys, label=name.upper())
        au.plot(r["t"], np.asarray(r["u"]) * us, label=name.upper())
    t_end = max(float(np.asarray(r["t"])[-1]) for r in runs.values())
    ay.plot([0, t_end], [ref * ys] * 2, "k--", lw=0.8, label="reference")
    ay.axhspan(ref * ys * 0.98, ref * ys * 1.02, color="0.85", label="±2 %")
    ay.set(ylabel=ylab, title=f"step responses, plant: {plant}")
    au.set(ylabel=ulab, xlabel="time (s)")
    for a in (ay, au):
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, out / "step_response.png", dpi=110)
    if plant == "paper":  # the first milliseconds, where everything happens
        for a in (ay, au):
            a.set_xlim(0, 0.05)
        ay.set_title("step responses, first 50 ms")
        save_figure(fig, out / "step_response_zoom.png", dpi=110)
        return ["step_response.png", "step_response_zoom.png"]
    return ["step_response.png"]


def plot_loops(out, loops: dict) -> list[str]:
    from softarm_drake.analysis.stability import plot_bode, plot_pole_zero

    plot_bode({k.upper(): v for k, v in loops.items()}, out / "loop_bode.png", title="loop L = C G")
    closed = {k.upper(): ct.feedback(v, 1) for k, v in loops.items()}
    plot_pole_zero(closed, out / "closed_loop_pzmap.png", title="closed loop T = L / (1 + L)")
    return ["loop_bode.png", "closed_loop_pzmap.png"]


def _plot_arm(out, runs, info):
    fig, axes = subplots(3, 1, figsize=(10, 9), sharex=True)
    target = info["target_m"]
    for name, r in runs.items():
        for k, ax in enumerate(axes):
            ax.plot(r["t"], np.asarray(r["tip"])[:, k] * 1e3, label=name)
    for k, ax in enumerate(axes):
        ax.axhline(target[k] * 1e3, color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"{'xyz'[k]} (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, ncol=3)
    axes[0].set_title("arm control test: true tip per controller")
    axes[-1].set_xlabel("time in trial (s)")
    fig.tight_layout()
    save_figure(fig, out / "step_response.png", dpi=110)
    return ["step_response.png"]
