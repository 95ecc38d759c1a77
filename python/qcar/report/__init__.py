"""The HTML report (``qcar report``): one self-contained page of the results a controller's
review needs, each kind read from what the commands above it wrote.

    detect       what a path is, told from its contents (certificate, campaign, HIL run, synthesis,
                 stability map), with a clear error for anything else
    section      Section: one part of the page (kind, verdict, HTML and plotly figures); ReportError
    certificate  claims, verdict, μ bounds with the proof's intervals, the worst case
    campaign     the verdict against the certificate, the cases over the parameters, the worst runs;
                 the stability map of ``qcar campaign map``
    hil          how the run ended, the gate, faults, signals, drive state, frames per CAN ID
    synthesis    iterations, weights, RS/RP μ of a ``qcar synth`` controller
    figures      plotly figures as page fragments, plotly.js inline once
    page         the page, written atomically

In a notebook, ``qcar.report.read(path)`` gives the Section, which shows itself (``_repr_html_``).
"""
from __future__ import annotations

from .detect import KINDS, detect
from .section import ReportError, Section

__all__ = ["KINDS", "ReportError", "Section", "detect", "read", "build", "write"]


def read(path, rig=None, trust=()) -> Section:
    """The Section of ``path`` (its kind detected); ``rig``: a rig TOML for certificates; ``trust``:
    the public keys a campaign's certificate is verified with (as ``qcar campaign report``)."""
    kind = detect(path)
    if kind == "certificate":
        from .certificate import section

        return section(path, rig)
    if kind == "campaign":
        from .campaign import section

        return section(path, trust=trust)
    if kind == "stability map":
        from .campaign import map_section

        return map_section(path)
    if kind == "hil":
        from .hil import section

        return section(path)
    from .synthesis import section

    return section(path)


def build(paths, rig=None, trust=()) -> list[Section]:
    """The sections of ``paths``, in order (ReportError at the first path that is none of KINDS)."""
    return [read(p, rig, trust) for p in paths]


def write(sections, out) -> None:
    from .page import write as write_page

    write_page(sections, out)
