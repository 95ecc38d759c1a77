"""The lockstep fast path: the steady cycle of both in-process nodes run by C++ many ticks a call.

A lockstep session on the ``local`` bus spends most of a tick in the interpreter (frames built,
sent, received, decoded, supervised, logged: some 200 Python calls). Once both nodes are in
their steady operational state -- the drive enabled and obeying a stream of valid commands, the
controller running, nothing else on the bus -- every tick takes the same path through that
code, and ``qcar._plant.LockstepCycle`` runs that path in C++: SYNC, the plant node's cycle
(SYNC counter, watchdog, drive, sensor frame, plant tick, drive status), the controller's
(decode, counter and range checks, the C++ controller runtime, the command frame), the
watchdog and reject-budget counters, bus.log lines and both signal CSV rows as the Python
nodes write them (the same bytes).

Python stays the definition: the frames' bit positions, scales, ranges and CRC rules are taken
from the DBC's cantools objects here, at set-up; each C++ check is the condition under which
the Python nodes take their plain path, and wherever a tick would take any other path the call
returns before it and the session runs that tick in Python as always: a frame out of range or
rejected, a missed command, a heartbeat or status-line tick, the monitor's due cycle, the run's
last tick, another node or listener on the bus. Two things are known only half way through a
tick -- the plant left its valid range, the controller's output is no valid command -- and
there C++ hands the half-done tick to the nodes' own methods (``PlantNode.stepped``,
``ControllerNode.output``), which finish it. ``Session(fast_cycle=False)`` runs every tick in
Python (the reference: tests/hil/test_fastcycle.py runs both and compares the files).
"""
from __future__ import annotations

import contextlib
import math
import time

import cantools

from qcar import _plant
from qcar.io.candump import LOCKSTEP_EPOCH

from . import localbus
from .drive import CW_ENABLE_OPERATION, State
from .logs import LogWriteError
from .plant_node import NMT_OPERATIONAL
from .protocol import COUNTER_MOD, SYNC_COUNTER_MAX, e2e_crc_rule, new_message

__all__ = ["FastCycle", "FRAMES"]

# The cycle's frames and their signals, in the order LockstepCycle takes them (CRC first).
FRAMES = (("SYNC", ("SyncCounter",)),
          ("Sensor_TPDO2", ("SensorCRC", "SampleCounter", "ChassisAccel", "ArmAngle", "ChassisVel")),
          ("Drive_TPDO1", ("Statusword", "ActualForce", "FaultCode")),
          ("Drive_RPDO1", ("CommandCRC", "AliveCounter", "Controlword", "TargetForce")))
HEARTBEAT_CYCLES = 100          # both nodes' heartbeat period (plant_node, controller_node)


def _signal_layout(message, name: str) -> tuple:
    s = message.get_signal_by_name(name)
    c = s.conversion
    identity = type(c) is cantools.database.conversion.IdentityConversion
    if not (identity or type(c) is cantools.database.conversion.LinearConversion):
        raise ValueError(f"{message.name}.{name}: a conversion the compiled cycle does not do")
    return (s.start, s.length, bool(s.is_signed), identity, 1.0 if identity else float(c.scale),
            0.0 if identity else float(c.offset), float(s.minimum), float(s.maximum))


def _frame_layout(protocol, name: str, signals: tuple[str, ...]) -> tuple:
    codec = protocol._codec[name]
    if not codec.native or set(codec.names) != set(signals):
        raise ValueError(f"{name}: a layout the compiled cycle does not do")
    seed, table = e2e_crc_rule(codec.frame_id)
    protected = codec.crc_signal is not None
    if protected and codec.crc_signal != signals[0]:
        raise ValueError(f"{name}: its CRC signal is not {signals[0]}")
    return ((codec.frame_id, codec.length, protected, seed if protected else 0,
             [_signal_layout(codec.message, n) for n in signals]), table)


def unavailable(session) -> str | None:
    """Why the ticks of this HIL run cannot go through the fast path at all (None: they can)."""
    if session.node != "all":
        return "one node per process"
    plant_node, ctrl, runtime = session.plant_node, session.ctrl, session.runtime
    checks = ((lambda: not session.realtime, "real time"),
              (lambda: session.spec.interface == "local", f"the {session.spec.interface} bus"),
              (lambda: not session.protocol.reference, "cantools' reference frames"),
              (lambda: session.bus_log_formats == ("log",), "bus.asc / bus.blf"),
              (lambda: session.on_cycle is None and session.drop_sensor is None,
               "a per-cycle hook"),
              (lambda: plant_node.law_gain is None and plant_node._shadow is None,
               "the drive checks the certified law"),
              (lambda: isinstance(runtime, _plant.Controller)
               and not isinstance(runtime, _plant.CallbackController), "a Python controller"),
              (lambda: isinstance(getattr(session.plant, "_loop", None), _plant.PlantLoop),
               "the plant"),
              (lambda: ctrl.table is not None and plant_node.table is not None, "no signal tables"),
              (lambda: plant_node.supervisor.budget.leak == ctrl.budget.leak, "the budgets' leaks"))
    for ok, why in checks:              # in this order: each check may rely on the ones before
        if not ok():
            return why
    return None


class FastCycle:
    """The C++ cycle of one session; :meth:`run` does as many steady ticks as it may."""

    def __init__(self, session, status_every: int):
        self.session = session
        self.status_every = status_every   # the session's status line: after every that many cycles
        layouts = [_frame_layout(session.protocol, name, signals) for name, signals in FRAMES]
        protocol = session.protocol
        self._cycle = _plant.LockstepCycle(
            frames=tuple(layout for layout, _ in layouts), crc_table=list(layouts[0][1]),
            Ts=session.Ts, force_limit=session.plant_node.supervisor.force_limit,
            leak=session.ctrl.budget.leak, counter_mod=COUNTER_MOD, sync_max=SYNC_COUNTER_MAX,
            sync_jump=SYNC_COUNTER_MAX // 2, cw_enable=CW_ENABLE_OPERATION,
            force_lo=-protocol.force_range[1], force_hi=protocol.force_range[1])
        self._state = _plant.LockstepState()
        self._command_id, self._command_length = protocol.command.frame_id, protocol.command.length
        self._sensor_id, self._sensor_length = protocol.sensors.frame_id, protocol.sensors.length
        self.ticks = 0                  # ticks the C++ cycle ran (whole or half)
        self.reached = 0                # the clock slot after the last tick it began

    @classmethod
    def make(cls, session, status_every: int) -> "FastCycle | None":
        """The fast path of ``session``, or None where it cannot have one."""
        if unavailable(session) is not None:
            return None
        try:
            return cls(session, status_every)
        except ValueError:              # a DBC whose cycle frames it does not do: Python runs them
            return None

    # ------------------------------------------------------------------ entry

    def _limit(self, slot: int, n_slots: int) -> int:
        """Ticks from ``slot`` on that may run in C++ (the first special tick excluded)."""
        s, pn, ct = self.session, self.session.plant_node, self.session.ctrl
        limit = min(n_slots - slot, ct.n_ticks - ct.ticks,
                    HEARTBEAT_CYCLES - pn.syncs % HEARTBEAT_CYCLES,
                    HEARTBEAT_CYCLES - ct.cycles % HEARTBEAT_CYCLES)
        every = self.status_every
        if s.status is not None:
            limit = min(limit, every - ct.cycles % every)
        monitor = s.monitor
        if monitor is not None:
            if monitor.state is not ct.drive_state:
                return 0
            limit = min(limit, monitor.due - ct.cycles)
        return limit - 1

    def _steady(self) -> bool:
        s, pn, ct = self.session, self.session.plant_node, self.session.ctrl
        drive, sup, log = pn.drive, pn.supervisor, s._buslog
        return (pn.nmt_state == NMT_OPERATIONAL and pn.running and not pn.ended
                and drive.state is State.OPERATION_ENABLED and drive._controlword == CW_ENABLE_OPERATION
                and not drive._last_reset_bit and not sup.over_budget and sup._last_alive is not None
                and pn._last_sync is not None and s.plant.ended is None and pn.ticks == ct.ticks
                and ct.phase == "running" and ct.drive_state is State.OPERATION_ENABLED
                and log.plant_time and log._candump.last_timestamp is not None
                and len(log._writers) == 1 and not any(w.failed for w in s._writers)
                and math.isfinite(drive._target))

    def _pending_command(self):
        """The frames waiting for each node: (True, command bytes or None) where they are what a
        steady cycle has (the drive: at most last cycle's command; the controller: nothing)."""
        pn, ct = self.session.plant_node, self.session.ctrl
        channel = pn.bus.channel_id
        if (len(localbus._channels.get(channel, ())) != 2 or pn.bus._filters is not None
                or ct.bus._filters is not None or not ct.bus._queue.empty()):
            return False, None          # another listener, or frames for the controller
        rx = pn.bus._queue
        frames = []
        while not rx.empty():
            frames.append(rx.get_nowait())
        if not frames:
            return True, None
        msg = frames[0]
        if (len(frames) == 1 and msg.arbitration_id == self._command_id and not msg.is_extended_id
                and not msg.is_remote_frame and not msg.is_error_frame
                and len(msg.data) == self._command_length):
            return True, int.from_bytes(msg.data, "little")
        for msg in frames:              # not a steady cycle's: back, in their order
            rx.put(msg)
        return False, None

    # ------------------------------------------------------------------ the run

    def run(self, slot: int, n_slots: int) -> int:
        """Run ticks from clock slot ``slot`` in C++; the slots consumed (0: none, Python
        runs the next one). A tick handed back half way is finished here, in Python."""
        limit = self._limit(slot, n_slots)
        if limit < 1 or not self._steady():
            return 0
        # A call's ticks reach the nodes and the files only after it returns: a stop signal
        # waits for that (the session's handler raises at the end of the block), so the run
        # stops between ticks.
        signals = self.session._signals
        with signals.held() if signals is not None else contextlib.nullcontext():
            return self._run(slot, limit)

    def _run(self, slot: int, limit: int) -> int:
        ok, command = self._pending_command()
        if not ok:
            return 0
        st = self._load(slot, command)
        s = self.session
        done, log_text, plant_rows, ctrl_rows = self._cycle.run(st, s.plant._loop, s.runtime, limit)
        if done == 0 and st.stage == 0:
            self._give_back(st)         # nothing ran: the command goes to the drive as it was
            return 0
        # A log that cannot be written ends the run (LogWriteError), once the nodes hold what C++
        # did and the tick is whole: up to a call's ticks after the block that failed, as the
        # Python nodes stop at the tick whose line filled the block.
        self.reached = slot + done + (st.stage != 0)
        failed = self._write(log_text, plant_rows, ctrl_rows, done, st.stage)
        self._store(st, done)
        self.ticks += done + (st.stage != 0)
        if st.stage == 1:
            self._finish_plant_half(st)
        elif st.stage == 2:
            self._finish_controller_half(st)
        else:
            self._give_back(st)
        if failed is not None:
            raise failed
        return done + (st.stage != 0)

    def _load(self, slot: int, command):
        s, pn, ct = self.session, self.session.plant_node, self.session.ctrl
        sup, drive, log = pn.supervisor, pn.drive, s._buslog
        st = self._state
        st.slot = slot
        st.log_t, st.log_n, st.log_last = log._t, log._n, log._last
        st.log_first, st.epoch, st.frames = log._candump.last_timestamp, float(LOCKSTEP_EPOCH), log.frames
        st.p_syncs, st.p_ticks, st.p_sensors_sent = pn.syncs, pn.ticks, pn.sensors_sent
        st.last_sync, st.last_alive, st.accepted = pn._last_sync, sup._last_alive, sup.accepted
        st.valid_this_cycle, st.p_level = sup._valid_this_cycle, sup.budget.level
        st.target, st.setpoint = drive._target, drive.setpoint
        st.statusword, st.fault_code = drive.statusword, drive.fault_code
        st.c_ticks, st.c_cycles, st.c_alive = ct.ticks, ct.cycles, ct._alive
        st.c_phase_cycles, st.c_level = ct._phase_cycles, ct.budget.level
        st.pending = command is not None
        st.pending_data = command if command is not None else 0
        return st

    def _write(self, log_text: str, plant_rows: str, ctrl_rows: str, done: int,
               stage: int) -> LogWriteError | None:
        """The texts into their files, each one tried; the first LogWriteError, if any."""
        s, failed = self.session, None
        for write in (lambda: s._buslog.write_text(log_text),
                      lambda: s.plant_node.table.add_text(plant_rows, done + (stage == 2)),
                      lambda: s.ctrl.table.add_text(ctrl_rows, done)):
            try:
                write()
            except LogWriteError as exc:
                failed = failed or exc
        return failed

    def _store(self, st, done: int) -> None:
        """The counters back into the Python objects (what their own methods would have left)."""
        s, pn, ct = self.session, self.session.plant_node, self.session.ctrl
        sup, drive, log = pn.supervisor, pn.drive, s._buslog
        log._t, log._n, log._last, log.frames = st.log_t, st.log_n, st.log_last, st.frames
        pn.syncs, pn.ticks, pn.sensors_sent, pn._last_sync = (st.p_syncs, st.p_ticks,
                                                              st.p_sensors_sent, st.last_sync)
        pn._sync_rejects = 0
        sup._last_alive, sup.accepted, sup.budget.level = st.last_alive, st.accepted, st.p_level
        sup._valid_this_cycle, sup._silent = st.valid_this_cycle, 0
        drive._target, drive.setpoint = st.target, st.setpoint
        ct.ticks, ct.cycles, ct._alive = st.c_ticks, st.c_cycles, st.c_alive
        ct._phase_cycles, ct.budget.level = st.c_phase_cycles, st.c_level
        if done or st.stage == 2:       # the last cycle's readings and status, as decoded
            ct._reading = (st.y_acc, st.y_phi, st.y_vel)
            ct._sensor_ok, ct._silent = True, 0
            ct._status = (st.statusword, st.s_force, st.reply_ms)
            ct.monitor._in_a_row = 0
        if done:
            last = st.slot - 1
            ct._slot = s._slot = last

    def _give_back(self, st) -> None:
        """The last command, still on its way: onto the bus, to the drive's queue."""
        if st.pending:
            data = bytearray(st.pending_data.to_bytes(self._command_length, "little"))
            self.session.ctrl.bus.send(new_message(self._command_id, data))

    def _finish_plant_half(self, st) -> None:
        """The tick stopped after the plant step: the nodes' own methods finish it."""
        s, pn, ct = self.session, self.session.plant_node, self.session.ctrl
        ct._sensor_ok, ct._status, ct._t_sync, ct._slot = False, None, time.perf_counter(), st.slot
        data = bytearray(st.sensor_data.to_bytes(self._sensor_length, "little"))
        pn._send(new_message(self._sensor_id, data))
        pn.stepped(st.p_ticks - 1, st.force, st.s_acc, st.s_phi, st.s_vel, tuple(st.row))
        pn.end_cycle()
        ct.finish_cycle(s._wait, 0.0, s._stale)
        s._cycle_done(st.slot)

    def _finish_controller_half(self, st) -> None:
        """The tick stopped after the controller's update: its own method acts on the output."""
        s, ct = self.session, self.session.ctrl
        ct._slot = st.slot
        ct.output(st.u, 0.0)
        ct.end_cycle()
        s._cycle_done(st.slot)
