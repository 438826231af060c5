"""Figures without pyplot: no backend is chosen or switched (a notebook keeps its own), and no
figure stays registered after it is saved."""

from __future__ import annotations

from typing import Any

from matplotlib.figure import Figure


def subplots(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float], **kwargs: Any) -> tuple[Figure, Any]:
    """A new figure and its axes, as ``pyplot.subplots`` returns them. The tight layout is worked
    out once, when the figure is drawn (a ``tight_layout()`` call draws it one more time)."""
    fig = Figure(figsize=figsize, layout="tight")
    return fig, fig.subplots(nrows, ncols, **kwargs)
