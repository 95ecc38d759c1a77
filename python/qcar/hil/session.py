"""A whole HIL session: buses, nodes, clock, logs and the summary.

``node="all"`` runs the plant node and the controller node in this process (each on its own bus
connection) and interleaves them in one thread, which makes lockstep runs deterministic:
SYNC k -> plant node (sensors k, apply command k-1, step) -> controller node (update, command k;
it logs every frame it sends and receives) -> ``on_cycle`` hook (e.g. a rogue node).
``node="plant"`` / ``node="controller"``
run one side only, for separate processes on a shared bus (python-can-remote or SocketCAN): the
plant node is then driven purely by the SYNCs it receives, the controller node waits for the
drive's status of each SYNC (lockstep) or until shortly before the next deadline (real time).

Everything is validated and every bus opened before the first file is written; once the logs are
open, the ``finally`` of :meth:`Session.run` closes them and writes summary.json whatever happens
(completed, fault, diverged, Ctrl-C, or an internal error, which is re-raised after).
"""
from __future__ import annotations

import datetime
import hashlib
import math
import time
from pathlib import Path

from . import logs
from .bus import parse_bus_spec
from .clock import LockstepClock, RealtimeClock, gc_paused, realtime_priority
from .controller_node import CONTROLLER_COLUMNS, ControllerNode
from .drive import Drive
from .gate import GateDecision
from .plant_node import NMT_STOPPED, PLANT_COLUMNS, PlantNode
from .protocol import NODE_DRIVE, Protocol
from .supervisor import CommandSupervisor, SensorMonitor

__all__ = ["Session", "NODES", "EXIT_CODES"]

NODES = ("all", "plant", "controller")
EXIT_CODES = {"completed": 0, "fault": 3, "diverged": 4, "interrupted": 130, "error": 1}
STATUS_EVERY = 250              # cycles between status-line updates
LOCKSTEP_REPLY_TIMEOUT = 2.0    # [s] controller waits this long for the drive (other process)
FIRST_SYNC_TIMEOUT = 60.0       # [s] plant process waits this long for the controller to start
SYNC_TIMEOUT_CYCLES = 500       # plant process: SYNC lost after this many periods of silence
HEARTBEAT_WAIT = 0.1            # [s] plant process: heartbeat period while waiting for SYNC
DRIVE_LOST_S = 0.5              # [s] real time, other process: no drive status for this long
_EXTRA_CYCLES = 40000           # clock slots beyond the run: enable sequence and stop ramp


class Session:
    """One HIL run. Build it with objects (``params``, ``road``, ``controller``), call run().

    ``on_cycle(slot, session)`` runs after the controller's command of every cycle (fault
    injection by a rogue node, a slow tick, Ctrl-C...). ``drop_sensor(k)`` makes the emulated
    sensor skip its frame at tick k. ``status(text)`` receives the live status line.
    """

    def __init__(self, *, params, mass: float, road, controller, duration: float, log_dir,
                 Ts: float = 1e-3, dt: float = 1e-4, seed: int = 0, realtime: bool = False,
                 bus: str = "local", node: str = "all", bus_log=("log",),
                 watchdog_cycles: int = 5, sensor_loss_cycles: int = 5,
                 ramp_rate: float | None = None, dbc=None, gate: GateDecision | None = None,
                 describe: dict | None = None, on_cycle=None, drop_sensor=None, status=None,
                 rig_path=None, y_trim=None, rt_priority: int = 10):
        if node not in NODES:
            raise ValueError(f"--node {node!r}: allowed: {', '.join(NODES)}")
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
            raise ValueError(f"--duration must be a number > 0 s, got {duration!r}")
        if not (math.isfinite(Ts) and Ts > 0 and math.isfinite(dt) and 0 < dt <= Ts):
            raise ValueError(f"sample time Ts={Ts!r} and step dt={dt!r} need 0 < dt <= Ts")
        self.spec = parse_bus_spec(bus)
        if self.spec.in_process and node != "all":
            raise ValueError(f"--node {node}: the {self.spec.interface} bus lives inside one "
                             "process; use --bus remote:ws://HOST:PORT/ (or socketcan) for "
                             "separate processes")
        self.params, self.mass, self.road, self.controller = params, float(mass), road, controller
        self.duration, self.Ts, self.dt, self.seed = float(duration), float(Ts), float(dt), seed
        self.n_ticks = int(round(self.duration / self.Ts))
        self.realtime, self.node = bool(realtime), node
        self.log_dir = Path(log_dir)
        self.bus_log_formats = tuple(bus_log)
        self.protocol = Protocol(dbc)
        self.watchdog_cycles, self.sensor_loss_cycles = watchdog_cycles, sensor_loss_cycles
        actuator = params.actuator
        self.force_limit = float(actuator.force_max)
        self.ramp_rate = float(ramp_rate if ramp_rate is not None else actuator.rate_max)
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
        self.rig_path, self.y_trim = rig_path, y_trim
        if int(rt_priority) != rt_priority or not 0 <= rt_priority <= 99:
            raise ValueError(f"--rt-priority must be an integer 0..99, got {rt_priority!r}")
        self.rt_priority = int(rt_priority) if self.realtime else 0
        self.scheduling = "default"
        self.plant_node = self.ctrl = self.clock = None
        self.summary: dict = {}
        self._build_models()             # bad mass, road or controller: an error before any file
        self._buses = []
        self._closers = []
        self._buslog = None

    # ------------------------------------------------------------------ set-up

    def _check_sensor_resolution(self, params) -> None:
        """The frame must not be coarser than a sensor: its quantisation would dominate."""
        sensors = getattr(params, "sensors", None)
        for channel, signal in (("acceleration", "ChassisAccel"), ("arm_angle", "ArmAngle"),
                                ("velocity", "ChassisVel")):
            quantum = getattr(getattr(sensors, channel, None), "quantum", 0.0) or 0.0
            lsb = self.protocol.resolution("Sensor_TPDO2", signal)
            if quantum > 0 and lsb > quantum * (1 + 1e-9):
                raise ValueError(f"{self.protocol.path}: Sensor_TPDO2.{signal} resolution {lsb} "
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
                         self.drop_sensor)

    def _make_controller_node(self, bus, table):
        return ControllerNode(bus, self.protocol, self.runtime, self.n_ticks, self.Ts,
                              SensorMonitor(self.sensor_loss_cycles), table, self._buslog.write)

    def _make_clock(self):
        if self.node == "plant":
            return None                  # a plant process is paced by the SYNCs it receives
        n = self.n_ticks + _EXTRA_CYCLES
        return RealtimeClock(self.Ts, n) if self.realtime else LockstepClock(n)

    # ------------------------------------------------------------------ running

    def run(self) -> dict:
        """Run the session; returns the summary (also written to log_dir)."""
        if self._ran:
            raise RuntimeError("a Session runs once (its plant has moved on); make a new one")
        self._ran = True
        plant_bus, ctrl_bus = self._open_buses()
        started, t_wall = datetime.datetime.now().astimezone().isoformat(), time.perf_counter()
        ended, error = "error", None
        try:
            self._open_logs_and_nodes(plant_bus, ctrl_bus)
            ended = self._run_loop()
        except BaseException as exc:
            error = f"{type(exc).__name__}: {exc}"
            raise
        finally:
            self._shutdown(ended, error, started, time.perf_counter() - t_wall)
        return self.summary

    def _open_buses(self):
        """(plant bus, controller bus) of this node role; none left open on failure."""
        try:
            plant_bus = self._open_bus() if self.node in ("all", "plant") else None
            ctrl_bus = self._open_bus() if self.node in ("all", "controller") else None
        except BaseException:
            for bus in self._buses:
                bus.shutdown()
            raise
        return plant_bus, ctrl_bus

    def _open_logs_and_nodes(self, plant_bus, ctrl_bus) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        if ctrl_bus is not None:          # the controller logs the bus
            self._buslog = logs.BusLog(self.log_dir, self.bus_log_formats)
            self._closers.append(self._buslog.close)
        if plant_bus is not None:
            table = logs.SignalTable(self.log_dir / "signals_plant.csv", PLANT_COLUMNS)
            self._closers.append(table.close)
            self.plant_node = self._make_plant_node(plant_bus, table)
        if ctrl_bus is not None:
            table = logs.SignalTable(self.log_dir / "signals_controller.csv", CONTROLLER_COLUMNS)
            self._closers.append(table.close)
            self.ctrl = self._make_controller_node(ctrl_bus, table)
        self.clock = self._make_clock()

    def _run_loop(self) -> str:
        """The loop with real-time priority (if asked) and without gc; Ctrl-C ends it."""
        try:
            with realtime_priority(self.rt_priority) as self.scheduling, \
                    gc_paused(collect=self.realtime):
                return self._loop()
        except KeyboardInterrupt:
            if self.ctrl is not None:
                self.ctrl.interrupt()
            return "interrupted"

    def _loop(self) -> str:
        if self.node == "plant":
            return self._loop_plant()
        ctrl, plant_node = self.ctrl, self.plant_node
        clock, on_cycle = self.clock, self.on_cycle
        # On an external bus (a python-can-remote server, SocketCAN) frames arrive some time
        # after they were sent: the nodes wait for them, and in real time a reply of an earlier
        # SYNC can still come in late.
        external = not self.spec.in_process
        wait = (0.9 * self.Ts if self.realtime else LOCKSTEP_REPLY_TIMEOUT) if external else 0.0
        stale = self.realtime and external
        if external:
            # A lockstep drive answers at once, so one wait of 2 s is silence; in real time a
            # busy machine can hold a process off for tens of ms, so allow DRIVE_LOST_S.
            ctrl.drive_lost_cycles = (max(1, int(DRIVE_LOST_S / self.Ts)) if self.realtime
                                      else 1)
        lateness = getattr(clock, "lateness", None)
        if not ctrl.start(FIRST_SYNC_TIMEOUT if external else 0.0):
            return "fault"
        for slot in clock:
            late_ms = lateness[clock.executed - 1] * 1e3 if lateness is not None else 0.0
            ctrl.send_sync(slot)
            if plant_node is not None:
                plant_node.poll_sync(wait)
            ctrl.finish_cycle(wait, late_ms, stale)
            if on_cycle is not None:
                on_cycle(slot, self)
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
        timeout = SYNC_TIMEOUT_CYCLES * self.Ts if self.realtime else LOCKSTEP_REPLY_TIMEOUT * 5
        while node.nmt_state != NMT_STOPPED:
            if node.poll(timeout) == 0:
                node.fault("sync_lost", f"no frame for {timeout:g} s")
                return "fault"
            if self.on_cycle is not None:
                self.on_cycle(node.syncs, self)
        if node.ended:
            return node.ended
        return "fault" if node.faults else "completed"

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
            if self.ctrl is not None and self._buses:
                # Tell a plant process that the run is over.
                self.ctrl._send(self.protocol.encode_nmt(2, NODE_DRIVE))
            if self.plant_node is not None and self.node == "all":
                self.plant_node.poll()
            if self._buslog is not None and self.ctrl is not None:
                # The last replies (and frames still in flight from another process).
                self._buslog.drain(self.ctrl.bus, 0.0 if self.spec.in_process else 0.2)
        finally:
            for close in self._closers:
                close()
            for bus in self._buses:
                bus.shutdown()
            if self.log_dir.is_dir():
                self.summary = self._summary(ended, error, started, wall)
                name = "summary_plant.json" if self.node == "plant" else "summary.json"
                logs.write_summary(self.log_dir / name, self.summary)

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
        ticks = ctrl.ticks if ctrl is not None else plant.ticks
        summary = {
            "ended": ended,
            "error": error,
            "started": started,
            "wall_time_s": wall,
            "config": self._config(),
            "gate": self.gate.as_dict(),
            "ticks": ticks,
            "sim_time_s": ticks * self.Ts,
            "faults": faults,
            "fault_counts": self._fault_counts(),
            "timing": self.clock.stats() if self.clock is not None else None,
            "scheduling": self.scheduling,
            "ticks_per_s": ticks / wall if wall > 0 else None,
            "files": sorted({p.name for p in self.log_dir.iterdir()
                             if p.is_file() and not p.name.endswith(".tmp")}
                            | {"summary_plant.json" if self.node == "plant" else "summary.json"}),
        }
        if plant is not None:
            summary["plant"] = plant.summary()
        if ctrl is not None:
            summary["controller"] = ctrl.summary()
        if self._buslog is not None:
            summary["bus_frames_logged"] = self._buslog.frames
        return summary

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
            data = Path(self.rig_path).read_bytes()
            config["rig"] = str(self.rig_path)
            config["rig_sha256"] = hashlib.sha256(data).hexdigest()
        config.update(self.describe)
        return config
