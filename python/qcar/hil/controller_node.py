"""Controller node: NMT master, SYNC producer, and the control law on the bus.

A cycle is :meth:`ControllerNode.send_sync` (SYNC k) followed by :meth:`finish_cycle`, which
waits for the drive's status of that SYNC (the sensor frame of tick k comes before it), runs the
controller's C++ fixed-step runtime on the decoded sensor values and sends the command
(Drive_RPDO1) within the cycle; the drive applies it at SYNC k+1.

Phases: "enabling" (brings the drive up: shutdown -> switch on -> enable operation, target 0),
"running" (one controller update per plant tick), "stopping" (shutdown, or quick stop after a
fault of this node, until the drive reports its power stage off), "done".

Lost or bad sensor frames make this cycle's output the safe force (0 N, the passive suspension;
the controller's state is not advanced on a missing sample); after ``monitor.max_lost`` in a row
the node faults, sends its EMCY and quick-stops the drive. So do: a controller output that is
not finite or beyond the force limit (the command carries it saturated, then the quick stop), a
drive status whose statusword is no CiA 402 state, more rejected frames than the budget
(:class:`~qcar.hil.supervisor.RejectBudget`), and :meth:`ControllerNode.stop_now` (a signal or an
exception elsewhere in the process). The stop phase ends only when a drive status confirms the
power stage off (``confirmed_off``), or after STOP_TIMEOUT_CYCLES, which the summary reports.
"""
from __future__ import annotations

import math
import time

from .drive import CW_ENABLE_OPERATION, CW_QUICK_STOP, CW_SHUTDOWN, CW_SWITCH_ON, State, state_of_statusword
from .protocol import COUNTER_MOD, NODE_CONTROLLER, NODE_DRIVE, SYNC_COUNTER_MAX, FrameError, Protocol
from .supervisor import FAULT_CODES, Fault, RejectBudget, SensorMonitor, error_register

__all__ = ["ControllerNode", "CONTROLLER_COLUMNS", "SAFE_FORCE"]

SAFE_FORCE = 0.0                 # [N] output while sensor samples are missing
HEARTBEAT_CYCLES = 100
ENABLE_TIMEOUT_CYCLES = 100      # the drive must be enabled within this many SYNCs
STOP_TIMEOUT_CYCLES = 20000      # and off within this many after the end (ramps take time)
FORCE_OFF_N = 1.0                # [N] reported actuator force that counts as zero at the end
DRIVE_LOST_CYCLES = 50           # no drive status for this many cycles: the drive is gone
_ENABLE_STEP = {State.SWITCH_ON_DISABLED: CW_SHUTDOWN, State.NOT_READY: CW_SHUTDOWN,
                State.READY_TO_SWITCH_ON: CW_SWITCH_ON, State.SWITCHED_ON: CW_ENABLE_OPERATION,
                State.OPERATION_ENABLED: CW_ENABLE_OPERATION}
_OFF = (State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON, State.SWITCHED_ON, State.FAULT,
        State.NOT_READY)
_NO_STATUS = (0, float("nan"), float("nan"))     # table columns of a cycle without a status
CONTROLLER_COLUMNS = ("k", "slot", "t", "y_acc", "y_phi", "y_vel", "sensor_valid", "u",
                      "controlword", "statusword", "F_act_reported", "reply_ms", "lateness_ms")


class ControllerNode:
    """See the module docstring. ``runtime`` is the C++ runtime (``update(y) -> float``)."""

    def __init__(self, bus, protocol: Protocol, runtime, n_ticks: int, Ts: float,
                 monitor: SensorMonitor, table=None, log=None, force_limit: float = 2500.0,
                 announce: bytes | None = None):
        self.bus, self.protocol, self.runtime = bus, protocol, runtime
        self.force_limit = float(force_limit)
        self.announce = announce          # certificate digest sent before enabling (the gate)
        self.budget = RejectBudget()
        self.confirmed_off = False        # a drive status showed the power stage off at the end
        self.n_ticks, self.Ts, self.monitor, self.table = int(n_ticks), float(Ts), monitor, table
        self.phase = "enabling"
        self.ended = ""               # "completed", "fault", "diverged", "interrupted"
        self.ticks = 0                # controller updates done (= plant ticks)
        self.cycles = 0
        self.faults: list[Fault] = []
        self.emcy: list[dict] = []    # EMCY frames received from the drive
        self.drive_state = State.NOT_READY
        self.missing_status = 0
        self._silent = 0              # consecutive cycles without a drive status
        self.drive_lost_cycles = DRIVE_LOST_CYCLES
        self.other_rejected = 0       # bad frames that are not sensor frames
        self._alive = 0
        self._phase_cycles = 0
        self._stop_word = CW_SHUTDOWN
        self._reading = (0.0, 0.0, 0.0)  # the last sensor values (the controller's input)
        self._fault_code = 0              # FaultCode of the last drive status
        self._sensor_ok = False
        self._status = None           # (statusword, actual force, reply ms) of this cycle
        self._t_sync = 0.0
        self._slot = 0                # clock slot of this cycle (gaps: skipped slots)
        self._states: dict[int, State] = {}
        # The controller hears every other node; logging what it receives and what it sends
        # logs the whole bus without a monitor bus (which costs a copy of every frame).
        self._log = log
        self._send = self._send_logged if log is not None else bus.send
        self._handlers = {"EMCY_Drive": self._on_emcy, "EStop": self._on_estop}
        # The frames of every cycle: read into a tuple by ID (no name lookup, no dict).
        self._cyclic = {
            protocol.sensors.frame_id: (protocol.reader("Sensor_TPDO2", (
                "SampleCounter", "ChassisAccel", "ArmAngle", "ChassisVel")), self._on_sample),
            protocol.drive_status.frame_id: (protocol.reader("Drive_TPDO1", (
                "Statusword", "ActualForce", "FaultCode")), self._on_status_values)}

    def _send_logged(self, msg) -> None:
        msg.timestamp = time.time()
        msg.is_rx = False
        self.bus.send(msg)
        self._log(msg)

    @property
    def done(self) -> bool:
        return self.phase == "done"

    def start(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for a heartbeat of the drive, then start it (NMT start).

        False (and a fault) if the drive never showed up: a controller process may well start
        before the plant process, so it waits like a CANopen master waits for its slaves.
        """
        self._send(self.protocol.encode_heartbeat(NODE_CONTROLLER, 0))
        hb_id = self.protocol.hb_drive.frame_id
        waited_until = time.monotonic() + timeout
        msg = self.bus.recv(0.0)
        while msg is None or msg.arbitration_id != hb_id:
            if msg is not None and self._log is not None:
                self._log(msg)
            remaining = waited_until - time.monotonic()
            if remaining <= 0:
                self.fault("drive_absent", f"no heartbeat of the drive within {timeout:g} s")
                self.phase = "done"
                return False
            msg = self.bus.recv(min(remaining, 0.1))
        if self._log is not None:
            self._log(msg)
        self._send(self.protocol.encode_nmt(1, NODE_DRIVE))
        self._announce()
        return True

    def _announce(self) -> None:
        if self.announce is not None:
            self._send(self.protocol.encode_announce(self.announce))

    def send_sync(self, slot: int) -> None:
        """SYNC of clock slot ``slot`` (counter 1..240)."""
        self._sensor_ok = False
        self._status = None
        self._send(self.protocol.encode_sync(slot % SYNC_COUNTER_MAX + 1))
        self._t_sync = time.perf_counter()
        self._slot = slot

    # ------------------------------------------------------------------ receiving

    def finish_cycle(self, timeout: float = 0.0, lateness_ms: float = 0.0,
                     stale_possible: bool = False) -> None:
        """Receive this cycle's frames for up to ``timeout`` s after the SYNC, then act.

        The cycle's replies are complete with a drive status that follows the sensor frame of
        this tick. ``stale_possible`` (real time across processes): a reply of an earlier SYNC
        may still arrive late, so a status alone does not end the wait; the sensor frame's
        sample counter tells this tick's frame from a stale one.
        """
        bus, handle = self.bus, self.handle
        deadline = self._t_sync + timeout
        msg = bus.recv(max(deadline - time.perf_counter(), 0.0) if timeout > 0.0 else 0.0)
        while msg is not None:
            handle(msg)
            if self._status is not None and (self._sensor_ok or self.phase != "running"
                                             or not stale_possible):
                break
            remaining = deadline - time.perf_counter()
            msg = bus.recv(remaining if remaining > 0.0 else 0.0)
        if self._status is None:
            self.missing_status += 1
            self._silent += 1
            if self._silent >= self.drive_lost_cycles and self.phase != "done":
                self.fault("drive_lost", f"no drive status for {self._silent} cycle(s)")
                self.phase = "done"       # nobody left to stop
        else:
            self._silent = 0
        self.budget.cycle()
        self._act(lateness_ms)
        self.end_cycle()

    def end_cycle(self) -> None:
        """The cycle's last step: counted, and the heartbeat every HEARTBEAT_CYCLES."""
        self.cycles += 1
        if self.cycles % HEARTBEAT_CYCLES == 0:
            self._send(self.protocol.encode_heartbeat(NODE_CONTROLLER, 5))

    def handle(self, msg) -> None:
        if self._log is not None:
            self._log(msg)
        cyclic = self._cyclic.get(msg.arbitration_id)
        try:
            if cyclic is not None:
                values = cyclic[0](msg)
            else:
                name, values = self.protocol.decode(msg)
        except FrameError as exc:
            if msg.arbitration_id == self.protocol.sensors.frame_id:
                self.monitor.rejected[exc.kind] += 1
            else:
                self.other_rejected += 1
            if msg.arbitration_id == self.protocol.estop.frame_id:
                self._on_estop({"EStopActive": 1})    # unreadable stop button: pressed
            self._rejected()
            return
        if cyclic is not None:
            cyclic[1](*values)
            return
        handler = self._handlers.get(name)
        if handler is not None:
            handler(values)

    def _on_sample(self, counter: int, accel: float, phi: float, vel: float) -> None:
        if self.phase == "enabling":
            # The run's first sensor frame: the plant is at tick SampleCounter (more than 0 if
            # earlier replies came too late to be used, across processes in real time).
            self.ticks = counter
        if counter != self.ticks % COUNTER_MOD or self._sensor_ok:
            self.monitor.rejected["counter"] += 1     # stale, repeated or foreign sample
            self._rejected()
            return
        self._reading = (accel, phi, vel)
        self._sensor_ok = True
        self._status = None               # a status seen before this tick's sensors was older

    def _rejected(self) -> None:
        if self.budget.reject() and self.phase in ("enabling", "running"):
            self.fault("frames_rejected", "more rejected frames than the budget "
                                          f"(sensor {self.monitor.rejected}, other "
                                          f"{self.other_rejected})")

    def _on_status_values(self, word: int, force: float, fault_code: int) -> None:
        state = self._states.get(word)
        if state is None:                 # decode each statusword value once
            try:
                state = self._states[word] = state_of_statusword(word)
            except ValueError as exc:     # not a drive's status: never believed
                self.other_rejected += 1
                if self.phase in ("enabling", "running"):
                    self.fault("status_invalid", str(exc))
                self._rejected()
                return
        self.drive_state = state
        self._fault_code = fault_code
        # Reply time: SYNC out -> the drive's status of that SYNC in (sensors come before it).
        self._status = (word, force, (time.perf_counter() - self._t_sync) * 1e3)

    def _on_emcy(self, v: dict) -> None:
        self.emcy.append({"code": f"0x{v['ErrorCode']:04X}", "register": v["ErrorRegister"],
                          "tick": v["FaultDetail"], "cycle": self.cycles})

    def _on_estop(self, v: dict) -> None:
        if v["EStopActive"]:
            self.fault("estop", "emergency stop frame received")

    # ------------------------------------------------------------------ acting

    def _act(self, lateness_ms: float) -> None:
        if self.phase == "done":
            return
        self._phase_cycles += 1
        if self.phase == "enabling":
            self._enabling()
        if self.phase == "running":
            self._running(lateness_ms)
        elif self.phase == "stopping":
            self._stopping()

    def _enabling(self) -> None:
        if self._sensor_ok:            # the drive is enabled and the plant made tick 0
            self._set_phase("running")
            return
        if self.drive_state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            self._drive_fault_named()
            self._finish("fault")
            return
        if self._phase_cycles > ENABLE_TIMEOUT_CYCLES:
            self.fault("enable_timeout", f"drive not enabled after {ENABLE_TIMEOUT_CYCLES} "
                                         f"cycles (state {self.drive_state.name})")
            return
        if self._phase_cycles % 10 == 1:
            self._announce()              # again, in case the drive came up after the first
        self._command(_ENABLE_STEP.get(self.drive_state, CW_SHUTDOWN), 0.0)

    def _running(self, lateness_ms: float) -> None:
        if self.drive_state in (State.FAULT_REACTION_ACTIVE, State.FAULT):
            self._drive_fault_named()
            self._stop("fault", CW_SHUTDOWN)      # the drive faulted: let its ramp finish
            return
        if self._sensor_ok:
            self.monitor.received()
            # (the C++ runtime takes any sequence)
            self.output(self.runtime.update(self._reading), lateness_ms)
            return
        if self.monitor.missing():
            self.fault("sensor_lost", f"{self.monitor.max_lost} sensor frames lost in a row")
            return
        self.output(SAFE_FORCE, lateness_ms)

    def output(self, u: float, lateness_ms: float) -> None:
        """Act on this cycle's output ``u`` (also where qcar.hil.fastcycle hands a tick back)."""
        limit = self.force_limit
        if not -limit <= u <= limit:             # also NaN: saturate, then quick stop
            saturated = 0.0 if math.isnan(u) else max(-limit, min(limit, u))
            self._command(CW_ENABLE_OPERATION, saturated)
            self.fault("output_range", f"controller output {u!r} N outside "
                                       f"[-{limit:g}, {limit:g}] N (sent saturated to "
                                       f"{saturated:g} N, then quick stop)")
            return
        if self.table is not None:
            status = self._status or _NO_STATUS
            self.table.add((self.ticks, self._slot, self.ticks * self.Ts) + self._reading
                           + (float(self._sensor_ok), u, CW_ENABLE_OPERATION) + status
                           + (lateness_ms,))
        self.ticks += 1
        if self.ticks >= self.n_ticks:
            # u of the last tick would act after the run: the drive gets the shutdown instead.
            self._stop("completed", CW_SHUTDOWN)
        else:
            self._command(CW_ENABLE_OPERATION, u)

    def _stopping(self) -> None:
        # A status of this cycle must show the power stage off and the actuator's force gone
        # (it lags the set-point): an earlier status may be stale.
        if (self._status is not None and self.drive_state in _OFF
                and abs(self._status[1]) <= FORCE_OFF_N):
            self.confirmed_off = True
            self.phase = "done"
            return
        if self._phase_cycles > STOP_TIMEOUT_CYCLES:
            self.phase = "done"           # reported: confirmed_off stays False
            return
        self._command(self._stop_word, 0.0)

    def _command(self, controlword: int, force: float) -> None:
        self._alive = (self._alive + 1) % COUNTER_MOD
        self._send(self.protocol.encode_command(self._alive, controlword, force))

    def _set_phase(self, phase: str) -> None:
        self.phase, self._phase_cycles = phase, 0

    def _stop(self, ended: str, controlword: int) -> None:
        if ended == "fault" and any(e["code"] == "0xFF01" for e in self.emcy):
            ended = "diverged"            # the drive's EMCY says the plant left its range
        if not self.ended:
            self.ended = ended
        self._stop_word = controlword
        self._set_phase("stopping")
        self._command(controlword, 0.0)

    def _finish(self, ended: str) -> None:
        self.ended = self.ended or ended
        self.confirmed_off = self._status is not None and self.drive_state in _OFF
        self.phase = "done"

    # ------------------------------------------------------------------ faults and exits

    def _record(self, kind: str, message: str) -> None:
        """A fault of this node, in the summary and as EMCY (the drive's side learns why)."""
        code = FAULT_CODES.get(kind, 0xFF00)
        self.faults.append(Fault(kind, code, self.ticks, "controller", message))
        self._send(self.protocol.encode_emcy(NODE_CONTROLLER, code, error_register(code),
                                             self.ticks))

    def _drive_fault_named(self) -> None:
        """A drive status in fault ends the run as a fault; unless the drive's EMCY named that
        fault, the controller names it (a spoofed status must not end a run with no fault)."""
        code = self._fault_code
        if any(e["code"] == f"0x{code:04X}" for e in self.emcy):
            return
        self._record("drive_reported_fault",
                     f"the drive status says {self.drive_state.name} (FaultCode 0x{code:04X}) "
                     "without an EMCY of the drive for it")

    def fault(self, kind: str, message: str) -> None:
        """A fault seen by the controller: EMCY, then quick stop of the drive."""
        self._record(kind, message)
        self._stop("fault", CW_QUICK_STOP)

    def stop_now(self, ended: str, kind: str | None = None, message: str = "") -> None:
        """End the run from outside the cycle (a signal, an exception in the process): quick
        stop; the session then runs cycles until the drive confirms its power stage off."""
        if kind is not None:
            self._record(kind, message)
        self.ended = ended
        self._stop_word = CW_QUICK_STOP
        self.confirmed_off = False
        self._set_phase("stopping")
        self._command(CW_QUICK_STOP, 0.0)

    def summary(self) -> dict:
        return {"ticks": self.ticks, "cycles": self.cycles, "phase": self.phase,
                "drive_state": self.drive_state.name, "sensors": self.monitor.counts(),
                "missing_drive_status": self.missing_status,
                "other_rejected": self.other_rejected, "drive_confirmed_off": self.confirmed_off,
                "announced_digest": self.announce.hex() if self.announce else None,
                "faults": [f.as_dict() for f in self.faults], "emcy_received": self.emcy}
