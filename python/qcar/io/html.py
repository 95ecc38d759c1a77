"""HTML fragments for notebooks (the result objects' ``_repr_html_``) and the HTML report: escaped
text, tables, a verdict badge and a matplotlib figure as inline SVG.

Every fragment carries its own inline styles and no script, so it renders the same in Jupyter, in
a notebook viewer that strips scripts, and inside the report page; nothing is fetched from the
network when it is shown."""
from __future__ import annotations

import html
import io
import math

__all__ = ["esc", "num", "table", "fields", "badge", "svg", "card", "line_svg"]

_CELL = "padding:2px 8px;border-bottom:1px solid #ddd;text-align:{align}"
_OK, _BAD, _NEUTRAL = "#1b7f3b", "#b3261e", "#555"


def esc(value) -> str:
    """``value`` as HTML text."""
    return html.escape(str(value), quote=True)


def num(value, digits: int = 4, unit: str = "") -> str:
    """A number as text with ``digits`` significant digits (an int as it is; None, NaN and inf in
    words), and its unit."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        text = str(value)
    elif isinstance(value, float):
        if math.isnan(value):
            return "—"
        text = ("∞" if value > 0 else "−∞") if math.isinf(value) else f"{value:.{digits}g}"
    else:
        return str(value)
    return f"{text} {unit}" if unit else text


def _cell(value, tag: str = "td") -> str:
    text = value if isinstance(value, str) else num(value)
    align = "left" if isinstance(value, str) else "right"
    return f"<{tag} style=\"{_CELL.format(align=align)}\">{esc(text)}</{tag}>"


def table(rows, header=None, caption: str = "") -> str:
    """Rows (lists of cells: numbers are right-aligned and formatted by :func:`num`) as a table."""
    out = ["<table style=\"border-collapse:collapse;font-size:13px;margin:4px 0\">"]
    if caption:
        out.append(f"<caption style=\"text-align:left;font-weight:bold;padding:2px 0\">{esc(caption)}</caption>")
    if header:
        out.append("<thead><tr>" + "".join(_cell(h if isinstance(h, str) else str(h), "th") for h in header)
                   + "</tr></thead>")
    out.append("<tbody>")
    out += ["<tr>" + "".join(_cell(v) for v in row) + "</tr>" for row in rows]
    out.append("</tbody></table>")
    return "".join(out)


def fields(pairs, caption: str = "") -> str:
    """(name, value) pairs as a two-column table."""
    return table([[str(k), v if isinstance(v, str) else num(v)] for k, v in pairs], caption=caption)


def badge(text: str, ok: bool | None) -> str:
    """A verdict: green when ``ok``, red when not, grey when it judges nothing (None)."""
    colour = _NEUTRAL if ok is None else _OK if ok else _BAD
    return (f"<span class=\"qcar-verdict\" data-ok=\"{'' if ok is None else str(bool(ok)).lower()}\" "
            f"style=\"display:inline-block;padding:2px 8px;border-radius:4px;color:#fff;"
            f"background:{colour};font-weight:bold\">{esc(text)}</span>")


def svg(fig) -> str:
    """A matplotlib figure as inline SVG markup (the figure is closed)."""
    from qcar.io.report import pyplot

    buf = io.StringIO()
    try:
        fig.savefig(buf, format="svg", bbox_inches="tight")
    finally:
        pyplot().close(fig)
    text = buf.getvalue()
    return text[text.find("<svg"):]       # no XML prolog or DOCTYPE inside an HTML page


def line_svg(x, curves, xlabel: str, ylabel: str, logx: bool = False, hline: float | None = None,
             size=(6.0, 2.6)) -> str:
    """A small line plot as SVG: ``curves`` is a list of (label, y, style) over ``x``."""
    from qcar.io.report import pyplot

    fig, ax = pyplot().subplots(figsize=size)
    for label, y, style in curves:
        (ax.semilogx if logx else ax.plot)(x, y, style, lw=1.0, label=label)
    if hline is not None:
        ax.axhline(hline, color="k", ls=":", lw=0.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, which="both")
    if len(curves) > 1:
        ax.legend(fontsize=8)
    return svg(fig)


def card(title: str, *parts: str) -> str:
    """A titled block around ``parts`` (HTML already escaped)."""
    return (f"<div class=\"qcar-card\" style=\"font-family:sans-serif;border:1px solid #ccc;border-radius:6px;"
            f"padding:8px 12px;margin:4px 0;max-width:900px\"><div style=\"font-weight:bold;margin-bottom:4px\">"
            f"{esc(title)}</div>{''.join(parts)}</div>")
