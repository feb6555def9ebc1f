"""A picture of a knowledge database: where it has data and what it holds."""

from pathlib import Path

import numpy as np

from softarm_drake.io.figures import save_figure, subplots

#: the paper's lookup example [XU22 §3.2], shown when it lies in the grid
EXAMPLE_QUERY_M = (0.111, 0.098, 0.733)


def plot_database(store, path: Path) -> Path:
    """Three panels: the stored steady PEA pressure on the y = 0 slice, the
    stored bending pressures on a z slice through the example query, and the
    5-channel sequence of the example's knowledge point (or of the grid's
    central reachable point when the example is outside the grid)."""
    shape = store.shape
    data = np.asarray(store.data)
    flags = np.asarray(store.flags).reshape(shape).astype(bool)
    last = data[:, -1, :].astype(float).reshape(shape + (data.shape[2],))
    axes_m = [np.round((np.arange(n) + lo) * store.spacing, 9) for n, lo in zip(shape, store.lo, strict=True)]
    try:
        point, flat = store.nearest_reachable(EXAMPLE_QUERY_M)
        label = f"stored outputs at {point.round(3).tolist()} m\n(the paper's lookup example)"
    except Exception:
        reach = np.flatnonzero(store.flags)
        flat = int(reach[len(reach) // 2]) if len(reach) else 0
        label = "stored outputs at a central reachable point"
    ix, iy, iz = np.unravel_index(flat, shape)
    j0 = int(np.argmin(np.abs(axes_m[1])))

    fig, ax = subplots(1, 3, figsize=(15, 4.6))
    pea = np.where(flags[:, j0, :], last[:, j0, :, 0], np.nan) / 1e3
    im = ax[0].pcolormesh(axes_m[0], axes_m[2], pea.T, shading="nearest", cmap="viridis")
    fig.colorbar(im, ax=ax[0], label="PEA pressure, last stored step (kPa)")
    ax[0].set(title=f"y = {axes_m[1][j0]:.2f} m slice (blank: unreachable)", xlabel="x (m)", ylabel="z (m)")
    ax[0].set_aspect("equal")
    bend = np.where(flags[:, :, iz], last[:, :, iz, 1:].max(axis=-1), np.nan) / 1e3
    im = ax[1].pcolormesh(axes_m[0], axes_m[1], bend.T, shading="nearest", cmap="magma")
    fig.colorbar(im, ax=ax[1], label="largest bending-chamber pressure (kPa)")
    ax[1].plot(axes_m[0][ix], axes_m[1][iy], "c+", ms=12, mew=2)
    ax[1].set(title=f"z = {axes_m[2][iz]:.2f} m slice", xlabel="x (m)", ylabel="y (m)")
    ax[1].set_aspect("equal")
    seq = data[flat].astype(float) / 1e3
    t = store.header["step_offset_s"] + store.header["step_period_s"] * np.arange(seq.shape[0])
    for k, name in enumerate(store.header["channels"]):
        ax[2].step(t, seq[:, k], where="post", label=name)
    ax[2].set(title=label, xlabel="time in trial (s)", ylabel="stored output (kPa)")
    ax[2].legend(ncol=3, fontsize=8)
    ax[2].grid(alpha=0.3)
    fig.suptitle(
        f"{Path(store.path).name}: {int(flags.sum())} of {flags.size} points reachable, "
        f"{store.spacing * 100:g} cm grid"
    )
    fig.tight_layout()
    path = Path(path)
    save_figure(fig, path, dpi=110)
    return path
