"""Headless Chromium for the browser tests: the HTML report's pages, and any page qcar serves on
127.0.0.1 (the live monitor's tests use the same fixtures).

API (pytest fixtures of this directory; a test takes them by name):

``chromium_path`` (session)  the system Chromium (Debian's ``chromium``: ``QCAR_CHROMIUM`` or
                             /usr/bin/chromium, chromium-browser, google-chrome on PATH). The test is
                             skipped where there is none, or where playwright is not installed.
``browser`` (module)         a playwright sync ``Browser``: that Chromium, headless, closed after the
                             module (playwright's sync API holds an asyncio loop in this thread while it
                             is open, which would break asyncio.run in later tests, e.g. Dask's client).
``open_page`` (function)     ``open_page(url, allow=(), timeout_ms=120000) -> Visit``: a new page that
                             records every console message, uncaught page error and request, then goes
                             to ``url`` (a ``Path`` is opened as file://) and waits for its load event.
                             Requests are answered only for ``url`` itself and for URLs starting with
                             one of ``allow`` (e.g. ``"http://127.0.0.1:8765/"`` for a served page);
                             any other is aborted and recorded, so a page that tries the network
                             fails ``Visit.check()``. Pages are closed after the test.
``Visit``                    ``.page`` (playwright Page), ``.console`` [(type, text)], ``.errors``
                             (console errors and page errors), ``.blocked`` (URLs refused),
                             ``.check()`` asserts no errors and nothing blocked.
``plotly_marks`` (function)  ``plotly_marks(page) -> list``: per plotly graph on the page: {"id", "svg": number of svg.main-svg,
                             "marks": drawn marks (trace paths, bars, points whose
                             path is non-empty, holds no NaN and has a box of non-zero size)}.
"""
from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import pytest

_CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str | None:
    """The Chromium executable to drive (None: none installed)."""
    env = os.environ.get("QCAR_CHROMIUM")
    if env:
        return env if os.access(env, os.X_OK) else None
    if os.access("/usr/bin/chromium", os.X_OK):
        return "/usr/bin/chromium"
    for name in _CANDIDATES:
        found = shutil.which(name)
        if found:
            return found
    return None


@pytest.fixture(scope="session")
def chromium_path():
    pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[test]')")
    path = find_chromium()
    if path is None:
        pytest.skip("no Chromium on this machine (apt-get install chromium)")
    return path


@pytest.fixture(scope="module")
def browser(chromium_path):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        # (--no-sandbox: CI runs as root, where Chromium's sandbox refuses to start)
        b = pw.chromium.launch(executable_path=chromium_path, headless=True,
                               args=["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"])
        try:
            yield b
        finally:
            b.close()


@dataclass
class Visit:
    page: object
    console: list = field(default_factory=list)
    page_errors: list = field(default_factory=list)
    blocked: list = field(default_factory=list)

    @property
    def errors(self) -> list:
        return [text for kind, text in self.console if kind == "error"] + self.page_errors

    def check(self) -> None:
        assert not self.errors, f"errors in the page: {self.errors}"
        assert not self.blocked, f"the page tried the network: {self.blocked}"


@pytest.fixture
def open_page(browser):
    contexts = []

    def open_(url, allow=(), timeout_ms: int = 120000) -> Visit:
        url = Path(url).resolve().as_uri() if isinstance(url, Path) else str(url)
        ctx = browser.new_context(viewport={"width": 1280, "height": 900})
        contexts.append(ctx)
        page = ctx.new_page()
        visit = Visit(page)
        page.on("console", lambda msg: visit.console.append((msg.type, msg.text)))
        page.on("pageerror", lambda exc: visit.page_errors.append(str(exc)))

        def route(r):
            req_url = r.request.url
            if req_url == url or any(req_url.startswith(a) for a in allow):
                r.continue_()
            else:
                visit.blocked.append(req_url)
                r.abort()

        ctx.route("**/*", route)
        page.goto(url, wait_until="load", timeout=timeout_ms)
        return visit

    yield open_
    for ctx in contexts:
        ctx.close()


_MARKS_JS = """
() => Array.from(document.querySelectorAll('.plotly-graph-div')).map(div => {
  const paths = Array.from(div.querySelectorAll('.scatterlayer .trace path.js-line, .scatterlayer .trace path.point,'
    + ' .barlayer .trace path, .scatterlayer .trace .points path'));
  const drawn = p => {
    const d = p.getAttribute('d') || '';
    if (d.includes('NaN') || d.replace(/[MZ\\s]/g, '').length === 0) return false;
    const box = p.getBoundingClientRect();
    return box.width > 0 || box.height > 0;
  };
  return {id: div.id, svg: div.querySelectorAll('svg.main-svg').length, marks: paths.filter(drawn).length};
})
"""


@pytest.fixture
def plotly_marks():
    """What each plotly graph on a page drew (see the module docstring)."""
    return lambda page: page.evaluate(_MARKS_JS)
