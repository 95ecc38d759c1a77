"""The rig's CAN protocol: rig/qcar.dbc, encoded and decoded with cantools.

Frames follow a CANopen CiA 402 drive in cyclic synchronous force mode (see docs/hil.md). Every
frame is built and read through the DBC with cantools:

* encoding is strict: a value outside the DBC range raises :class:`FrameError` ("range"), it is
  never clamped;
* decoding checks the length (DLC) against the DBC, the E2E CRC of protected frames, and the DBC
  range of every signal (cantools' decoder does not check ranges itself).

cantools stays the definition of every frame: at start-up each frame's bit layout (start bit,
length, signedness) and its cantools conversion objects (scaled <-> raw) are taken from the
loaded database into a :class:`FrameCodec`, which then packs and unpacks the 8 bytes itself.
cantools' ``Message.encode``/``decode`` spend ~4 us a frame on generic work (signal dicts,
bitstruct formats, container/multiplex checks) that a 1 kHz loop with four frames a tick cannot
afford; the codec does the same conversion with the same cantools functions, and
tests/hil/test_protocol.py proves it gives cantools' bytes and values for random frames. Frames
whose layout the codec does not handle (big-endian or float signals, multiplexing, containers)
go through cantools itself.

Protected frames (the drive command and the sensor frame) carry a CRC-8 SAE J1850 in byte 0 over
the two bytes of the CAN ID (little endian, the AUTOSAR E2E "data ID") and bytes 1..7, and a 4-bit
counter. The counter's sequence is checked by the receiver (:mod:`qcar.hil.supervisor`), which has
the state to do it.
"""
from __future__ import annotations

from operator import itemgetter
from pathlib import Path

import can
import cantools

__all__ = ["Protocol", "FrameCodec", "FrameError", "crc8_j1850", "default_dbc_path", "e2e_crc",
           "NODE_DRIVE", "NODE_CONTROLLER", "COUNTER_MOD", "SYNC_COUNTER_MAX"]

NODE_DRIVE = 1          # CANopen node id of the drive (and its sensor TPDO)
NODE_CONTROLLER = 16    # CANopen node id of the controller (NMT master, SYNC producer)
COUNTER_MOD = 16        # alive / sample counters are 4 bits
SYNC_COUNTER_MAX = 240  # CiA 301: the SYNC counter runs 1..240

# Frame names in the DBC that carry a CRC in byte 0, with the name of their CRC signal.
_PROTECTED = {"Drive_RPDO1": "CommandCRC", "Sensor_TPDO2": "SensorCRC"}


def default_dbc_path() -> Path:
    """rig/qcar.dbc: the wheel's packaged copy, or the source tree's (qcar.io.rigdata)."""
    from qcar.io.rigdata import rig_file

    return rig_file("qcar.dbc")


class FrameError(ValueError):
    """A frame that cannot be sent or accepted.

    ``kind`` is one of "unknown_id", "dlc", "crc", "range" (the category the supervisor counts);
    the message names the frame, the signal and the value.
    """

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def _crc8_table() -> tuple[int, ...]:
    """Lookup table of CRC-8 SAE J1850 (polynomial 0x1D, MSB first)."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table()


def crc8_j1850(data: bytes | bytearray, crc: int = 0xFF) -> int:
    """CRC-8 SAE J1850 (init 0xFF, xor-out 0xFF); check value of b"123456789" is 0x4B."""
    table = _CRC8_TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ 0xFF


def _id_seed(can_id: int) -> int:
    """CRC register after the two data-ID bytes (before the final xor): constant per ID."""
    crc = 0xFF
    for byte in (can_id & 0xFF, (can_id >> 8) & 0xFF):
        crc = _CRC8_TABLE[crc ^ byte]
    return crc


_ID_SEEDS: dict[int, int] = {}


def e2e_crc(can_id: int, data: bytes | bytearray) -> int:
    """E2E CRC of a protected frame: over the CAN ID (2 bytes LE) and bytes 1..7 of ``data``."""
    crc = _ID_SEEDS.get(can_id)
    if crc is None:
        crc = _ID_SEEDS[can_id] = _id_seed(can_id)
    table = _CRC8_TABLE
    for byte in data[1:]:           # iterating a slice: faster than indexing byte by byte
        crc = table[crc ^ byte]
    return crc ^ 0xFF


def e2e_crc_rule(can_id: int) -> tuple[int, tuple[int, ...]]:
    """(register after the two data-ID bytes, CRC-8 table): :func:`e2e_crc` of a frame with this
    ID is the table walked over bytes 1.. from that register, xor 0xFF (for a compiled cycle)."""
    return _id_seed(can_id), _CRC8_TABLE


def e2e_crc_terms(can_id: int, length: int) -> tuple[int, list[tuple[int, ...]]]:
    """(K, T) with e2e_crc(can_id, data) == K ^ T[0][data[1]] ^ ... ^ T[length-2][data[-1]].

    The CRC register's update is linear over GF(2) in the register and the byte, so the CRC of
    a frame is an affine function of its bytes: K is the CRC of the all-zero payload and T[i][b]
    what byte i+1 = b adds to it. A generated codec evaluates this on the frame's packed
    integer in one expression instead of a loop over the bytes; both come from
    :func:`e2e_crc` itself.
    """
    zero = bytes(length)
    k = e2e_crc(can_id, zero)
    terms = []
    for i in range(1, length):
        row = []
        for b in range(256):
            data = bytearray(length)
            data[i] = b
            row.append(e2e_crc(can_id, data) ^ k)
        terms.append(tuple(row))
    return k, terms


_CRC_TABLES: dict[tuple[int, int], tuple[int, list]] = {}


def e2e_crc_tables(can_id: int, length: int) -> tuple[int, list[tuple[int, ...]]]:
    """(K, W): the terms of :func:`e2e_crc_terms` for two bytes at a time, W[j][v] the CRC
    term of bytes 1+2j (low) and 2+2j (high) of a frame = v: half the lookups per frame.
    Made once per (ID, length) in a process (65536 entries a table)."""
    key = (can_id, length)
    if key not in _CRC_TABLES:
        k, terms = e2e_crc_terms(can_id, length)
        wide = []
        for j in range(0, len(terms), 2):
            low = terms[j]
            high = terms[j + 1] if j + 1 < len(terms) else (0,)
            wide.append(tuple([lo ^ hi for hi in high for lo in low]))
        _CRC_TABLES[key] = (k, wide)
    return _CRC_TABLES[key]


# A frame built by the codecs: can.Message's fields set one by one (can.Message.__init__ with
# its keyword arguments and checks costs several times as much). With a python-can release whose Message
# has other slots, the constructor is used.
MESSAGE_FIELDS = ("arbitration_id", "bitrate_switch", "channel", "data", "dlc",
                  "error_state_indicator", "is_error_frame", "is_extended_id", "is_fd",
                  "is_remote_frame", "is_rx", "timestamp")
SLOT_MESSAGES = set(can.Message.__slots__) - {"__weakref__"} == set(MESSAGE_FIELDS)


def new_message(frame_id: int, data: bytearray) -> can.Message:
    """``can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)``."""
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)



class FrameCodec:
    """Encoder/decoder of one DBC frame, derived from its cantools ``Message`` at start-up.

    A frame of little-endian integer signals (every frame of rig/qcar.dbc) is one integer of
    ``length`` bytes, little endian, in which a signal occupies bits ``start .. start+length-1``
    (cantools' "start" of a little-endian signal is its least significant bit). For such a frame
    the codec generates Python functions with the frame's layout, scales and ranges as
    constants: ``encode(dict) -> bytearray`` and ``decode(data) -> dict``, and for the nodes'
    cycle ``frame(<signal>=value, ...) -> can.Message`` (with the E2E CRC of a protected frame,
    ``crc_signal``) and the readers of :meth:`reader` (``msg -> tuple``, every check of
    :meth:`Protocol.decode`). A generic loop over signals costs as much as cantools itself
    (~4 us), the generated code ~1 us. The scaled <-> raw conversion is cantools'
    own: for its linear and identity conversions the generated line is the expression of
    cantools' ``numeric_scaled_to_raw`` / ``raw_to_scaled`` with the signal's scale and offset,
    any other conversion is called as the cantools object itself. tests/hil/test_protocol.py
    checks bytes and values against cantools for random frames of every message of the DBC.

    Range checks are strict and this class's: every signal within its DBC [minimum, maximum]
    exactly (cantools' strict mode lets 1e-6 LSB beyond the maximum pass; here a value outside
    the DBC range is rejected, never clamped), and every raw value within its bit field.

    Frames of another layout (big-endian or float signals, multiplexing, containers), and
    every frame with ``reference=True``, are packed by cantools' ``encode``/``decode``, with the
    same range checks. :attr:`source` shows the generated code.
    """

    def __init__(self, message, crc_signal: str | None = None, reference: bool = False):
        self.message, self.name = message, message.name
        self.frame_id, self.length = message.frame_id, message.length
        for s in message.signals:
            if s.minimum is None or s.maximum is None:
                raise ValueError(f"{message.name}.{s.name} needs a range")
        self.names = tuple(s.name for s in message.signals)
        self.ranges = tuple((s.name, s.minimum, s.maximum) for s in message.signals)
        self.crc_signal = crc_signal
        if crc_signal is not None:
            crc = message.get_signal_by_name(crc_signal)
            if (crc.start, crc.length, crc.byte_order, crc.is_signed) != (0, 8, "little_endian",
                                                                          False):
                raise ValueError(f"{message.name}.{crc_signal} must be byte 0 (an unsigned "
                                 "8-bit signal at bit 0): the E2E CRC's place")
        # reference: cantools' Message.encode/decode for every frame (the slow path the
        # generated code is checked against, also in whole runs).
        self.native = (not reference and not message.is_container
                       and not message.is_multiplexed()
                       and all(s.byte_order == "little_endian" and not s.conversion.is_float
                               for s in message.signals))
        self.source = self._generate() if self.native else ""
        if self.native:
            namespace = {"_range": self._range_error, "_fit": self._fit_error,
                         "_signals": self._signals_error, "_dlc": self._dlc_error,
                         "_crc": self._crc_error, "_flags": self._flags_error, "round": round,
                         "_message": new_message, "_new": can.Message.__new__,
                         "_Message": can.Message}
            namespace.update({f"_conv{i}": s.conversion for i, s in enumerate(message.signals)})
            if crc_signal is not None:
                k, wide = e2e_crc_tables(self.frame_id, self.length)
                namespace.update({"_crc0": k, **{f"_crc{j + 1}": t for j, t in enumerate(wide)}})
            self._namespace = dict(namespace)
            self._read_source = self.source[self.source.index("def read(msg):"):]
            self.source = self.source.replace(
                "    return ()", "    return (" + "".join(f"v{i}, " for i in
                                                      range(len(self.names))) + ")")
            exec(compile(self.source, f"<FrameCodec {self.name}>", "exec"), namespace)
            # encode(values) -> bytearray and decode(data) -> dict; bound as plain attributes,
            # so a frame costs one Python call each way.
            self.encode, self.decode = namespace["encode"], namespace["decode"]
            self.frame, self._read_all = namespace["frame"], namespace["read"]
        else:
            self.encode, self.decode = self._cantools_encode, self._cantools_decode
            self.frame, self._read_all = self._cantools_frame, self._cantools_read

    def _generate(self) -> str:
        """Python source of ``encode(values) -> bytearray`` and ``decode(data) -> dict``."""
        enc = []                                   # the body of encode's try block
        dec = ["def decode(data):", "    packed = int.from_bytes(data, 'little')"]
        for i, s in enumerate(self.message.signals):
            c, name, low, high = s.conversion, s.name, s.minimum, s.maximum
            mask, shift = (1 << s.length) - 1, s.start
            raw_low, raw_high = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) \
                if s.is_signed else (0, mask)
            # The expressions of cantools' IdentityConversion / LinearConversion (non-float).
            if type(c) is cantools.database.conversion.IdentityConversion:
                to_raw, to_scaled = "round(v)", "r"
            elif type(c) is cantools.database.conversion.LinearConversion:
                # A zero offset (every signal of rig/qcar.dbc) is left out where that gives
                # the same number: v - 0 is v for every int and float (-0.0 too); r * scale + 0
                # is r * scale unless that is -0.0 (r = 0 with a negative scale), which + 0
                # turns into 0.0.
                to_raw = (f"round(v / {c.scale!r})" if c.offset == 0 else
                          f"round((v - {c.offset!r}) / {c.scale!r})")
                to_scaled = (f"r * {c.scale!r}" if c.offset == 0 and c.scale > 0 else
                             f"r * {c.scale!r} + {c.offset!r}")
            else:
                to_raw, to_scaled = f"_conv{i}.numeric_scaled_to_raw(v)", \
                    f"_conv{i}.raw_to_scaled(r, False)"
            enc += [f"v = values[{name!r}]",
                    f"if not {low!r} <= v <= {high!r}:",       # also false for NaN
                    f"    _range({name!r}, v, {low!r}, {high!r})",
                    f"r = {to_raw}"]
            # The conversions are monotonic: if the raw values of the DBC range's ends fit
            # the field, every value in the range does, and the check can go.
            if not all(raw_low <= c.numeric_scaled_to_raw(end) <= raw_high
                       for end in (low, high)):
                enc += [f"if not {raw_low} <= r <= {raw_high}:",
                        f"    _fit({name!r}, v, {s.length})"]
            enc += [f"packed |= (r & {mask:#x}) << {shift}"]
            dec += [f"    r = (packed >> {shift}) & {mask:#x}"]
            if s.is_signed:
                dec += [f"    if r & {1 << (s.length - 1):#x}:",
                        f"        r -= {mask + 1:#x}"]            # two's complement
            dec += [f"    v{i} = {to_scaled}"]
            # Likewise, a field whose every raw value decodes inside the DBC range needs no
            # check (e.g. an 8-bit CRC of range 0..255).
            if not all(low <= c.raw_to_scaled(end, False) <= high for end in (raw_low, raw_high)):
                dec += [f"    if not {low!r} <= v{i} <= {high!r}:",
                        f"        _range({name!r}, v{i}, {low!r}, {high!r})"]
        dec += ["    return {" + ", ".join(f"{s.name!r}: v{i}"
                                           for i, s in enumerate(self.message.signals)) + "}"]
        head = ["def encode(values):",
                f"    if len(values) != {len(self.names)}:",
                "        _signals(values)",
                "    packed = 0",
                "    try:"]                                # free in Python 3.11 unless raised
        tail = ["    except KeyError:",                    # a signal missing, another given
                "        _signals(values)",
                f"    return bytearray(packed.to_bytes({self.length}, 'little'))"]
        return "\n".join(head + ["        " + line for line in enc] + tail + [""] + dec + [""]
                         + self._generate_frame(enc) + [""] + self._generate_read(dec)) + "\n"

    def _crc_expression(self) -> str:
        """The E2E CRC of bytes 1.. of ``packed`` (see :func:`e2e_crc_terms`)."""
        # bytes 1+2j and 2+2j of the frame are bits 8+16j .. 23+16j of packed
        chunks = -(-(self.length - 1) // 2)
        return " ^ ".join(["_crc0"] + [f"_crc{j + 1}[(packed >> {8 + 16 * j}) & 0xFFFF]"
                                       for j in range(chunks)])

    def _generate_frame(self, enc: list[str]) -> list[str]:
        """``frame(*, <signal>=value, ...) -> can.Message``: encode with keyword arguments
        (no dict), the CRC (protected frames) and the message, in one call."""
        lines = [f"def frame(*, {', '.join(self.names)}):", "    packed = 0"]
        for line in enc:
            if line.startswith("v = values["):
                line = f"v = {line[len('v = values[') + 1:-2]}"      # the keyword argument
            lines.append("    " + line)
        if self.crc_signal is not None:
            lines += ["    packed &= ~0xFF",
                      f"    packed |= {self._crc_expression()}"]
        data = f"bytearray(packed.to_bytes({self.length}, 'little'))"
        if not SLOT_MESSAGES:
            return lines + [f"    return _message({self.frame_id}, {data})"]
        return lines + ["    m = _new(_Message)",
                        f"    m.arbitration_id, m.data, m.dlc = {self.frame_id}, {data}, "
                        f"{self.length}",
                        "    m.timestamp, m.channel, m.is_rx = 0.0, None, True",
                        "    m.is_extended_id = m.is_remote_frame = m.is_error_frame = False",
                        "    m.is_fd = m.bitrate_switch = m.error_state_indicator = False",
                        "    return m"]

    def _generate_read(self, dec: list[str]) -> list[str]:
        """``read(msg) -> tuple`` of every signal in DBC order: the checks of
        :meth:`Protocol.decode` (flags, DLC, CRC, ranges, in that order) and the values."""
        lines = ["def read(msg):",
                 "    if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:",
                 "        _flags(msg)",
                 "    data = msg.data",
                 f"    if len(data) != {self.length}:",
                 "        _dlc(data)",
                 "    packed = int.from_bytes(data, 'little')"]
        if self.crc_signal is not None:
            lines += [f"    crc = {self._crc_expression()}",
                      "    if packed & 0xFF != crc:",
                      "        _crc(data, crc)"]
        return lines + dec[2:-1] + ["    return ()"]        # the decoder's per-signal lines

    def _dlc_error(self, data):
        raise FrameError("dlc", f"{self.name}: DLC {len(data)}, the DBC says {self.length}")

    def _crc_error(self, data, crc: int):
        raise FrameError("crc", f"{self.name}: CRC 0x{data[0]:02X} does not match 0x{crc:02X}")

    def _flags_error(self, msg):
        raise FrameError("unknown_id", f"unknown frame id 0x{msg.arbitration_id:X}")

    def reader(self, fields: tuple[str, ...]):
        """``read(msg) -> tuple`` of the values of ``fields`` (signal names, in this order) of
        a frame with this codec's ID, after every check of :meth:`Protocol.decode`."""
        missing = [f for f in fields if f not in self.names]
        if missing:
            raise ValueError(f"{self.name} has no signal(s) {missing}; it has {list(self.names)}")
        order = [self.names.index(f) for f in fields]
        if not self.native:
            pick = itemgetter(*order) if len(order) > 1 else (lambda v: (v[order[0]],))
            read_all = self._read_all
            return lambda msg: pick(read_all(msg))
        # The generated read with this return tuple (every signal is still decoded and
        # range-checked: a frame is rejected for any of its signals).
        source = self._read_source.replace(
            "    return ()", "    return (" + "".join(f"v{i}, " for i in order) + ")")
        namespace = dict(self._namespace)
        exec(compile(source, f"<FrameCodec {self.name} read>", "exec"), namespace)
        return namespace["read"]

    def _range_error(self, name: str, value, low, high):
        raise FrameError("range", f"{self.name}.{name} = {value!r} outside the DBC range "
                                  f"[{low}, {high}]")

    def _fit_error(self, name: str, value, bits: int):
        raise FrameError("range", f"{self.name}.{name} = {value!r} does not fit its "
                                  f"{bits}-bit field")

    def _signals_error(self, values: dict):
        raise FrameError("range", f"{self.name}: signals {sorted(values)} given, the DBC has "
                                  f"{list(self.names)}")

    # encode(values) -> bytearray: the frame's bytes for ``values`` (every signal, in scaled
    # units), FrameError("range") if one is missing or outside its range. decode(data) -> dict:
    # the scaled values of the frame's bytes (the DLC checked before), FrameError("range").
    # Both are the generated functions, or these two for frames cantools packs itself.

    def _cantools_encode(self, values: dict) -> bytearray:
        if len(values) != len(self.names):
            self._signals_error(values)
        for name, low, high in self.ranges:
            if not low <= values[name] <= high:
                self._range_error(name, values[name], low, high)
        return bytearray(self.message.encode(values, strict=False))

    def _cantools_frame(self, **values) -> can.Message:
        data = self._cantools_encode(values)
        if self.crc_signal is not None:
            data[0] = e2e_crc(self.frame_id, data)
        return new_message(self.frame_id, data)

    def _cantools_read(self, msg) -> tuple:
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            self._flags_error(msg)
        data = msg.data
        if len(data) != self.length:
            self._dlc_error(data)
        if self.crc_signal is not None and data[0] != e2e_crc(self.frame_id, data):
            self._crc_error(data, e2e_crc(self.frame_id, data))
        values = self._cantools_decode(data)
        return tuple(values[name] for name in self.names)

    def _cantools_decode(self, data) -> dict:
        values = self.message.decode(bytes(data), decode_choices=False, allow_excess=False)
        for name, low, high in self.ranges:
            if not low <= values[name] <= high:
                self._range_error(name, values[name], low, high)
        return values


class Protocol:
    """The DBC with fast encoders/decoders for the frames of a HIL cycle.

    One instance per node; nothing here keeps per-cycle state, so it is safe to share.
    ``reference=True`` packs and reads every frame with cantools' own ``Message.encode`` /
    ``decode`` and the byte-wise CRC instead of the generated codecs: the same frames (a test
    runs a session both ways and compares bus.log), several times slower.
    """

    def __init__(self, dbc_path: str | Path | None = None, reference: bool = False):
        from qcar.io.infiles import DBC, read_text

        path = Path(dbc_path) if dbc_path is not None else default_dbc_path()
        text = read_text(path, DBC)
        try:
            self.db = cantools.database.load_string(text, database_format="dbc", strict=True)
        except Exception as exc:  # cantools raises several parse error types
            raise ValueError(f"CAN database {path} cannot be parsed: {exc}") from exc
        self.path, self.reference = path, bool(reference)
        try:
            self._codecs = {m.frame_id: FrameCodec(m, _PROTECTED.get(m.name), reference)
                            for m in self.db.messages}
        except ValueError as exc:   # every signal needs both bounds: the strict range checks
            raise ValueError(f"CAN database {path}: {exc}") from None
        msg = self.db.get_message_by_name
        self.nmt, self.estop, self.sync = msg("NMT"), msg("EStop"), msg("SYNC")
        self.emcy_drive, self.emcy_controller = msg("EMCY_Drive"), msg("EMCY_Controller")
        self.drive_status, self.sensors = msg("Drive_TPDO1"), msg("Sensor_TPDO2")
        self.command = msg("Drive_RPDO1")
        self.hb_drive, self.hb_controller = msg("Heartbeat_Drive"), msg("Heartbeat_Controller")
        self._crc_ids = {msg(name).frame_id for name in _PROTECTED}
        self._codec = {codec.name: codec for codec in self._codecs.values()}
        # The cycle's frames: their generated builders bound once (no lookup per frame).
        self._sync_frame, self._command_frame = self._codec["SYNC"].frame, \
            self._codec["Drive_RPDO1"].frame
        self._sensor_frame, self._status_frame = self._codec["Sensor_TPDO2"].frame, \
            self._codec["Drive_TPDO1"].frame
        force = self.command.get_signal_by_name("TargetForce")
        self.force_range = (force.minimum, force.maximum)

    # ------------------------------------------------------------------ encoding

    def _frame(self, name: str, values: dict) -> can.Message:
        # Strict encoding: every signal given and inside its DBC range, else FrameError.
        return self._codec[name].frame(**values)

    def encode_sync(self, counter: int) -> can.Message:
        """SYNC with counter 1..240."""
        return self._sync_frame(SyncCounter=counter)

    def encode_command(self, alive: int, controlword: int, force: float) -> can.Message:
        """Drive RPDO1 (controlword, target force [N]) with alive counter and CRC."""
        return self._command_frame(CommandCRC=0, AliveCounter=alive, Controlword=controlword,
                                   TargetForce=force)

    def encode_sensors(self, counter: int, accel: float, phi: float, vel: float) -> can.Message:
        """Sensor TPDO2 (z_C_ddot [m/s^2], phi [rad], z_C_dot [m/s]) with counter and CRC."""
        return self._sensor_frame(SensorCRC=0, SampleCounter=counter, ChassisAccel=accel,
                                  ArmAngle=phi, ChassisVel=vel)

    def encode_drive_status(self, statusword: int, force: float, fault_code: int) -> can.Message:
        """Drive TPDO1 (statusword, actual force [N], error code)."""
        return self._status_frame(Statusword=statusword, ActualForce=force, FaultCode=fault_code)

    def encode_emcy(self, node: int, code: int, register: int, detail: int) -> can.Message:
        """EMCY of the drive (node 1) or the controller (node 16)."""
        name = "EMCY_Drive" if node == NODE_DRIVE else "EMCY_Controller"
        return self._frame(name, {"ErrorCode": code, "ErrorRegister": register,
                                  "FaultDetail": detail})

    def encode_heartbeat(self, node: int, state: int) -> can.Message:
        """Heartbeat (NMT state 0 boot-up, 4 stopped, 5 operational, 127 pre-operational)."""
        name = "Heartbeat_Drive" if node == NODE_DRIVE else "Heartbeat_Controller"
        return self._frame(name, {"NMTState": state})

    def encode_nmt(self, command: int, node: int) -> can.Message:
        """NMT module control (1 start, 2 stop, 128 pre-operational, 129 reset node)."""
        return self._frame("NMT", {"NMT_Command": command, "NMT_NodeId": node})

    def encode_announce(self, digest: bytes) -> can.Message:
        """Gate_Certificate: the first 8 bytes of the verified certificate's claims digest."""
        value = int.from_bytes(digest[:8], "little")
        return self._frame("Gate_Certificate", {"DigestLo": value & 0xFFFFFFFF,
                                                "DigestHi": value >> 32})

    def encode_estop(self, active: bool = True) -> can.Message:
        """The emergency-stop frame."""
        return self._frame("EStop", {"EStopActive": int(active)})

    # ------------------------------------------------------------------ decoding

    def decode(self, msg: can.Message) -> tuple[str, dict]:
        """(frame name, scaled signal values) of a received frame, or FrameError.

        Checks, in this order: known ID, DLC, CRC (protected frames), DBC ranges.
        """
        frame_id = msg.arbitration_id
        codec = self._codecs.get(frame_id)
        if codec is None or msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            raise FrameError("unknown_id", f"unknown frame id 0x{frame_id:X}")
        data = msg.data
        if len(data) != codec.length:
            raise FrameError("dlc", f"{codec.name}: DLC {len(data)}, the DBC says "
                                    f"{codec.length}")
        if frame_id in self._crc_ids and data[0] != e2e_crc(frame_id, data):
            raise FrameError("crc", f"{codec.name}: CRC 0x{data[0]:02X} does not match "
                                    f"0x{e2e_crc(frame_id, data):02X}")
        return codec.name, codec.decode(data)

    def reader(self, name: str, fields: tuple[str, ...]):
        """``read(msg) -> tuple`` of the signals ``fields`` of frame ``name``, for a message
        with that frame's ID: the checks of :meth:`decode` after the ID (flags, DLC, CRC,
        ranges, in that order, FrameError) without a dict per frame. The nodes dispatch on the
        ID and call it for the frames of every cycle."""
        return self._codec[name].reader(tuple(fields))

    # ------------------------------------------------------------------ helpers

    def quantise_sensors(self, accel: float, phi: float, vel: float) -> tuple[float, float, float]:
        """The sensor values as a receiver decodes them (the frame's resolution applied)."""
        _, v = self.decode(self.encode_sensors(0, accel, phi, vel))
        return v["ChassisAccel"], v["ArmAngle"], v["ChassisVel"]

    def quantise_force(self, force: float) -> float:
        """A target force as the drive decodes it."""
        return self.decode(self.encode_command(0, 0, force))[1]["TargetForce"]

    def resolution(self, frame: str, signal: str) -> float:
        """Scale (one LSB) of ``frame.signal`` in the DBC."""
        return self.db.get_message_by_name(frame).get_signal_by_name(signal).scale
