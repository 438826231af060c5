"""Figures without pyplot: no backend is chosen or switched (a notebook keeps its own), and no
figure stays registered after it is saved."""

from __future__ import annotations

from typing import Any

from matplotlib.figure import Figure

RUN_MARGINS_IN = (0.85, 0.2, 0.55, 0.5)
"""A run figure's margins, left, right, bottom and top [in]: room for tick labels, an axis label
and a title at the default font sizes."""


def subplots(
    nrows: int = 1,
    ncols: int = 1,
    *,
    figsize: tuple[float, float],
    margins_in: tuple[float, float, float, float] | None = None,
    gap_in: float = 0.45,
    **kwargs: Any,
) -> tuple[Figure, Any]:
    """A new figure and its axes, as ``pyplot.subplots`` returns them. With ``margins_in`` (left,
    right, bottom, top [in]) and ``gap_in`` between rows of axes [in] the layout is fixed; else the
    tight layout is worked out once, when the figure is drawn (that costs a second draw: a third
    of the time of saving a run's figures)."""
    if margins_in is None:
        fig = Figure(figsize=figsize, layout="tight")
        return fig, fig.subplots(nrows, ncols, **kwargs)
    fig = Figure(figsize=figsize)
    (w, h), (left, right, bottom, top) = figsize, margins_in
    axes_h = (h - bottom - top - (nrows - 1) * gap_in) / nrows
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h, hspace=gap_in / axes_h)
    return fig, fig.subplots(nrows, ncols, **kwargs)
