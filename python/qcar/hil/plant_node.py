"""Plant node: the rig side of the bus (CiA 402 drive + sensors around the C++ plant).

On every SYNC the node

1. closes the command watchdog's cycle and advances the drive state machine with the command
   latched during cycle k-1 (one cycle of latency, like a real drive): the force set-point;
2. samples the sensors for tick k (``plant.sensors()``) and sends them (Sensor_TPDO2);
3. steps the plant from t_k to t_{k+1} with the set-point;
4. sends the drive status (Drive_TPDO1: statusword, actual force at t_k, error code).

Steps 2 and 3 start with the first SYNC at which the drive is enabled (tick 0: the enable
sequence happens with the rig at rest); before that a SYNC only does 1 and 4.
Command frames pass through :class:`~qcar.hil.supervisor.CommandSupervisor`; a frame that fails a
check is counted and dropped, so it never reaches the set-point; more rejected frames than the
supervisor's budget fault the drive.

Whatever the bus does, the drive ends with its power stage off:

* NMT stop or pre-operational while the power stage is on faults the drive (its force ramps to
  zero); once the run started the drive keeps its cycle and its status in any NMT state, and
  commands that only lower the state (quick stop, disable voltage) are obeyed in any NMT state:
  NMT can never switch off the quick-stop path.
* The E-stop latches (see :mod:`qcar.hil.drive`); a frame on the E-stop's ID that fails
  validation (e.g. a DLC of 2) counts as an E-stop: an unreadable stop button is a pressed one.
* :meth:`PlantNode.ramp_down` runs the drive's cycle on its own clock (no SYNC needed): the plant
  process calls it when SYNCs stop, the session when it could not confirm the drive off.
* The gate: with ``required_digest`` set the drive refuses "shutdown -> ready to switch on"
  (so it is never enabled) until the controller announced that certificate digest; with
  ``law_gain`` (the certified velocity-feedback gain R) it checks what it sees of the
  controller: a non-zero target must be R times a velocity reading it sent (rounded to the
  frame's 1 mN, as the controller's frame is), else the command is rejected ("law") and the
  drive faults. The drive knows its own readings exactly, so a controller running another
  gain than the certified one is caught on its first command. With ``law_controller`` (a
  certified state-space controller) the drive runs that controller itself on the readings it
  sent (:class:`~qcar.hil.shadow.ShadowLaw`) and rejects the same way a command it does not
  explain.
"""
from __future__ import annotations

import math
import operator
import time
from collections import deque

from .drive import CW_DISABLE_VOLTAGE, Command, Drive, command_of
from .protocol import COUNTER_MOD, NODE_DRIVE, SYNC_COUNTER_MAX, FrameError, Protocol
from .shadow import ShadowLaw
from .supervisor import FAULT_CODES, CommandSupervisor, Fault, error_register

__all__ = ["PlantNode", "PLANT_COLUMNS", "NMT_PRE_OPERATIONAL", "NMT_OPERATIONAL"]

NMT_BOOT_UP, NMT_STOPPED, NMT_OPERATIONAL, NMT_PRE_OPERATIONAL = 0, 4, 5, 127
_LOWERING = (Command.QUICK_STOP, Command.DISABLE_VOLTAGE)   # obeyed in any NMT state
SYNC_JUMP_MAX = SYNC_COUNTER_MAX // 2   # a SYNC counter may skip ahead by up to this
LAW_WINDOW = 4                  # readings whose certified-law target a command may carry
SYNC_RESYNC = 2                 # out-of-sequence SYNCs in a row before the next one is taken
HEARTBEAT_CYCLES = 100          # heartbeat period in SYNC cycles (100 ms at 1 kHz)
_STATE_KEYS = ("z_C", "z_C_dot", "phi", "phi_dot", "F_act", "z_R", "F_tyre")
PLANT_COLUMNS = (("k", "t", "y_acc", "y_phi", "y_vel", "F_set") + _STATE_KEYS
                 + ("statusword",))
_state_row = operator.itemgetter(*_STATE_KEYS)   # state dict -> tuple of the table's columns


class PlantNode:
    """Drive and sensor emulation on one bus (see the module docstring).

    ``drop_sensor(k) -> bool`` makes the emulated sensor fail to send its frame at tick k
    (fault injection: lost sensor frames). ``table`` (optional) gets one row per plant tick.
    """

    def __init__(self, bus, protocol: Protocol, plant, Ts: float, drive: Drive,
                 supervisor: CommandSupervisor, table=None, drop_sensor=None,
                 required_digest: bytes | None = None, law_gain: float | None = None,
                 law_controller=None):
        self.bus, self.protocol, self.plant, self.Ts = bus, protocol, plant, Ts
        self.drive, self.supervisor = drive, supervisor
        self.table, self.drop_sensor = table, drop_sensor
        self.nmt_state = NMT_PRE_OPERATIONAL
        self.running = False          # the plant is stepped from the first enable on
        self.ticks = 0
        self.syncs = 0
        self.faults: list[Fault] = []
        self.sensors_sent = 0
        self.ended = ""               # "diverged" once the plant left its valid range
        self.run_ticks: int | None = None   # ticks when the controller's first stop command came
        self.controller_emcy: list[dict] = []   # why the controller ended the run, if it says
        self._send = bus.send
        self._force_limit = protocol.force_range[1]
        self.estop_active = False     # the E-stop input as the last E-stop frame gave it
        self._last_sync: int | None = None
        self.sync_timing = None       # real time, own process: records when each SYNC is handled
        self.law_gain = law_gain
        self._lawful: deque = deque(maxlen=LAW_WINDOW)   # targets the certified law gives for recent readings
        self._shadow = None if law_controller is None else ShadowLaw(
            law_controller, protocol.resolution("Drive_RPDO1", "TargetForce"), supervisor.force_limit)
        self._sync_rejects = 0
        self.required_digest = required_digest
        self.announced: bytes | None = None   # certificate digest the controller announced
        drive.enable_allowed = required_digest is None
        self._handlers = {"NMT": self._on_nmt, "EStop": self._on_estop,
                          "Gate_Certificate": self._on_announce,
                          "EMCY_Controller": self._on_controller_emcy}
        # The frames of every cycle: read into a tuple by ID (no name lookup, no dict).
        self._cyclic = {protocol.sync.frame_id: (protocol.reader("SYNC", ("SyncCounter",)),
                                                 self._on_sync_counter),
                        protocol.command.frame_id: (
                            protocol.reader("Drive_RPDO1", ("AliveCounter", "Controlword",
                                                            "TargetForce")),
                            self._on_command_values)}
        self._rx_ids = {protocol.db.get_message_by_name(name).frame_id
                        for name in self._handlers} | set(self._cyclic)
        self._estop_id = protocol.estop.frame_id
        self._send(protocol.encode_heartbeat(NODE_DRIVE, NMT_BOOT_UP))

    # ------------------------------------------------------------------ receiving

    def poll(self, timeout: float = 0.0) -> int:
        """Handle every frame waiting on the bus (the first recv may wait ``timeout``)."""
        n = 0
        msg = self.bus.recv(timeout)
        while msg is not None:
            self.handle(msg)
            n += 1
            msg = self.bus.recv(0.0)
        return n

    def poll_sync(self, timeout: float) -> None:
        """Handle frames until a SYNC was handled or ``timeout`` s passed (0: what is there)."""
        syncs, deadline = self.syncs, time.perf_counter() + timeout
        msg = self.bus.recv(timeout)
        while msg is not None:
            self.handle(msg)
            if self.syncs != syncs and timeout > 0.0:
                return
            remaining = deadline - time.perf_counter()
            msg = self.bus.recv(remaining if remaining > 0.0 else 0.0)

    def handle(self, msg) -> None:
        """Dispatch one received frame; bad frames are counted by the supervisor."""
        cyclic = self._cyclic.get(msg.arbitration_id)
        try:
            if cyclic is not None:
                values = cyclic[0](msg)
            else:
                name, values = self.protocol.decode(msg)
        except FrameError as exc:
            # Counted if the frame was for the drive (or nobody's); a broken frame of another
            # node's (e.g. a sensor frame) is that node's receiver's business.
            if exc.kind == "unknown_id" or msg.arbitration_id in self._rx_ids:
                self.supervisor.reject(exc.kind)
            if msg.arbitration_id == self._estop_id:
                self._on_estop({"EStopActive": 1})    # unreadable stop button: pressed
            return
        if cyclic is not None:
            cyclic[1](*values)
            return
        handler = self._handlers.get(name)
        if handler is not None:
            handler(values)

    def _on_command_values(self, alive: int, word: int, target: float) -> None:
        if self.nmt_state != NMT_OPERATIONAL and command_of(word) not in _LOWERING:
            return                    # PDOs are processed in "operational", stops always
        if self.law_gain is not None and target != 0.0 and target not in self._lawful:
            self.supervisor.reject("law")
            self.fault("law", f"target {target!r} N is not the certified velocity feedback "
                              f"R = {self.law_gain!r} of a reading the drive sent")
            return
        explained = (None if self._shadow is None else
                     self._shadow.explain(target, self.supervisor.commands_lost(alive)))
        if self._shadow is not None and explained is None:
            self.supervisor.reject("law")
            self.fault("law", f"target {target!r} N is not the certified state-space controller's "
                              "output for the readings the drive sent (the drive runs it too)")
            return
        if self.supervisor.check_command(alive, target):
            self.drive.latch(word, target)
            if self.running and self.run_ticks is None and command_of(word) is not Command.ENABLE_OPERATION:
                self.run_ticks = self.ticks   # the run proper ends here; the stop sequence follows
            if explained is not None:
                self._shadow.accept(explained)

    def _on_nmt(self, v: dict) -> None:
        if v["NMT_NodeId"] not in (0, NODE_DRIVE):
            return
        command = v["NMT_Command"]
        if command == 1:
            self.nmt_state = NMT_OPERATIONAL
        elif command in (2, 128):
            self.nmt_state = NMT_STOPPED if command == 2 else NMT_PRE_OPERATIONAL
            if self.drive.powered:
                self.fault("nmt", f"NMT command {command} while the power stage was on")
        self.heartbeat()

    def _on_announce(self, v: dict) -> None:
        digest = (v["DigestLo"] | v["DigestHi"] << 32).to_bytes(8, "little")
        self.announced = digest
        if self.required_digest is not None:
            self.drive.enable_allowed = digest == self.required_digest

    def _on_controller_emcy(self, v: dict) -> None:
        self.controller_emcy.append({"code": f"0x{v['ErrorCode']:04X}", "tick": v["FaultDetail"]})

    def heartbeat(self) -> None:
        """Send a heartbeat now (also while waiting for a controller that is not there yet)."""
        self._send(self.protocol.encode_heartbeat(NODE_DRIVE, self.nmt_state))

    def _on_estop(self, v: dict) -> None:
        self.estop_active = bool(v["EStopActive"])
        if self.estop_active:
            self.drive.estop_latched = True
            self.fault("estop", "emergency stop frame received")

    def operator_reset(self) -> bool:
        """The operator's E-stop reset at the rig: refused while the E-stop input is active."""
        return self.drive.operator_reset(self.estop_active)

    # ------------------------------------------------------------------ the cycle

    def _on_sync_counter(self, counter: int) -> None:
        # The SYNC counter must move forward (by more than 1 where a real-time clock skipped
        # slots): a repeated or backward counter is another node's SYNC, which would make the
        # plant tick faster than the controller's cycle. After SYNC_RESYNC such SYNCs in a row
        # the next one is taken as the sequence (a rogue cannot starve the drive of cycles);
        # every rejected one counts against the rejected-frame budget.
        last = self._last_sync
        if (last is not None and self._sync_rejects < SYNC_RESYNC
                and not 1 <= (counter - last) % SYNC_COUNTER_MAX <= SYNC_JUMP_MAX):
            self._sync_rejects += 1
            self.supervisor.reject("sync")
            return
        self._last_sync, self._sync_rejects = counter, 0
        if self.sync_timing is not None:
            self.sync_timing.record(counter)
        self.syncs += 1
        self.cycle()

    def cycle(self) -> None:
        """One drive cycle (on a SYNC, or on the drive's own clock in :meth:`ramp_down`).

        Before the run (the plant at rest) only in NMT operational; once the plant runs, in any
        NMT state: the rig does not stop moving, and the drive keeps reporting it.
        """
        if self.nmt_state != NMT_OPERATIONAL and not (self.running or self.drive.powered):
            return
        if self.supervisor.over_budget:
            self.fault("frames_rejected", f"{sum(self.supervisor.rejected.values())} frames "
                                          "rejected: more than the budget")
        if self.supervisor.end_cycle():
            self.fault("watchdog", f"no valid command for {self.supervisor.watchdog_cycles} "
                                   "cycles")
        force = self.drive.on_sync()
        if not self.running and self.drive.enabled:
            self.running = True       # tick 0: the first SYNC with the drive enabled
        if self.running and not self.ended:
            self._tick(force)
        else:
            self._send_status(0.0)
        self.end_cycle()

    def end_cycle(self) -> None:
        """The cycle's last step: the heartbeat every HEARTBEAT_CYCLES SYNCs."""
        if self.syncs % HEARTBEAT_CYCLES == 0:
            self.heartbeat()

    def _expect(self, frame) -> None:
        """The certified law's target for the reading in ``frame`` (as the controller decodes
        it), kept for the last LAW_WINDOW readings: across processes a command may come in
        after the next SYNC's reading went out."""
        reading = self.protocol.decode(frame)[1]["ChassisVel"]
        try:
            target = self.protocol.quantise_force(self.law_gain * reading)
        except FrameError:            # beyond the frame: no valid command can carry it
            return
        self._lawful.append(target)

    def ramp_down(self, kind: str, message: str, pace: float = 0.0,
                  max_cycles: int = 1_000_000) -> bool:
        """Fault (``kind``) and run the drive's cycle on its own clock, one cycle per ``pace``
        seconds (0: as fast as possible, lockstep), until the power stage is off.

        True once the drive is off (FAULT, zero force); the plant keeps being stepped meanwhile.
        """
        if self.drive.powered:
            self.fault(kind, message)
        self.drive.latch(CW_DISABLE_VOLTAGE, 0.0)      # nothing enables it again on its own
        self.nmt_state = NMT_STOPPED
        cycles = 0
        while self.drive.powered and cycles < max_cycles:
            if pace > 0.0:
                time.sleep(pace)
            self.cycle()
            cycles += 1
        return not self.drive.powered

    def _tick(self, force: float) -> None:
        plant, k = self.plant, self.ticks
        acc, phi, vel = plant.sensors().tolist()      # Python floats in one call
        if self.drop_sensor is None or not self.drop_sensor(k):
            try:
                frame = self.protocol.encode_sensors(k % COUNTER_MOD, acc, phi, vel)
                self._send(frame)
                self.sensors_sent += 1
                if self.law_gain is not None:
                    self._expect(frame)
                if self._shadow is not None:
                    r = self.protocol.decode(frame)[1]        # as the controller decodes it
                    self._shadow.reading(r["ChassisAccel"], r["ArmAngle"], r["ChassisVel"])
            except FrameError as exc:
                self.fault("sensor_range", str(exc))
        state = plant.state               # x(t_k): the row of tick k, as qcar.simulate records
        plant.tick(force)
        self.ticks += 1
        self.stepped(k, force, acc, phi, vel, _state_row(state))

    def stepped(self, k: int, force: float, acc: float, phi: float, vel: float,
                row: tuple) -> None:
        """The rest of tick ``k`` once the plant stepped: its end, the status, the table row
        (``row``: the state columns at t_k; also where qcar.hil.fastcycle hands a tick back)."""
        plant = self.plant
        if plant.ended:
            self.ended = "diverged"
            self.fault("diverged", f"plant: {plant.reason}")
        f_act = row[4]                    # F_act
        self._send_status(f_act if math.isfinite(f_act) else 0.0)
        if self.table is not None:
            self.table.add((k, k * self.Ts, acc, phi, vel, force) + row
                           + (self.drive.statusword,))

    def _send_status(self, force: float) -> None:
        limit = self._force_limit
        force = max(-limit, min(limit, force))   # report, never fail, on an extreme reading
        self._send(self.protocol.encode_drive_status(self.drive.statusword, force,
                                                     self.drive.fault_code))

    # ------------------------------------------------------------------ faults

    def fault(self, kind: str, message: str) -> None:
        """Drive to fault reaction (force ramps to zero) and send an EMCY, once per fault."""
        code = FAULT_CODES[kind]
        if all(f.kind != kind for f in self.faults):   # e.g. the watchdog fires every cycle
            self.faults.append(Fault(kind, code, self.ticks, "drive", message))
        if self.drive.fault(code):
            self._send(self.protocol.encode_emcy(NODE_DRIVE, code, error_register(code),
                                                 self.ticks))

    def summary(self) -> dict:
        """This node's part of summary.json."""
        return {"ticks": self.ticks, "syncs": self.syncs, "sensor_frames": self.sensors_sent,
                "drive_state": self.drive.state.name,
                "fault_code": f"0x{self.drive.fault_code:04X}",
                "commands": self.supervisor.counts(), "powered": self.drive.powered,
                "force_setpoint_N": self.drive.setpoint, "estop_latched": self.drive.estop_latched,
                "gate": {"required_digest": _hex(self.required_digest),
                         "announced_digest": _hex(self.announced),
                         "enable_allowed": self.drive.enable_allowed},
                "faults": [f.as_dict() for f in self.faults], "ended": self.ended,
                "run_ticks": self.run_ticks, "controller_emcy": self.controller_emcy}


def _hex(digest: bytes | None) -> str | None:
    return None if digest is None else digest.hex()
