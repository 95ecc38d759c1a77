"""A live, read-only view of a HIL run in a browser (``qcar hil --monitor``).

Two parts, so that the run's loop pays for nothing but two cheap checks a cycle:

* :class:`Monitor`, the feed. A session given one calls :meth:`Monitor.publish` from its cycle
  when the controller's cycle counter reaches :attr:`Monitor.due` -- every cycle while the drive
  is being enabled or stopped, every :attr:`Monitor.every` cycles while the run goes on
  (SAMPLE_HZ of plant time) -- or when the drive's state (as its status reports it) is not
  :attr:`Monitor.state`, so every transition is recorded at its cycle. A publish copies a few
  numbers into bounded deques under a lock; the HTTP side reads only these copies, never the
  session.
* :class:`MonitorServer`: the standard library's ThreadingHTTPServer on 127.0.0.1 only, in a
  daemon thread. GET on fixed paths: ``/`` (the page, its script embedded: no network) and
  ``/api/snapshot?since=N`` (JSON: the run, the gate's verdict, the current state, the samples
  after sequence number N, every drive-state transition and fault kept). Any other method is
  refused with 405, any other path is 404, a Host header that is not this address (a DNS-
  rebinding page) is refused with 403. Nothing on it changes the run: there is no endpoint
  that writes, and the feed holds no reference to the session, its nodes or its bus.

The server's threads are started before the run and so keep the default scheduling when the
loop runs under SCHED_FIFO; they share the interpreter with the loop, so a response is kept
small (at most MAX_ROWS samples; the page asks again until it has caught up).
"""
from __future__ import annotations

import base64
import collections
import datetime
import errno
import hashlib
import itertools
import json
import math
import socket
import sys
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlsplit

__all__ = ["Monitor", "MonitorServer", "DEFAULT_PORT", "HOST", "COLUMNS", "SAMPLE_HZ",
           "HISTORY", "MAX_ROWS", "check_port"]

HOST = "127.0.0.1"      # never another interface: the page is for the rig's own machine
DEFAULT_PORT = 8402     # `--monitor` without a port
SAMPLE_HZ = 25.0        # samples per second of plant time while the run goes on
HISTORY = 30_000        # samples kept (20 min of plant time at SAMPLE_HZ): a late page sees them
MAX_ROWS = 500          # samples per response (a few ms of the interpreter at most)
MAX_EVENTS = 1000       # drive-state transitions and faults kept (the first and the last)
COLUMNS = ("cycle", "k", "t", "y_acc", "y_vel", "y_phi", "F_act", "F_set", "z_C", "z_R",
           "plant_k")
_NAN = float("nan")
_INFINITE = (math.inf, -math.inf)
_PAGE = "monitor_page.html"


class _Events:
    """A bounded event list that keeps the first MAX_EVENTS // 2 and the last MAX_EVENTS // 2
    (a flood of faults must not push out how the run started)."""

    def __init__(self, limit: int = MAX_EVENTS):
        self.first: list = []
        self.last = collections.deque(maxlen=limit - limit // 2)
        self._limit = limit // 2
        self.total = 0

    def add(self, event: dict) -> None:
        self.total += 1
        (self.first if len(self.first) < self._limit else self.last).append(event)

    def listed(self) -> list:
        return self.first + list(self.last)


class Monitor:
    """The feed of one session (see the module docstring)."""

    def __init__(self, history: int = HISTORY):
        self._lock = threading.Lock()
        self._samples = collections.deque(maxlen=int(history))
        self._seq = 0                      # samples published so far
        self._next_sample = 0
        self._transitions = _Events()
        self._faults = _Events()
        self._seen = [0, 0, 0]             # controller faults, drive faults, drive EMCYs handled
        self.state = None
        self._offset = None                # cycles - ticks while the run goes on
        self._phase = None
        self._now: tuple | None = None
        self._run: dict = {}
        self._end: dict | None = None
        self._t0 = None
        self.every = 1
        self.due = 0                       # the session publishes once ctrl.cycles >= due

    # ------------------------------------------------------------------ the session's side

    def attach(self, session) -> None:
        """What the run is (called when the session is set up, before it runs)."""
        self.every = max(1, round(1.0 / (SAMPLE_HZ * session.Ts)))
        gate = session.gate.as_dict()
        with self._lock:
            self._run = {"config": session._config(), "gate": gate,
                         "gate_verdict": _verdict(session.gate), "n_ticks": session.n_ticks,
                         "Ts_s": session.Ts, "duration_s": session.duration,
                         "realtime": session.realtime, "node": session.node,
                         "log_dir": str(session.log_dir), "every_cycles": self.every,
                         "in_process_plant": session.node == "all"}

    def publish(self, session) -> None:
        """Copy the state of the cycle just done (the session calls it when ``cycles >= due``)."""
        ctrl = session.ctrl
        cycles = ctrl.cycles
        with self._lock:
            if self._t0 is None:
                self._t0 = time.perf_counter()
                self._run["started"] = datetime.datetime.now().astimezone().isoformat()
            phase = ctrl.phase
            if phase == "running":
                self._offset = cycles - ctrl.ticks
            state = ctrl.drive_state
            if state is not self.state:
                self.state = state
                k = None if self._offset is None else cycles - self._offset - 1
                self._transitions.add({"cycle": cycles, "tick": k,
                                       "t_s": None if k is None else k * session.Ts,
                                       "wall_s": time.perf_counter() - self._t0,
                                       "state": state.name,
                                       "enabled": state.name == "OPERATION_ENABLED"})
            self._new_faults(ctrl, session.plant_node, cycles)
            if phase != self._phase:        # a sample where the run starts and where it stops
                self._phase, self._next_sample = phase, cycles
            if cycles >= self._next_sample:
                self._samples.append(_row(session, ctrl, cycles, self._offset))
                self._seq += 1
                self._next_sample = cycles + self.every
            self._now = _now(session, ctrl, cycles, time.perf_counter() - self._t0)
        self.due = cycles + (self.every if ctrl.phase == "running" else 1)

    def finish(self, session) -> None:
        """The run is over and its summary written: the last state and how it ended."""
        if session.ctrl is not None:
            self.publish(session)
        summary = session.summary
        end = {key: summary.get(key) for key in (
            "ended", "error", "sim_time_s", "plant_time_s", "faults", "fault_counts", "shutdown",
            "timing", "files")}
        end = json.loads(json.dumps(end, default=_plain))   # a copy of plain values only
        with self._lock:
            self._end = end

    @property
    def ended(self) -> str | None:
        """How the run ended (summary.json's ``ended``) once it is over, else None."""
        with self._lock:
            return None if self._end is None else self._end["ended"]

    def _new_faults(self, ctrl, plant, cycles: int) -> None:
        """Faults recorded since the last publish: both nodes' own, and the drive's EMCYs when
        the drive is in another process (in-process its own record says more)."""
        sources = (ctrl.faults, plant.faults if plant is not None else (),
                   ctrl.emcy if plant is None else ())
        for i, items in enumerate(sources):
            for item in items[self._seen[i]:]:
                event = (item.as_dict() if hasattr(item, "as_dict") else
                         {"kind": "emcy", "code": item["code"], "tick": item["tick"],
                          "node": "drive", "message": "EMCY received by the controller"})
                event["cycle"] = cycles
                self._faults.add(event)
            self._seen[i] = len(items)

    # ------------------------------------------------------------------ the server's side

    def snapshot(self, since: int = -1) -> dict:
        """Everything the page shows; the samples with a sequence number above ``since``."""
        with self._lock:
            first = self._seq - len(self._samples)      # sequence number of the oldest kept
            start = max(since + 1, first, 0)
            rows = _slice(self._samples, start - first, min(start + MAX_ROWS, self._seq) - first)
            status = ("ended" if self._end is not None else
                      "running" if self._t0 is not None else "waiting")
            now = _now_dict(self._now, self._run.get("Ts_s", 0.0))
            snap = {"status": status, "run": dict(self._run), "now": now,
                    "columns": COLUMNS,
                    "samples": {"first": start, "next": start + len(rows), "total": self._seq,
                                "dropped": max(0, first - (since + 1)),
                                "rows": rows},
                    "transitions": self._transitions.listed(),
                    "transitions_total": self._transitions.total,
                    "faults": self._faults.listed(), "faults_total": self._faults.total,
                    "end": self._end}
        samples = snap.pop("samples")
        samples["rows"] = [_json_row(r) for r in rows]
        snap = _finite(snap)
        snap["samples"] = samples
        return snap


def _slice(samples: collections.deque, lo: int, hi: int) -> list:
    """samples[lo:hi], walked from the nearer end (a page's poll asks for the newest few)."""
    n = len(samples)
    if n - lo < lo:
        return list(itertools.islice(reversed(samples), n - hi, n - lo))[::-1]
    return list(itertools.islice(samples, lo, hi))


def _verdict(gate) -> str:
    """The gate's note ("certified: mu upper peak ... < 1 ..."), loud when there was no gate."""
    return ("NO GATE: " if gate.no_gate else "") + gate.note


def _row(session, ctrl, cycles: int, offset: int | None) -> tuple:
    """A sample of the cycle just done, whose plant tick is k: the drive's reported force (its
    status of this cycle), the sensor readings the controller's update of tick k used (NaN in a
    cycle without an update: enabling, stopping) and, with the plant in this process, the
    drive's set-point over tick k and the plant's state after it (at tick plant_k = k + 1).

    ``offset``: cycles - ticks while the run goes on (one update per cycle), so that k counts
    on through the stop sequence, where the controller's tick count stays put."""
    status = ctrl._status               # read here, so that the controller node does no extra work
    f_act = status[1] if status is not None else _NAN
    if offset is None:                  # before the run: the plant at rest, no tick yet
        k, reading = -1, (_NAN, _NAN, _NAN)
    else:
        k = cycles - offset - 1
        reading = ctrl._reading if cycles - ctrl.ticks == offset else (_NAN, _NAN, _NAN)
    plant = session.plant_node
    if plant is not None:
        state = plant.plant.state
        f_set, z_c, z_r, plant_k = plant.drive.setpoint, state["z_C"], state["z_R"], plant.ticks
    else:
        f_set = z_c = z_r = _NAN
        plant_k = -1
    return (cycles, k, max(k, 0) * session.Ts, reading[0], reading[2], reading[1], f_act,
            f_set, z_c, z_r, plant_k)


def _now(session, ctrl, cycles: int, wall: float) -> tuple:
    """The counters of this cycle, raw (:func:`_now_dict` names them when a page asks)."""
    clock, plant = session.clock, session.plant_node
    misses = clock.late + clock.skipped if session.realtime else 0
    if plant is None:
        return (cycles, ctrl.ticks, wall, ctrl.phase, ctrl.drive_state, len(ctrl.faults),
                len(ctrl.emcy), ctrl.monitor.lost, misses, None, None)
    return (cycles, ctrl.ticks, wall, ctrl.phase, ctrl.drive_state,
            len(ctrl.faults) + len(plant.faults), len(ctrl.emcy), ctrl.monitor.lost, misses,
            plant.drive.powered, sum(plant.supervisor.rejected.values()))


_NOW = ("cycle", "ticks", "wall_s", "phase", "drive_state", "faults", "emcy_received",
        "sensor_frames_lost", "misses", "drive_powered", "commands_rejected")


def _now_dict(now: tuple | None, Ts: float) -> dict:
    if now is None:
        return {}
    d = dict(zip(_NOW, now))
    d["t_s"] = d["ticks"] * Ts
    d["drive_enabled"] = d["drive_state"].name == "OPERATION_ENABLED"
    d["drive_state"] = d["drive_state"].name
    if d["drive_powered"] is None:        # the drive is in another process
        del d["drive_powered"], d["commands_rejected"]
    return d


def _plain(value):
    """numpy scalars and paths of the summary as JSON values."""
    return value.item() if hasattr(value, "item") else str(value)


def _json_row(row: tuple) -> list:
    return [None if x != x or x in _INFINITE else x for x in row]


def _finite(value):
    """NaN and infinities as null: the response is strict JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


# ---------------------------------------------------------------------- the server


def check_port(port) -> int:
    """A TCP port number 0..65535 (0: the system picks a free one)."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ValueError(f"--monitor {port!r}: a port number 0..65535 (0: pick a free one)")
    return port


def _page() -> tuple[bytes, str]:
    """The page and its Content-Security-Policy: only its own embedded script (by hash), and
    requests to this server only."""
    text = resources.files(__package__).joinpath(_PAGE).read_text(encoding="utf-8")
    script = text.split("<script>", 1)[1].split("</script>", 1)[0]
    digest = hashlib.sha256(script.encode()).digest()
    csp = ("default-src 'none'; connect-src 'self'; style-src 'unsafe-inline'; img-src data:; "
           f"script-src 'sha256-{base64.b64encode(digest).decode()}'; base-uri 'none'; "
           "form-action 'none'; frame-ancestors 'none'")
    return text.encode("utf-8"), csp


class _Handler(BaseHTTPRequestHandler):
    """GET on fixed paths; everything else refused (see the module docstring)."""

    server_version = "qcar-monitor"
    protocol_version = "HTTP/1.1"        # a page's polls reuse its connection (and its thread)
    timeout = 10                         # a client that sends nothing is dropped

    def __getattr__(self, name):
        # http.server dispatches a request to do_<METHOD> and answers 501 when there is none;
        # every method but GET gets the 405 of a read-only resource instead.
        if name.startswith("do_"):
            return self._refuse
        raise AttributeError(name)

    def _refuse(self) -> None:
        self._send(HTTPStatus.METHOD_NOT_ALLOWED, b"read-only: GET only\n", "text/plain",
                   {"Allow": "GET"})

    def do_GET(self) -> None:  # noqa: N802 -- http.server's naming
        if not self._host_ok():
            self._send(HTTPStatus.FORBIDDEN, b"unknown host\n", "text/plain")
            return
        url = urlsplit(self.path)
        if url.path == "/":
            page, csp = self.server.page
            self._send(HTTPStatus.OK, page, "text/html; charset=utf-8",
                       {"Content-Security-Policy": csp})
        elif url.path == "/api/snapshot":
            since = _since(url.query)
            if since is None:
                self._send(HTTPStatus.BAD_REQUEST, b"since: an integer >= -1\n", "text/plain")
                return
            body = json.dumps(self.server.monitor.snapshot(since), allow_nan=False).encode()
            self._send(HTTPStatus.OK, body, "application/json")
        else:
            self._send(HTTPStatus.NOT_FOUND, b"not found: / and /api/snapshot only\n",
                       "text/plain")

    def _host_ok(self) -> bool:
        port = self.server.server_address[1]
        return self.headers.get("Host", "") in (f"{HOST}:{port}", f"localhost:{port}")

    def _send(self, status, body: bytes, ctype: str, headers: dict | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        for key, value in (headers or {}).items():
            self.send_header(key, value)
        self.end_headers()
        if self.command != "HEAD":       # a HEAD answer has the headers only
            self.wfile.write(body)

    def log_message(self, format, *args) -> None:  # noqa: A002 -- http.server's signature
        pass                             # no line per request on the run's stderr


def _since(query: str) -> int | None:
    values = parse_qs(query).get("since", ["-1"])
    try:
        since = int(values[-1])
    except ValueError:
        return None
    return since if since >= -1 else None


class _Server(ThreadingHTTPServer):
    """Keeps its open connections, so that closing it ends those kept alive by a page too."""

    daemon_threads = True

    def __init__(self, *args):
        self._open: set = set()
        self._open_lock = threading.Lock()
        super().__init__(*args)

    def process_request(self, request, client_address):
        with self._open_lock:
            self._open.add(request)
        super().process_request(request, client_address)

    def shutdown_request(self, request):
        with self._open_lock:
            self._open.discard(request)
        super().shutdown_request(request)

    def handle_error(self, request, client_address) -> None:
        """A page that went away (reset, broken pipe, timeout) is nothing to report; anything
        else is one line on stderr, not socketserver's traceback in the run's output."""
        exc = sys.exc_info()[1]
        if not isinstance(exc, OSError):
            print(f"qcar hil: monitor: a request failed: {type(exc).__name__}: {exc}",
                  file=sys.stderr)

    def close_connections(self) -> None:
        with self._open_lock:
            for request in self._open:
                try:
                    request.shutdown(socket.SHUT_RDWR)   # its handler's next read ends it
                except OSError:
                    pass


class MonitorServer:
    """Serves ``monitor`` on http://127.0.0.1:PORT/ from a daemon thread until :meth:`close`.

    ``port`` 0 picks a free port (:attr:`port`, :attr:`url` say which); a port in use is a
    ValueError naming it.
    """

    def __init__(self, monitor: Monitor, port: int = DEFAULT_PORT):
        port = check_port(port)
        page = _page()
        try:
            self._httpd = _Server((HOST, port), _Handler)
        except OSError as exc:
            why = ("is in use" if exc.errno == errno.EADDRINUSE else
                   f"cannot be opened ({exc.strerror or exc})")
            raise ValueError(f"--monitor {port}: port {port} on {HOST} {why}; give another "
                             "port, or 0 for a free one") from None
        self._httpd.monitor, self._httpd.page = monitor, page
        self.monitor = monitor
        self.port = self._httpd.server_address[1]
        self.url = f"http://{HOST}:{self.port}/"
        self._thread = threading.Thread(target=self._httpd.serve_forever,
                                        kwargs={"poll_interval": 0.2},
                                        name="qcar-monitor", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop serving and free the port."""
        self._httpd.shutdown()
        self._httpd.server_close()
        self._httpd.close_connections()
        self._thread.join()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
