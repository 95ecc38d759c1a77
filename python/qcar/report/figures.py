"""Plotly figures as fragments of the report page, and the plotly.js bundle the page embeds once.

Plotly (not bokeh): its Python package is pure Python and needs neither pandas nor a server, its
offline bundle is one script that the page carries inline (nothing is fetched when the page is
opened), and it draws log-frequency axes, filled bands and hover text with units, which the μ plots
and the HIL traces need. The traces are SVG (``scatter``), not WebGL: a long signal is thinned to
its per-bucket extremes instead (:func:`thin`), so that a page renders on a machine without a GPU."""
from __future__ import annotations

import itertools

import numpy as np

__all__ = ["plotly_js", "fragment", "thin", "MAX_POINTS", "new_figure"]

MAX_POINTS = 4000           # per trace: a 1 kHz signal of an hour keeps its peaks in 4000 points
_IDS = itertools.count()


def plotly_js() -> str:
    """The plotly.js bundle (minified) that the plotly package ships."""
    from plotly.offline import get_plotlyjs

    return get_plotlyjs()


def new_figure(title: str, xlabel: str, ylabel: str, logx: bool = False, height: int = 380):
    import plotly.graph_objects as go

    fig = go.Figure()
    fig.update_layout(title=dict(text=title, font=dict(size=14)), height=height, template="plotly_white",
                      margin=dict(l=60, r=20, t=40, b=50), legend=dict(font=dict(size=11)),
                      hovermode="closest")
    fig.update_xaxes(title_text=xlabel, type="log" if logx else "linear", showgrid=True)
    fig.update_yaxes(title_text=ylabel, showgrid=True)
    return fig


def fragment(fig) -> str:
    """The figure as a <div> and the script that draws it (plotly.js is the page's, not repeated)."""
    return fig.to_html(full_html=False, include_plotlyjs=False, div_id=f"qcar-plot-{next(_IDS)}",
                       config={"displaylogo": False, "responsive": True})


def thin(x, y, limit: int = MAX_POINTS):
    """(x, y) with at most about ``limit`` points: each of limit/2 buckets keeps its smallest and
    its largest y in time order, so peaks and spikes survive (a plain stride would drop them)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    n = len(x)
    if n <= limit:
        return x, y
    edges = np.linspace(0, n, limit // 2 + 1).astype(int)
    keep = []
    for a, b in zip(edges[:-1], edges[1:]):
        if b <= a:
            continue
        seg = y[a:b]
        finite = np.isfinite(seg)
        if not finite.any():
            keep.append(a)
            continue
        lo = a + int(np.nanargmin(np.where(finite, seg, np.inf)))
        hi = a + int(np.nanargmax(np.where(finite, seg, -np.inf)))
        keep += sorted({lo, hi})
    idx = np.asarray(keep)
    return x[idx], y[idx]
