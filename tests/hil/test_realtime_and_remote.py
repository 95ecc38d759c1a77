"""Real-time pacing in a session, and nodes in separate processes over python-can-remote."""
import json
import os
import signal
import subprocess
import sys
import time

import can
import numpy as np
import pytest

from helpers import read_csv
from qcar.cli.hil import main
from qcar.hil.bus import RemoteServer

TRAJECTORY = ("F_set", "z_C", "z_C_dot", "phi", "phi_dot", "F_act", "y_acc", "y_phi", "y_vel")
CLI = ["--controller", "velocity:-3000", "--road", "iso8608:C", "--duration", "0.5",
       "--no-gate", "--quiet"]


def test_realtime_skips_slots_after_a_slow_tick_and_keeps_the_lockstep_trajectory(make_session):
    def slow_tick(slot, session):
        if slot == 100:
            time.sleep(0.006)                     # at least 6 periods: >= 5 slots are gone

    lock = make_session(duration=0.3)
    lock.run()
    rt = make_session(duration=0.3, realtime=True, on_cycle=slow_tick)
    summary = rt.run()
    assert summary["ended"] == "completed" and summary["ticks"] == 300
    timing = summary["timing"]
    assert timing["mode"] == "realtime" and timing["skipped"] >= 5
    assert summary["scheduling"] == "SCHED_FIFO 10" or "refused" in summary["scheduling"]
    assert timing["misses"] == timing["late"] + timing["skipped"]
    assert set(timing["lateness_ms"]) == {"p50", "p99", "max"}
    ctrl = read_csv(rt.log_dir / "signals_controller.csv")
    assert np.all(ctrl["lateness_ms"] < 1.0)      # resumed on the current slot: no burst
    gaps = np.diff(ctrl["slot"])
    assert np.all(gaps >= 1) and gaps.max() >= 6   # each slot at most once; the skipped ones
    # Skipped slots delay the plant (one tick per SYNC), they do not change what it does.
    a = read_csv(lock.log_dir / "signals_plant.csv")
    b = read_csv(rt.log_dir / "signals_plant.csv")
    for name in TRAJECTORY:
        assert np.array_equal(a[name], b[name]), name


def _node(role, bus, log_dir, *extra):
    return subprocess.Popen([sys.executable, "-m", "qcar.hil", *CLI, "--node", role,
                             "--bus", bus, "--log-dir", str(log_dir), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(*procs, timeout=120):
    out = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=timeout)
        out.append((p.returncode, stderr))
    return out


def test_nodes_in_separate_processes_over_python_can_remote_equal_the_in_process_run(tmp_path):
    assert main([*CLI, "--log-dir", str(tmp_path / "local")]) == 0
    with RemoteServer() as server:                 # 127.0.0.1, a free port
        plant = _node("plant", server.spec, tmp_path / "plant")
        ctrl = _node("controller", server.spec, tmp_path / "ctrl")
        (rc_p, err_p), (rc_c, err_c) = _finish(plant, ctrl)
    assert (rc_p, rc_c) == (0, 0), err_p + err_c
    local = read_csv(tmp_path / "local" / "signals_plant.csv")
    remote = read_csv(tmp_path / "plant" / "signals_plant.csv")
    for name in TRAJECTORY:
        assert np.array_equal(local[name], remote[name]), name
    s_ctrl = json.loads((tmp_path / "ctrl" / "summary.json").read_text())
    s_plant = json.loads((tmp_path / "plant" / "summary_plant.json").read_text())
    assert s_ctrl["ended"] == s_plant["ended"] == "completed"
    assert s_ctrl["config"]["bus"] == server.spec and s_ctrl["gate"]["no_gate"] is True
    # The controller side logged the traffic of both processes.
    ids = {m.arbitration_id for m in can.LogReader(str(tmp_path / "ctrl" / "bus.log"))}
    assert {0x000, 0x080, 0x181, 0x281, 0x201, 0x701, 0x710} <= ids


def test_realtime_across_processes_completes_with_timing_statistics(tmp_path):
    with RemoteServer() as server:
        plant = _node("plant", server.spec, tmp_path / "plant", "--realtime")
        ctrl = _node("controller", server.spec, tmp_path / "ctrl", "--realtime")
        (rc_p, err_p), (rc_c, err_c) = _finish(plant, ctrl)
    s = json.loads((tmp_path / "ctrl" / "summary.json").read_text())
    # Across processes a late reply is possible on a loaded machine: the run may then fault
    # on lost sensor frames, but it must end cleanly with its statistics either way.
    assert s["ended"] in ("completed", "fault"), err_c
    assert rc_c == {"completed": 0, "fault": 3}[s["ended"]]
    assert s["timing"]["mode"] == "realtime" and s["timing"]["executed"] > 0
    assert s["timing"]["lateness_ms"]["p50"] is not None
    # Both processes report the same kind of timing and set-up; the plant's from its SYNCs.
    p = json.loads((tmp_path / "plant" / "summary_plant.json").read_text())
    for summary in (s, p):
        t = summary["timing"]
        assert t["mode"] == "realtime" and t["executed"] > 0
        assert sum(t["lateness_histogram"].values()) == t["executed"] + t["skipped"]
        assert t["misses"] == t["late"] + t["skipped"] == t["lateness_histogram"][">500us"] + \
            t["lateness_histogram"]["skipped"]
        assert set(summary["realtime_setup"]) >= {"sched_fifo", "mlockall", "gc", "refused"}
    assert p["timing"]["lateness_ms"]["p50"] >= 0.0 and p["timing"]["unrecorded"] == 0
    assert p["plant"]["syncs"] == p["timing"]["executed"]      # every SYNC it handled


def test_sigint_to_a_running_cli_leaves_complete_logs(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "qcar.hil", "--controller", "velocity:-3000",
                             "--duration", "60", "--realtime", "--no-gate", "--quiet",
                             "--log-dir", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = tmp_path / "signals_controller.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 100):
        time.sleep(0.1)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["ended"] == "interrupted" and 0 < summary["ticks"] < 60000
    assert len(list(can.LogReader(str(tmp_path / "bus.log")))) == summary["bus_frames_logged"]
    rows = read_csv(tmp_path / "signals_plant.csv")["k"]
    assert np.array_equal(rows, np.arange(len(rows))) and len(rows) == summary["plant"]["ticks"]
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


# python-can-remote's server thread for the killed client dies on the broken pipe: its problem,
# reported by pytest as a warning from that thread.
@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_killing_the_plant_process_ends_the_controller_with_a_fault(tmp_path):
    cli = ["--controller", "velocity:-3000", "--duration", "30", "--no-gate", "--quiet"]
    with RemoteServer() as server:
        plant = subprocess.Popen([sys.executable, "-m", "qcar.hil", *cli, "--node", "plant",
                                  "--bus", server.spec, "--log-dir", str(tmp_path / "plant")],
                                 stderr=subprocess.DEVNULL)
        ctrl = subprocess.Popen([sys.executable, "-m", "qcar.hil", *cli, "--node", "controller",
                                 "--bus", server.spec, "--log-dir", str(tmp_path / "ctrl")],
                                stderr=subprocess.PIPE, text=True)
        log = tmp_path / "ctrl" / "signals_controller.csv"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 10000):
            time.sleep(0.05)
        plant.kill()
        plant.wait()
        _, stderr = ctrl.communicate(timeout=60)
    assert ctrl.returncode == 3, stderr
    summary = json.loads((tmp_path / "ctrl" / "summary.json").read_text())
    assert summary["ended"] == "fault" and summary["ticks"] < 30000
    assert [f["kind"] for f in summary["faults"]] == ["drive_lost"]
    assert len(list(can.LogReader(str(tmp_path / "ctrl" / "bus.log")))) == \
        summary["bus_frames_logged"]


def test_both_nodes_in_one_process_on_a_remote_bus_equal_the_virtual_run(tmp_path):
    assert main([*CLI, "--log-dir", str(tmp_path / "local")]) == 0
    with RemoteServer() as server:
        assert main([*CLI, "--bus", server.spec, "--log-dir", str(tmp_path / "remote")]) == 0
    local = read_csv(tmp_path / "local" / "signals_plant.csv")
    remote = read_csv(tmp_path / "remote" / "signals_plant.csv")
    for name in TRAJECTORY:
        assert np.array_equal(local[name], remote[name]), name
