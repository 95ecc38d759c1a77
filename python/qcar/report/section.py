"""One part of a report: what was read (its kind and path), its verdict, and its content as HTML
fragments and plotly figures in page order."""
from __future__ import annotations

from dataclasses import dataclass, field

from qcar.io import html

__all__ = ["Section", "ReportError"]


class ReportError(ValueError):
    """A path the report cannot read (one line naming it, exit code 2)."""


@dataclass
class Section:
    kind: str                  # "certificate", "campaign", "hil", "synthesis", "stability map"
    path: str
    title: str
    verdict: str
    ok: bool | None            # the verdict's colour: passed, failed, or judges nothing (None)
    parts: list = field(default_factory=list)   # HTML strings and plotly figures
    notes: list = field(default_factory=list)   # what the section could not show, and why

    def add(self, *parts) -> Section:
        self.parts.extend(parts)
        return self

    def note(self, text: str) -> Section:
        self.notes.append(text)
        return self

    @property
    def figures(self) -> list:
        return [p for p in self.parts if not isinstance(p, str)]

    def body(self) -> str:
        """The section's HTML (its figures as plotly fragments: the page supplies plotly.js)."""
        from .figures import fragment

        out = [f"<p>{html.badge(self.verdict, self.ok)}</p>"]
        out += [f"<p class=\"note\">{html.esc(n)}</p>" for n in self.notes]
        out += [p if isinstance(p, str) else f"<div class=\"plot\">{fragment(p)}</div>" for p in self.parts]
        return "\n".join(out)

    def _repr_html_(self) -> str:
        """A notebook's view: the section with plotly.js inline (the output is self-contained)."""
        from .figures import plotly_js

        return (f"<div class=\"qcar-report\"><script type=\"text/javascript\">{plotly_js()}</script>"
                f"<h3>{html.esc(self.title)}</h3>{self.body()}</div>")
