"""Figures without a global backend: ``subplots`` builds a ``matplotlib.figure.Figure``
directly (no pyplot state, no backend chosen at import), ``save`` writes it as PNG. Works
headless and inside Jupyter alike (display a returned figure with ``IPython.display``)."""

from __future__ import annotations

import pathlib

__all__ = ["save", "subplots"]

DPI = 130  # PNG resolution of every figure the package writes


def subplots(nrows: int = 1, ncols: int = 1, **kwargs):
    """``(fig, axes)`` like ``pyplot.subplots``, on a standalone ``Figure``."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=kwargs.pop("figsize", None))
    axes = fig.subplots(nrows, ncols, **kwargs)
    return fig, axes


def save(fig, path) -> pathlib.Path:
    """Write ``fig`` as a PNG at ``path`` (folders created); returns the path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)  # render with Agg whatever pyplot's backend is
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return path
