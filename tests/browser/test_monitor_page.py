"""The live monitor in a real browser: headless Chromium (the system's ``chromium``, driven by
playwright) opens the page before a short lockstep run and follows it: the drive disabled, then
enabled, then disabled again at the end, the plots drawn, no console error.

The run is held (its ``on_cycle`` hook waits) at two points until the page has shown the state of
that moment, so the test does not depend on how fast the machine is. The browser is the fixture of this
directory (skipped where Chromium or playwright is missing)."""
import threading

from qcar.hil.monitor import Monitor, MonitorServer

HOLD_S = 60.0            # the run waits at most this long for the page
WAIT_MS = 30_000         # the page has this long to show a state

DRIVE = "document.getElementById('drive-state')"
# pixels of a series' colour inside a plot's axes (the legend swatch above them excluded)
SERIES_PIXELS = """(id) => {
  const c = document.getElementById('plot-' + id);
  const top = Math.ceil(23 * (window.devicePixelRatio || 1));
  const d = c.getContext('2d').getImageData(0, top, c.width, c.height - top).data;
  let n = 0;
  for (let i = 0; i < d.length; i += 4) {
    if (d[i] === 31 && d[i + 1] === 119 && d[i + 2] === 180 && d[i + 3] === 255) { n++; }
  }
  return n;
}"""


def drive_badge(page):
    return page.evaluate(f"() => [{DRIVE}.textContent, {DRIVE}.dataset.enabled]")


def test_the_page_follows_a_lockstep_run(browser, make_session):
    release = {"start": threading.Event(), "running": threading.Event()}

    def hold(slot, session):
        ctrl = session.ctrl
        if ctrl.cycles == 1:                                   # the drive's first status
            release["start"].wait(HOLD_S)
        elif ctrl.phase == "running" and ctrl.ticks == 500:    # half way through the run
            release["running"].wait(HOLD_S)

    monitor = Monitor()
    session = make_session(monitor=monitor, duration=1.0, on_cycle=hold)
    errors = []
    with MonitorServer(monitor, 0) as server:
        page = browser.new_page()
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        runner = threading.Thread(target=session.run)
        try:
            page.goto(server.url)
            page.wait_for_function("() => document.getElementById('run-status').textContent"
                                   ".startsWith('waiting')", timeout=WAIT_MS)
            runner.start()
            seen = []
            page.wait_for_function(f"() => {DRIVE}.textContent === 'SWITCH_ON_DISABLED'",
                                   timeout=WAIT_MS)
            seen.append(drive_badge(page))
            release["start"].set()
            page.wait_for_function(f"() => {DRIVE}.dataset.enabled === 'true'", timeout=WAIT_MS)
            seen.append(drive_badge(page))
            assert page.evaluate("() => document.getElementById('run-status').textContent") == "running"
            release["running"].set()
            runner.join(HOLD_S)
            assert not runner.is_alive() and session.summary["ended"] == "completed"
            page.wait_for_function("() => window.qcarMonitor.ended === true", timeout=WAIT_MS)
            seen.append(drive_badge(page))
            assert seen == [["SWITCH_ON_DISABLED", "false"], ["OPERATION_ENABLED", "true"],
                            ["READY_TO_SWITCH_ON", "false"]]
            assert page.evaluate("() => document.getElementById('run-status').textContent") == \
                "ended: completed"
            states = page.eval_on_selector_all(
                "#transitions tbody tr", "rows => rows.map(r => r.cells[4].textContent)")
            assert states == [e["state"] for e in monitor.snapshot()["transitions"]]
            assert states[0] == "SWITCH_ON_DISABLED" and "OPERATION_ENABLED" in states
            assert states[-1] == "READY_TO_SWITCH_ON"
            drawn = page.evaluate("() => window.qcarMonitor.drawn")
            for plot in ("force", "acc", "vel", "plant"):
                assert drawn[plot] > 20, (plot, drawn)
                assert page.evaluate(SERIES_PIXELS, plot) > 50, plot
            assert errors == []
        finally:
            for event in release.values():
                event.set()
            if runner.is_alive() or runner.ident is not None:
                runner.join(HOLD_S)
            page.close()
