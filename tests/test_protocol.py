"""Codecs, key expressions, the state receiver and the in-memory transport (no network)."""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest

from server.protocol import (
    ALIVE_ALL,
    ALL_JOINTS,
    STATE_HEADER_SIZE,
    AckMessage,
    AckStatus,
    BatchFlag,
    Command,
    CommandType,
    DeviceInfo,
    DeviceKind,
    JointInfo,
    ProtocolError,
    RefusalReason,
    RunState,
    SafetyFlag,
    StateBatch,
    ack_key,
    alive_key,
    command_key,
    decode_ack,
    decode_command,
    decode_command_header,
    decode_event,
    decode_info,
    decode_state_batch,
    empty_samples,
    encode_ack,
    encode_command,
    encode_event,
    encode_info,
    encode_state_batch,
    info_key,
    message_type,
    new_opaque_id,
    parse_alive_key,
    parse_device_key,
    sample_size,
    session_events_key,
    setpoint_values,
    split_setpoint,
    state_key,
    validate_id,
)
from server.receiver import ReceiverEvent, StateReceiver
from server.transport import InMemoryTransport, fetch_device_info, zenoh_config

# A NaN with a payload: survives only if the codec copies bits instead of converting floats.
ODD_NAN = struct.unpack("<d", struct.pack("<Q", 0x7FF8_0000_0000_0123))[0]


def make_batch(
    kind: str = "knee_ankle", n: int = 10, start: int = 0, n_sensors: int = 0, seed: int = 0,
    flags: int = 0,
) -> StateBatch:
    rng = np.random.default_rng(seed)
    s = empty_samples(kind, n, n_sensors)
    s["seq"] = np.arange(start, start + n, dtype=np.uint64)
    s["t"] = s["seq"] / 1000.0
    s["safety"] = rng.integers(0, 2**32, n, dtype=np.uint32)
    s["run_state"] = rng.integers(0, 4, n, dtype=np.uint32)
    for name in s.dtype["joints"].base.names:
        s["joints"][name] = rng.normal(size=s["joints"][name].shape)
    s["sensors"] = rng.normal(size=s["sensors"].shape)
    if n_sensors:
        s["sensors"][0, 0] = ODD_NAN
    s["joints"]["human_torque"][0, 0] = ODD_NAN
    return StateBatch(DeviceKind.parse(kind), s, flags)


def samples_of(payload: bytes) -> np.ndarray:
    return decode_state_batch(payload).samples


# --------------------------------------------------------------------------- keys


def test_keys_and_ids():
    assert state_key("ka-1") == "exotwin/device/ka-1/state"
    assert command_key("ka-1") == "exotwin/device/ka-1/command"
    assert ack_key("ka-1") == "exotwin/device/ka-1/ack"
    assert info_key("ka-1") == "exotwin/device/ka-1/info"
    assert alive_key("ka-1") == "exotwin/alive/ka-1"
    assert session_events_key("s_42") == "exotwin/session/s_42/events"
    assert parse_alive_key("exotwin/alive/ka-1") == "ka-1"
    assert parse_device_key("exotwin/device/ka-1/state") == ("ka-1", "state")
    assert ALIVE_ALL == "exotwin/alive/*"
    new = new_opaque_id("ka")
    assert validate_id(new) == new and new.startswith("ka-")
    for bad in ("", "a/b", "*", "**", "a b", "x" * 65, "ünï", "$*", "a?b", "a#b"):
        with pytest.raises(ProtocolError, match="invalid"):
            state_key(bad)
    with pytest.raises(ProtocolError, match="not a liveliness key"):
        parse_alive_key("exotwin/device/ka-1/state")
    with pytest.raises(ProtocolError, match="unknown device channel"):
        parse_device_key("exotwin/device/ka-1/other")


# --------------------------------------------------------------------------- state batches


@pytest.mark.parametrize(
    "kind,n_sensors", [("knee_ankle", 0), ("sit_to_stand", 3), ("elbow", 1), ("elbow", 0)]
)
def test_state_batch_round_trip_is_bit_identical(kind, n_sensors):
    batch = make_batch(kind, n=10, start=2**40, n_sensors=n_sensors, flags=BatchFlag.STREAM_START)
    payload = encode_state_batch(batch)
    joints = len(DeviceKind.parse(kind).joints)
    assert len(payload) == STATE_HEADER_SIZE + 10 * sample_size(joints, n_sensors)
    decoded = decode_state_batch(payload)
    assert decoded.kind == DeviceKind.parse(kind)
    assert decoded.flags == BatchFlag.STREAM_START
    assert decoded.samples.tobytes() == batch.samples.tobytes()  # bits, NaN payloads included
    assert encode_state_batch(decoded) == payload
    assert struct.pack("<d", decoded.samples["joints"]["human_torque"][0, 0]) == struct.pack(
        "<d", ODD_NAN
    )


def test_state_layout_matches_the_document():
    """Build a sit_to_stand batch byte by byte from docs/device-protocol.md §4."""
    j, s, n = 3, 2, 2
    payload = struct.pack("<4sHBBBBHI", b"EXOT", 1, 1, 2, j, s, n, 1)
    for i in range(n):
        payload += struct.pack("<QdII", 7 + i, 0.007 + i / 1000, 0b101, 1)
        for joint in range(j):
            base = 10 * joint + i
            payload += struct.pack("<6d", base + 0.1, base + 0.2, base + 0.3, base + 0.4,
                                   math.nan, base + 0.6)
        payload += struct.pack("<2d", 24.0, math.nan)
    batch = decode_state_batch(payload)
    assert batch.kind == DeviceKind.SIT_TO_STAND and batch.flags == BatchFlag.STREAM_START
    smp = batch.samples
    assert list(smp["seq"]) == [7, 8]
    assert smp["safety"][0] == SafetyFlag.ESTOP | SafetyFlag.TORQUE_CAP
    assert smp["run_state"][1] == RunState.RUNNING
    assert smp["joints"]["angle"][1, 2] == 21.1
    assert smp["joints"]["motor_command"][0, 1] == 10.6
    assert math.isnan(smp["joints"]["human_torque"][0, 0])
    assert smp["sensors"][1, 0] == 24.0 and math.isnan(smp["sensors"][1, 1])
    assert encode_state_batch(batch) == payload


def _patch(payload: bytes, offset: int, fmt: str, value) -> bytes:
    out = bytearray(payload)
    struct.pack_into(fmt, out, offset, value)
    return bytes(out)


GOOD = encode_state_batch(make_batch("knee_ankle", n=10, n_sensors=1))
STRIDE = sample_size(2, 1)
ANGLE0 = STATE_HEADER_SIZE + 24  # joint 0 angle of sample 0


@pytest.mark.parametrize(
    "payload,reason",
    [
        (b"", "truncated payload"),
        (GOOD[:7], "truncated payload"),
        (GOOD[:12], "truncated state header"),
        (b"EXOX" + GOOD[4:], "wrong magic"),
        (_patch(GOOD, 4, "<H", 2), "unknown protocol version 2"),
        (_patch(GOOD, 6, "<B", 2), "expected a STATE_BATCH message, got COMMAND"),
        (_patch(GOOD, 6, "<B", 9), "unknown message type 9"),
        (_patch(GOOD, 7, "<B", 7), "unknown device kind 7"),
        (_patch(GOOD, 8, "<B", 3), "header says 3 joints, a knee_ankle device has 2"),
        (_patch(GOOD, 9, "<B", 200), "sensor channels"),
        (_patch(GOOD, 10, "<H", 0), "header says 0 samples"),
        (_patch(GOOD, 10, "<H", 11), "size mismatch"),
        (_patch(GOOD, 9, "<B", 2), "size mismatch"),
        (GOOD[:-1], "size mismatch"),
        (GOOD + b"\0", "size mismatch"),
        (GOOD[: STATE_HEADER_SIZE + 3 * STRIDE], "size mismatch"),
        (_patch(GOOD, ANGLE0, "<d", math.nan), "joint 0: angle is nan, must be finite"),
        (_patch(GOOD, ANGLE0 + STRIDE + 8, "<d", math.inf), "seq 1\\) joint 0: velocity"),
        (_patch(GOOD, ANGLE0 + 48 + 40, "<d", -math.inf), "joint 1: motor_command"),
        (_patch(GOOD, STATE_HEADER_SIZE + 8, "<d", math.nan), "device time is not finite"),
        (_patch(GOOD, ANGLE0 + 32, "<d", math.inf), "human_torque is infinite"),
        (_patch(GOOD, ANGLE0 + 96, "<d", math.inf), "sensor value is infinite"),
        (_patch(GOOD, STATE_HEADER_SIZE + 20, "<I", 9), "unknown run state 9"),
        ("EXOT", "payload must be bytes"),
    ],
)
def test_malformed_state_batches_raise_protocol_error(payload, reason):
    with pytest.raises(ProtocolError, match=reason):
        decode_state_batch(payload)


def test_protocol_error_is_a_value_error():
    assert issubclass(ProtocolError, ValueError)


def test_random_corruption_never_raises_anything_but_protocol_error():
    rng = np.random.default_rng(1)
    good = encode_state_batch(make_batch("sit_to_stand", n=10, n_sensors=2))
    decoded = 0
    for _ in range(3000):
        buf = bytearray(good)
        action = rng.integers(3)
        if action == 0:
            buf = buf[: rng.integers(len(buf))]
        elif action == 1:
            for _ in range(rng.integers(1, 4)):
                buf[rng.integers(len(buf))] = rng.integers(256)
        else:
            buf += bytes(rng.integers(0, 256, rng.integers(1, 64), dtype=np.uint8))
        try:
            decode_state_batch(bytes(buf))
            decoded += 1
        except ProtocolError:
            pass
    assert decoded > 0  # flips inside plain values are legal; all else is refused cleanly


def test_encoder_refuses_what_the_decoder_refuses():
    batch = make_batch("elbow", n=3)
    batch.samples["joints"]["setpoint"][1, 0] = math.nan
    with pytest.raises(ProtocolError, match="setpoint is nan"):
        encode_state_batch(batch)
    wrong = StateBatch(DeviceKind.KNEE_ANKLE, make_batch("elbow").samples)
    with pytest.raises(ProtocolError, match="knee_ankle has 2 joints"):
        encode_state_batch(wrong)
    with pytest.raises(ProtocolError, match="sample dtype"):
        encode_state_batch(StateBatch(DeviceKind.ELBOW, np.zeros(3)))
    with pytest.raises(ProtocolError, match="1..4096 samples"):
        encode_state_batch(StateBatch(DeviceKind.ELBOW, empty_samples("elbow", 0)))


# --------------------------------------------------------------------------- commands and acks


COMMANDS = [
    Command(1, CommandType.SETPOINT, 0, (1.2, -0.1)),
    Command(2, CommandType.SETPOINT, ALL_JOINTS, (1.0, 0.0, 1.1, 0.0, 0.2, 0.0)),
    Command(13, CommandType.SETPOINT, 0, (1.2, -0.1, 12345.0)),  # stamped
    Command(14, CommandType.SETPOINT, ALL_JOINTS, (1.0, 0.0, 1.1, 0.5, 2.0**53)),
    Command(3, CommandType.SET_ASSIST_GAIN, 1, (0.7,)),
    Command(4, CommandType.SET_RANGE_OF_MOTION, ALL_JOINTS, (0.8, 1.5)),
    Command(5, CommandType.START),
    Command(6, CommandType.PAUSE),
    Command(7, CommandType.STOP),
    Command(8, CommandType.EMERGENCY_STOP),
    Command(2**64 - 1, CommandType.CLEAR_EMERGENCY_STOP),
    Command(10, CommandType.PATIENT_CUE, ALL_JOINTS, (1.0, 0.1, 2.0, 3.0)),  # one joint
    Command(11, CommandType.PATIENT_CUE, ALL_JOINTS, (1.0, 0.1, 0.0, 3.0, 1.0)),  # relaxed
    Command(12, CommandType.PATIENT_CUE, ALL_JOINTS, (1.0, 0.1, -0.5, 3.0, 2.0)),  # maximal
]


@pytest.mark.parametrize("cmd", COMMANDS, ids=lambda c: c.type.name)
def test_command_round_trip(cmd):
    payload = encode_command(cmd)
    assert len(payload) == 24 + 8 * len(cmd.values)
    assert message_type(payload).name == "COMMAND"
    assert decode_command(payload) == cmd
    assert encode_command(decode_command(payload)) == payload
    assert decode_command_header(payload) == (cmd.seq, int(cmd.type))


def test_a_setpoint_s_stamp_is_its_last_value_and_optional():
    """§5.1: an odd number of SETPOINT values ends with the stamp, the seq of the first
    sample the reference is valid for; a u64 seq round-trips exactly up to 2^53."""
    stamped = setpoint_values([1.0, 1.1], [0.0, 0.5], 2**53)
    assert stamped == (1.0, 0.0, 1.1, 0.5, 2.0**53)
    cmd = decode_command(encode_command(Command(1, CommandType.SETPOINT, ALL_JOINTS, stamped)))
    assert split_setpoint(cmd) == ([(1.0, 0.0), (1.1, 0.5)], 2**53)
    plain = Command(2, CommandType.SETPOINT, ALL_JOINTS, setpoint_values([1.0], [0.2]))
    assert split_setpoint(plain) == ([(1.0, 0.2)], None)
    one = Command(3, CommandType.SETPOINT, 0, (0.4, 0.1, 7.0))
    assert split_setpoint(decode_command(encode_command(one))) == ([(0.4, 0.1)], 7)
    payload = struct.pack("<4sHBBQBBBBI3d", b"EXOT", 1, 2, 0, 3, 1, 0, 3, 0, 0, 0.4, 0.1, 7.0)
    assert decode_command(payload) == one


def test_command_layout_matches_the_document():
    payload = struct.pack("<4sHBBQBBBBI2d", b"EXOT", 1, 2, 0, 99, 3, 1, 2, 0, 0, 0.8, 1.4)
    assert decode_command(payload) == Command(99, CommandType.SET_RANGE_OF_MOTION, 1, (0.8, 1.4))


CMD = encode_command(Command(9, CommandType.SETPOINT, 0, (1.0, 0.0)))


@pytest.mark.parametrize(
    "payload,reason",
    [
        (CMD[:20], "truncated command"),
        (CMD[:-1], "size mismatch"),
        (CMD + b"\0" * 8, "size mismatch"),
        (_patch(CMD, 16, "<B", 42), "unknown command type 42"),
        (_patch(CMD, 24, "<d", math.nan), "value 0 is nan"),
        (_patch(CMD, 6, "<B", 1), "expected a COMMAND message, got STATE_BATCH"),
        (CMD[:7], "truncated payload"),
        (b"EXOX" + CMD[4:], "wrong magic"),
    ],
)
def test_malformed_commands_raise_protocol_error(payload, reason):
    with pytest.raises(ProtocolError, match=reason):
        decode_command(payload)


@pytest.mark.parametrize(
    "cmd,reason",
    [
        (Command(1, CommandType.SETPOINT, 0, (1.0,)), "needs 2 values, or 3 with the stamp"),
        (Command(1, CommandType.SETPOINT, 0, (1.0, 0.0, 5.0, 1.0)), "got 4"),
        (Command(1, CommandType.SETPOINT, ALL_JOINTS, (1.0,)), "pairs"),
        # the stamp is a sample seq: an integer, exact in an f64 up to 2^53
        (Command(1, CommandType.SETPOINT, ALL_JOINTS, (1.0, 0.0, 10.5)), "stamp 10.5 is not"),
        (Command(1, CommandType.SETPOINT, 0, (1.0, 0.0, -1.0)), "stamp -1.0 is not"),
        (Command(1, CommandType.SETPOINT, 0, (1.0, 0.0, 2.0**53 + 2)), "integer 0..2\\^53"),
        (Command(1, CommandType.SET_ASSIST_GAIN, 0, ()), "needs 1 values"),
        (Command(1, CommandType.SET_RANGE_OF_MOTION, 0, (1.5, 0.8)), "min 1.5 > max 0.8"),
        (Command(1, CommandType.START, 0), "whole device"),
        (Command(1, CommandType.STOP, ALL_JOINTS, (1.0,)), "needs 0 values"),
        (Command(-1, CommandType.STOP), "outside u64"),
        (Command(1, CommandType.SET_ASSIST_GAIN, 0, (math.inf,)), "must be finite"),
        (Command(1, CommandType.PATIENT_CUE, ALL_JOINTS, (1.0, 0.1, 0.0, 3.0, 1.0, 0.0)),
         "optionally the effort, got 6 values"),
    ],
)
def test_invalid_commands_are_refused_by_the_encoder(cmd, reason):
    with pytest.raises(ProtocolError, match=reason):
        encode_command(cmd)


ACKS = [
    AckMessage(1, CommandType.START, AckStatus.ACCEPTED, 1.234),
    AckMessage(2, CommandType.SETPOINT, AckStatus.REFUSED, 2.5, RefusalReason.ESTOP_ACTIVE,
        "emergency stop latched"),
    AckMessage(3, 200, AckStatus.REFUSED, 0.0, RefusalReason.UNKNOWN_COMMAND, "unknown type 200 ✗"),
]


@pytest.mark.parametrize("ack", ACKS, ids=lambda a: str(a.seq))
def test_ack_round_trip(ack):
    payload = encode_ack(ack)
    assert decode_ack(payload) == ack
    assert encode_ack(decode_ack(payload)) == payload
    assert decode_ack(payload).accepted == (ack.status == AckStatus.ACCEPTED)


def test_ack_layout_matches_the_document():
    text = b"out of range"
    payload = struct.pack("<4sHBBQdBBHHH", b"EXOT", 1, 3, 0, 5, 0.25, 1, 1, 3, len(text), 0)
    ack = decode_ack(payload + text)
    assert ack == AckMessage(5, CommandType.SETPOINT, AckStatus.REFUSED, 0.25,
                      RefusalReason.OUT_OF_RANGE, "out of range")


ACK = encode_ack(ACKS[1])


@pytest.mark.parametrize(
    "payload,reason",
    [
        (ACK[:31], "truncated ack"),
        (ACK[:-1], "size mismatch"),
        (ACK[:32] + b"\xff" * (len(ACK) - 32), "not valid UTF-8"),
        (_patch(ACK, 16, "<d", math.nan), "device time is nan"),
        (_patch(ACK, 24, "<B", 7), "AckStatus"),
        (_patch(ACK, 26, "<H", 999), "RefusalReason"),
        (_patch(ACK, 26, "<H", 0), "refused ack needs a reason"),
        (_patch(_patch(ACK, 24, "<B", 0), 26, "<H", 4), "accepted ack carries refusal"),
        (_patch(ACK, 4, "<H", 0), "unknown protocol version 0"),
    ],
)
def test_malformed_acks_raise_protocol_error(payload, reason):
    with pytest.raises(ProtocolError, match=reason):
        decode_ack(payload)


# --------------------------------------------------------------------------- info and events


def make_info(device_id: str = "ka-1") -> DeviceInfo:
    return DeviceInfo(
        device_id=device_id,
        kind=DeviceKind.KNEE_ANKLE,
        joints=(
            JointInfo("ankle", 0.785, 1.571, "N", 40.0),
            JointInfo("knee", 0.785, 1.571, "N"),
        ),
        control_rate_hz=1000.0,
        batch_size=10,
        model_parameters={"m1": 3.5, "l1": 0.43},
        sensors=("spring_deflection_ankle_m",),
    )


def test_info_round_trip():
    info = make_info()
    assert decode_info(encode_info(info)) == info
    doc = json.loads(encode_info(info))
    assert doc["kind"] == "knee_ankle" and doc["protocol_version"] == 1
    assert doc["joints"][0] == {"name": "ankle", "min_rad": 0.785, "max_rad": 1.571,
                                "motor_command_unit": "N", "max_torque_nm": 40.0}


def _info_doc(**changes) -> bytes:
    doc = json.loads(encode_info(make_info()))
    doc.update(changes)
    return json.dumps(doc).encode()


@pytest.mark.parametrize(
    "payload,reason",
    [
        (b"\xff", "not UTF-8 JSON"),
        (b"{", "not UTF-8 JSON"),
        (b"[]", "JSON object"),
        (_info_doc(kind="hip"), "unknown device kind"),
        (_info_doc(protocol_version=2), "protocol version 2"),
        (_info_doc(device_id="a/b"), "invalid device id"),
        (_info_doc(joints=[]), "joints must be"),
        (_info_doc(joints="ankle"), "malformed field"),
        (_info_doc(control_rate_hz=0), "control rate"),
        (_info_doc(model_parameters={"m1": "heavy"}), "not a finite number"),
        (b'{"kind": "elbow"}', "lacks field"),
        (encode_info(make_info()).replace(b"0.785", b"NaN", 1), "limits"),
        (encode_info(make_info()).replace(b'"N"', b'"A"', 1), "motor command unit"),
    ],
)
def test_malformed_info_raises_protocol_error(payload, reason):
    with pytest.raises(ProtocolError, match=reason):
        decode_info(payload)


def test_events():
    event = {"type": "phase", "t": 1.5, "phase": "isometric"}
    assert decode_event(encode_event(event)) == event
    with pytest.raises(ProtocolError):
        encode_event({"t": 1.0})
    with pytest.raises(ProtocolError):
        encode_event({"type": "x", "t": math.nan})
    with pytest.raises(ProtocolError):
        decode_event(b'{"type": 1, "t": 0}')


# --------------------------------------------------------------------------- receiver


class Recorder:
    def __init__(self, timeout_s: float = 0.1) -> None:
        self.samples: list[int] = []
        self.events: list[ReceiverEvent] = []
        self.rx = StateReceiver(
            "ka-1", self.sink, on_event=self.events.append, timeout_s=timeout_s, now=0.0
        )

    def sink(self, batch: StateBatch) -> None:
        self.samples.extend(int(s) for s in batch.samples["seq"])

    def feed(self, start: int, n: int = 10, now: float = 0.0, flags: int = 0, seqs=None):
        batch = make_batch("knee_ankle", n=n, start=start, flags=flags)
        if seqs is not None:
            batch = make_batch("knee_ankle", n=len(seqs), flags=flags)
            batch.samples["seq"] = seqs
        return self.rx.feed(batch, now=now)

    def kinds(self) -> list[str]:
        return [e.kind for e in self.events]


def test_receiver_accepts_a_contiguous_stream_from_any_start():
    r = Recorder()
    for k in range(5):
        assert r.feed(5000 + 10 * k, now=0.01 * k) == []
    assert r.samples == list(range(5000, 5050))
    assert r.rx.stats.samples == 50 and r.rx.stats.gaps == 0 and r.rx.stats.batches == 5
    assert r.rx.next_seq == 5050


def test_receiver_reports_a_gap_with_its_range():
    r = Recorder()
    r.feed(0)
    (event,) = r.feed(15)  # 10..14 never arrived
    assert event.kind == "gap" and (event.first_seq, event.last_seq, event.count) == (10, 14, 5)
    assert "seq 10..14" in event.message
    assert r.samples == list(range(10)) + list(range(15, 25))
    assert r.rx.stats.gaps == 1 and r.rx.stats.missing == 5
    # a gap inside one batch
    (event,) = r.feed(0, seqs=[25, 26, 30, 31])
    assert (event.first_seq, event.last_seq) == (27, 29)
    assert r.rx.stats.gaps == 2 and r.rx.stats.missing == 8


def test_receiver_drops_duplicates_and_reports_each_incident_once():
    r = Recorder()
    r.feed(0)
    r.feed(10)
    (event,) = r.feed(0)  # the first batch again
    assert event.kind == "duplicate"
    assert (event.first_seq, event.last_seq, event.count) == (0, 9, 10)
    assert "already received" in event.message
    assert r.feed(10) == []  # the same incident continues: counted, not re-reported
    assert r.rx.stats.duplicates == 20
    r.feed(20)  # the stream resumes; the incident is over
    (event,) = r.feed(20)
    assert event.kind == "duplicate" and event.first_seq == 20
    assert r.samples == list(range(30))
    assert r.kinds() == ["duplicate", "duplicate"]


def test_receiver_drops_late_samples_as_out_of_order():
    r = Recorder()
    r.feed(0)
    r.feed(20)  # gap 10..19
    (event,) = r.feed(10)  # the missing batch arrives late
    assert event.kind == "out_of_order" and (event.first_seq, event.last_seq) == (10, 19)
    assert "arrived after later samples" in event.message
    assert r.samples == list(range(10)) + list(range(20, 30))  # never reordered
    assert r.rx.stats.out_of_order == 10 and r.rx.stats.duplicates == 0
    # a swapped pair inside one batch: 31 before 30
    events = r.feed(0, seqs=[31, 30, 32])
    assert [e.kind for e in events] == ["gap", "out_of_order"]
    assert r.samples[-2:] == [31, 32]


def test_receiver_resets_on_stream_start():
    r = Recorder()
    r.feed(1000)
    (event,) = r.feed(0, flags=BatchFlag.STREAM_START)
    assert event.kind == "restart" and "restarted" in event.message
    assert r.feed(10) == []
    assert r.samples == list(range(1000, 1010)) + list(range(20))
    assert r.rx.stats.restarts == 1


def test_receiver_detects_a_silent_device_once():
    r = Recorder(timeout_s=0.1)
    assert r.rx.check(0.05) is None  # never heard of yet, but not for long
    lost = r.rx.check(0.1)
    assert lost is not None and lost.kind == "lost" and "no state for 100 ms" in lost.message
    assert r.rx.check(0.2) is None and r.rx.is_lost
    (resumed,) = r.feed(0, now=0.3)
    assert resumed.kind == "resumed" and not r.rx.is_lost
    assert r.rx.check(0.35) is None
    assert r.rx.check(0.401).kind == "lost"  # silent again
    assert r.rx.stats.lost == 2
    assert r.kinds() == ["lost", "resumed", "lost"]


def test_receiver_timeout_is_configurable():
    r = Recorder(timeout_s=2.0)
    r.feed(0, now=0.0)
    assert r.rx.check(1.9) is None
    assert r.rx.check(2.0).kind == "lost"
    with pytest.raises(ValueError):
        StateReceiver("x", lambda b: None, timeout_s=0)


def test_receiver_turns_malformed_payloads_into_events():
    r = Recorder()
    (event,) = r.rx.feed_payload(b"EXOTgarbage", now=0.0)
    assert event.kind == "malformed" and "dropped payload" in event.message
    assert r.rx.feed_payload(encode_state_batch(make_batch(start=0)), now=0.0) == []
    assert r.rx.stats.malformed == 1 and r.rx.stats.samples == 10


# --------------------------------------------------------------------------- in-memory transport


def test_in_memory_transport_pub_sub_is_synchronous_and_matches_wildcards():
    t = InMemoryTransport()
    seen: list[tuple[str, bytes]] = []
    h = t.subscribe("exotwin/device/*/state", lambda k, p: seen.append((k, p)))
    t.publish(state_key("a"), b"1")
    t.publish(command_key("a"), b"x")
    assert seen == [("exotwin/device/a/state", b"1")]  # delivered before publish returned
    h.close()
    t.publish(state_key("a"), b"2")
    assert len(seen) == 1


def test_in_memory_device_round_trip():
    """A device and a server wired through one InMemoryTransport, as headless replay does."""
    t = InMemoryTransport()
    info = make_info("ka-7")
    alive: list[tuple[str, bool]] = []
    acks: list[AckMessage] = []

    def on_command(key: str, payload: bytes) -> None:
        cmd = decode_command(payload)
        t.publish(ack_key("ka-7"),
                  encode_ack(AckMessage(cmd.seq, cmd.type, AckStatus.ACCEPTED, 0.5)))

    device = [
        t.declare_queryable(info_key("ka-7"), lambda selector: encode_info(info)),
        t.subscribe(command_key("ka-7"), on_command),
    ]
    token = t.declare_token(alive_key("ka-7"))
    t.subscribe_liveliness(ALIVE_ALL, lambda k, a: alive.append((k, a)))  # history
    t.subscribe(ack_key("ka-7"), lambda k, p: acks.append(decode_ack(p)))
    assert alive == [("exotwin/alive/ka-7", True)]
    assert fetch_device_info(t, "ka-7") == info
    t.publish(command_key("ka-7"), encode_command(Command(1, CommandType.START)))
    assert [a.seq for a in acks] == [1]  # nested publish delivered depth-first
    token.close()
    assert alive[-1] == ("exotwin/alive/ka-7", False)
    for h in device:
        h.close()
    with pytest.raises(ProtocolError, match="did not answer"):
        fetch_device_info(t, "ka-7")


# --------------------------------------------------------------------------- zenoh config


def _get(conf, path: str):
    return json.loads(conf.get_json(path))  # get_json returns JSON text


def test_zenoh_config_is_loopback_only_by_default():
    conf = zenoh_config(listen=["tcp/127.0.0.1:7999"], connect=["tcp/[::1]:7998"])
    assert _get(conf, "mode") == "peer"
    assert _get(conf, "listen/endpoints") == ["tcp/127.0.0.1:7999"]
    assert _get(conf, "connect/endpoints") == ["tcp/[::1]:7998"]
    assert _get(conf, "scouting/multicast/enabled") is False
    assert _get(zenoh_config(mode="router"), "listen/endpoints") == []  # not tcp/[::]:7447
    with pytest.raises(ValueError, match="allow_remote"):
        zenoh_config(listen=["tcp/0.0.0.0:7447"])
    with pytest.raises(ValueError, match="allow_remote"):
        zenoh_config(connect=["tls/router.example.org:7447"], mode="client")
    remote = zenoh_config(
        connect=["tls/router.example.org:7447"], mode="client", allow_remote=True,
        extra={"transport/link/tls/root_ca_certificate": '"/etc/exotwin/ca.pem"'},
    )
    assert _get(remote, "transport/link/tls/root_ca_certificate") == "/etc/exotwin/ca.pem"
    with pytest.raises(ValueError, match="client"):
        zenoh_config(listen=["tcp/127.0.0.1:1"], connect=["tcp/127.0.0.1:2"], mode="client")
    with pytest.raises(ValueError, match="mode"):
        zenoh_config(mode="server")  # type: ignore[arg-type]
