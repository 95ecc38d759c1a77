"""The report page: one HTML file with every section, its table of contents and the plotly.js
bundle inline. Its Content-Security-Policy allows no source but the page itself (inline scripts
and styles, data: images), so a browser fetches nothing when it opens it, on- or offline."""
from __future__ import annotations

from datetime import datetime, timezone

from qcar.io import html

from .figures import plotly_js

__all__ = ["render", "write", "CSP"]

CSP = ("default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data: blob:; "
       "font-src data:; connect-src 'none'")

_STYLE = """
body{font-family:system-ui,sans-serif;margin:0 auto;max-width:1100px;padding:12px 20px;color:#222}
h1{font-size:22px} h2{font-size:18px;margin-top:28px;border-bottom:2px solid #ccc;padding-bottom:4px}
.path{color:#666;font-family:monospace;font-size:12px} .note{color:#8a5a00;font-size:13px}
nav li{margin:2px 0} .plot{margin:8px 0} section{margin-bottom:24px}
"""


def render(sections) -> str:
    """The page of ``sections`` (qcar.report.section.Section), in the order given."""
    import qcar

    now = datetime.now(timezone.utc).replace(microsecond=0).isoformat()
    toc = "".join(f"<li><a href=\"#s{i}\">{html.esc(s.title)}</a> {html.badge(s.verdict, s.ok)}</li>"
                  for i, s in enumerate(sections, 1))
    body = "\n".join(f"<section id=\"s{i}\" class=\"qcar-section\" data-kind=\"{html.esc(s.kind)}\">"
                     f"<h2>{html.esc(s.title)}</h2><p class=\"path\">{html.esc(s.kind)}: {html.esc(s.path)}</p>"
                     f"{s.body()}</section>" for i, s in enumerate(sections, 1))
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta http-equiv=\"Content-Security-Policy\" content=\"{CSP}\">"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>qcar report</title><style>{_STYLE}</style>"
            f"<script type=\"text/javascript\">{plotly_js()}</script></head>\n<body>"
            f"<h1>qcar report</h1><p class=\"path\">written {now} by qcar {html.esc(qcar.__version__)}</p>"
            f"<nav><ol>{toc}</ol></nav>\n{body}\n</body></html>\n")


def write(sections, out) -> None:
    """The page, written atomically (no half-written report)."""
    from qcar.io.outfiles import atomic_write

    text = render(sections)
    with atomic_write(out, "--out") as fh:
        fh.write(text)
