"""The one way this package makes and saves a figure.

Matplotlib's object-oriented API (:class:`matplotlib.figure.Figure`) needs no
pyplot and no backend: nothing is set at import, no global figure state is
kept (figures are safe to make from worker processes and threads), and
``savefig`` renders PNG with Agg on its own.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure


def subplots(nrows: int = 1, ncols: int = 1, *, figsize, **kw):
    """(Figure, axes) as ``pyplot.subplots`` would return them, without pyplot."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kw)


def figure(*, figsize) -> Figure:
    """An empty figure (add axes with ``fig.add_subplot``, e.g. ``projection="3d"``)."""
    return Figure(figsize=figsize)


def save_figure(fig: Figure, path, *, dpi: int = 120) -> Path:
    """Write ``fig`` to ``path`` (format from the suffix); returns the path."""
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    return path
