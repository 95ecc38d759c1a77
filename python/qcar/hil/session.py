"""A whole HIL session: buses, nodes, clock, logs and the summary.

``node="all"`` runs the plant node and the controller node in this process (each on its own bus
connection) and interleaves them in one thread, which makes lockstep runs deterministic:
SYNC k -> plant node (sensors k, apply command k-1, step) -> controller node (update, command k;
it logs every frame it sends and receives) -> ``on_cycle`` hook (e.g. a rogue node).
``node="plant"`` / ``node="controller"``
run one side only, for separate processes on a shared bus (python-can-remote or SocketCAN): the
plant node is then driven purely by the SYNCs it receives, the controller node waits for the
drive's status of each SYNC (lockstep) or until shortly before the next deadline (real time).

Everything is validated and every bus opened before the first file is written; the log
directory must be new or empty and is locked for the run (qcar.hil.logs.LogDir), and
summary.json is written at the start ("running") and at the end.

Whatever ends the run -- completion, a fault, SIGINT / SIGTERM / SIGHUP, an exception in a node
or a log that cannot be written -- the ``finally`` of :meth:`Session.run` stops the drive first:
the controller quick-stops it and runs cycles until a drive status confirms the power stage
off, then sends NMT stop; if that cannot be confirmed, the in-process drive ramps down on its
own clock (:meth:`PlantNode.ramp_down`). Then every file is closed and summary.json says how the
run ended, why, and whether the drive was confirmed off (``shutdown``). Signals that arrive
during that sequence are recorded, not obeyed: they cannot cut it short.
"""
from __future__ import annotations

import contextlib
import datetime
import hashlib
import math
import signal
import threading
import time
import traceback
from pathlib import Path

from qcar.io.infiles import RIG, read_bytes

from . import logs
from .bus import parse_bus_spec
from .clock import DEFAULT_SPIN, LockstepClock, RealtimeClock, SyncArrivals
from .controller_node import CONTROLLER_COLUMNS, STOP_TIMEOUT_CYCLES, ControllerNode
from .drive import Drive
from .fastcycle import FastCycle
from .gate import GateDecision
from .plant_node import NMT_STOPPED, PLANT_COLUMNS, PlantNode
from .protocol import NODE_DRIVE, SYNC_COUNTER_MAX, Protocol
from .rtsetup import RealtimeSetup
from .supervisor import FAULT_CODES, CommandSupervisor, SensorMonitor

__all__ = ["Session", "NODES", "EXIT_CODES", "Stopped", "MAX_TICKS", "MAX_STEPS_PER_TICK", "MIN_DT",
           "whole_ticks", "check_steps_per_tick"]

NODES = ("all", "plant", "controller")
EXIT_CODES = {"completed": 0, "fault": 3, "diverged": 4, "interrupted": 130, "error": 1}
STATUS_EVERY = 250              # cycles between status-line updates
LOCKSTEP_REPLY_TIMEOUT = 2.0    # [s] controller waits this long for the drive (other process)
FIRST_SYNC_TIMEOUT = 60.0       # [s] plant process waits this long for the controller to start
SYNC_TIMEOUT_CYCLES = 500       # plant process: SYNC lost after this many periods of silence
HEARTBEAT_WAIT = 0.1            # [s] plant process: heartbeat period while waiting for SYNC
DRIVE_LOST_S = 0.5              # [s] real time, other process: no drive status for this long
_EXTRA_CYCLES = 40000           # clock slots beyond the run: enable sequence and stop ramp
MAX_TICKS = 10_000_000          # a run's length in SYNC periods (2.8 h at 1 kHz): bounds memory
# A tick's plant work is one C++ call of Ts/dt integration steps, and Python handles a signal only
# between such calls: bounding the steps bounds how long SIGINT/SIGTERM wait (~1 ms at the bound).
MAX_STEPS_PER_TICK = 1000
MIN_DT = 1e-6                   # [s] the smallest plant step (--dt)
# cycles the stop sequence may take: the controller gives up after as many (the ramp must fit in half)
STOP_CYCLES = STOP_TIMEOUT_CYCLES
STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")
_FAULT_KIND = {f"0x{code:04X}": kind for kind, code in FAULT_CODES.items()}


class Stopped(KeyboardInterrupt):
    """A stop signal (SIGINT, SIGTERM or SIGHUP) arrived during the run."""

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


class _StopSignals:
    """SIGINT/SIGTERM/SIGHUP raise :class:`Stopped` in the run; after :meth:`defer` they are
    only recorded, so that the stop sequence runs to its end.

    Handlers are installed even where a signal was ignored -- a shell's background job starts
    with SIGINT ignored, and a run must still stop on it -- except SIGHUP under ``nohup``, whose
    point is to ignore it. Only the main thread can install handlers; elsewhere this is a no-op.
    """

    def __init__(self):
        self.received: list[str] = []
        self._deferred = False
        self._holding = False
        self._pending = None              # a signal that arrived inside held()
        self._old = {}

    def __enter__(self):
        if threading.current_thread() is not threading.main_thread():
            return self
        for name in STOP_SIGNALS:
            sig = getattr(signal, name, None)
            if sig is None:
                continue
            old = signal.getsignal(sig)
            if name == "SIGHUP" and old == signal.SIG_IGN:
                continue
            self._old[sig] = old
            signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        self.received.append(signal.Signals(signum).name)
        if self._holding:
            self._pending = self._pending or signum
        elif not self._deferred:
            self._deferred = True         # one Stopped: the next ones cannot interrupt the stop
            raise Stopped(signum)

    def defer(self) -> None:
        self._deferred = True

    @contextlib.contextmanager
    def held(self):
        """A stop signal that arrives inside the block raises :class:`Stopped` at its end, not
        in it: for work that must not be cut half way (the fast path's compiled ticks and the
        bookkeeping that gives them to the nodes and the files)."""
        self._holding, self._pending = True, None
        try:
            yield
        finally:
            self._holding = False
        if self._pending is not None and not self._deferred:
            self._deferred = True
            raise Stopped(self._pending)

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)


class Session:
    """One HIL run. Build it with objects (``params``, ``road``, ``controller``), call run().

    ``on_cycle(slot, session)`` runs after the controller's command of every cycle (fault
    injection by a rogue node, a slow tick, Ctrl-C...). ``drop_sensor(k)`` makes the emulated
    sensor skip its frame at tick k. ``status(text)`` receives the live status line.
    ``monitor`` (a :class:`qcar.hil.monitor.Monitor`) is fed from the cycle when its ``due``
    cycle comes or the drive's state changed: two checks per cycle, a cheap copy a few tens of
    times per second of plant time.
    """

    def __init__(self, *, params, mass: float, road, controller, duration: float, log_dir,
                 Ts: float = 1e-3, dt: float = 1e-4, seed: int = 0, realtime: bool = False,
                 bus: str = "local", node: str = "all", bus_log=("log",),
                 watchdog_cycles: int = 5, sensor_loss_cycles: int = 5,
                 ramp_rate: float | None = None, dbc=None, gate: GateDecision | None = None,
                 describe: dict | None = None, on_cycle=None, drop_sensor=None, status=None,
                 rig_path=None, rt_priority: int = 10, reference_frames: bool = False, mf4: bool = False,
                 spin_us: float = DEFAULT_SPIN * 1e6, lock_memory: bool = True, monitor=None,
                 fast_cycle: bool = True):
        if node not in NODES:
            raise ValueError(f"--node {node!r}: allowed: {', '.join(NODES)}")
        if monitor is not None and node == "plant":
            raise ValueError("--monitor: serve it from the controller's process (--node controller "
                             "or all): it has the readings, the drive's status, the faults and the gate")
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
            raise ValueError(f"--duration must be a number > 0 s, got {duration!r}")
        if not (math.isfinite(Ts) and Ts > 0):
            raise ValueError(f"--Ts must be a finite number > 0 s, got {Ts!r}")
        check_steps_per_tick(Ts, dt)
        self.spec = parse_bus_spec(bus)
        if self.spec.in_process and node != "all":
            raise ValueError(f"--node {node}: the {self.spec.interface} bus lives inside one "
                             "process; use --bus remote:ws://HOST:PORT/ (or socketcan) for "
                             "separate processes")
        self.params, self.mass, self.road, self.controller = params, float(mass), road, controller
        self.duration, self.Ts, self.dt, self.seed = float(duration), float(Ts), float(dt), seed
        self.n_ticks = whole_ticks(self.duration, self.Ts)
        self.realtime, self.node = bool(realtime), node
        self.log_dir = Path(log_dir)
        self.bus_log_formats = tuple(bus_log)
        self.mf4 = bool(mf4)             # bus.mf4: bus.log decoded (ASAM MDF4) when the run ends
        # reference_frames: every frame packed and read by cantools itself (the slow path the
        # generated codecs are checked against; the frames are the same).
        self.protocol = Protocol(dbc, reference=reference_frames)
        self.watchdog_cycles, self.sensor_loss_cycles = watchdog_cycles, sensor_loss_cycles
        actuator = params.actuator
        self.force_limit = float(actuator.force_max)
        self.ramp_rate = float(ramp_rate if ramp_rate is not None else actuator.rate_max)
        ramp_cycles = self.force_limit / (self.ramp_rate * self.Ts) if self.ramp_rate > 0 else math.inf
        if not ramp_cycles <= STOP_CYCLES // 2:
            raise ValueError(f"--ramp-rate {self.ramp_rate!r} N/s: the stop ramp from the force "
                             f"limit {self.force_limit:g} N would take {ramp_cycles:.3g} cycles; "
                             f"at most {STOP_CYCLES // 2}, i.e. at least "
                             f"{self.force_limit / (STOP_CYCLES // 2 * self.Ts):g} N/s")
        self._check_sensor_resolution(params)
        self.plant = self.runtime = None
        self._ran = False
        # Fail on bad limits now, before anything is opened.
        CommandSupervisor(self.force_limit, watchdog_cycles)
        SensorMonitor(sensor_loss_cycles)
        Drive(self.Ts, self.ramp_rate)
        self.gate = gate or GateDecision(False, True, None, "no certificate check (Python API)")
        self.describe = describe or {}
        self.on_cycle, self.drop_sensor, self.status = on_cycle, drop_sensor, status
        self.rig_path = rig_path
        # The rig file as it is now, when the run is set up (not when it ends).
        self.rig_sha256 = (hashlib.sha256(read_bytes(rig_path, RIG)).hexdigest()
                           if rig_path is not None else None)
        logs.check_log_dir(self.log_dir)  # refused now, before anything is opened
        # On an external bus (a python-can-remote server, SocketCAN) frames arrive some time
        # after they were sent: the nodes wait for them, and in real time a reply of an earlier
        # SYNC can still come in late.
        external = not self.spec.in_process
        self._wait = ((0.9 * self.Ts if self.realtime else LOCKSTEP_REPLY_TIMEOUT)
                      if external else 0.0)
        self._stale = self.realtime and external
        self._pace = self.Ts if self.realtime else 0.0   # the stop sequence's cycle period
        self._slot = -1
        self.traceback = None
        self._why = None                 # why the run ended early, as the plant side saw it
        self._logdir = None
        self._signals = None
        self.shutdown: dict = {}
        if int(rt_priority) != rt_priority or not 0 <= rt_priority <= 99:
            raise ValueError(f"--rt-priority must be an integer 0..99, got {rt_priority!r}")
        self.rt_priority = int(rt_priority) if self.realtime else 0
        if not (isinstance(spin_us, (int, float)) and 0 <= spin_us <= self.Ts * 1e6):
            raise ValueError(f"--spin-us must be a number of µs in [0, {self.Ts * 1e6:g}] (at most "
                             f"one period --Ts), got {spin_us!r}")
        self.spin_us = float(spin_us)
        self.lock_memory = bool(lock_memory) and self.realtime
        self.scheduling = "default"
        self._rt = None                  # RealtimeSetup of the loop and the stop sequence
        self._rt_active = False
        self.sync_arrivals = None        # a real-time plant process: when it handled each SYNC
        self.plant_node = self.ctrl = self.clock = None
        self.summary: dict = {}
        self._build_models()             # bad mass, road or controller: an error before any file
        self._buses = []
        self._closers = []
        self._writers = []
        self._buslog = None
        self.monitor = monitor
        if monitor is not None:
            monitor.attach(self)
        # the steady lockstep ticks in C++ (qcar.hil.fastcycle); False: every tick in Python
        self.fast_cycle = bool(fast_cycle)
        self._fast = None

    # ------------------------------------------------------------------ set-up

    def _check_sensor_resolution(self, params) -> None:
        """The frame must not be coarser than a sensor: its quantisation would dominate."""
        sensors = getattr(params, "sensors", None)
        for channel, name in (("acceleration", "ChassisAccel"), ("arm_angle", "ArmAngle"),
                              ("velocity", "ChassisVel")):
            quantum = getattr(getattr(sensors, channel, None), "quantum", 0.0) or 0.0
            lsb = self.protocol.resolution("Sensor_TPDO2", name)
            if quantum > 0 and lsb > quantum * (1 + 1e-9):
                raise ValueError(f"{self.protocol.path}: Sensor_TPDO2.{name} resolution {lsb} "
                                 f"is coarser than the rig's sensors.{channel}.quantum "
                                 f"{quantum}; the frame would dominate the sensor's "
                                 "quantisation: refine the DBC scale")

    def _open_bus(self):
        bus = self.spec.open()
        self._buses.append(bus)
        return bus

    def _build_models(self) -> None:
        """The C++ plant and controller runtime (they check mass, road, controller, Ts)."""
        import qcar
        try:
            if self.node in ("all", "plant"):
                self.plant = qcar.Plant(self.params, m_C=self.mass, road=self.road, Ts=self.Ts,
                                        dt=self.dt, solver="fixed", seed=self.seed)
        except ValueError as exc:
            raise ValueError(f"the plant (--rig, --mass, --road, --Ts, --dt): {exc}") from exc
        if self.node in ("all", "controller"):
            try:
                # the controller's own design point (qcar.controllers), never the payload's trim
                self.runtime = self.controller.runtime(self.Ts)
            except ValueError as exc:
                raise ValueError(f"--controller: {exc}") from exc

    def _make_plant_node(self, bus, table):
        drive = Drive(self.Ts, self.ramp_rate)
        supervisor = CommandSupervisor(self.force_limit, self.watchdog_cycles)
        return PlantNode(bus, self.protocol, self.plant, self.Ts, drive, supervisor, table,
                         self.drop_sensor, required_digest=self.gate.announce,
                         law_gain=self.gate.gain, law_controller=self.gate.law_controller)

    def _make_controller_node(self, bus, table):
        return ControllerNode(bus, self.protocol, self.runtime, self.n_ticks, self.Ts,
                              SensorMonitor(self.sensor_loss_cycles), table, self._buslog.write,
                              force_limit=self.force_limit, announce=self.gate.announce)

    def _make_clock(self):
        if self.node == "plant":
            return None                  # a plant process is paced by the SYNCs it receives
        n = self.n_ticks + _EXTRA_CYCLES
        return (RealtimeClock(self.Ts, n, spin=self.spin_us * 1e-6) if self.realtime
                else LockstepClock(n))

    # ------------------------------------------------------------------ running

    def run(self) -> dict:
        """Run the session; returns the summary (also written to log_dir)."""
        if self._ran:
            raise RuntimeError("a Session runs once (its plant has moved on); make a new one")
        self._ran = True
        plant_bus, ctrl_bus = self._open_buses()
        started, t_wall = datetime.datetime.now().astimezone().isoformat(), time.perf_counter()
        try:
            self._logdir = logs.LogDir(self.log_dir)   # refused: nothing of ours was written
        except BaseException:
            self._close_buses()
            raise
        ended, error = "error", None
        with _StopSignals() as self._signals:
            try:
                self._begin_realtime()    # before a node shows itself on the bus
                self._open_logs_and_nodes(plant_bus, ctrl_bus)
                self._write_summary("running", None, started, 0.0)
                ended = self._loop()
                error = self._why
            except KeyboardInterrupt as exc:          # Ctrl-C, or Stopped by a signal
                ended = "interrupted"
                error = f"stopped by {exc}" if isinstance(exc, Stopped) else "KeyboardInterrupt"
            except Exception as exc:                  # a node, a log, the bus: stop safely
                ended, error = "error", f"{type(exc).__name__}: {exc}"
                self.traceback = traceback.format_exc()
            finally:
                self._signals.defer()
                self._shutdown(ended, error, started, time.perf_counter() - t_wall)
        return self.summary

    def _close_buses(self) -> None:
        for bus in self._buses:
            try:
                bus.shutdown()
            except Exception:             # a broken connection is closed as far as it goes
                pass

    def _open_buses(self):
        """(plant bus, controller bus) of this node role; none left open on failure."""
        try:
            plant_bus = self._open_bus() if self.node in ("all", "plant") else None
            ctrl_bus = self._open_bus() if self.node in ("all", "controller") else None
        except BaseException:
            self._close_buses()
            raise
        return plant_bus, ctrl_bus

    def _open_logs_and_nodes(self, plant_bus, ctrl_bus) -> None:
        logdir = self._logdir
        if ctrl_bus is not None:          # the controller logs the bus
            self._buslog = logs.BusLog(logdir, self.bus_log_formats,
                                       plant_time=not self.realtime)
            self._closers.append(self._buslog.close)
            self._writers.append(self._buslog)
        if plant_bus is not None:
            table = logs.SignalTable(logdir.path / "signals_plant.csv", PLANT_COLUMNS, logdir)
            self._closers.append(table.close)
            self._writers.append(table)
            self.plant_node = self._make_plant_node(plant_bus, table)
        if ctrl_bus is not None:
            table = logs.SignalTable(logdir.path / "signals_controller.csv",
                                     CONTROLLER_COLUMNS, logdir)
            self._closers.append(table.close)
            self._writers.append(table)
            self.ctrl = self._make_controller_node(ctrl_bus, table)
        self.clock = self._make_clock()
        if self.fast_cycle:
            self._fast = FastCycle.make(self, STATUS_EVERY)
        if self.node == "plant" and self.realtime:
            self.sync_arrivals = self.plant_node.sync_timing = SyncArrivals(
                self.Ts, self.n_ticks + _EXTRA_CYCLES, SYNC_COUNTER_MAX)

    def _begin_realtime(self) -> None:
        """The real-time set-up (SCHED_FIFO, memory locked, no gc: rtsetup) of the loop and the
        stop sequence; it ends in _shutdown once the drive is off. It is made before the nodes
        announce themselves: locking the memory of a process takes ~1 s on a loaded machine, and
        the other side's SYNCs must not wait for it."""
        self._rt = RealtimeSetup(self.rt_priority, self.lock_memory, collect=self.realtime)
        self._rt.__enter__()
        self._rt_active = True
        self.scheduling = self._rt.scheduling

    def _end_realtime(self) -> None:
        if self._rt_active:
            self._rt_active = False
            self._rt.__exit__(None, None, None)

    def _cycle(self, slot: int, late_ms: float = 0.0) -> None:
        """One SYNC cycle: SYNC, the plant node's reply (in-process), the controller's act."""
        if self._buslog is not None:
            self._buslog.cycle(slot * self.Ts)
        self.ctrl.send_sync(slot)
        if self.plant_node is not None:
            self.plant_node.poll_sync(self._wait)
        self.ctrl.finish_cycle(self._wait, late_ms, self._stale)
        self._cycle_done(slot)

    def _cycle_done(self, slot: int) -> None:
        """The end of cycle ``slot``, after the controller acted."""
        self._slot = slot
        monitor = self.monitor           # two cheap checks a cycle: its due cycle, a new drive state
        if monitor is not None and (self.ctrl.cycles >= monitor.due
                                    or self.ctrl.drive_state is not monitor.state):
            monitor.publish(self)

    def _loop(self) -> str:
        if self.node == "plant":
            return self._loop_plant()
        ctrl = self.ctrl
        clock, on_cycle = self.clock, self.on_cycle
        external = not self.spec.in_process
        if external:
            # A lockstep drive answers at once, so one wait of 2 s is silence; in real time a
            # busy machine can hold a process off for tens of ms, so allow DRIVE_LOST_S.
            ctrl.drive_lost_cycles = (max(1, int(DRIVE_LOST_S / self.Ts)) if self.realtime
                                      else 1)
        realtime = clock.realtime
        if not ctrl.start(FIRST_SYNC_TIMEOUT if external else 0.0):
            return "fault"
        if self._fast is not None:
            return self._loop_fast(clock)
        for slot in clock:
            self._cycle(slot, clock.last_lateness_ns * 1e-6 if realtime else 0.0)
            if on_cycle is not None:
                on_cycle(slot, self)
            if ctrl.done:
                break
            if self.status is not None and ctrl.cycles % STATUS_EVERY == 0:
                self.status(self.status_line())
        return ctrl.ended or "completed"

    def _loop_fast(self, clock: LockstepClock) -> str:
        """The lockstep loop with the fast path: steady ticks in C++ (several a call), any
        other tick in Python (no per-cycle hook: the fast path is not made with one)."""
        ctrl, fast, slot = self.ctrl, self._fast, 0
        while slot < clock.n_slots:
            try:
                n = fast.run(slot, clock.n_slots)
            finally:                      # also a tick it handed to Python that raised
                clock.executed = max(clock.executed, fast.reached)
            if n == 0:
                clock.executed = slot + 1
                self._cycle(slot)
                n = 1
            slot += n
            clock.executed = slot
            if ctrl.done:
                break
            if self.status is not None and ctrl.cycles % STATUS_EVERY == 0:
                self.status(self.status_line())
        return ctrl.ended or "completed"

    def _loop_plant(self) -> str:
        """Plant process: driven by the SYNCs on the bus until the controller's NMT stop."""
        node = self.plant_node
        waited_until = time.monotonic() + FIRST_SYNC_TIMEOUT
        while not node.syncs:            # heartbeats until the controller shows up
            if node.poll(HEARTBEAT_WAIT) == 0:
                if time.monotonic() > waited_until:
                    node.fault("sync_lost", f"no SYNC within {FIRST_SYNC_TIMEOUT:g} s")
                    return "fault"
                node.heartbeat()
        # The drive's own watchdog, on its own clock (not on SYNCs of the node it watches):
        # while its power stage is on, SYNC silence of watchdog_cycles periods (real time) or of
        # LOCKSTEP_REPLY_TIMEOUT (lockstep: the controller answers at once) faults it and its
        # force ramps down on its own clock.
        watchdog = (self.watchdog_cycles * self.Ts if self.realtime
                    else LOCKSTEP_REPLY_TIMEOUT)
        idle = SYNC_TIMEOUT_CYCLES * self.Ts if self.realtime else LOCKSTEP_REPLY_TIMEOUT * 5
        last_sync, t_sync = node.syncs, time.monotonic()
        while node.nmt_state != NMT_STOPPED:
            limit = watchdog if node.drive.powered else idle
            node.poll(max(limit - (time.monotonic() - t_sync), 0.0))
            now = time.monotonic()
            if node.syncs != last_sync:
                last_sync, t_sync = node.syncs, now
            elif now - t_sync >= limit:
                node.ramp_down("sync_lost", f"no SYNC for {limit:g} s (the drive's own clock)",
                               self._pace)
                return "fault"
            if self.on_cycle is not None:
                self.on_cycle(node.syncs, self)
        if node.ended:
            return node.ended
        return "fault" if node.faults else self._controller_ending(node)

    def _controller_ending(self, node) -> str:
        """How the run ended as the drive saw it: the controller's EMCY says why it stopped; a
        stop before the run's last tick without one is not a completed run either."""
        if node.controller_emcy:
            first = node.controller_emcy[0]
            kind = _FAULT_KIND.get(first["code"], "unknown")
            self._why = (f"the controller ended the run at tick {first['tick']} of "
                         f"{self.n_ticks}: EMCY {first['code']} ({kind})")
            return {"signal": "interrupted", "internal": "error"}.get(kind, "fault")
        if node.run_ticks is None or node.run_ticks < self.n_ticks:
            self._why = (f"the controller stopped the run after {node.run_ticks or 0} of "
                         f"{self.n_ticks} ticks without an EMCY saying why")
            return "error"
        return "completed"

    def status_line(self) -> str:
        """time, drive state, misses, faults."""
        ctrl = self.ctrl
        clock = self.clock               # counters only: no statistics in the loop
        misses = clock.late + clock.skipped if self.realtime else 0
        faults = len(ctrl.faults) + len(ctrl.emcy)
        return (f"t={ctrl.ticks * self.Ts:8.3f} s  drive={ctrl.drive_state.name:<22} "
                f"misses={misses}  faults={faults}")

    # ------------------------------------------------------------------ closing

    def _shutdown(self, ended: str, error, started: str, wall: float) -> None:
        """Stop the drive, close every file, write the summary (runs in ``finally``)."""
        try:
            self._stop_drive(ended, error)
        finally:
            self._end_realtime()          # the drive is off: priority, memory lock, gc restored
            self._logdir.release("logs")  # the space the logs' last lines (the stop) need
            for close in self._closers:
                try:
                    close()
                except OSError as exc:    # disk full at the last flush: say so
                    error = error or f"{type(exc).__name__}: {exc}"
                    ended = "error" if ended == "completed" else ended
            if any(w.failed for w in self._writers) and ended == "completed":
                ended = "error"           # a log that missed lines is not a completed run
                error = error or "; ".join(w.failed for w in self._writers if w.failed)
            self._close_buses()
            if self.mf4 and self._buslog is not None:
                failed = self._write_mf4()
                if failed:
                    error = error or failed
                    ended = "error" if ended == "completed" else ended
            self._logdir.release("summary")
            self._write_summary(ended, error, started, wall)
            self._logdir.unlock()
            if self.monitor is not None:
                self.monitor.finish(self)

    def _write_mf4(self) -> str | None:
        """bus.log decoded with the run's DBC into bus.mf4 (qcar.io.mf4); the error, if any."""
        from qcar.io.logdecode import decode_log, write_table

        raw = []
        try:
            columns, _ = decode_log(self.log_dir / "bus.log", self.protocol.path, raw)
            write_table(columns, self.log_dir / "bus.mf4", "mf4", self.protocol.path, raw)
        except Exception as exc:  # noqa: BLE001 -- the run is over, the drive off: whatever failed
            return f"bus.mf4: {type(exc).__name__}: {exc}"   # here is recorded, and the summary written
        return None

    def _stop_drive(self, ended: str, error) -> None:
        """The stop sequence of the module docstring; what it achieved goes to ``shutdown``."""
        ctrl, plant = self.ctrl, self.plant_node
        steps = []
        for writer in self._writers:      # a log that fails now must not cut the stop short
            writer.quiet = True
        if ctrl is not None:
            try:
                if not ctrl.done:         # the run ended outside the controller's own stop
                    kind = {"interrupted": "signal", "error": "internal"}.get(ended)
                    ctrl.stop_now(ended, kind, error or "")
                    self._stop_cycles()
                    steps.append("quick stop")
                ctrl._send(self.protocol.encode_nmt(2, NODE_DRIVE))   # the run is over
                steps.append("NMT stop")
                if plant is not None and self.node == "all":
                    plant.poll()
            except Exception as exc:      # the bus itself failed: the drive's own clock is left
                steps.append(f"controller could not finish: {type(exc).__name__}: {exc}")
        if plant is not None and plant.drive.powered:
            why = {"interrupted": "signal", "error": "internal"}.get(ended, "sync_lost")
            plant.ramp_down(why, "the controller did not bring the drive down", self._pace)
            steps.append("drive ramped down on its own clock")
        if self._buslog is not None and ctrl is not None:
            try:                          # the last replies (and frames still in flight)
                self._buslog.drain(ctrl.bus, 0.0 if self.spec.in_process else 0.2)
            except Exception as exc:
                steps.append(f"bus log not drained: {exc}")
        self.shutdown = {"steps": steps,
                         "controller_confirmed_off": ctrl.confirmed_off if ctrl else None,
                         "drive_off": (not plant.drive.powered) if plant else None,
                         "drive_state": plant.drive.state.name if plant else
                         (ctrl.drive_state.name if ctrl else None),
                         "force_setpoint_N": plant.drive.setpoint if plant else None,
                         "signals": list(self._signals.received) if self._signals else []}

    def _stop_cycles(self) -> None:
        """SYNC cycles (paced at Ts in real time) until the controller's stop phase is done."""
        ctrl, slot = self.ctrl, self._slot + 1
        for _ in range(STOP_CYCLES):
            if ctrl.done:
                return
            if self._pace:
                time.sleep(self._pace)
            self._cycle(slot)
            slot += 1

    def _write_summary(self, ended: str, error, started: str, wall: float) -> None:
        self.summary = self._summary(ended, error, started, wall)
        name = "summary_plant.json" if self.node == "plant" else "summary.json"
        try:
            logs.write_summary(self.log_dir / name, self.summary)
        except OSError as exc:            # e.g. disk full: the caller still gets the summary
            self.summary["summary_write_error"] = f"{type(exc).__name__}: {exc}"
            if ended == "running":
                raise                     # the run does not start without its summary
            try:                          # what can be written: how it ended, and why
                logs.write_summary(self.log_dir / name, {
                    k: self.summary.get(k) for k in ("ended", "error", "summary_write_error",
                                                      "shutdown", "faults", "sim_time_s")})
            except OSError:
                pass

    def _summary(self, ended: str, error, started: str, wall: float) -> dict:
        plant, ctrl = self.plant_node, self.ctrl
        faults = []
        for node in (plant, ctrl):
            if node is not None:
                faults += [f.as_dict() for f in node.faults]
        if ended == "completed" and faults:
            ended = "fault"
        if plant is not None and plant.ended == "diverged" and ended != "interrupted":
            ended = "diverged"
        if ctrl is not None:
            ticks = ctrl.ticks
        elif plant is not None:           # the run proper: up to the controller's stop command
            ticks = plant.ticks if plant.run_ticks is None else plant.run_ticks
        else:
            ticks = 0
        summary = {
            "ended": ended,
            "error": error,
            "traceback": self.traceback,
            "shutdown": self.shutdown,
            "started": started,
            "wall_time_s": wall,
            "config": self._config(),
            "gate": self.gate.as_dict(),
            "ticks": ticks,
            "sim_time_s": ticks * self.Ts,
            # the plant also moves during the stop sequence after the run (its ramp to zero)
            "plant_time_s": plant.ticks * self.Ts if plant is not None else None,
            "faults": faults,
            "fault_counts": self._fault_counts(),
            "timing": self._timing(ended),
            "scheduling": self.scheduling,
            "realtime_setup": self._rt.as_dict() if self._rt is not None and self.realtime else None,
            "ticks_per_s": ticks / wall if wall > 0 else None,
            "fast_cycle_ticks": self._fast.ticks if self._fast is not None else 0,
            "files": sorted({p.name for p in self.log_dir.iterdir()
                             if p.is_file() and not p.name.endswith(".tmp")
                             and p.name not in logs.INTERNAL_FILES}
                            | {"summary_plant.json" if self.node == "plant" else "summary.json"}),
        }
        if plant is not None:
            summary["plant"] = plant.summary()
        if ctrl is not None:
            summary["controller"] = ctrl.summary()
        if self._buslog is not None:
            summary["bus_frames_logged"] = self._buslog.frames
            if self._buslog.failed:
                summary["bus_log_error"] = self._buslog.failed
        failed = [w for w in self._writers if w.failed]
        if failed and ended != "running":  # after a failed write: did the retry at close get all?
            summary["log_errors"] = {w.name: {"error": w.failed, "complete": w.complete}
                                     for w in failed}
        return summary

    def _timing(self, ended: str) -> dict | None:
        if ended == "running":
            return None
        if self.clock is not None:
            return self.clock.stats()
        return self.sync_arrivals.stats() if self.sync_arrivals is not None else None

    def _fault_counts(self) -> dict:
        counts = {}
        if self.plant_node is not None:
            counts["commands_rejected"] = dict(self.plant_node.supervisor.rejected)
            counts["cycles_without_command"] = self.plant_node.supervisor.missed_cycles
        if self.ctrl is not None:
            counts["sensor_frames_lost"] = self.ctrl.monitor.lost
            counts["sensor_frames_rejected"] = dict(self.ctrl.monitor.rejected)
            counts["other_frames_rejected"] = self.ctrl.other_rejected
            counts["emcy_received"] = len(self.ctrl.emcy)
        return counts

    def _config(self) -> dict:
        config = {"mass_kg": self.mass, "duration_s": self.duration, "Ts_s": self.Ts,
                  "dt_s": self.dt, "seed": self.seed, "realtime": self.realtime,
                  "bus": self.spec.text, "node": self.node, "dbc": str(self.protocol.path),
                  "force_limit_N": self.force_limit, "ramp_rate_N_per_s": self.ramp_rate,
                  "watchdog_cycles": self.watchdog_cycles,
                  "sensor_loss_cycles": self.sensor_loss_cycles}
        if self.rig_path is not None:
            config["rig"] = str(self.rig_path)
            config["rig_sha256"] = self.rig_sha256         # taken when the run was set up
        config.update(self.describe)
        return config


def whole_ticks(duration: float, Ts: float) -> int:
    """duration / Ts if it is a whole number (within 1e-9) and at most MAX_TICKS."""
    n = duration / Ts
    if n > MAX_TICKS:
        raise ValueError(f"--duration {duration:g} s at --Ts {Ts:g} s is {n:.3g} ticks; at most "
                         f"{MAX_TICKS} ({MAX_TICKS * Ts:g} s at this Ts)")
    k = round(n)
    if k < 1 or abs(n - k) > 1e-9 * max(1.0, n):
        raise ValueError(f"--duration {duration:g} s must be a whole number of sample times "
                         f"--Ts {Ts:g} s (e.g. {max(k, 1) * Ts:g})")
    return int(k)


def check_steps_per_tick(Ts: float, dt: float) -> None:
    """--dt in [max(MIN_DT, Ts / MAX_STEPS_PER_TICK), Ts]: a tick's plant work (one C++ call, and so
    the time a stop signal waits for it) stays bounded."""
    lo = max(MIN_DT, Ts / MAX_STEPS_PER_TICK)
    if not (math.isfinite(dt) and lo * (1 - 1e-9) <= dt <= Ts):
        raise ValueError(f"--dt {dt:g} s at --Ts {Ts:g} s: allowed [{lo:g}, {Ts:g}] s (at least "
                         f"{MIN_DT:g} s and at most {MAX_STEPS_PER_TICK} plant steps per tick)")
