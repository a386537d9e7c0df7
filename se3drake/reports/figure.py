"""The one way the reports make a figure: matplotlib's ``Figure`` on the Agg canvas
(never pyplot, so a user's backend and open figures are left alone), with matplotlib
loaded when the first figure is drawn: a verb that draws none (``--no-plots``, a
linearisation read from Python) never loads it.
"""

from __future__ import annotations


def new_figure(figsize, dpi, layout="constrained", three_d=False):
    """A ``Figure`` of ``figsize`` inches at ``dpi``, with its Agg canvas attached
    (``layout``: matplotlib's layout engine, None for none; ``three_d``: registers the
    ``projection="3d"`` axes)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # deferred: matplotlib
    from matplotlib.figure import Figure  # deferred: matplotlib, only to draw
    if three_d:
        from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  deferred: the 3d projection
    fig = Figure(figsize=figsize, dpi=dpi, layout=layout)
    FigureCanvasAgg(fig)
    return fig
