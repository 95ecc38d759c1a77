"""The lockstep frame path: the generated frame builders and readers are cantools' frames, and a
whole session through them writes the files a session through cantools itself writes.

cantools stays the definition: the codecs are generated from the DBC at start-up, and
``Protocol(reference=True)`` / ``Session(reference_frames=True)`` pack and read every frame with
cantools' ``Message.encode``/``decode`` and the byte-wise CRC, so one test run holds both.
"""
import json
import math
import random

import can
import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qcar
from helpers import Rogue
from qcar.hil import protocol as P
from qcar.hil.protocol import FrameError, Protocol, e2e_crc

_DB = cantools.database.load_file(str(P.default_dbc_path()), strict=True)
_PROTECTED = {"Drive_RPDO1": "CommandCRC", "Sensor_TPDO2": "SensorCRC"}
FAST, REFERENCE = Protocol(), Protocol(reference=True)


def _value(draw, s):
    """A value of signal ``s`` inside its DBC range: an end of the range, zero, a raw-grid
    value or any float of the range."""
    lo, hi = s.minimum, s.maximum
    kind = draw(st.sampled_from(["low", "high", "zero", "grid", "any"]))
    if kind == "low" or (kind == "zero" and not lo <= 0 <= hi):
        return lo
    if kind == "high":
        return hi
    if kind == "zero":
        return 0
    if s.scale == 1 and s.offset == 0:
        return draw(st.integers(math.ceil(lo), math.floor(hi)))
    if kind == "grid":
        raw = draw(st.integers(math.ceil((lo - s.offset) / s.scale - 1e-9),
                               math.floor((hi - s.offset) / s.scale + 1e-9)))
        return min(max(s.conversion.raw_to_scaled(raw, False), lo), hi)
    return draw(st.floats(lo, hi))


def _cantools_frame(message, values):
    """The frame as cantools packs it, the E2E CRC written into byte 0 (protected frames)."""
    data = bytearray(message.encode(values, strict=True))
    if message.name in _PROTECTED:
        data[0] = e2e_crc(message.frame_id, data)
    return bytes(data)


@settings(max_examples=600, deadline=None)
@given(data=st.data())
def test_built_frames_and_read_values_are_cantools_on_every_message(data):
    message = data.draw(st.sampled_from(_DB.messages))
    values = {s.name: _value(data.draw, s) for s in message.signals}
    if message.name in _PROTECTED:
        values[_PROTECTED[message.name]] = 0
    expected = _cantools_frame(message, values)
    theirs = message.decode(expected, decode_choices=False)
    for proto in (FAST, REFERENCE):
        codec = proto._codecs[message.frame_id]
        assert codec.native is (proto is FAST)
        msg = codec.frame(**values)
        assert (msg.arbitration_id, bytes(msg.data), msg.dlc) == (message.frame_id, expected,
                                                                    message.length)
        order = data.draw(st.permutations([s.name for s in message.signals]))
        assert proto.reader(message.name, order)(msg) == tuple(theirs[n] for n in order)


@settings(max_examples=400, deadline=None)
@given(data=st.data())
def test_readers_reject_what_decode_rejects_with_the_same_kind(data):
    """Any payload, any length, flags: the reader of a frame's ID accepts what
    Protocol.decode accepts (same values) and raises FrameError of the same kind otherwise."""
    message = data.draw(st.sampled_from(_DB.messages))
    length = data.draw(st.sampled_from([message.length, message.length - 1, 8]))
    payload = data.draw(st.binary(min_size=max(length, 0), max_size=max(length, 0)))
    if message.name in _PROTECTED and data.draw(st.booleans()):
        payload = bytes([e2e_crc(message.frame_id, payload)]) + payload[1:] if payload else payload
    msg = can.Message(arbitration_id=message.frame_id, data=payload, is_extended_id=False)
    names = [s.name for s in message.signals]
    for proto in (FAST, REFERENCE):
        try:
            expected = proto.decode(msg)[1]
        except FrameError as exc:
            with pytest.raises(FrameError) as err:
                proto.reader(message.name, names)(msg)
            assert err.value.kind == exc.kind
        else:
            assert proto.reader(message.name, names)(msg) == tuple(expected[n] for n in names)
    ext = can.Message(arbitration_id=message.frame_id, data=payload, is_extended_id=True)
    with pytest.raises(FrameError) as err:
        FAST.reader(message.name, names)(ext)
    assert err.value.kind == "unknown_id"


@settings(max_examples=300, deadline=None)
@given(name=st.sampled_from(sorted(_PROTECTED)), payload=st.binary(min_size=8, max_size=8))
def test_the_crc_tables_give_the_bytewise_crc(name, payload):
    frame_id = _DB.get_message_by_name(name).frame_id
    k, wide = P.e2e_crc_tables(frame_id, 8)
    packed = int.from_bytes(payload, "little")
    crc = k
    for j, table in enumerate(wide):
        crc ^= table[(packed >> (8 + 16 * j)) & 0xFFFF]
    assert crc == e2e_crc(frame_id, payload)


def test_a_built_message_has_the_fields_of_can_messages_constructor():
    built = FAST.encode_sensors(5, 1.234, 2.5, -0.0123)
    made = P.new_message(built.arbitration_id, bytearray(built.data))
    assert all(getattr(built, f) == getattr(made, f) for f in P.MESSAGE_FIELDS)
    assert type(built.data) is bytearray and built is not FAST.encode_sensors(5, 1.234, 2.5,
                                                                              -0.0123)


def test_range_errors_name_the_signal_on_both_paths():
    for proto in (FAST, REFERENCE):
        with pytest.raises(FrameError, match="Drive_RPDO1.TargetForce") as err:
            proto.encode_command(1, 0x0F, 20000.001)
        assert err.value.kind == "range"
        with pytest.raises(FrameError, match="Sensor_TPDO2.ChassisAccel"):
            proto.encode_sensors(0, float("nan"), 0.0, 0.0)


# ---------------------------------------------------------------------- whole sessions

def _bad_frames(rogue):
    """Frames the drive and the controller must count and drop."""
    good = rogue.proto.encode_command(0, 0x0F, 100.0)
    bad_crc = bytearray(good.data)
    bad_crc[0] ^= 0x55
    rnd = random.Random(len(rogue.sent))
    return [can.Message(arbitration_id=0x201, data=bad_crc, is_extended_id=False),
            can.Message(arbitration_id=0x5FF, data=bytes(8), is_extended_id=False),
            can.Message(arbitration_id=0x281, data=bytes(rnd.randrange(256) for _ in range(6)),
                        is_extended_id=False)]


def _files(session):
    """bus.log, the signal tables without the wall-clock column, the summary without wall
    times and paths."""
    d = session.log_dir
    out = {"bus.log": (d / "bus.log").read_bytes(),
           "signals_plant.csv": (d / "signals_plant.csv").read_bytes()}
    lines = (d / "signals_controller.csv").read_text().splitlines()
    wall = lines[0].split(",").index("reply_ms")
    out["signals_controller.csv"] = [[x for i, x in enumerate(line.split(",")) if i != wall]
                                     for line in lines]
    summary = json.loads((d / "summary.json").read_text())
    # fast_cycle_ticks: how many ticks the lockstep fast path ran (it does not run cantools')
    for key in ("started", "wall_time_s", "ticks_per_s", "timing", "fast_cycle_ticks"):
        summary.pop(key)
    summary["config"].pop("log_dir", None)
    out["summary.json"] = summary
    return out


@pytest.mark.parametrize("case", ["velocity", "state_space_with_losses_and_bad_frames"])
def test_a_session_through_the_generated_codecs_writes_the_files_of_the_cantools_path(
        make_session, case):
    runs = []
    for reference in (False, True):
        kw = {}
        if case == "velocity":
            kw.update(duration=0.8)
        else:
            rogue = Rogue("local:frame-path", {s: _bad_frames for s in range(60, 500, 45)})
            kw.update(duration=0.6, bus="local:frame-path", on_cycle=rogue,
                      drop_sensor=lambda k: k % 41 == 7,
                      controller=qcar.controllers.parse_controller_spec(
                          "rig/controllers/example_ss.toml"))
        session = make_session(reference_frames=reference, **kw)
        try:
            summary = session.run()
        finally:
            if case != "velocity":
                rogue.close()
        assert summary["ended"] == "completed", summary["faults"]
        assert {c.native for c in session.protocol._codecs.values()} == {not reference}
        runs.append(_files(session))
        if case != "velocity":
            assert sum(summary["fault_counts"]["commands_rejected"].values()) > 0
            assert summary["fault_counts"]["sensor_frames_lost"] > 0
    fast, ref = runs
    assert fast["bus.log"].count(b"\n") > 2000
    for name in fast:
        assert fast[name] == ref[name], name


_NEGATIVE_SCALE = '''VERSION ""
BS_:
BU_: A
BO_ 300 Flipped: 2 A
 SG_ Down : 0|8@1- (-0.5,0) [-63.5|64] "" A
 SG_ Up : 8|8@1+ (0.25,-10) [-10|53.75] "" A
'''


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_negative_scales_and_offsets_decode_to_cantools_numbers_sign_of_zero_included(data):
    """r * scale is -0.0 for r = 0 and a negative scale: the generated reader must give what
    cantools gives (its r * scale + offset), bit for bit."""
    message = cantools.database.load_string(_NEGATIVE_SCALE, strict=True).messages[0]
    codec = P.FrameCodec(message)
    assert codec.native
    payload = data.draw(st.sampled_from([bytes(2), bytes([0, 40])])
                        | st.binary(min_size=2, max_size=2))
    msg = can.Message(arbitration_id=300, data=payload, is_extended_id=False)
    theirs = message.decode(payload, decode_choices=False)
    names = ("Down", "Up")
    if all(s.minimum <= theirs[s.name] <= s.maximum for s in message.signals):
        ours = codec.reader(names)(msg)
        assert [math.copysign(1, v) for v in ours] == [math.copysign(1, theirs[n]) for n in names]
        assert ours == tuple(theirs[n] for n in names)
    else:
        with pytest.raises(FrameError):
            codec.reader(names)(msg)
