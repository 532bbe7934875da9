"""The device protocol: key expressions and payload codecs (docs/device-protocol.md).

Everything here is pure (no Zenoh session, no clock) so that the same codecs serve the
live Zenoh path, the in-memory transport of headless replay, and recorded sessions.
The byte layouts are the contract with C devices: change them only together with
PROTOCOL_VERSION and the document.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import re
import secrets
import struct
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from typing import Any

import numpy as np

from fmus.devices import DEVICES, device
from sessions.device_interface import JOINT_FIELDS, RunState, SafetyFlag  # noqa: F401 (wire vocabulary)

PROTOCOL_VERSION = 1
MAGIC = b"EXOT"

ROOT = "exotwin"
ALIVE_ALL = f"{ROOT}/alive/*"
STATE_ALL = f"{ROOT}/device/*/state"
ACK_ALL = f"{ROOT}/device/*/ack"

# Upper bounds keep a corrupted header from making us allocate or loop over nonsense;
# they are far above anything a real device sends (10 samples per batch at 1 kHz).
MAX_SAMPLES_PER_BATCH = 4096
MAX_SENSORS = 64
MAX_COMMAND_VALUES = 32
MAX_ACK_TEXT_BYTES = 1024
# A SETPOINT's stamp is a u64 sample seq carried in an f64 value: exact up to 2^53 (at
# 1 kHz, 285 000 years of ticks), so larger ones are refused rather than rounded.
MAX_SETPOINT_STAMP = 2**53

ALL_JOINTS = 0xFF


class ProtocolError(ValueError):
    """A payload or key that does not follow the device protocol; the message says why."""


class MessageType(IntEnum):
    STATE_BATCH = 1
    COMMAND = 2
    ACK = 3


class _DeviceKindCodes(IntEnum):
    """The state batch's device-kind byte; the members come from the registry."""

    @property
    def label(self) -> str:
        return self.name.lower()

    @property
    def joints(self) -> tuple[str, ...]:
        return device(self.label).joints

    @classmethod
    def parse(cls, value: DeviceKind | str | int) -> DeviceKind:
        if isinstance(value, cls):
            return value
        try:
            if isinstance(value, str):
                return cls[value.upper()]
            return cls(value)
        except (KeyError, ValueError):
            raise ProtocolError(f"unknown device kind {value!r}") from None


# One member per registry entry: DeviceKind.KNEE_ANKLE == 1, … (fmus/devices.py).
DeviceKind = _DeviceKindCodes(
    "DeviceKind", {d.kind.upper(): d.wire_code for d in DEVICES.values()}, module=__name__)


class BatchFlag(IntFlag):
    # Set on the first batch after the device (re)starts streaming, so a receiver resets its
    # sequence expectation instead of reading a restarted counter as thousands of duplicates.
    STREAM_START = 1 << 0


class CommandType(IntEnum):
    SETPOINT = 1
    SET_ASSIST_GAIN = 2
    SET_RANGE_OF_MOTION = 3
    START = 4
    PAUSE = 5
    STOP = 6
    EMERGENCY_STOP = 7
    CLEAR_EMERGENCY_STOP = 8
    SET_MODE = 9  # [mode, load_0 … load_{J−1}]: ASSIST 0, POSITION 1, TORQUE 2 (N·m loads)
    # simulated devices only: [target_j, velocity_j, push_j]·J, completed[, effort]
    PATIENT_CUE = 10


class CueEffort(IntEnum):
    """PATIENT_CUE's optional last value: what the simulated patient does with the cue."""

    FOLLOW = 0  # follow the target, pushing with push_j N·m
    RELAXED = 1  # no voluntary torque at all (a passive test)
    MAXIMAL = 2  # a maximal effort: push_j is the share (−1..1) of their maximal torque


class AckStatus(IntEnum):
    ACCEPTED = 0
    REFUSED = 1


class RefusalReason(IntEnum):
    NONE = 0
    UNKNOWN_COMMAND = 1
    BAD_JOINT = 2
    OUT_OF_RANGE = 3
    ESTOP_ACTIVE = 4
    INVALID_STATE = 5
    FAULT = 6
    MALFORMED = 7
    STALE_SEQUENCE = 8


# --------------------------------------------------------------------------- key expressions

_ID_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")


def validate_id(value: str, what: str = "id") -> str:
    """Return `value` if it is a safe opaque id (letters, digits, '_' '-', at most 64).

    The id becomes one chunk of a key expression: '/', '*', '$', '?', '#' would change
    which keys it matches, so they are refused rather than escaped.
    """
    if not isinstance(value, str) or not _ID_RE.fullmatch(value):
        raise ProtocolError(f"invalid {what} {value!r}: use 1-64 of [A-Za-z0-9_-]")
    return value


def new_opaque_id(prefix: str) -> str:
    """A random technical id such as 'ka-3f9c2a1b7d04'; never derive ids from patient data."""
    return f"{validate_id(prefix, 'prefix')}-{secrets.token_hex(6)}"


def state_key(device_id: str) -> str:
    return f"{ROOT}/device/{validate_id(device_id, 'device id')}/state"


def command_key(device_id: str) -> str:
    return f"{ROOT}/device/{validate_id(device_id, 'device id')}/command"


def ack_key(device_id: str) -> str:
    return f"{ROOT}/device/{validate_id(device_id, 'device id')}/ack"


def info_key(device_id: str) -> str:
    return f"{ROOT}/device/{validate_id(device_id, 'device id')}/info"


def alive_key(device_id: str) -> str:
    return f"{ROOT}/alive/{validate_id(device_id, 'device id')}"


def session_events_key(session_id: str) -> str:
    return f"{ROOT}/session/{validate_id(session_id, 'session id')}/events"


def parse_alive_key(key: str) -> str:
    """Device id of a liveliness key `exotwin/alive/<id>`."""
    parts = str(key).split("/")
    if len(parts) != 3 or parts[0] != ROOT or parts[1] != "alive":
        raise ProtocolError(f"not a liveliness key: {key!r}")
    return validate_id(parts[2], "device id")


def parse_device_key(key: str) -> tuple[str, str]:
    """(device id, channel) of `exotwin/device/<id>/<channel>`."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[0] != ROOT or parts[1] != "device":
        raise ProtocolError(f"not a device key: {key!r}")
    if parts[3] not in ("state", "command", "ack", "info"):
        raise ProtocolError(f"unknown device channel {parts[3]!r} in {key!r}")
    return validate_id(parts[2], "device id"), parts[3]


# --------------------------------------------------------------------------- common prefix

# magic[4], u16 version, u8 message type, u8 device kind (0 when not a state batch)
_PREFIX = struct.Struct("<4sHBB")


def _read_prefix(payload: bytes) -> tuple[int, int]:
    """Validate magic and version; returns the raw (message type, kind) bytes."""
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise ProtocolError(f"payload must be bytes, got {type(payload).__name__}")
    if len(payload) < _PREFIX.size:
        raise ProtocolError(f"truncated payload: {len(payload)} bytes, prefix needs 8")
    magic, version, mtype, kind = _PREFIX.unpack_from(payload)
    if magic != MAGIC:
        raise ProtocolError(f"wrong magic {bytes(magic)!r}, expected {MAGIC!r}")
    if version != PROTOCOL_VERSION:
        raise ProtocolError(
            f"unknown protocol version {version}, this decoder speaks {PROTOCOL_VERSION}"
        )
    return mtype, kind


def message_type(payload: bytes) -> MessageType:
    """Type of a protocol message after checking magic and version (for generic recorders)."""
    mtype, _ = _read_prefix(payload)
    try:
        return MessageType(mtype)
    except ValueError:
        raise ProtocolError(f"unknown message type {mtype}") from None


def _check_prefix(payload: bytes, expected: MessageType) -> int:
    """Validate the 8-byte prefix for one message type; returns the kind byte."""
    got = message_type(payload)
    if got != expected:
        raise ProtocolError(f"expected a {expected.name} message, got {got.name}")
    return _PREFIX.unpack_from(payload)[3]


# --------------------------------------------------------------------------- state batches

# prefix, u8 J, u8 S, u16 N, u32 batch flags  -> 16 bytes, so every f64 after it is 8-aligned
_STATE_HEADER = struct.Struct("<4sHBBBBHI")
STATE_HEADER_SIZE = _STATE_HEADER.size
SAMPLE_FIXED_SIZE = 24  # u64 seq, f64 t, u32 safety, u32 run_state

JOINT_DTYPE = np.dtype([(name, "<f8") for name in JOINT_FIELDS])

# NaN is how a device says "not measured": only for the human's torque share (estimated by
# the twin when the hardware cannot sense it) and auxiliary sensor channels.
_NAN_ALLOWED_JOINT_FIELDS = ("human_torque",)
_FINITE_JOINT_FIELDS = tuple(f for f in JOINT_FIELDS if f not in _NAN_ALLOWED_JOINT_FIELDS)


def sample_dtype(n_joints: int, n_sensors: int) -> np.dtype:
    """Structured little-endian dtype of one sample; its itemsize is the wire stride."""
    return np.dtype(
        [
            ("seq", "<u8"),
            ("t", "<f8"),
            ("safety", "<u4"),
            ("run_state", "<u4"),
            ("joints", JOINT_DTYPE, (n_joints,)),
            ("sensors", "<f8", (n_sensors,)),
        ]
    )


def sample_size(n_joints: int, n_sensors: int) -> int:
    return SAMPLE_FIXED_SIZE + 8 * (len(JOINT_FIELDS) * n_joints + n_sensors)


@dataclass
class StateBatch:
    """N consecutive control-tick samples of one device (`samples` has `sample_dtype`)."""

    kind: DeviceKind
    samples: np.ndarray
    flags: int = 0

    @property
    def n_joints(self) -> int:
        return self.samples.dtype["joints"].shape[0]

    @property
    def n_sensors(self) -> int:
        return self.samples.dtype["sensors"].shape[0]

    @property
    def seq(self) -> np.ndarray:
        return self.samples["seq"]

    def __len__(self) -> int:
        return len(self.samples)


def empty_samples(kind: DeviceKind | str, n: int, n_sensors: int = 0) -> np.ndarray:
    """Zeroed sample array for `n` ticks of a device kind, ready to fill and encode."""
    kind = DeviceKind.parse(kind)
    return np.zeros(n, dtype=sample_dtype(len(kind.joints), n_sensors))


def _check_state_values(samples: np.ndarray) -> None:
    if not np.isfinite(samples["t"]).all():
        i = int(np.flatnonzero(~np.isfinite(samples["t"]))[0])
        raise ProtocolError(f"sample {i} (seq {int(samples['seq'][i])}): device time is not finite")
    joints = samples["joints"]
    for name in _FINITE_JOINT_FIELDS:
        bad = ~np.isfinite(joints[name])
        if bad.any():
            i, j = (int(x) for x in np.argwhere(bad)[0])
            raise ProtocolError(
                f"sample {i} (seq {int(samples['seq'][i])}) joint {j}: {name} is "
                f"{float(joints[name][i, j])!r}, must be finite"
            )
    for name, values in (
        ("human_torque", joints["human_torque"]),
        ("sensor value", samples["sensors"]),
    ):
        if np.isinf(values).any():
            i = int(np.argwhere(np.isinf(values))[0][0])
            raise ProtocolError(
                f"sample {i} (seq {int(samples['seq'][i])}): {name} is infinite (NaN is allowed)"
            )
    bad_state = samples["run_state"] > max(RunState)
    if bad_state.any():
        i = int(np.flatnonzero(bad_state)[0])
        raise ProtocolError(
            f"sample {i} (seq {int(samples['seq'][i])}): unknown run state "
            f"{int(samples['run_state'][i])}"
        )


def encode_state_batch(batch: StateBatch) -> bytes:
    """Header + raw samples. Validates like the decoder so we never emit what we would refuse."""
    kind = DeviceKind.parse(batch.kind)
    samples = batch.samples
    try:
        n_joints, n_sensors = batch.n_joints, batch.n_sensors
    except (KeyError, TypeError, AttributeError):
        raise ProtocolError("samples do not have the protocol's sample dtype") from None
    if n_joints != len(kind.joints):
        raise ProtocolError(
            f"{kind.label} has {len(kind.joints)} joints, samples carry {n_joints}"
        )
    if samples.dtype != sample_dtype(n_joints, n_sensors):
        raise ProtocolError("samples do not have the protocol's sample dtype")
    if not 1 <= len(samples) <= MAX_SAMPLES_PER_BATCH:
        raise ProtocolError(f"a batch holds 1..{MAX_SAMPLES_PER_BATCH} samples, got {len(samples)}")
    if n_sensors > MAX_SENSORS:
        raise ProtocolError(f"at most {MAX_SENSORS} sensor channels, got {n_sensors}")
    _check_state_values(samples)
    header = _STATE_HEADER.pack(
        MAGIC, PROTOCOL_VERSION, MessageType.STATE_BATCH, kind, n_joints, n_sensors,
        len(samples), int(batch.flags),
    )
    return header + np.ascontiguousarray(samples).tobytes()


def decode_state_batch(payload: bytes) -> StateBatch:
    """Parse and validate a state batch; raises ProtocolError with the reason."""
    kind_code = _check_prefix(payload, MessageType.STATE_BATCH)
    if len(payload) < STATE_HEADER_SIZE:
        raise ProtocolError(
            f"truncated state header: {len(payload)} bytes, needs {STATE_HEADER_SIZE}"
        )
    _, _, _, _, n_joints, n_sensors, n, flags = _STATE_HEADER.unpack_from(payload)
    kind = DeviceKind.parse(kind_code)
    if n_joints != len(kind.joints):
        raise ProtocolError(
            f"header says {n_joints} joints, a {kind.label} device has {len(kind.joints)}"
        )
    if n_sensors > MAX_SENSORS:
        raise ProtocolError(f"header says {n_sensors} sensor channels, at most {MAX_SENSORS}")
    if not 1 <= n <= MAX_SAMPLES_PER_BATCH:
        raise ProtocolError(f"header says {n} samples, a batch holds 1..{MAX_SAMPLES_PER_BATCH}")
    stride = sample_size(n_joints, n_sensors)
    expected = STATE_HEADER_SIZE + n * stride
    if len(payload) != expected:
        raise ProtocolError(
            f"size mismatch: header (J={n_joints}, S={n_sensors}, N={n}) implies "
            f"{expected} bytes, payload has {len(payload)}"
        )
    dtype = sample_dtype(n_joints, n_sensors)
    samples = np.frombuffer(payload, dtype=dtype, count=n, offset=STATE_HEADER_SIZE).copy()
    _check_state_values(samples)
    return StateBatch(kind=kind, samples=samples, flags=flags)


# --------------------------------------------------------------------------- channel rows
# A device's samples as the runner and the store see them: float64 rows of channels
# t, safety, run_state, the joint fields joint by joint (JOINT_FIELDS), then the sensors,
# which is VirtualDevice.channels. rows_to_samples and samples_to_rows are one codec: a
# remote simulated device's rows are bit for bit those of the same device in process.


def channel_names(joints: tuple[str, ...], sensors: tuple[str, ...]) -> tuple[str, ...]:
    """The runner's channels of a device: the same order as VirtualDevice.channels."""
    per_joint = tuple(f"{j}_{f}" for j in joints for f in JOINT_FIELDS)
    return ("t", "safety", "run_state") + per_joint + tuple(sensors)


def samples_to_rows(samples: np.ndarray) -> np.ndarray:
    """Protocol samples (sample_dtype) as channel rows, the inverse of rows_to_samples.
    Returns an (N, 3 + 6·J + S) array."""
    n_joints = samples.dtype["joints"].shape[0]
    n_sensors = samples.dtype["sensors"].shape[0]
    n_fields = len(JOINT_FIELDS)
    rows = np.empty((len(samples), 3 + n_fields * n_joints + n_sensors))
    rows[:, 0] = samples["t"]
    rows[:, 1] = samples["safety"]
    rows[:, 2] = samples["run_state"]
    joints = samples["joints"]
    for f, name in enumerate(JOINT_FIELDS):
        rows[:, 3 + f:3 + n_fields * n_joints:n_fields] = joints[name]
    rows[:, 3 + n_fields * n_joints:] = samples["sensors"]
    return rows


def rows_to_samples(rows: np.ndarray, first_seq: int, n_joints: int,
                    n_sensors: int) -> np.ndarray:
    """Channel rows as protocol samples numbered from `first_seq`. The channel order after
    the first three is exactly the wire's float block, so it is one copy."""
    dtype = sample_dtype(n_joints, n_sensors)
    n_floats = len(JOINT_FIELDS) * n_joints + n_sensors
    flat = np.dtype({
        "names": ["seq", "t", "safety", "run_state", "floats"],
        "formats": ["<u8", "<f8", "<u4", "<u4", ("<f8", (n_floats,))],
        "itemsize": dtype.itemsize,
    })
    out = np.zeros(len(rows), dtype=flat)
    out["seq"] = np.arange(first_seq, first_seq + len(rows), dtype=np.uint64)
    out["t"] = rows[:, 0]
    out["safety"] = rows[:, 1].astype(np.uint32)
    out["run_state"] = rows[:, 2].astype(np.uint32)
    out["floats"] = rows[:, 3:3 + n_floats]
    return out.view(dtype)


_MAX_RUN_STATE = max(RunState)


class StateEncoder:
    """`encode_state_batch(StateBatch(kind, rows_to_samples(rows, ...), flags))` for one
    device's channel rows, made once per device: a device process encodes 100 batches a
    second, each after 10 ms of the machine running others, so what counts is how little
    code one batch runs cold (a dozen numpy calls cost twice the struct packing of the
    same values). The checks are the same, made per row on plain floats; a batch that
    fails one goes through the general path, which raises its precise error."""

    def __init__(self, kind: DeviceKind | int | str, n_joints: int, n_sensors: int) -> None:
        self.kind = DeviceKind.parse(kind)
        if n_joints != len(self.kind.joints):
            raise ProtocolError(f"{self.kind.label} has {len(self.kind.joints)} joints, "
                                f"not {n_joints}")
        self.n_joints, self.n_sensors = n_joints, n_sensors
        n_floats = len(JOINT_FIELDS) * n_joints + n_sensors
        # a row's columns on the wire: t, safety, run_state, then the float block
        self._width = 3 + n_floats
        # one sample as the wire lays it out (sample_dtype, no padding)
        self._sample_format = "QdII" + "d" * n_floats
        self._batches: dict[int, struct.Struct] = {}  # samples per batch -> its packing
        self._header = functools.partial(_STATE_HEADER.pack, MAGIC, PROTOCOL_VERSION,
                                         MessageType.STATE_BATCH, self.kind, n_joints,
                                         n_sensors)

    def encode(self, rows: np.ndarray, first_seq: int, flags: int = 0) -> bytes:
        """The state batch of `rows` (channel rows, as rows_to_samples takes them)."""
        n, width = len(rows), self._width
        values: list[float | int] = []
        if 1 <= n <= MAX_SAMPLES_PER_BATCH and self.n_sensors <= MAX_SENSORS:
            for seq, row in enumerate(rows.tolist(), first_seq):
                used = row[:width]
                # A finite sum means every value is finite, which passes both checks;
                # only otherwise (a NaN human torque, a fault) does the general path
                # check the columns one kind at a time.
                if not (math.isfinite(sum(used)) and 0 <= used[2] <= _MAX_RUN_STATE):
                    break
                used[0:3] = seq, used[0], int(used[1]), int(used[2])
                values += used
            else:
                packing = self._batches.get(n)
                if packing is None:
                    packing = self._batches[n] = struct.Struct("<" + self._sample_format * n)
                with contextlib.suppress(struct.error):  # flags beyond u32: general path
                    return self._header(n, int(flags)) + packing.pack(*values)
        return encode_state_batch(StateBatch(self.kind, rows_to_samples(
            rows, first_seq, self.n_joints, self.n_sensors), flags))


# --------------------------------------------------------------------------- commands

# prefix, u64 seq, u8 type, u8 joint, u8 n values, u8 reserved, u32 reserved -> 24 bytes
_COMMAND_HEADER = struct.Struct("<4sHBBQBBBBI")
COMMAND_HEADER_SIZE = _COMMAND_HEADER.size

# How many values each command carries (None: SETPOINT depends on the joint field).
_COMMAND_ARITY: dict[CommandType, int | None] = {
    CommandType.SETPOINT: None,
    CommandType.SET_ASSIST_GAIN: 1,
    CommandType.SET_RANGE_OF_MOTION: 2,
    CommandType.START: 0,
    CommandType.PAUSE: 0,
    CommandType.STOP: 0,
    CommandType.EMERGENCY_STOP: 0,
    CommandType.CLEAR_EMERGENCY_STOP: 0,
    CommandType.SET_MODE: None,
    CommandType.PATIENT_CUE: None,
}
_WHOLE_DEVICE = {
    CommandType.START, CommandType.PAUSE, CommandType.STOP,
    CommandType.EMERGENCY_STOP, CommandType.CLEAR_EMERGENCY_STOP,
    CommandType.SET_MODE, CommandType.PATIENT_CUE,
}


@dataclass(frozen=True)
class Command:
    """A command to one device. `seq` increases by one per command sent to that device.

    values by type: SETPOINT [angle rad, velocity rad/s] for one joint, or the pairs of every
    joint in order when joint == ALL_JOINTS, then optionally the stamp, the seq of the first
    sample the reference is valid for (`setpoint_values`, `split_setpoint`);
    SET_ASSIST_GAIN [gain]; SET_RANGE_OF_MOTION [min rad, max rad]; the others none (and
    joint == ALL_JOINTS).
    """

    seq: int
    type: CommandType
    joint: int = ALL_JOINTS
    values: tuple[float, ...] = ()


def _check_command(cmd: Command) -> None:
    if not 0 <= cmd.seq < 2**64:
        raise ProtocolError(f"command seq {cmd.seq} outside u64")
    if not 0 <= cmd.joint <= 0xFF:
        raise ProtocolError(f"joint index {cmd.joint} outside u8")
    arity = _COMMAND_ARITY[cmd.type]
    n = len(cmd.values)
    if n > MAX_COMMAND_VALUES:
        raise ProtocolError(f"{cmd.type.name}: {n} values, at most {MAX_COMMAND_VALUES}")
    if cmd.type in _WHOLE_DEVICE and cmd.joint != ALL_JOINTS:
        raise ProtocolError(f"{cmd.type.name} applies to the whole device: joint must be 255")
    if cmd.type == CommandType.SET_MODE:
        if n < 2:
            raise ProtocolError(f"SET_MODE needs the mode and one load per joint, got {n} values")
    elif cmd.type == CommandType.PATIENT_CUE:
        if n < 4 or (n - 1) % 3 == 2:  # 3·J + 1, or 3·J + 2 with the effort
            raise ProtocolError(f"PATIENT_CUE needs (target, velocity, push) per joint, the "
                                f"completed repetitions and optionally the effort, got {n} "
                                "values")
    elif arity is None:
        if cmd.joint == ALL_JOINTS:
            if n < 2:
                raise ProtocolError(f"SETPOINT for all joints needs (angle, velocity) pairs "
                                    f"and optionally the stamp, got {n} values")
        elif n not in (2, 3):
            raise ProtocolError(f"SETPOINT for one joint needs 2 values, or 3 with the "
                                f"stamp, got {n}")
        if n % 2 and not (0 <= cmd.values[-1] <= MAX_SETPOINT_STAMP
                          and float(cmd.values[-1]).is_integer()):
            raise ProtocolError(f"SETPOINT: stamp {cmd.values[-1]!r} is not a sample seq "
                                f"(an integer 0..2^53)")
    elif n != arity:
        raise ProtocolError(f"{cmd.type.name} needs {arity} values, got {n}")
    for i, v in enumerate(cmd.values):
        if not math.isfinite(v):
            raise ProtocolError(f"{cmd.type.name}: value {i} is {v!r}, must be finite")
    if cmd.type == CommandType.SET_RANGE_OF_MOTION and cmd.values[0] > cmd.values[1]:
        raise ProtocolError(f"SET_RANGE_OF_MOTION: min {cmd.values[0]} > max {cmd.values[1]}")


def setpoint_values(target: Any, velocity: Any, stamp: int | None = None
                    ) -> tuple[float, ...]:
    """A SETPOINT's values: each joint's (angle rad, velocity rad/s), then the stamp (the
    seq of the first sample the reference is valid for) unless None."""
    pairs = np.column_stack([np.atleast_1d(np.asarray(target, float)),
                             np.atleast_1d(np.asarray(velocity, float))]).ravel()
    return (*map(float, pairs), *(() if stamp is None else (float(stamp),)))


def split_setpoint(cmd: Command) -> tuple[list[tuple[float, float]], int | None]:
    """A well-formed SETPOINT's (angle, velocity) pairs and its stamp (None: unstamped,
    valid from the tick it arrives at): an odd number of values ends with the stamp."""
    values = cmd.values
    n = len(values) - len(values) % 2
    pairs = [(values[k], values[k + 1]) for k in range(0, n, 2)]
    return pairs, int(values[n]) if len(values) > n else None


def encode_command(cmd: Command) -> bytes:
    cmd = Command(cmd.seq, CommandType(cmd.type), cmd.joint, tuple(float(v) for v in cmd.values))
    _check_command(cmd)
    header = _COMMAND_HEADER.pack(
        MAGIC, PROTOCOL_VERSION, MessageType.COMMAND, 0, cmd.seq, cmd.type, cmd.joint,
        len(cmd.values), 0, 0,
    )
    return header + struct.pack(f"<{len(cmd.values)}d", *cmd.values)


def decode_command_header(payload: bytes) -> tuple[int, int]:
    """(seq, raw type byte) of a command, enough for a device to refuse it with an ack.

    Raises ProtocolError when not even that can be trusted (too short, wrong magic/version).
    """
    _check_prefix(payload, MessageType.COMMAND)
    if len(payload) < COMMAND_HEADER_SIZE:
        raise ProtocolError(
            f"truncated command: {len(payload)} bytes, header needs {COMMAND_HEADER_SIZE}"
        )
    _, _, _, _, seq, ctype, _, _, _, _ = _COMMAND_HEADER.unpack_from(payload)
    return seq, ctype


def decode_command(payload: bytes) -> Command:
    decode_command_header(payload)
    _, _, _, _, seq, ctype, joint, n, _, _ = _COMMAND_HEADER.unpack_from(payload)
    expected = COMMAND_HEADER_SIZE + 8 * n
    if len(payload) != expected:
        raise ProtocolError(
            f"size mismatch: command with {n} values is {expected} bytes, payload has "
            f"{len(payload)}"
        )
    try:
        ctype = CommandType(ctype)
    except ValueError:
        raise ProtocolError(f"unknown command type {ctype}") from None
    values = struct.unpack_from(f"<{n}d", payload, COMMAND_HEADER_SIZE)
    cmd = Command(seq=seq, type=ctype, joint=joint, values=values)
    _check_command(cmd)
    return cmd


# --------------------------------------------------------------------------- acknowledgements

# prefix, u64 seq, f64 device time, u8 status, u8 command type, u16 reason, u16 text length,
# u16 reserved -> 32 bytes, then the UTF-8 text
_ACK_HEADER = struct.Struct("<4sHBBQdBBHHH")
ACK_HEADER_SIZE = _ACK_HEADER.size


@dataclass(frozen=True)
class AckMessage:
    """The device's answer to command `seq`; `device_time` is when it took effect (or was
    refused), on the clock of the state samples' `t`."""

    seq: int
    command_type: CommandType | int  # int: the type byte of a command the device did not know
    status: AckStatus
    device_time: float
    reason: RefusalReason = RefusalReason.NONE
    text: str = ""

    @property
    def accepted(self) -> bool:
        return self.status == AckStatus.ACCEPTED


def _command_type_or_byte(value: int) -> CommandType | int:
    if not 0 <= int(value) <= 0xFF:
        raise ProtocolError(f"command type {value} outside u8")
    try:
        return CommandType(value)
    except ValueError:
        return int(value)


def _check_ack(ack: AckMessage, text_bytes: bytes) -> None:
    if not 0 <= ack.seq < 2**64:
        raise ProtocolError(f"ack seq {ack.seq} outside u64")
    if not math.isfinite(ack.device_time):
        raise ProtocolError(f"ack device time is {ack.device_time!r}, must be finite")
    if len(text_bytes) > MAX_ACK_TEXT_BYTES:
        raise ProtocolError(f"ack text is {len(text_bytes)} bytes, at most {MAX_ACK_TEXT_BYTES}")
    if ack.status == AckStatus.ACCEPTED and ack.reason != RefusalReason.NONE:
        raise ProtocolError(f"accepted ack carries refusal reason {ack.reason.name}")
    if ack.status == AckStatus.REFUSED and ack.reason == RefusalReason.NONE:
        raise ProtocolError("refused ack needs a reason code")


def encode_ack(ack: AckMessage) -> bytes:
    ack = AckMessage(
        ack.seq, _command_type_or_byte(ack.command_type), AckStatus(ack.status),
        float(ack.device_time), RefusalReason(ack.reason), ack.text,
    )
    text = ack.text.encode("utf-8")
    _check_ack(ack, text)
    header = _ACK_HEADER.pack(
        MAGIC, PROTOCOL_VERSION, MessageType.ACK, 0, ack.seq, ack.device_time, ack.status,
        ack.command_type, ack.reason, len(text), 0,
    )
    return header + text


def decode_ack(payload: bytes) -> AckMessage:
    _check_prefix(payload, MessageType.ACK)
    if len(payload) < ACK_HEADER_SIZE:
        raise ProtocolError(f"truncated ack: {len(payload)} bytes, header needs {ACK_HEADER_SIZE}")
    _, _, _, _, seq, t, status, ctype, reason, n_text, _ = _ACK_HEADER.unpack_from(payload)
    if len(payload) != ACK_HEADER_SIZE + n_text:
        raise ProtocolError(
            f"size mismatch: ack with {n_text} text bytes is {ACK_HEADER_SIZE + n_text} "
            f"bytes, payload has {len(payload)}"
        )
    ctype = _command_type_or_byte(ctype)
    try:
        status = AckStatus(status)
        reason = RefusalReason(reason)
    except ValueError as exc:
        raise ProtocolError(f"ack: {exc}") from None
    raw = bytes(payload[ACK_HEADER_SIZE:])
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ProtocolError("ack text is not valid UTF-8") from None
    ack = AckMessage(seq, ctype, status, t, reason, text)
    _check_ack(ack, raw)
    return ack


# --------------------------------------------------------------------------- device description


@dataclass(frozen=True)
class JointInfo:
    name: str
    min_rad: float  # mechanical limits: the device never goes beyond, whatever the ROM setting
    max_rad: float
    motor_command_unit: str  # 'N' (SEA force), 'N.m' or 'V' (servo / DC motor voltage)
    max_torque_nm: float | None = None  # what the actuators deliver: loads and pushes above
    max_velocity_rad_s: float | None = None  # the speed limit (OVER_VELOCITY above it)


@dataclass(frozen=True)
class DeviceInfo:
    """What the `info` queryable returns (as JSON)."""

    device_id: str
    kind: DeviceKind
    joints: tuple[JointInfo, ...]
    control_rate_hz: float
    batch_size: int
    model_parameters: dict[str, float] = field(default_factory=dict)
    sensors: tuple[str, ...] = ()
    simulated: bool = False
    protocol_version: int = PROTOCOL_VERSION
    firmware: str = ""


_MOTOR_UNITS = ("N", "N.m", "V")


def _check_info(info: DeviceInfo) -> None:
    validate_id(info.device_id, "device id")
    expected = info.kind.joints
    names = tuple(j.name for j in info.joints)
    if names != expected:
        raise ProtocolError(f"{info.kind.label} joints must be {expected}, got {names}")
    for j in info.joints:
        if not (math.isfinite(j.min_rad) and math.isfinite(j.max_rad) and j.min_rad < j.max_rad):
            raise ProtocolError(f"joint {j.name}: limits {j.min_rad}..{j.max_rad} rad invalid")
        for what, bound in (("torque", j.max_torque_nm), ("speed", j.max_velocity_rad_s)):
            if bound is not None and not (math.isfinite(bound) and bound > 0):
                raise ProtocolError(f"joint {j.name}: {what} limit {bound!r} must be positive")
        if j.motor_command_unit not in _MOTOR_UNITS:
            raise ProtocolError(
                f"joint {j.name}: motor command unit {j.motor_command_unit!r} not in "
                f"{_MOTOR_UNITS}"
            )
    if not (math.isfinite(info.control_rate_hz) and info.control_rate_hz > 0):
        raise ProtocolError(f"control rate {info.control_rate_hz!r} Hz invalid")
    if not 1 <= info.batch_size <= MAX_SAMPLES_PER_BATCH:
        raise ProtocolError(f"batch size {info.batch_size} invalid")
    if not all(isinstance(name, str) for name in info.sensors):
        raise ProtocolError("sensor names must be strings")
    if len(info.sensors) > MAX_SENSORS:
        raise ProtocolError(f"{len(info.sensors)} sensors, at most {MAX_SENSORS}")
    for name, value in info.model_parameters.items():
        if not isinstance(value, int | float) or not math.isfinite(value):
            raise ProtocolError(f"model parameter {name!r} = {value!r} is not a finite number")
    if info.protocol_version != PROTOCOL_VERSION:
        raise ProtocolError(f"device speaks protocol version {info.protocol_version}")


def encode_info(info: DeviceInfo) -> bytes:
    _check_info(info)
    doc: dict[str, Any] = {
        "protocol_version": info.protocol_version,
        "device_id": info.device_id,
        "kind": info.kind.label,
        "control_rate_hz": info.control_rate_hz,
        "batch_size": info.batch_size,
        "joints": [
            {
                "name": j.name,
                "min_rad": j.min_rad,
                "max_rad": j.max_rad,
                "motor_command_unit": j.motor_command_unit,
                **({"max_torque_nm": j.max_torque_nm} if j.max_torque_nm is not None else {}),
                **({"max_velocity_rad_s": j.max_velocity_rad_s}
                   if j.max_velocity_rad_s is not None else {}),
            }
            for j in info.joints
        ],
        "sensors": list(info.sensors),
        "model_parameters": dict(info.model_parameters),
        "simulated": info.simulated,
        "firmware": info.firmware,
    }
    return json.dumps(doc, allow_nan=False, sort_keys=True).encode("utf-8")


def _optional_float(doc: dict[str, Any], name: str) -> float | None:
    return None if doc.get(name) is None else float(doc[name])


def decode_info(payload: bytes) -> DeviceInfo:
    try:
        doc = json.loads(bytes(payload).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError(f"info is not UTF-8 JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise ProtocolError("info must be a JSON object")
    try:
        info = DeviceInfo(
            device_id=doc["device_id"],
            kind=DeviceKind.parse(doc["kind"]),
            joints=tuple(
                JointInfo(
                    name=j["name"],
                    min_rad=float(j["min_rad"]),
                    max_rad=float(j["max_rad"]),
                    motor_command_unit=j["motor_command_unit"],
                    max_torque_nm=_optional_float(j, "max_torque_nm"),
                    max_velocity_rad_s=_optional_float(j, "max_velocity_rad_s"),
                )
                for j in doc["joints"]
            ),
            control_rate_hz=float(doc["control_rate_hz"]),
            batch_size=int(doc["batch_size"]),
            model_parameters=dict(doc.get("model_parameters", {})),
            sensors=tuple(doc.get("sensors", ())),
            simulated=bool(doc.get("simulated", False)),
            protocol_version=int(doc["protocol_version"]),
            firmware=str(doc.get("firmware", "")),
        )
    except KeyError as exc:
        raise ProtocolError(f"info lacks field {exc.args[0]!r}") from None
    except (TypeError, ValueError, AttributeError) as exc:
        if isinstance(exc, ProtocolError):
            raise
        raise ProtocolError(f"info has a malformed field: {exc}") from None
    _check_info(info)
    return info


# --------------------------------------------------------------------------- session events


def encode_event(event: dict[str, Any]) -> bytes:
    """Session events are JSON objects with at least 'type' (str) and 't' (s, session clock)."""
    if not isinstance(event.get("type"), str) or not isinstance(event.get("t"), int | float):
        raise ProtocolError("an event needs a string 'type' and a numeric 't'")
    try:
        return json.dumps(event, allow_nan=False, sort_keys=True).encode("utf-8")
    except ValueError as exc:
        raise ProtocolError(f"event is not JSON-serialisable: {exc}") from None


def decode_event(payload: bytes) -> dict[str, Any]:
    try:
        event = json.loads(bytes(payload).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError(f"event is not UTF-8 JSON: {exc}") from None
    if not isinstance(event, dict):
        raise ProtocolError("event must be a JSON object")
    if not isinstance(event.get("type"), str) or not isinstance(event.get("t"), int | float):
        raise ProtocolError("an event needs a string 'type' and a numeric 't'")
    return event
