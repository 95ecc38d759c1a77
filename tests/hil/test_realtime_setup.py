"""The real-time process set-up (SCHED_FIFO, mlockall, timer slack, gc) and how a run reports
it: applied where the system permits, refused with the errno where not, restored after."""
import errno
import gc
import json
import os

import pytest

from qcar.hil import rtsetup
from qcar.hil.clock import HISTOGRAM_BINS
from qcar.hil.launch import summary_lines
from qcar.hil.rtsetup import RealtimeSetup


def _locked_kib():
    with open("/proc/self/status") as f:
        return int(next(line for line in f if line.startswith("VmLck:")).split()[1])


def _deny_fifo(monkeypatch):
    def refuse(pid, policy, param):
        raise PermissionError(errno.EPERM, os.strerror(errno.EPERM))
    monkeypatch.setattr(os, "sched_setscheduler", refuse)


def test_what_the_system_permits_is_applied_inside_and_restored_after():
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    assert _locked_kib() == 0
    with RealtimeSetup(5, lock_memory=True) as rt:
        if rt.fifo["applied"]:
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
            assert os.sched_getparam(0).sched_priority == 5
            assert rt.scheduling == "SCHED_FIFO 5"
        else:                                   # a system without CAP_SYS_NICE says why
            assert rt.fifo["error"].startswith(("refused: E", "not available"))
        if rt.memory["applied"]:
            assert _locked_kib() > 0
        else:
            assert rt.memory["error"]
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        assert len(rt.refusals()) == (not rt.fifo["applied"]) + (not rt.memory["applied"])
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    assert _locked_kib() == 0 and gc.isenabled() and gc.get_freeze_count() == 0


def test_a_refused_sched_fifo_is_reported_with_its_errno(monkeypatch):
    _deny_fifo(monkeypatch)
    with RealtimeSetup(10) as rt:
        assert os.sched_getscheduler(0) != os.SCHED_FIFO
    assert rt.fifo == {"requested": 10, "applied": False,
                       "error": "refused: EPERM (Operation not permitted)"}
    assert rt.scheduling == "default (SCHED_FIFO 10 refused: EPERM (Operation not permitted))"
    assert rt.refusals() == ["SCHED_FIFO 10 refused: EPERM (Operation not permitted)"]


def test_a_refused_mlockall_is_reported_with_its_errno(monkeypatch):
    monkeypatch.setattr(rtsetup, "memlock_room", lambda: None)
    monkeypatch.setattr(rtsetup, "mlockall", lambda flags: errno.ENOMEM)
    with RealtimeSetup(0, lock_memory=True) as rt:
        pass
    assert rt.memory["applied"] is False
    assert rt.memory["error"] == f"refused: ENOMEM ({os.strerror(errno.ENOMEM)})"
    assert rt.as_dict()["refused"] == [f"mlockall refused: ENOMEM ({os.strerror(errno.ENOMEM)})"]


def test_mlockall_asks_for_current_and_future_pages(monkeypatch):
    monkeypatch.setattr(rtsetup, "memlock_room", lambda: None)
    flags = []
    monkeypatch.setattr(rtsetup, "mlockall", lambda f: flags.append(f) or 0)
    monkeypatch.setattr(rtsetup, "munlockall", lambda: flags.append("unlocked"))
    with RealtimeSetup(0, lock_memory=True) as rt:
        assert rt.memory["applied"]
    assert flags == [rtsetup.MCL_CURRENT | rtsetup.MCL_FUTURE, "unlocked"]


@pytest.mark.parametrize("limit_mib, tried", [(100, True), (300, False), (1000, True)])
def test_mlockall_is_not_tried_where_future_allocations_could_fail(monkeypatch, limit_mib, tried):
    # Without CAP_IPC_LOCK a process of 200 MiB: below its size the kernel refuses at once (and
    # is asked, for its errno); between one and two times its size it is not tried.
    monkeypatch.setattr(rtsetup, "_has_ipc_lock", lambda: False)
    monkeypatch.setattr(rtsetup, "_mapped_bytes", lambda: 200 << 20)
    monkeypatch.setattr(rtsetup.resource, "getrlimit", lambda r: (limit_mib << 20, limit_mib << 20))
    assert (rtsetup.memlock_room() is None) == tried


def test_gc_is_collected_before_and_after_and_off_in_between():
    with RealtimeSetup(0, collect=True) as rt:
        assert not gc.isenabled()
        junk = [[] for _ in range(50)]          # tracked objects made inside the block
    assert rt.gc["collected_before"] and rt.gc["young_objects_at_end"] >= 50
    assert gc.isenabled() and gc.get_count()[0] < 50
    del junk
    with pytest.raises(KeyboardInterrupt):
        with RealtimeSetup(0, collect=False):
            raise KeyboardInterrupt
    assert gc.isenabled()


def test_a_realtime_run_reports_timing_and_the_refusals(make_session, monkeypatch):
    _deny_fifo(monkeypatch)
    monkeypatch.setattr(rtsetup, "memlock_room", lambda: None)
    monkeypatch.setattr(rtsetup, "mlockall", lambda flags: errno.EPERM)
    session = make_session(duration=0.2, realtime=True, spin_us=150)
    summary = session.run()
    assert summary["ended"] == "completed"
    setup = summary["realtime_setup"]
    assert setup["sched_fifo"]["error"] == "refused: EPERM (Operation not permitted)"
    assert setup["mlockall"]["error"] == "refused: EPERM (Operation not permitted)"
    assert "EPERM" in summary["scheduling"]
    t = summary["timing"]
    assert t["spin_us"] == 150
    assert list(t["lateness_histogram"]) == list(HISTOGRAM_BINS)
    assert sum(t["lateness_histogram"].values()) == t["executed"] + t["skipped"]
    assert t["lateness_histogram"][">500us"] == t["late"]
    assert t["lateness_histogram"]["skipped"] == t["skipped"]
    assert t["misses"] == t["late"] + t["skipped"]
    assert t["lateness_ms"]["p50"] <= t["lateness_ms"]["p99"] <= t["lateness_ms"]["max"]
    assert json.loads((session.log_dir / "summary.json").read_text())["timing"] == t
    lines = summary_lines(summary, session.log_dir)
    assert f"misses {t['misses']} of {t['executed'] + t['skipped']}" in lines[0]
    assert "histogram 0-10us" in lines[0]
    assert "  real time: SCHED_FIFO 10 refused: EPERM (Operation not permitted)" in lines
    assert "  real time: mlockall refused: EPERM (Operation not permitted)" in lines


def test_a_lockstep_run_has_no_realtime_setup(make_session):
    summary = make_session(duration=0.05).run()
    assert summary["realtime_setup"] is None and summary["timing"]["mode"] == "lockstep"


@pytest.mark.parametrize("value", [-1, 1001, float("nan"), "200"])
def test_bad_spin_is_refused(make_session, value):
    with pytest.raises(ValueError, match=r"--spin-us must be a number of µs in \[0, 1000\]"):
        make_session(realtime=True, spin_us=value)


@pytest.mark.parametrize("extra, match", [(["--spin-us", "5000"], "--spin-us must be"),
                                          (["--rt-priority", "100"], "--rt-priority must be")])
def test_bad_realtime_options_are_one_line_and_write_nothing(tmp_path, capsys, extra, match):
    from qcar.cli.hil import main

    out = tmp_path / "run"
    assert main(["--controller", "velocity:-3000", "--duration", "0.1", "--no-gate", "--quiet",
                 "--realtime", "--log-dir", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0]
    assert not out.exists() or not any(out.iterdir())


def test_no_mlock_leaves_memory_alone(make_session, monkeypatch):
    monkeypatch.setattr(rtsetup, "mlockall", lambda flags: pytest.fail("mlockall called"))
    summary = make_session(duration=0.05, realtime=True, lock_memory=False).run()
    assert summary["realtime_setup"]["mlockall"] == {"requested": False, "applied": False,
                                                     "error": None}
