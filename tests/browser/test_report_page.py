"""The report in a real browser: headless Chromium opens the page of a signed certificate, a
campaign and a gated lockstep HIL run, offline; no console error, no request beyond the file, and
every plot drawn (plotly's SVG holds marks with a non-empty path)."""
from __future__ import annotations

import pytest

from qcar import report
from qcar.cli import main
from report.artifacts import artifacts


@pytest.fixture(scope="module")
def page_file(tmp_path_factory):
    made = artifacts(tmp_path_factory)
    out = made.dir / "report.html"
    assert main(["report", str(made.cert), str(made.campaign), str(made.hil), "--out", str(out),
                 "--trust", str(made.keys / "lab.pub")]) == 0
    expected = sum(len(s.figures) for s in report.build([made.cert, made.campaign, made.hil],
                                                            trust=(made.keys / "lab.pub",)))
    return out, expected


def test_the_report_opens_offline_with_every_plot_drawn(page_file, open_page, plotly_marks):
    out, expected = page_file
    visit = open_page(out)
    page = visit.page
    page.wait_for_function("() => typeof Plotly === 'object' && document.querySelectorAll('.plotly-graph-div').length"
                           " > 0 && Array.from(document.querySelectorAll('.plotly-graph-div')).every("
                           "d => d.querySelector('svg.main-svg'))", timeout=120000)
    visit.check()
    kinds = page.eval_on_selector_all("section.qcar-section", "els => els.map(e => e.dataset.kind)")
    assert kinds == ["certificate", "campaign", "hil"]
    marks = plotly_marks(page)
    # the certificate's μ plot, the campaign's map, the HIL run's chassis, forces, sensors, drive state, frames
    assert len(marks) == expected == 7
    blank = [m for m in marks if m["svg"] == 0 or m["marks"] == 0]
    assert not blank, blank
    verdicts = page.eval_on_selector_all("section .qcar-verdict", "els => els.map(e => e.dataset.ok)")
    assert verdicts[:1] == ["true"]                     # the certificate: robustly stable
    page.screenshot(path=str(out.with_suffix(".png")), full_page=True)


def test_a_page_that_reaches_for_the_network_fails_the_check(tmp_path, open_page):
    """The fixture's own check can fail: a page with an external script is caught."""
    bad = tmp_path / "bad.html"
    bad.write_text('<!DOCTYPE html><html><head><script src="https://cdn.example.invalid/x.js"></script></head>'
                   '<body><script>console.error("boom")</script></body></html>')
    visit = open_page(bad)
    with pytest.raises(AssertionError):
        visit.check()
    assert visit.blocked == ["https://cdn.example.invalid/x.js"]
    assert "boom" in visit.errors
