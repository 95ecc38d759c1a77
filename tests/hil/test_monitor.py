"""The live monitor without a browser: what it publishes equals the run's own logs (bus.log's
drive statuses, the signal CSVs, summary.json), its HTTP side answers GET on fixed paths only,
on 127.0.0.1 only, and `qcar hil --monitor` starts, reports and refuses as documented."""
import base64
import hashlib
import http.client
import json
import signal
import socket
import subprocess
import sys
import time

import can
import pytest

from helpers import one_line_error, read_csv, run_qcar
from qcar.hil.bus import RemoteServer
from qcar.hil.drive import state_of_statusword
from qcar.hil.monitor import COLUMNS, HOST, Monitor, MonitorServer, check_port
from qcar.hil.protocol import Protocol


def all_rows(monitor):
    """Every kept sample, asking again as the page does until it has caught up."""
    rows, since = [], -1
    while True:
        snap = monitor.snapshot(since)
        rows += snap["samples"]["rows"]
        if snap["samples"]["next"] >= snap["samples"]["total"]:
            return snap, rows
        since = snap["samples"]["next"] - 1


def status_states(bus_log):
    """The drive's state in every Drive_TPDO1 of bus.log, in order (the bus's own record)."""
    protocol = Protocol()
    states = []
    for msg in can.LogReader(str(bus_log)):
        if msg.arbitration_id == protocol.drive_status.frame_id:
            states.append(state_of_statusword(protocol.decode(msg)[1]["Statusword"]).name)
    return states


def transitions_of(states):
    """(cycle, state) at each change: the i-th status (0-based) is the one of cycle i + 1."""
    out, last = [], None
    for i, s in enumerate(states):
        if s != last:
            out.append((i + 1, s))
            last = s
    return out


def check_ticks(transitions, plant_csv):
    """A transition's tick is the plant tick of its cycle: the drive's statusword in the
    plant's row of that tick is the new state, in the row before it the old one."""
    timed = [e for e in transitions if e["tick"] is not None]
    assert timed[0]["state"] == "OPERATION_ENABLED" and timed[0]["tick"] == 0
    assert all(e["tick"] is None for e in transitions[:transitions.index(timed[0])])
    words = plant_csv["statusword"].astype(int)
    for e in timed[1:]:
        k = e["tick"]
        assert state_of_statusword(words[k]).name == e["state"], e
        assert state_of_statusword(words[k - 1]).name != e["state"], e
        assert e["t_s"] == k * 1e-3


def reported(force):
    """An actual force as Drive_TPDO1 carries it (the codec's 1 mN), read back."""
    protocol = Protocol()
    return protocol.decode(protocol.encode_drive_status(0x0227, float(force), 0))[1]["ActualForce"]


def run_with_monitor(make_session, **kw):
    monitor = Monitor()
    session = make_session(monitor=monitor, **kw)
    summary = session.run()
    return monitor, session, summary


def test_published_samples_and_transitions_are_the_runs_own_logs(make_session):
    monitor, session, summary = run_with_monitor(make_session, duration=2.0)
    assert summary["ended"] == "completed"
    snap, rows = all_rows(monitor)
    assert snap["status"] == "ended" and snap["end"]["ended"] == "completed"
    # every drive-state change on the bus, at its cycle: the enable sequence and the stop
    seen = [(e["cycle"], e["state"]) for e in snap["transitions"]]
    assert seen == transitions_of(status_states(session.log_dir / "bus.log"))
    names = [s for _, s in seen]
    assert names[0] == "SWITCH_ON_DISABLED" and "OPERATION_ENABLED" in names
    assert names[-1] != "OPERATION_ENABLED" and snap["now"]["drive_enabled"] is False
    assert [e["enabled"] for e in snap["transitions"]] == [s == "OPERATION_ENABLED" for s in names]
    check_ticks(snap["transitions"], read_csv(session.log_dir / "signals_plant.csv"))
    # the samples are the controller's and the plant's rows of the same ticks
    ctrl = read_csv(session.log_dir / "signals_controller.csv")
    plant = read_csv(session.log_dir / "signals_plant.csv")
    col = {name: i for i, name in enumerate(COLUMNS)}
    ticked = [r for r in rows if r[col["k"]] >= 0]
    updated = [r for r in ticked if r[col["y_acc"]] is not None]
    n = len(ctrl["k"])
    # 25 a second of plant time from the first tick to the last
    assert updated[0][col["k"]] < 40 and updated[-1][col["k"]] >= n - 40
    assert ticked[-1][col["k"]] >= n                # the stop sequence after the run's ticks
    for r in ticked:
        k = r[col["k"]]
        assert r[col["t"]] == k * 1e-3
        # the force the drive reported in its status of tick k (the plant's F_act of that tick
        # through the frame's 1 mN), the set-point over tick k and the plant's state after it:
        # the plant's own rows of tick k and k + 1
        assert r[col["F_act"]] == reported(plant["F_act"][k]), k
        assert r[col["F_set"]] == plant["F_set"][k]
        assert r[col["plant_k"]] == k + 1
        if k + 1 < len(plant["k"]):
            assert (r[col["z_C"]], r[col["z_R"]]) == (plant["z_C"][k + 1], plant["z_R"][k + 1])
    for r in updated:                               # the controller's inputs of its update k
        k = r[col["k"]]
        assert ctrl["k"][k] == k and ctrl["t"][k] == r[col["t"]]
        for name in ("y_acc", "y_vel", "y_phi"):
            assert r[col[name]] == ctrl[name][k], (name, k)
        assert r[col["F_act"]] == ctrl["F_act_reported"][k]
    assert all(r[col["y_acc"]] is None for r in ticked if r[col["k"]] >= n)
    # while the run goes on, one sample every `every` cycles (25 per second of plant time)
    every = snap["run"]["every_cycles"]
    assert every == 40
    cycles = [r[col["cycle"]] for r in updated]
    assert all(b - a == every for a, b in zip(cycles, cycles[1:]))
    assert snap["faults"] == [] and snap["faults_total"] == 0
    assert {k: snap["end"][k] for k in ("ended", "sim_time_s", "faults")} == \
        {k: summary[k] for k in ("ended", "sim_time_s", "faults")}
    assert snap["run"]["gate_verdict"] == "NO GATE: no certificate check (Python API)"
    assert snap["run"]["gate"] == summary["gate"]


def test_a_fault_its_transitions_and_the_end_are_published(make_session):
    def estop(slot, session):              # the controller's E-stop fault at tick 300
        if session.ctrl.phase == "running" and session.ctrl.ticks == 300:
            session.ctrl.fault("estop", "emergency stop frame received")

    # a slow stop ramp (500 N/s): the quick stop from the last command lasts cycles, not one
    monitor, session, summary = run_with_monitor(make_session, duration=1.0, ramp_rate=500.0,
                                                 on_cycle=estop)
    assert summary["ended"] == "fault"
    snap, _ = all_rows(monitor)
    assert [(f["kind"], f["tick"], f["node"]) for f in snap["faults"]] == \
        [(f["kind"], f["tick"], f["node"]) for f in summary["faults"]]
    assert snap["faults"][0]["kind"] == "estop" and snap["now"]["faults"] == 1
    seen = [(e["cycle"], e["state"]) for e in snap["transitions"]]
    assert seen == transitions_of(status_states(session.log_dir / "bus.log"))
    assert [s for _, s in seen][-3:] == ["OPERATION_ENABLED", "QUICK_STOP_ACTIVE",
                                         "SWITCH_ON_DISABLED"]
    check_ticks(snap["transitions"], read_csv(session.log_dir / "signals_plant.csv"))
    assert snap["transitions"][-2]["tick"] == 300   # sent after update 299, acts at the next SYNC
    assert snap["end"]["ended"] == "fault" and snap["end"]["shutdown"] == summary["shutdown"]


def test_a_real_time_run_publishes_its_deadline_misses(make_session):
    monitor, session, summary = run_with_monitor(make_session, duration=0.3, realtime=True)
    assert summary["ended"] == "completed"
    snap, rows = all_rows(monitor)
    assert snap["run"]["realtime"] is True and snap["now"]["misses"] == summary["timing"]["misses"]
    assert snap["end"]["timing"] == summary["timing"]
    seen = [(e["cycle"], e["state"]) for e in snap["transitions"]]
    assert seen == transitions_of(status_states(session.log_dir / "bus.log"))
    assert len([r for r in rows if r[COLUMNS.index("y_acc")] is not None]) >= 7   # 25 a second


def test_a_page_that_comes_late_gets_the_kept_history_in_pieces(make_session, monkeypatch):
    import qcar.hil.monitor as monitor_module

    monkeypatch.setattr(monitor_module, "MAX_ROWS", 7)
    monitor = Monitor(history=30)
    make_session(monitor=monitor, duration=2.0).run()
    total = monitor.snapshot()["samples"]["total"]
    assert total > 30                        # more than the history keeps
    first = monitor.snapshot(-1)["samples"]
    assert first["first"] == total - 30 and len(first["rows"]) == 7
    assert first["dropped"] == total - 30
    snap, rows = all_rows(monitor)
    assert len(rows) == 30
    cycles = [r[0] for r in rows]
    assert cycles == sorted(set(cycles))
    assert monitor.snapshot(total - 1)["samples"]["rows"] == []
    assert monitor.snapshot(total - 1)["samples"]["dropped"] == 0


def test_the_controllers_process_of_a_split_run_serves_what_it_sees(make_session, tmp_path):
    """Across processes the monitor is in the controller's: its readings, the drive's status and
    EMCYs off the bus, no plant state. An E-stop frame from it faults the plant process."""
    def estop(slot, session):
        if session.ctrl.phase == "running" and session.ctrl.ticks == 200:
            session.ctrl.bus.send(Protocol().encode_estop(True))

    with RemoteServer() as server:
        plant = subprocess.Popen([sys.executable, "-m", "qcar.hil", "--controller", "velocity:-3000",
                                  "--duration", "0.5", "--no-gate", "--quiet", "--node", "plant",
                                  "--bus", server.spec, "--log-dir", str(tmp_path / "plant")],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        monitor, session, summary = run_with_monitor(
            make_session, duration=0.5, node="controller", bus=server.spec, on_cycle=estop)
        _, err = plant.communicate(timeout=120)
    assert summary["ended"] == "fault" and plant.returncode == 3, err
    snap, rows = all_rows(monitor)
    assert snap["run"]["in_process_plant"] is False and "drive_powered" not in snap["now"]
    col = {name: i for i, name in enumerate(COLUMNS)}
    assert rows and all(r[col[c]] is None for r in rows for c in ("F_set", "z_C", "z_R"))
    seen = [(e["cycle"], e["state"]) for e in snap["transitions"]]
    assert seen == transitions_of(status_states(session.log_dir / "bus.log"))
    assert "FAULT" in [s for _, s in seen]
    plant_summary = json.loads((tmp_path / "plant" / "summary_plant.json").read_text())
    drive_fault = plant_summary["plant"]["faults"][0]
    assert [(f["node"], f["kind"], f["code"], f["tick"]) for f in snap["faults"]] == \
        [("drive", "emcy", drive_fault["code"], drive_fault["tick"])]
    assert drive_fault["kind"] == "estop"


def test_the_history_is_sliced_from_either_end_as_a_list_would_be():
    import collections

    from qcar.hil.monitor import _slice

    for n in (0, 1, 2, 7, 30):
        samples = collections.deque(range(n))
        for lo in range(n + 1):
            for hi in range(lo, n + 1):
                assert _slice(samples, lo, hi) == list(samples)[lo:hi], (n, lo, hi)


def test_a_plant_process_has_no_monitor(make_session):
    with pytest.raises(ValueError, match="controller's process"):
        make_session(monitor=Monitor(), node="plant", bus="remote:ws://127.0.0.1:9/")


# ---------------------------------------------------------------------- the HTTP side

def request(port, method, path, host=None):
    conn = http.client.HTTPConnection(HOST, port, timeout=10)
    headers = {"Host": host} if host else {}
    conn.request(method, path, headers=headers)
    resp = conn.getresponse()
    body = resp.read()
    conn.close()
    return resp, body


@pytest.fixture
def served(make_session):
    monitor, session, summary = run_with_monitor(make_session, duration=0.5)
    with MonitorServer(monitor, 0) as server:
        yield monitor, server


def test_the_endpoints_answer_get(served):
    monitor, server = served
    assert server.url == f"http://127.0.0.1:{server.port}/" and server.port > 0
    resp, body = request(server.port, "GET", "/")
    assert resp.status == 200 and resp.getheader("Content-Type").startswith("text/html")
    page = body.decode()
    script = page.split("<script>", 1)[1].split("</script>", 1)[0]
    digest = base64.b64encode(hashlib.sha256(script.encode()).digest()).decode()
    csp = resp.getheader("Content-Security-Policy")
    assert f"script-src 'sha256-{digest}'" in csp and "default-src 'none'" in csp
    assert "connect-src 'self'" in csp and "http" not in page.split("<script>")[1]  # no network
    resp, body = request(server.port, "GET", "/api/snapshot")
    assert resp.status == 200 and resp.getheader("Content-Type") == "application/json"
    assert json.loads(body) == json.loads(json.dumps(monitor.snapshot()))
    total = monitor.snapshot()["samples"]["total"]
    resp, body = request(server.port, "GET", f"/api/snapshot?since={total - 3}")
    assert [r[0] for r in json.loads(body)["samples"]["rows"]] == \
        [r[0] for r in monitor.snapshot()["samples"]["rows"][-2:]]
    for bad in ("abc", "-2", "1.5"):
        assert request(server.port, "GET", f"/api/snapshot?since={bad}")[0].status == 400
    for path in ("/api", "/api/snapshot/x", "/index.html", "/../etc/passwd", "/favicon.ico"):
        assert request(server.port, "GET", path)[0].status == 404, path
    assert request(server.port, "GET", "/", host=f"localhost:{server.port}")[0].status == 200


@pytest.mark.parametrize("method", ["POST", "PUT", "DELETE", "PATCH", "HEAD", "OPTIONS",
                                    "TRACE", "CONNECT", "ENABLE"])
@pytest.mark.parametrize("path", ["/", "/api/snapshot", "/api/enable"])
def test_every_method_but_get_is_refused(served, method, path):
    monitor, server = served
    before = monitor.snapshot()
    resp, _ = request(server.port, method, path)
    assert resp.status == 405 and resp.getheader("Allow") == "GET"
    assert monitor.snapshot() == before


def test_a_foreign_host_header_is_refused(served):
    _, server = served
    resp, _ = request(server.port, "GET", "/api/snapshot", host=f"attacker.example:{server.port}")
    assert resp.status == 403


def _other_address():
    """A non-loopback IPv4 address of this machine, if it has one."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))          # no packet is sent: picks the outgoing address
            address = s.getsockname()[0]
    except OSError:
        return None
    return None if address.startswith("127.") else address


def test_it_listens_on_127_0_0_1_only(served):
    _, server = served
    assert server._httpd.socket.getsockname() == (HOST, server.port)
    address = _other_address()
    if address is None:
        pytest.skip("this machine has no non-loopback IPv4 address to try")
    with pytest.raises(OSError):
        socket.create_connection((address, server.port), timeout=2).close()


def test_close_ends_the_connections_a_page_keeps_alive():
    server = MonitorServer(Monitor(), 0)
    conn = http.client.HTTPConnection(HOST, server.port, timeout=10)
    try:
        conn.request("GET", "/api/snapshot")
        first = conn.getresponse()
        assert first.status == 200 and first.version == 11 and not first.will_close
        first.read()
        server.close()
        with pytest.raises((OSError, http.client.HTTPException)):
            conn.request("GET", "/api/snapshot")
            conn.getresponse().read()
    finally:
        conn.close()


def test_a_page_that_resets_its_connection_prints_nothing(capfd):
    import struct

    with MonitorServer(Monitor(), 0) as server:
        for request_text in (b"", b"GET /api/snap"):        # nothing yet, half a request
            sock = socket.create_connection((HOST, server.port), timeout=5)
            sock.sendall(request_text)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            sock.close()                                    # linger 0: a reset, not a FIN
        assert request(server.port, "GET", "/api/snapshot")[0].status == 200
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_a_busy_port_is_a_clear_error_and_0_picks_a_free_one():
    with socket.socket() as taken:
        taken.bind((HOST, 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ValueError, match=f"--monitor {port}: port {port} on 127.0.0.1 is in use"):
            MonitorServer(Monitor(), port)
    with MonitorServer(Monitor(), 0) as a, MonitorServer(Monitor(), 0) as b:
        assert a.port != b.port
        body = json.loads(request(a.port, "GET", "/api/snapshot")[1])
        assert body["status"] == "waiting" and body["samples"]["rows"] == []
    for bad in (-1, 65536, 1.5, "80", True):
        with pytest.raises(ValueError, match="0..65535"):
            check_port(bad)


# ---------------------------------------------------------------------- qcar hil --monitor

BASE = ("hil", "--controller", "velocity:-3000", "--duration", "0.3", "--no-gate", "--quiet")


def test_cli_serves_during_the_run_and_holds_the_final_state(capsys, tmp_path):
    code, _, err = run_qcar(capsys, *BASE, "--log-dir", tmp_path / "run", "--monitor", "0",
                            "--monitor-hold", "0.1")
    assert code == 0, err
    line = next(x for x in err.splitlines() if x.startswith("qcar hil: monitor on "))
    url = line.split()[4]
    assert url.startswith("http://127.0.0.1:") and line.endswith("(read-only)")
    assert f"the run's final state stays on {url} for 0.1 s" in err
    port = int(url.rsplit(":", 1)[1].strip("/"))
    with pytest.raises(OSError):               # closed after the hold
        socket.create_connection((HOST, port), timeout=2).close()


def test_cli_busy_port_is_exit_2_and_nothing_written(capsys, tmp_path):
    with socket.socket() as taken:
        taken.bind((HOST, 0))
        taken.listen()
        port = taken.getsockname()[1]
        code, _, err = run_qcar(capsys, *BASE, "--log-dir", tmp_path / "run", "--monitor", port)
    one_line_error(code, err, f"--monitor {port}", "in use")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("extra, says", [
    (("--monitor-hold", "3"), "--monitor-hold needs --monitor"),
    (("--monitor", "0", "--monitor-hold", "-1"), "--monitor-hold -1.0"),
    (("--monitor", "0", "--monitor-hold", "nan"), "--monitor-hold nan"),
    (("--monitor", "0", "--node", "plant", "--bus", "remote:ws://127.0.0.1:9/"),
     "controller's process"),
])
def test_cli_bad_monitor_options(capsys, tmp_path, extra, says):
    code, _, err = run_qcar(capsys, *BASE, "--log-dir", tmp_path / "run", *extra)
    one_line_error(code, err, says)
    assert not (tmp_path / "run").exists()


def test_cli_monitor_without_a_port_takes_the_default_and_no_monitor_is_the_default():
    import argparse

    from qcar.cli.hil import add_arguments
    from qcar.hil.monitor import DEFAULT_PORT

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    base = ["--controller", "passive", "--log-dir", "x"]
    assert parser.parse_args([*base, "--monitor"]).monitor == DEFAULT_PORT == 8402
    assert parser.parse_args([*base, "--monitor", "--quiet"]).monitor == DEFAULT_PORT
    assert parser.parse_args([*base, "--monitor", "0"]).monitor == 0
    args = parser.parse_args(base)
    assert args.monitor is None and args.monitor_hold is None


@pytest.mark.parametrize("port", ["65536", "-1", "http"])
def test_cli_bad_port(capsys, tmp_path, port):
    with pytest.raises(SystemExit) as exc:
        run_qcar(capsys, *BASE, "--log-dir", tmp_path / "run", "--monitor", port)
    assert exc.value.code == 2
    assert "0..65535" in capsys.readouterr().err


def _cli_process(tmp_path, *extra):
    return subprocess.Popen([sys.executable, "-m", "qcar.hil", "--controller", "velocity:-3000",
                             "--no-gate", "--quiet", "--log-dir", str(tmp_path / "run"),
                             "--monitor", "0", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _read_until(stream, words):
    lines = []
    for line in stream:
        lines.append(line)
        if words in line:
            return lines
    raise AssertionError(f"no {words!r} in {''.join(lines)}")


def _port_of(lines):
    url = next(x for x in lines if x.startswith("qcar hil: monitor on ")).split()[4]
    return int(url.rsplit(":", 1)[1].strip("/"))


def test_ctrl_c_during_the_hold_stops_serving_with_the_runs_exit_code(tmp_path):
    proc = _cli_process(tmp_path, "--duration", "0.5", "--monitor-hold", "600")
    try:
        lines = _read_until(proc.stderr, "stays on")
        port = _port_of(lines)
        assert json.loads(request(port, "GET", "/api/snapshot")[1])["status"] == "ended"
        proc.send_signal(signal.SIGINT)
        _, rest = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0, rest
    assert "Traceback" not in rest
    with pytest.raises(OSError):
        socket.create_connection((HOST, port), timeout=2).close()


def test_no_hold_after_a_run_stopped_by_ctrl_c(tmp_path):
    proc = _cli_process(tmp_path, "--duration", "60", "--realtime", "--monitor-hold", "600")
    try:
        port = _port_of(_read_until(proc.stderr, "monitor on"))
        for _ in range(600):                 # until the page would show the run going
            if json.loads(request(port, "GET", "/api/snapshot")[1])["status"] == "running":
                break
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, rest = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, rest
    assert "interrupted" in rest and "stays on" not in rest
