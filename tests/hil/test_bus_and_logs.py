"""Bus specs, the python-can-remote bus, and the log writers (read back by independent readers)."""
import json
import socket
import subprocess
import sys
import threading
import time

import can
import numpy as np
import pytest

from qcar.hil.bus import BusSpecError, RemoteServer, parse_bus_spec
from qcar.hil.logs import BusLog, SignalTable, write_summary
from qcar.hil.protocol import Protocol, default_dbc_path


@pytest.mark.parametrize("text, interface, channel", [
    ("virtual:bench", "virtual", "bench"),
    ("remote:ws://127.0.0.1:54701/", "remote", "ws://127.0.0.1:54701/"),
    ("socketcan:vcan0", "socketcan", "vcan0"),
])
def test_bus_spec_forms(text, interface, channel):
    spec = parse_bus_spec(text)
    assert (spec.interface, spec.channel) == (interface, channel)


def test_plain_virtual_gets_a_private_channel():
    a, b = parse_bus_spec("virtual"), parse_bus_spec("virtual")
    assert a.interface == "virtual" and a.channel != b.channel and a.in_process


@pytest.mark.parametrize("text, says", [
    ("", "must not be empty"),
    ("pcan:1", "unknown bus kind 'pcan'"),
    ("remote:127.0.0.1:54701", "remote:ws://<host>:<port>/"),
    ("socketcan:", "interface name"),
])
def test_bad_bus_specs_name_the_value_and_the_allowed_forms(text, says):
    with pytest.raises(BusSpecError) as err:
        parse_bus_spec(text)
    assert "--bus" in str(err.value) and says in str(err.value)


def test_remote_bus_connection_refused_is_a_clear_error():
    with RemoteServer() as server:
        port = server.port
    with pytest.raises(BusSpecError, match="python-can-remote server"):
        parse_bus_spec(f"remote:ws://127.0.0.1:{port}/").open()


def test_remote_server_carries_frames_between_clients():
    with RemoteServer() as server:
        spec = parse_bus_spec(server.spec)
        a, b = spec.open(), spec.open()
        try:
            sent = Protocol().encode_command(3, 0x0F, 12.5)
            a.send(sent)
            got = b.recv(5.0)
            assert got is not None and got.arbitration_id == 0x201 and got.data == sent.data
            assert a.recv(0.2) is None                 # a node does not hear itself
        finally:
            a.shutdown()
            b.shutdown()


def test_two_servers_in_one_process_carry_only_their_own_frames():
    with RemoteServer() as one, RemoteServer() as other:
        a, b = parse_bus_spec(one.spec).open(), parse_bus_spec(other.spec).open()
        try:
            a.send(Protocol().encode_command(3, 0x0F, 12.5))
            assert b.recv(1.0) is None
        finally:
            a.shutdown()
            b.shutdown()


def test_a_stopped_server_ends_its_open_connections():
    """A client still connected when its server stops: the connection's thread that forwards the
    virtual bus's frames to it ends (it would carry frames into whatever runs next)."""
    server = RemoteServer().start()
    bus = parse_bus_spec(server.spec).open()
    try:
        # (the server answers the client before it starts the connection's forwarding thread)
        deadline = time.monotonic() + 30
        while not (server._server.clients and server._server.clients[0]._send_thread.is_alive()):
            assert time.monotonic() < deadline, "the connection's forwarding thread never started"
            time.sleep(0.01)
        forwarding = server._server.clients[0]._send_thread
        server.stop()
        forwarding.join(5)
        assert not forwarding.is_alive()
    finally:
        bus.shutdown()


def test_remote_buses_opened_at_once_leave_the_default_socket_timeout():
    """The client's connect is bounded through the process's default socket timeout, set and put
    back around it: opens from two threads at once must not put back each other's value."""
    before = socket.getdefaulttimeout()
    with RemoteServer() as server:
        spec = parse_bus_spec(server.spec)
        start, opened = threading.Barrier(2), []

        def open_some():
            start.wait()
            for _ in range(8):
                opened.append(spec.open())

        workers = [threading.Thread(target=open_some) for _ in range(2)]
        for w in workers:
            w.start()
        for w in workers:
            w.join(60)
        for bus in opened:
            bus.shutdown()
    assert len(opened) == 16
    assert socket.getdefaulttimeout() == before

def test_bus_log_is_candump_readable_by_python_can_and_cantools(tmp_path):
    proto = Protocol()
    channel = "test-buslog"
    sender = can.Bus(interface="virtual", channel=channel)
    monitor = can.Bus(interface="virtual", channel=channel)
    log = BusLog(tmp_path, ("log", "asc", "blf"))
    frames = [proto.encode_sync(1), proto.encode_sensors(0, 0.5, 1.3, -0.02),
              proto.encode_command(1, 0x0F, -42.0), proto.encode_drive_status(0x0627, -41.9, 0)]
    try:
        for f in frames:
            sender.send(f)
        assert log.drain(monitor) == 4
    finally:
        log.close()
        sender.shutdown()
        monitor.shutdown()
    lines = (tmp_path / "bus.log").read_text().splitlines()
    assert lines[0].split()[1:] == ["can0", "080#01", "R"]
    for path in ("bus.log", "bus.asc", "bus.blf"):
        back = list(can.LogReader(str(tmp_path / path)))
        assert [m.arbitration_id for m in back] == [0x80, 0x281, 0x201, 0x181], path
        assert [bytes(m.data) for m in back] == [bytes(f.data) for f in frames], path
    out = subprocess.run([sys.executable, "-m", "cantools", "decode", str(default_dbc_path())],
                         stdin=open(tmp_path / "bus.log"), capture_output=True, text=True,
                         check=True).stdout
    assert "TargetForce: -42.0 N" in out and "ArmAngle: 1.3" in out and "SyncCounter: 1" in out


def test_signal_table_keeps_exact_doubles_and_is_complete_after_close(tmp_path):
    table = SignalTable(tmp_path / "s.csv", ("k", "x"))
    for k in range(10):
        table.add((k, k * 0.1 + 1e-13))
    table.close()
    table.close()                                                        # idempotent
    data = np.loadtxt(tmp_path / "s.csv", delimiter=",", skiprows=1)
    assert data.shape == (10, 2) and table.rows == 10
    assert np.array_equal(data[:, 1], np.arange(10) * 0.1 + 1e-13)       # exact doubles


def test_summary_is_written_atomically(tmp_path):
    write_summary(tmp_path / "summary.json", {"ended": "completed", "x": np.float64(1.5)})
    assert json.loads((tmp_path / "summary.json").read_text()) == {"ended": "completed", "x": 1.5}
    with pytest.raises(TypeError):
        write_summary(tmp_path / "summary.json", {"bad": object()})
    # The failed write left the old summary intact and no temporary file.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]
    assert json.loads((tmp_path / "summary.json").read_text())["ended"] == "completed"


def _frames_of_every_kind():
    rng = np.random.default_rng(7)
    t = 1_700_000_000.0
    frames = []
    for i in range(300):
        t += float(rng.exponential(1e-4))
        kind = i % 10
        data = bytes(rng.integers(0, 256, int(rng.integers(0, 9))))
        if kind == 7:
            frames.append(can.Message(timestamp=t, arbitration_id=int(rng.integers(0, 1 << 29)),
                                      data=data, is_extended_id=True, is_rx=bool(i % 3)))
        elif kind == 8:
            frames.append(can.Message(timestamp=t, arbitration_id=0x123, is_remote_frame=True,
                                      dlc=4, is_extended_id=False))
        elif kind == 9:
            frames.append(can.Message(timestamp=t, is_error_frame=True))
        elif kind == 6:
            frames.append(can.Message(timestamp=t, arbitration_id=0x10, data=bytes(range(12)),
                                      is_fd=True, bitrate_switch=True, is_extended_id=False))
        else:
            frames.append(can.Message(timestamp=t if i % 50 else t - 5.0,  # some go back
                                      arbitration_id=int(rng.integers(0, 0x800)), data=data,
                                      is_extended_id=False, is_rx=bool(i % 2),
                                      channel="vcan1" if i % 25 == 0 else None))
    return frames


def test_the_fast_candump_writer_writes_python_cans_lines(tmp_path):
    """CandumpWriter's short path for plain frames must write exactly what python-can's
    CanutilsLogWriter writes, for every kind of frame (the others take python-can's path)."""
    from qcar.hil.logs import CandumpWriter
    ours = CandumpWriter(tmp_path / "ours.log", channel="can0")
    theirs = can.CanutilsLogWriter(tmp_path / "theirs.log", channel="can0")
    for msg in _frames_of_every_kind():
        ours.on_message_received(msg)
        theirs.on_message_received(msg)
    ours.stop()
    theirs.stop()
    lines = (tmp_path / "ours.log").read_text().splitlines()
    assert len(lines) == 300
    assert lines == (tmp_path / "theirs.log").read_text().splitlines()


def test_lockstep_bus_log_carries_plant_time_and_realtime_the_real_clock(make_session):
    """issue 13 item 5: lockstep logs in plant time (monotonic, one SYNC per Ts), real-time logs
    with the real clock."""
    import time
    lock = make_session(duration=0.5, bus_log=("log", "asc"))
    lock.run()
    for name in ("bus.log", "bus.asc"):
        frames = list(can.LogReader(str(lock.log_dir / name)))
        t = np.array([m.timestamp for m in frames])
        assert np.all(np.diff(t) >= 0), name
        syncs = np.array([m.timestamp for m in frames if m.arbitration_id == 0x80])
        assert np.allclose(np.diff(syncs), 1e-3, atol=2e-6), name    # plant seconds
        assert syncs[-1] - syncs[0] == pytest.approx(1e-3 * (len(syncs) - 1), abs=1e-5)
    t0 = time.time()
    rt = make_session(duration=0.1, realtime=True)
    rt.run()
    t = np.array([m.timestamp for m in can.LogReader(str(rt.log_dir / "bus.log"))])
    assert np.all(np.diff(t) >= 0) and t0 <= t[0] and t[-1] <= time.time()
