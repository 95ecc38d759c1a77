"""The lockstep fast path (qcar.hil.fastcycle) writes the files the Python nodes write.

Every scenario runs twice, with the steady ticks in C++ (the default) and with every tick in
Python (``fast_cycle=False``, the nodes as they were before the fast path existed), and the
two runs' bus.log, signals_plant.csv, signals_controller.csv and summary.json must be the same
bytes. The only columns and keys allowed to differ are wall-clock measurements: the
controller's reply_ms (the time from SYNC to the drive's status, measured by whichever code
ran the tick), the summary's start time, wall time and rate, and the count of ticks the fast
path ran. Each scenario also checks that the fast path did run most ticks, so that a
comparison of two Python runs cannot pass for one.
"""
import json

import numpy as np
import pytest

import qcar
from qcar.hil import fastcycle

WALL_KEYS = ("started", "wall_time_s", "ticks_per_s", "fast_cycle_ticks")


def controller_rows(path):
    """signals_controller.csv without its reply_ms column (wall clock)."""
    lines = path.read_text().splitlines()
    col = lines[0].split(",").index("reply_ms")
    return [",".join(v for i, v in enumerate(line.split(",")) if i != col) for line in lines]


def summary_of(path):
    s = json.loads(path.read_text())
    for key in WALL_KEYS:
        s.pop(key)
    if s["traceback"] is not None:     # an error's stack names the loop that ran the tick
        s["traceback"] = s["traceback"].strip().splitlines()[-1]
    return s


def run_both(make_session, **kw):
    runs = []
    for fast in (True, False):
        session = make_session(fast_cycle=fast, **kw)
        summary = session.run()
        runs.append((session.log_dir, summary))
    (fast_dir, fast), (py_dir, py) = runs
    for name in ("bus.log", "signals_plant.csv"):
        assert (fast_dir / name).read_bytes() == (py_dir / name).read_bytes(), name
    assert controller_rows(fast_dir / "signals_controller.csv") == \
        controller_rows(py_dir / "signals_controller.csv")
    assert summary_of(fast_dir / "summary.json") == summary_of(py_dir / "summary.json")
    assert py["fast_cycle_ticks"] == 0
    return fast


def test_a_quiet_run_is_the_same_bytes_and_runs_in_cpp(make_session):
    summary = run_both(make_session, duration=2.0)
    assert summary["ended"] == "completed"
    # every tick but the heartbeat ticks (1 in 100), the enabling and the last one
    assert summary["fast_cycle_ticks"] >= 0.97 * summary["ticks"]


def test_a_state_space_controller_off_the_force_grid_is_the_same_bytes(make_session):
    # a command off the 1 mN grid: the frame's rounding (half to even) is the C++ encoder's
    A, B = np.array([[0.5]]), np.array([[0.0, 0.0, 1.0]])
    C, D = np.array([[-700.3]]), np.array([[0.0, 0.0, -1234.56789]])
    ctrl = qcar.controllers.DiscreteStateSpace(A=A, B=B, C=C, D=D, Ts=1e-3)
    summary = run_both(make_session, controller=ctrl, duration=1.0)
    assert summary["ended"] == "completed"
    assert summary["fast_cycle_ticks"] >= 0.95 * summary["ticks"]


def test_an_output_beyond_the_force_limit_mid_run_is_the_same_fault(make_session):
    # a gain that first exceeds the force limit well into the run: C++ hands the tick over
    # after the controller's update, the controller node saturates and faults
    summary = run_both(make_session, controller=qcar.controllers.parse_controller_spec(
        "velocity:-30000"), duration=2.0)
    assert summary["ended"] == "fault"
    [fault] = [f for f in summary["faults"] if f["node"] == "controller"]
    assert fault["kind"] == "output_range" and fault["tick"] > 100
    assert summary["fast_cycle_ticks"] >= 0.5 * fault["tick"]


def test_a_diverging_plant_is_the_same_fault(make_session):
    # the plant leaves its range half way through a tick: C++ hands it over after the step
    road = qcar.roads.parse_road_spec("iso8608:H", duration=2.0, seed=1)
    summary = run_both(make_session, road=road)
    assert summary["ended"] == "diverged"
    assert summary["faults"][0]["kind"] == "diverged"
    assert summary["fast_cycle_ticks"] >= 0.5 * summary["faults"][0]["tick"]


def test_a_sensor_reading_beyond_its_frame_is_the_same_fault(make_session):
    # the encoder's range check: the tick is left to Python, whose drive faults on it
    road = qcar.roads.parse_road_spec("bump:0.5:0.3", duration=2.0)
    summary = run_both(make_session, road=road)
    assert summary["faults"][0]["kind"] == "sensor_range"
    assert summary["fast_cycle_ticks"] >= 0.5 * summary["faults"][0]["tick"]


def test_a_stop_mid_run_is_the_same_stop_sequence(make_session):
    # Ctrl-C from the status line's callback at cycle 500: quick stop, then the drive ramps down
    def status(text):
        if float(text[2:10]) > 0.4:          # "t=   0.500 s  drive=..."
            raise KeyboardInterrupt
    summary = run_both(make_session, duration=2.0, status=status)
    assert summary["ended"] == "interrupted"
    assert summary["shutdown"]["controller_confirmed_off"] is True
    assert summary["fast_cycle_ticks"] >= 0.9 * 500


def test_a_road_that_ends_before_the_run_is_the_same_error_with_every_tick_logged(make_session, road):
    # the fixture's road is 4 s long: the tick that would run past it raises, in Python
    summary = run_both(make_session, duration=6.0)
    assert summary["ended"] == "error" and "the road ends at t = 4 s" in summary["error"]
    assert summary["plant"]["ticks"] == 4000 and summary["fast_cycle_ticks"] >= 0.9 * 4000


def test_a_listener_on_the_bus_keeps_every_tick_in_python(make_session):
    session = make_session(fast_cycle=True)
    bus = session.spec.open()            # a third node on the session's channel, listening
    try:
        summary = session.run()
    finally:
        bus.shutdown()
    assert summary["ended"] == "completed" and summary["fast_cycle_ticks"] == 0


@pytest.mark.parametrize("kw, why", [({"reference_frames": True}, "cantools"),
                                     ({"bus_log": ("log", "asc")}, "bus.asc"),
                                     ({"drop_sensor": lambda k: False}, "hook")])
def test_what_the_fast_path_does_not_do_stays_in_python(make_session, kw, why):
    session = make_session(**kw)
    summary = session.run()
    assert summary["ended"] == "completed" and summary["fast_cycle_ticks"] == 0
    assert why in fastcycle.unavailable(session)


def test_a_stop_signal_during_the_cpp_cycle_loses_no_tick(make_session, monkeypatch):
    """SIGINT arriving while C++ runs a call's ticks (where a fast run spends its time) stops the
    run between ticks with every tick the plant made logged: the plant's CSV has a row per tick
    the node counted, bus.log a line per frame counted, and the plant's own clock agrees. The
    signal is a real one, sent as the third C++ call returns and before its ticks reach the nodes
    and the files: the window a handler raising at once would lose a call's ticks in (a wall-clock
    timer could fire before the fast path starts or after the run ends on another machine)."""
    import os
    import signal

    class SignalAsCallReturns:
        def __init__(self, cycle):
            self.cycle, self.calls = cycle, 0

        def run(self, *args):
            out = self.cycle.run(*args)
            self.calls += 1
            if self.calls == 3:
                os.kill(os.getpid(), signal.SIGINT)
            return out

    made = fastcycle.FastCycle.__init__

    def init(self, *args, **kw):
        made(self, *args, **kw)
        self._cycle = SignalAsCallReturns(self._cycle)

    monkeypatch.setattr(fastcycle.FastCycle, "__init__", init)
    road = qcar.roads.parse_road_spec("iso8608:C", duration=61.0, seed=1)
    session = make_session(fast_cycle=True, duration=60.0, road=road)
    summary = session.run()
    assert summary["ended"] == "interrupted" and summary["fast_cycle_ticks"] > 0
    assert summary["plant"]["ticks"] < 60_000
    rows = (session.log_dir / "signals_plant.csv").read_text().splitlines()[1:]
    assert len(rows) == summary["plant"]["ticks"]
    assert len((session.log_dir / "bus.log").read_text().splitlines()) == summary["bus_frames_logged"]
    assert session.plant.t == pytest.approx(summary["plant"]["ticks"] * session.Ts, abs=1e-9)
