"""Bus specifications (--bus) and python-can bus set-up.

Forms of a bus spec:

* ``local`` -- :class:`qcar.hil.localbus.LocalBus`, a python-can bus (a ``can.BusABC``) between
  the nodes of this process without python-can's per-frame deep copies: the fast lockstep bus;
* ``local:<channel>`` -- the local bus on a named channel (shared by everything in the process);
* ``virtual`` -- python-can's in-process virtual bus on a channel private to the session;
* ``virtual:<channel>`` -- the virtual bus on a named channel (shared by everything in the process);
* ``remote:ws://<host>:<port>/`` -- a python-can-remote server, for nodes in separate processes;
* ``socketcan:<channel>`` -- Linux SocketCAN, e.g. ``socketcan:vcan0`` or ``socketcan:can0``.

:class:`RemoteServer` runs a python-can-remote server (over a virtual bus) in a thread, on
127.0.0.1 and a free port by default: the tests and benchmarks start one, clients connect to its
:attr:`RemoteServer.url`.
"""
from __future__ import annotations

import itertools
import os
import re
import socket
import threading
from dataclasses import dataclass

import can

__all__ = ["BusSpec", "BusSpecError", "parse_bus_spec", "RemoteServer", "BUS_FORMS"]

BUS_FORMS = ('"local"', '"local:<channel>"', '"virtual"', '"virtual:<channel>"',
             '"remote:ws://<host>:<port>/"', '"socketcan:<channel>"')
IN_PROCESS = ("local", "virtual")   # interfaces whose nodes must all live in one process
_REMOTE_URL = re.compile(r"^wss?://[^/:]+:\d{1,5}/?.*$")
_private_channels = itertools.count()
CONNECT_TIMEOUT = 5.0               # [s] a remote server that does not answer: refused after this


class BusSpecError(ValueError):
    """A --bus value that is not one of BUS_FORMS, or a bus that cannot be opened."""


@dataclass(frozen=True)
class BusSpec:
    """A parsed bus spec: python-can interface name and channel."""

    interface: str
    channel: str
    text: str

    @property
    def in_process(self) -> bool:
        """True for the local and virtual buses: all nodes must live in this process."""
        return self.interface in IN_PROCESS

    def open(self) -> can.BusABC:
        """A new python-can bus on this spec (one per node: nodes do not hear themselves)."""
        try:
            if self.interface == "local":
                # Not registered with python-can's interface table (that takes a packaging
                # entry point): the BusABC subclass is made directly.
                from .localbus import LocalBus
                return LocalBus(channel=self.channel)
            if self.interface == "virtual":
                return can.Bus(interface="virtual", channel=self.channel)
            if self.interface == "remote":
                bus = _open_remote(self.channel)
                # python-can-remote's client leaves Nagle's algorithm on: small frames would
                # wait for the ACK of the previous one. A control loop needs them out at once.
                bus.socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                return bus
            return can.Bus(interface=self.interface, channel=self.channel)
        except (OSError, can.CanError, ValueError, ImportError, AssertionError) as exc:
            hint = ""
            if self.interface == "remote":
                hint = (" (is a python-can-remote server running there? e.g. "
                        "`python -m can_remote -i virtual -c qcar -H 127.0.0.1 -p 54701`)")
            elif self.interface == "socketcan":
                hint = (" (does this kernel have SocketCAN? `ip link add dev vcan0 type vcan; "
                        "ip link set up vcan0`)")
            raise BusSpecError(f"--bus {self.text!r}: cannot open the bus: {exc}{hint}") from exc


_DEFAULT_TIMEOUT = threading.Lock()


def _open_remote(url: str) -> can.BusABC:
    """A python-can-remote client, its connect and handshake bounded by CONNECT_TIMEOUT.

    The client (an http.client connection and a websocket handshake) takes the default socket
    timeout, which is "none": a listener that accepts but never answers would hang the run.
    """
    with _DEFAULT_TIMEOUT:   # (process-wide: two opens at once would each restore the other's value)
        previous = socket.getdefaulttimeout()
        socket.setdefaulttimeout(CONNECT_TIMEOUT)
        try:
            bus = can.Bus(interface="remote", channel=url)
        finally:
            socket.setdefaulttimeout(previous)
    bus.socket.settimeout(None)        # connected: the run's own timeouts take over
    return bus


def parse_bus_spec(text: str) -> BusSpec:
    """Parse a --bus value (see the module docstring); BusSpecError names what is allowed."""
    allowed = f"allowed: {', '.join(BUS_FORMS)}"
    if not isinstance(text, str) or not text.strip():
        raise BusSpecError(f"--bus must not be empty; {allowed}")
    text = text.strip()
    kind, _, rest = text.partition(":")
    if kind in IN_PROCESS:
        # A private channel keeps sessions in one process (e.g. tests) apart.
        channel = rest or f"qcar-{os.getpid()}-{next(_private_channels)}"
        return BusSpec(kind, channel, text)
    if kind == "remote":
        if not _REMOTE_URL.match(rest):
            raise BusSpecError(f"--bus {text!r}: the remote form is remote:ws://<host>:<port>/, "
                               f"got {rest!r}; {allowed}")
        return BusSpec("remote", rest, text)
    if kind == "socketcan":
        if not re.fullmatch(r"[A-Za-z0-9_.-]{1,15}", rest):
            raise BusSpecError(f"--bus {text!r}: socketcan needs an interface name such as "
                               f"vcan0 or can0, got {rest!r}")
        return BusSpec("socketcan", rest, text)
    raise BusSpecError(f"--bus {text!r}: unknown bus kind {kind!r}; {allowed}")


class RemoteServer:
    """A python-can-remote server over a virtual bus, served from a daemon thread.

    Use as a context manager; ``port=0`` picks a free port (see :attr:`url`).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, channel: str | None = None):
        from can_remote import RemoteServer as _Server  # optional dependency of the bus layer

        # A private virtual channel unless one is named: two servers in one process must not
        # carry each other's frames.
        channel = channel or f"qcar-remote-{os.getpid()}-{next(_private_channels)}"
        self._server = _Server(host, port, interface="virtual", channel=channel)
        self.host, self.port = host, self._server.server_port
        self._thread = threading.Thread(target=self._server.serve_forever,
                                        kwargs={"poll_interval": 0.05}, daemon=True)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}/"

    @property
    def spec(self) -> str:
        """The --bus value of this server."""
        return f"remote:{self.url}"

    def start(self) -> "RemoteServer":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        # Connections still open keep a handler thread each, forwarding the virtual bus's frames:
        # they are told to close and to stop forwarding.
        for client in list(self._server.clients):
            client.running = False
            try:
                client.close()
            except OSError:   # (the client already went)
                pass
        self._thread.join(5)

    def __enter__(self) -> "RemoteServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
