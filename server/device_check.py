"""`exotwin device-check`: one device against docs/device-protocol.md, one row per rule.

A device maker runs it against their hardware before connecting it to a server. It talks
to the device only through the protocol, as the server does, and judges only what it can
see on the wire: the info document, the order in which the device's entities appear, the
state batches (layout, rate, seq, flags, measured motion on the device clock) and the acks.

**It moves the device** (§11 of the document): after the checks at rest it starts the
device in POSITION mode and sends slow setpoints (at most MOTION_AMPLITUDE_RAD from where
the joints are, at most MOTION_SPEED_RAD_S), presses the emergency stop while the joints
move, then lets the watchdog fire while the reference still drifts at DRIFT_SPEED_RAD_S,
and stops the device. Nothing it sends is outside what the document allows a server to
send, except the deliberately malformed or out-of-bounds commands of the refusal checks,
which it sends at rest (a device that wrongly accepts one does not move, and the check
sends a holding setpoint right after).

    checker = DeviceCheck(transport, "ka-1")   # subscribes; start the device after this
    rows = checker.run()                       # list[Row]; any FAIL → exit 1
"""

from __future__ import annotations

import itertools
import json
import math
import struct
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import zenoh

from server.directory import DEFAULT_ACK_TIMEOUT_S
from server.protocol import (
    ALL_JOINTS,
    MAX_SAMPLES_PER_BATCH,
    AckMessage,
    BatchFlag,
    Command,
    CommandType,
    DeviceInfo,
    ProtocolError,
    RefusalReason,
    RunState,
    SafetyFlag,
    StateBatch,
    ack_key,
    alive_key,
    command_key,
    decode_ack,
    decode_info,
    decode_state_batch,
    encode_command,
    info_key,
    setpoint_values,
    state_key,
    validate_id,
)
from server.transport import ZenohTransport
from sessions.device_interface import ControlMode
from sessions.reported_parameters import parameter_names
from sessions.safety import WATCHDOG_TIMEOUT_S

Status = Literal["PASS", "FAIL", "WARN", "SKIP"]

# What the check asks of the device's motion, and how it judges it (device clock).
MOTION_AMPLITUDE_RAD = 0.1  # the motion phase moves each joint at most this far
MOTION_PERIOD_S = 2.0  # one cosine cycle; peak speed π·A/T ≈ 0.16 rad/s
MOTION_SPEED_RAD_S = math.pi * MOTION_AMPLITUDE_RAD / MOTION_PERIOD_S
ESTOP_AFTER_S = MOTION_PERIOD_S / 2  # pressed at the peak speed
DRIFT_SPEED_RAD_S = 0.1  # the last setpoint before the watchdog silence
SETPOINT_PERIOD_S = 0.01  # as the server sends them (§5.3)
# §5.1's stamp: a setpoint this late (its stamp this far behind the newest sample) must be
# extrapolated from its stamp, each sample's setpoint within STAMP_TOLERANCE of the line
# over STAMP_WINDOW_S; a stamp this old is older than any device's watchdog time (at most
# ours, §5.3), one this far ahead is in the future of any device's clock.
STAMP_LATE_S = 0.05
STAMP_WINDOW_S = 0.02
STAMP_TOLERANCE_TICKS = 0.25  # of one control tick's travel at DRIFT_SPEED_RAD_S
STAMP_STALE_S = 0.6
STAMP_AHEAD_S = 1.0
MOVING_RAD_S = 0.02  # faster than this, a joint counts as moving
HALT_WITHIN_S = 0.2  # after the e-stop or the watchdog took effect, every joint is slower
ESTOP_WITHIN_S = 0.05  # from sending to taking effect (estimated on the device clock)
MIN_WATCHDOG_S = 0.1  # §5.3: a device may use a shorter watchdog, not below this
WATCHDOG_SLACK_TICKS = 10  # a device polling commands once per batch counts late by that
RATE_TOLERANCE = 0.2  # device time per wall time: 1 ± this (a loaded machine wobbles)
# Bounds to probe when the info does not state them: beyond any joint of any device.
UNSTATED_SPEED_RAD_S = 1000.0
UNSTATED_TORQUE_NM = 1e4
BOUND_FACTOR = 10.0  # a stated bound is probed at this multiple
NOT_ANSWERED_WAIT_S = DEFAULT_ACK_TIMEOUT_S
# How long the check waits for an ack before calling it missing. Whether it came within
# the ack timeout of §5.2 is a timing row of its own, so that a slow moment of the machine
# does not pass for a wrong or missing answer.
ACK_PATIENCE_S = 5.0

# Byte offsets of the command header (§5.1), for building commands the encoder refuses.
_MESSAGE_TYPE_AT, _COMMAND_TYPE_AT, _JOINT_AT, _N_AT, _VALUES_AT = 6, 16, 17, 18, 24
_UNKNOWN_TYPE = 200


@dataclass(frozen=True)
class Row:
    """One rule of the document and what the device did about it."""

    section: str
    rule: str
    status: Status
    detail: str = ""
    # judged against the wall clock (latency over the network, real-time pace): a loaded
    # machine can fail it without the device being wrong, so it is a measurement first
    timing: bool = False


@dataclass
class _Batch:
    arrival: float  # monotonic, s
    batch: StateBatch | None
    error: str = ""


@dataclass
class _Sent:
    ctype: int
    at: float
    acks: list[AckMessage] = field(default_factory=list)
    answered_at: list[float] = field(default_factory=list)  # monotonic, s


def _patched(payload: bytes, changes: dict[int, int] | None = None,
             values: Sequence[float] | None = None, cut: int = 0) -> bytes:
    """A command payload with header bytes changed, its values replaced or bytes cut off:
    the malformed commands the encoder rightly refuses to make."""
    out = bytearray(payload)
    for offset, byte in (changes or {}).items():
        out[offset] = byte
    if values is not None:
        out[_VALUES_AT:] = struct.pack(f"<{len(values)}d", *values)
    return bytes(out[:len(out) - cut])


def info_schema_problems(doc: Any, device_id: str) -> list[str]:
    """Where a raw info document departs from §6 (types included: JSON 10 is not "10")."""
    if not isinstance(doc, dict):
        return ["info is not a JSON object"]
    problems = []

    def typed(name: str, kinds: tuple[type, ...], required: bool = True) -> bool:
        if name not in doc:
            if required:
                problems.append(f"{name} missing")
            return False
        value = doc[name]
        if isinstance(value, bool) and bool not in kinds or not isinstance(value, kinds):
            problems.append(f"{name} is {type(value).__name__}, not {kinds[0].__name__}")
            return False
        return True

    if typed("protocol_version", (int,)) and doc["protocol_version"] != 1:
        problems.append(f"protocol_version {doc['protocol_version']}, must be 1")
    if typed("device_id", (str,)) and doc["device_id"] != device_id:
        problems.append(f"device_id {doc['device_id']!r} differs from the key's {device_id!r}")
    typed("kind", (str,))
    if typed("control_rate_hz", (int, float)) and not doc["control_rate_hz"] > 0:
        problems.append("control_rate_hz must be positive")
    if typed("batch_size", (int,)) and not 1 <= doc["batch_size"] <= MAX_SAMPLES_PER_BATCH:
        problems.append(f"batch_size {doc['batch_size']} outside 1..{MAX_SAMPLES_PER_BATCH}")
    if typed("joints", (list,)):
        for i, j in enumerate(doc["joints"]):
            if not isinstance(j, dict):
                problems.append(f"joints[{i}] is not an object")
                continue
            for name in ("min_rad", "max_rad"):
                if not isinstance(j.get(name), int | float) or isinstance(j.get(name), bool):
                    problems.append(f"joints[{i}].{name} is not a number")
            for name in ("max_torque_nm", "max_velocity_rad_s"):
                if name in j and (not isinstance(j[name], int | float) or j[name] <= 0):
                    problems.append(f"joints[{i}].{name} must be a positive number")
    if typed("sensors", (list,), required=False) and not all(
            isinstance(s, str) for s in doc["sensors"]):
        problems.append("sensors must be strings")
    if typed("model_parameters", (dict,), required=False):
        for name, value in doc["model_parameters"].items():
            if isinstance(value, bool) or not isinstance(value, int | float):
                problems.append(f"model_parameters[{name!r}] is not a number")
    typed("simulated", (bool,), required=False)
    typed("firmware", (str,), required=False)
    return problems


class DeviceCheck:
    """The checker's side of the wire for one device; `run()` does the whole check.

    Construct it (it subscribes to the device's keys at once) before the device starts, so
    that it sees the device's first batch and the order of its declarations.
    """

    def __init__(self, transport: ZenohTransport, device_id: str, *,
                 log: Callable[[str], None] | None = None) -> None:
        self.transport = transport
        self.device_id = validate_id(device_id, "device id")
        self._log = log or (lambda _line: None)
        self._lock = threading.Lock()
        self._batches: list[_Batch] = []
        self._sent: dict[int, _Sent] = {}
        self._stray_acks: list[str] = []
        self._token = threading.Event()
        self._token_at: float | None = None
        self._seq = itertools.count(time.time_ns() // 1000)
        self._command_key = command_key(device_id)
        self.rows: list[Row] = []
        self._handles = [
            transport.subscribe(state_key(device_id), self._on_state),
            transport.subscribe(ack_key(device_id), self._on_ack),
            transport.subscribe_liveliness(alive_key(device_id), self._on_token, history=False),
        ]
        self.already_up = self._token_present()

    def close(self) -> None:
        for handle in self._handles:
            handle.close()

    # ------------------------------------------------------------------ wire

    def _token_present(self) -> bool:
        replies = self.transport.session.liveliness().get(alive_key(self.device_id),
                                                         timeout=1.0)
        return any(reply.ok is not None for reply in replies)

    def _on_token(self, _key: str, alive: bool) -> None:
        if alive and not self._token.is_set():
            self._token_at = time.monotonic()
            self._token.set()

    def _on_state(self, _key: str, payload: bytes) -> None:
        now = time.monotonic()
        try:
            item = _Batch(now, decode_state_batch(payload))
        except ProtocolError as exc:
            item = _Batch(now, None, str(exc))
        with self._lock:
            self._batches.append(item)

    def _on_ack(self, _key: str, payload: bytes) -> None:
        now = time.monotonic()
        try:
            ack = decode_ack(payload)
        except ProtocolError as exc:
            with self._lock:
                self._stray_acks.append(f"undecodable ack: {exc}")
            return
        with self._lock:
            sent = self._sent.get(ack.seq)
            if sent is None:
                self._stray_acks.append(f"ack for seq {ack.seq}, which was never sent")
            else:
                sent.acks.append(ack)
                sent.answered_at.append(now)

    def _send_raw(self, payload: bytes, seq: int, ctype: int) -> int:
        with self._lock:
            self._sent[seq] = _Sent(ctype, time.monotonic())
        self.transport.publish(self._command_key, payload)
        return seq

    def send(self, ctype: CommandType, joint: int = ALL_JOINTS,
             values: Sequence[float] = ()) -> int:
        seq = next(self._seq)
        payload = encode_command(Command(seq, ctype, joint, tuple(float(v) for v in values)))
        return self._send_raw(payload, seq, ctype)

    def send_patched(self, ctype: CommandType, joint: int, valid: Sequence[float],
                     **patch: Any) -> int:
        """Encode a valid command (`valid` values), then break it (see `_patched`)."""
        seq = next(self._seq)
        payload = _patched(encode_command(Command(seq, ctype, joint, tuple(valid))), **patch)
        return self._send_raw(payload, seq, payload[_COMMAND_TYPE_AT])

    def wait_ack(self, seq: int, timeout_s: float = ACK_PATIENCE_S) -> AckMessage | None:
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                acks = self._sent[seq].acks
                if acks:
                    return acks[0]
            if time.monotonic() > deadline:
                return None
            time.sleep(0.001)

    def ask(self, ctype: CommandType, joint: int = ALL_JOINTS,
            values: Sequence[float] = ()) -> AckMessage | None:
        return self.wait_ack(self.send(ctype, joint, values))

    def samples(self, since_t: float | None = None) -> np.ndarray:
        with self._lock:
            batches = [b.batch.samples for b in self._batches if b.batch is not None]
        if not batches:
            return np.zeros(0)
        s = np.concatenate(batches)
        return s if since_t is None else s[s["t"] >= since_t - 1e-9]

    def wait_samples(self, predicate: Callable[[np.ndarray], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            s = self.samples()
            if len(s) and predicate(s):
                return True
            time.sleep(0.005)
        return False

    def latest(self) -> np.void:
        return self.samples()[-1]

    def next_seq(self) -> int:
        """The seq after the newest sample received: how a server stamps a setpoint it
        computes now (§5.1)."""
        return int(self.latest()["seq"]) + 1

    def device_time_now(self) -> float:
        """The device clock now, estimated from the newest batch and its arrival."""
        with self._lock:
            last = next(b for b in reversed(self._batches) if b.batch is not None)
        return float(last.batch.samples["t"][-1]) + time.monotonic() - last.arrival

    # ------------------------------------------------------------------ rows

    def row(self, section: str, rule: str, status: Status, detail: str = "",
            timing: bool = False) -> None:
        self.rows.append(Row(section, rule, status, detail, timing))
        self._log(f"{status:4s} §{section} {rule}{': ' + detail if detail else ''}")

    def expect(self, section: str, rule: str,
               probes: Sequence[tuple[str, int, RefusalReason]]) -> None:
        """One row from several probes: (what, seq, expected reason)."""
        wrong = []
        for what, seq, expected in probes:
            ack = self.wait_ack(seq)
            if ack is None:
                wrong.append(f"{what}: no ack")
            elif ack.reason != expected:
                got = "accepted" if ack.accepted else ack.reason.name
                wrong.append(f"{what}: {got}, expected {expected.name}")
        self.row(section, rule, "FAIL" if wrong else "PASS",
                 "; ".join(wrong) or f"{len(probes)} probe(s)")

    # ------------------------------------------------------------------ the check

    def run(self, wait_s: float = 30.0) -> list[Row]:
        """Wait for the device, then check every rule in turn; returns the rows."""
        info = self._discover(wait_s)
        if info is None:
            return self.rows
        self._rate = info.control_rate_hz
        if not self.wait_samples(lambda s: len(s) >= info.control_rate_hz, 10.0):
            self.row("4", "state batches arrive", "FAIL", "less than 1 s of samples in 10 s")
            return self.rows
        last = self.latest()
        if last["safety"] & (SafetyFlag.ESTOP | SafetyFlag.FAULT):
            self.row("11", "device at rest and released", "FAIL",
                     "ESTOP or FAULT is set: release it on the device, then check again")
            return self.rows
        if last["run_state"] == RunState.RUNNING:
            self.ask(CommandType.STOP)  # the refusal checks run at rest
        supports_mode = self._refusals_at_rest(info)
        if self._motion_and_estop(info, supports_mode):
            self._watchdog(info)
            self._stamps(info)
        self.ask(CommandType.STOP)
        if supports_mode:
            self.ask(CommandType.SET_MODE, ALL_JOINTS, (ControlMode.ASSIST, *[0.0] * len(
                info.joints)))
        self._stream_rows(info)
        self._ack_rows()
        return self.rows

    def _discover(self, wait_s: float) -> DeviceInfo | None:
        if self.already_up:
            note = "the device was up before the check: restart it while the check waits"
            self.row("1", "token declared last: info answers at once", "SKIP", note)
            self.row("1", "token declared last: commands answered at once", "SKIP", note)
            raw = self._query_info(attempts=3)
        else:
            self._log(f"waiting up to {wait_s:g} s for device {self.device_id} to appear")
            if not self._token.wait(wait_s):
                self.row("1", "liveliness token exotwin/alive/<id> appears", "FAIL",
                         f"no token within {wait_s:g} s")
                return None
            # Both at once, as a server may: the token promises both are ready (§1).
            seq = self.send_patched(CommandType.START, ALL_JOINTS, (),
                                    changes={_COMMAND_TYPE_AT: _UNKNOWN_TYPE, _JOINT_AT: 99})
            raw = self._query_info(attempts=1)
            self.row("1", "token declared last: info answers at once",
                     "PASS" if raw is not None else "FAIL",
                     "" if raw is not None else "no info reply to a query sent when the "
                     "token appeared (token declared before the queryable?)")
            ack = self.wait_ack(seq)
            if ack is None:
                with self._lock:  # judged here, not again by the one-ack rule
                    self._sent[seq].ctype = -1
            self.row("1", "token declared last: commands answered at once",
                     "PASS" if ack is not None else "FAIL",
                     "" if ack is not None else "no ack to a command sent when the token "
                     "appeared (token declared before the command subscriber?)")
            if raw is None:
                raw = self._query_info(attempts=3)
        if raw is None:
            self.row("6", "info answers a query", "FAIL", "no reply in 3 attempts")
            return None
        return self._info_rows(raw)

    def _query_info(self, attempts: int) -> bytes | None:
        """The raw info, asking up to `attempts` times, a second apart (a query with no
        queryable to answer it returns at once)."""
        for attempt in range(attempts):
            began = time.monotonic()
            replies = self.transport.query(info_key(self.device_id), timeout_s=1.0)
            if replies:
                return replies[0][1]
            if attempt + 1 < attempts:
                time.sleep(max(0.0, began + 1.0 - time.monotonic()))
        return None

    def _info_rows(self, raw: bytes) -> DeviceInfo | None:
        try:
            doc = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            self.row("6", "info is a UTF-8 JSON object with the fields of §6", "FAIL", str(exc))
            return None
        problems = info_schema_problems(doc, self.device_id)
        try:
            info = decode_info(raw)
        except ProtocolError as exc:
            problems.append(str(exc))
            info = None
        self.row("6", "info is a UTF-8 JSON object with the fields of §6",
                 "FAIL" if problems else "PASS", "; ".join(problems))
        if info is None:
            return None
        unstated = [f"{j.name}: {name}" for j in info.joints
                    for name, v in (("max_velocity_rad_s", j.max_velocity_rad_s),
                                    ("max_torque_nm", j.max_torque_nm)) if v is None]
        self.row("6", "joints state their speed and torque limits",
                 "WARN" if unstated else "PASS",
                 f"not stated: {', '.join(unstated)}; probed at {UNSTATED_SPEED_RAD_S:g} rad/s, "
                 f"{UNSTATED_TORQUE_NM:g} N·m" if unstated else "")
        known = parameter_names(info.kind.label)
        sent = set(info.model_parameters)
        notes = []
        if sent - known:
            notes.append(f"unknown (ignored): {', '.join(sorted(sent - known))}")
        if known - sent:
            missing = sorted(known - sent)
            more = f", … ({len(missing) - 6} more)" if len(missing) > 6 else ""
            notes.append(f"{len(missing)} of {len(known)} missing (the server uses its "
                         f"defaults): {', '.join(missing[:6])}{more}")
        self.row("6.1", f"model_parameters are the {info.kind.label} parameter set",
                 "WARN" if notes else "PASS", "; ".join(notes))
        return info

    # ------------------------------------------------------------------ at rest

    def _bounds(self, info: DeviceInfo) -> tuple[list[float], list[float]]:
        speed = [BOUND_FACTOR * j.max_velocity_rad_s if j.max_velocity_rad_s
                 else UNSTATED_SPEED_RAD_S for j in info.joints]
        torque = [BOUND_FACTOR * j.max_torque_nm if j.max_torque_nm
                  else UNSTATED_TORQUE_NM for j in info.joints]
        return speed, torque

    def _hold(self) -> AckMessage | None:
        """A setpoint at the joints' latest angles, at rest: what the check leaves behind."""
        angles = self.latest()["joints"]["angle"]
        return self.ask(CommandType.SETPOINT, ALL_JOINTS,
                        [x for a in angles for x in (float(a), 0.0)])

    def _refusals_at_rest(self, info: DeviceInfo) -> bool:
        """The refusal order of §5.1 and the cases of §5.4; True if SET_MODE is supported."""
        n = len(info.joints)
        zeros = [0.0] * n
        angle0 = float(self.latest()["joints"]["angle"][0])
        R = RefusalReason
        gain = CommandType.SET_ASSIST_GAIN
        self.expect("5.1", "1. length ≠ 24 + 8·n → MALFORMED", [
            ("gain with 7 value bytes", self.send_patched(gain, 0, (0.5,), cut=1), R.MALFORMED),
        ])
        self.expect("5.1", "2. unknown type → UNKNOWN_COMMAND, before the joint check", [
            ("type 200, joint 99", self.send_patched(
                CommandType.START, ALL_JOINTS, (),
                changes={_COMMAND_TYPE_AT: _UNKNOWN_TYPE, _JOINT_AT: 99}), R.UNKNOWN_COMMAND),
        ])
        self.expect("5.1", "3. joint ≥ J → BAD_JOINT, before the value checks", [
            (f"gain at joint {n}", self.send(gain, n, (0.5,)), R.BAD_JOINT),
            (f"gain at joint {n} with 2 values", self.send_patched(
                CommandType.SET_RANGE_OF_MOTION, n, (0.5, 1.0),
                changes={_COMMAND_TYPE_AT: gain}), R.BAD_JOINT),
        ])
        self.expect("5.1", "4. wrong n, joint ≠ 255, non-finite, min > max → MALFORMED", [
            ("gain with 2 values", self.send_patched(
                CommandType.SET_RANGE_OF_MOTION, 0, (0.5, 1.0),
                changes={_COMMAND_TYPE_AT: gain}), R.MALFORMED),
            (f"SETPOINT for all joints with {2 * n + 2} values", self.send(
                CommandType.SETPOINT, ALL_JOINTS, [angle0, 0.0] * (n + 1)), R.MALFORMED),
            ("SETPOINT for one joint with 4 values", self.send_patched(
                CommandType.SETPOINT, 0, (angle0, 0.0, 1.0), changes={_N_AT: 4},
                values=(angle0, 0.0, 1.0, 1.0)), R.MALFORMED),
            ("SETPOINT stamp 0.5", self.send_patched(
                CommandType.SETPOINT, 0, (angle0, 0.0, 1.0), values=(angle0, 0.0, 0.5)),
             R.MALFORMED),
            ("SETPOINT stamp -1", self.send_patched(
                CommandType.SETPOINT, 0, (angle0, 0.0, 1.0), values=(angle0, 0.0, -1.0)),
             R.MALFORMED),
            ("PAUSE at joint 0", self.send_patched(
                CommandType.PAUSE, ALL_JOINTS, (), changes={_JOINT_AT: 0}), R.MALFORMED),
            ("gain NaN", self.send_patched(gain, 0, (0.5,), values=(math.nan,)), R.MALFORMED),
            ("range min > max", self.send_patched(
                CommandType.SET_RANGE_OF_MOTION, 0, (0.5, 1.0), values=(1.0, 0.5)),
             R.MALFORMED),
        ])
        bad_estop = self.send_patched(gain, ALL_JOINTS, (0.0,),
                                      changes={_COMMAND_TYPE_AT: CommandType.EMERGENCY_STOP})
        self.expect("5.4", "EMERGENCY_STOP with a value → MALFORMED, not latched", [
            ("EMERGENCY_STOP with 1 value", bad_estop, R.MALFORMED)])
        if (ack := self.wait_ack(bad_estop)) is not None and ack.accepted:
            self.ask(CommandType.CLEAR_EMERGENCY_STOP)  # the check latched it: release it
        speed, torque = self._bounds(info)
        mode_ack = self.ask(CommandType.SET_MODE, ALL_JOINTS, (ControlMode.ASSIST, *zeros))
        supports_mode = mode_ack is not None and mode_ack.reason != R.UNKNOWN_COMMAND
        probes = [
            ("gain 1.5", self.send(gain, 0, (1.5,)), R.OUT_OF_RANGE),
            ("range below the mechanical limit", self.send(
                CommandType.SET_RANGE_OF_MOTION, 0,
                (info.joints[0].min_rad - 0.5, info.joints[0].max_rad)), R.OUT_OF_RANGE),
            (f"SETPOINT velocity {speed[0]:g} rad/s", self.send(
                CommandType.SETPOINT, 0, (angle0, speed[0])), R.OUT_OF_RANGE),
        ]
        if supports_mode:
            probes += [
                ("SET_MODE mode 7", self.send(CommandType.SET_MODE, ALL_JOINTS, (7.0, *zeros)),
                 R.OUT_OF_RANGE),
                (f"SET_MODE TORQUE load {torque[0]:g} N·m", self.send(
                    CommandType.SET_MODE, ALL_JOINTS,
                    (ControlMode.TORQUE, torque[0], *zeros[1:])), R.OUT_OF_RANGE),
            ]
        self.expect("5.1", "5. values beyond the physical bounds → OUT_OF_RANGE", probes)
        self.expect("5.1", "SETPOINT angle beyond the range of motion → accepted (clamped)", [
            ("angle above the mechanical range", self.send(
                CommandType.SETPOINT, 0, (info.joints[0].max_rad + 0.1, 0.0)), R.NONE)])
        self._hold()  # in case a device took an absurd setpoint: it is not running
        cue = [x for _ in range(n) for x in (angle0 if n == 1 else 0.0, 0.0, 0.0)] + [0.0]
        if info.simulated:
            cue[2] = torque[0]
            seq = self.send(CommandType.PATIENT_CUE, ALL_JOINTS, cue)
            if (ack := self.wait_ack(seq)) is not None and ack.reason == R.UNKNOWN_COMMAND:
                self.row("5.1", "PATIENT_CUE push beyond the bounds → OUT_OF_RANGE", "SKIP",
                         "this simulated device has no simulated patient (UNKNOWN_COMMAND)")
            else:
                self.expect("5.1", "PATIENT_CUE push beyond the bounds → OUT_OF_RANGE", [
                    (f"push {torque[0]:g} N·m", seq, R.OUT_OF_RANGE)])
        if supports_mode:
            self.ask(CommandType.SET_MODE, ALL_JOINTS, (ControlMode.ASSIST, *zeros))
            self.expect("5.4", "SET_MODE mode 0.5 → MALFORMED; wrong n → MALFORMED", [
                ("mode 0.5", self.send(CommandType.SET_MODE, ALL_JOINTS, (0.5, *zeros)),
                 R.MALFORMED),
                (f"{n + 2} values", self.send(CommandType.SET_MODE, ALL_JOINTS,
                                              (0.0, *zeros, 0.0)), R.MALFORMED),
            ])
        else:
            self.row("5.1", "SET_MODE", "FAIL", "refused as UNKNOWN_COMMAND: every device "
                     "implements the three modes" if mode_ack else "no ack")
        if not info.simulated:
            self.expect("5.1", "a real device refuses PATIENT_CUE → UNKNOWN_COMMAND", [
                ("PATIENT_CUE", self.send(CommandType.PATIENT_CUE, ALL_JOINTS, cue),
                 R.UNKNOWN_COMMAND)])
        self.expect("5.1", "5. PAUSE when not running → INVALID_STATE", [
            ("PAUSE at rest", self.send(CommandType.PAUSE), R.INVALID_STATE)])
        self.row("5.1", "5. motion command while FAULT → FAULT", "SKIP",
                 "not provoked: the check does not cause a safe stop")
        self.expect("5.4", "CLEAR_EMERGENCY_STOP with nothing latched → accepted", [
            ("CLEAR_EMERGENCY_STOP", self.send(CommandType.CLEAR_EMERGENCY_STOP), R.NONE)])
        self._not_answered()
        return supports_mode

    def _not_answered(self) -> None:
        """§5.2: a command with a wrong message type, magic or version gets no ack."""
        seqs = []
        for what, changes in (("message type 3", {_MESSAGE_TYPE_AT: 3}), ("magic XXOT", {0: 88}),
                              ("version 2", {4: 2})):
            seq = self.send_patched(CommandType.PAUSE, ALL_JOINTS, (), changes=changes)
            seqs.append((what, seq))
        time.sleep(NOT_ANSWERED_WAIT_S)  # an ack, if one comes, comes by then (§5.2)
        with self._lock:
            answered = [what for what, seq in seqs if self._sent[seq].acks]
            for _, seq in seqs:
                self._sent[seq].ctype = -1  # not a command: left out of the one-ack rule
        self.row("5.2", "wrong message type, magic or version → not answered",
                 "FAIL" if answered else "PASS",
                 f"answered: {', '.join(answered)}" if answered else "")

    # ------------------------------------------------------------------ in motion

    def _effect_rows(self, section: str, what: str, ack: AckMessage | None,
                     shows: Callable[[np.void], bool]) -> bool:
        """The first sample reflecting an accepted command is the one at the ack's t."""
        if ack is None or not ack.accepted:
            got = "no ack" if ack is None else f"refused {ack.reason.name}: {ack.text}"
            self.row(section, f"{what} accepted", "FAIL", got)
            return False
        period = 1.0 / self._rate
        self.wait_samples(lambda s: s["t"][-1] >= ack.device_time + 0.05, 2.0)
        s = self.samples(ack.device_time - 0.05)
        before, after = s[s["t"] < ack.device_time - period / 2], s[
            np.abs(s["t"] - ack.device_time) < period / 2]
        ok = len(after) == 1 and shows(after[0]) and not any(shows(x) for x in before[-1:])
        self.row("5.2", f"{what}: ack time is the first sample showing it",
                 "PASS" if ok else "FAIL",
                 "" if ok else f"ack t = {ack.device_time:.4f} s does not mark the change")
        return True

    def _motion_and_estop(self, info: DeviceInfo, supports_mode: bool) -> bool:
        n = len(info.joints)
        if supports_mode:
            self.ask(CommandType.SET_MODE, ALL_JOINTS, (ControlMode.POSITION, *[0.0] * n))
        self._hold()
        start = self.ask(CommandType.START)
        if not self._effect_rows("5.1", "START", start,
                                 lambda x: x["run_state"] == RunState.RUNNING):
            return False
        self.expect("5.4", "START while running → accepted", [
            ("START", self.send(CommandType.START), RefusalReason.NONE)])
        a0 = self.latest()["joints"]["angle"].astype(float)
        mid = np.array([(j.min_rad + j.max_rad) / 2 for j in info.joints])
        span = np.array([j.max_rad - j.min_rad for j in info.joints])
        direction = np.where(a0 <= mid, 1.0, -1.0)
        amplitude = np.minimum(MOTION_AMPLITUDE_RAD, span / 4) * direction
        omega = 2 * math.pi / MOTION_PERIOD_S
        t0 = time.monotonic()
        setpoints = []
        for k in itertools.count():
            t = k * SETPOINT_PERIOD_S
            if t >= ESTOP_AFTER_S:
                break
            target = a0 + amplitude * (1 - math.cos(omega * t)) / 2
            rate = amplitude * omega * math.sin(omega * t) / 2
            seq = self.send(CommandType.SETPOINT, ALL_JOINTS, setpoint_values(target, rate))
            setpoints.append(seq)
            time.sleep(max(0.0, t0 + (k + 1) * SETPOINT_PERIOD_S - time.monotonic()))
        sent_device_t = self.device_time_now()
        estop = self.ask(CommandType.EMERGENCY_STOP)
        not_ok = [seq for seq in setpoints
                  if (a := self.wait_ack(seq)) is None or not a.accepted]
        self.row("5.1", "SETPOINTs while running are accepted",
                 "FAIL" if not_ok else "PASS",
                 f"{len(not_ok)} of {len(setpoints)} not accepted" if not_ok else
                 f"{len(setpoints)} at {1 / SETPOINT_PERIOD_S:g} Hz")
        if not self._effect_rows("5.1", "EMERGENCY_STOP", estop,
                                 lambda x: bool(x["safety"] & SafetyFlag.ESTOP)):
            return False
        assert estop is not None
        latency = estop.device_time - sent_device_t
        self.row("5.1", f"EMERGENCY_STOP takes effect within {ESTOP_WITHIN_S * 1e3:g} ms",
                 "PASS" if latency <= ESTOP_WITHIN_S else "FAIL",
                 f"{latency * 1e3:.1f} ms after it was sent, ± one batch ("
                 f"{info.batch_size / self._rate * 1e3:g} ms): the device clock at sending is "
                 "estimated from the newest batch's arrival", timing=True)
        self._halt_row("4.3", "e-stop", estop.device_time)
        blocked = self.send(CommandType.SETPOINT, ALL_JOINTS, [x for a in a0 for x in (a, 0.0)])
        self.expect("5.2", "while latched: motion → ESTOP_ACTIVE, malformed → MALFORMED", [
            ("SETPOINT", blocked, RefusalReason.ESTOP_ACTIVE),
            ("START", self.send(CommandType.START), RefusalReason.ESTOP_ACTIVE),
            ("gain NaN", self.send_patched(CommandType.SET_ASSIST_GAIN, 0, (0.5,),
                                           values=(math.nan,)), RefusalReason.MALFORMED),
            ("STOP", self.send(CommandType.STOP), RefusalReason.NONE),
        ])
        latched = self.samples(estop.device_time)
        held = bool(len(latched)) and bool(np.all(latched["safety"] & SafetyFlag.ESTOP)) and \
            bool(np.all(latched["run_state"] == RunState.STOPPED))
        self.row("4.3", "ESTOP set and run state stopped from the ack's t on",
                 "PASS" if held else "FAIL")
        clear = self.ask(CommandType.CLEAR_EMERGENCY_STOP)
        if not self._effect_rows("5.1", "CLEAR_EMERGENCY_STOP", clear,
                                 lambda x: not x["safety"] & SafetyFlag.ESTOP):
            return False
        assert clear is not None
        self.wait_samples(lambda s: s["t"][-1] >= clear.device_time + 0.05, 2.0)
        after = self.samples(clear.device_time)
        stays = bool(np.all(after["run_state"] == RunState.STOPPED))
        self.row("5.1", "after CLEAR_EMERGENCY_STOP the device stays stopped until START",
                 "PASS" if stays else "FAIL")
        return True

    def _halt_row(self, section: str, what: str, from_t: float) -> None:
        """Every joint below MOVING_RAD_S within HALT_WITHIN_S of `from_t`, and staying so."""
        before = self.samples(from_t - 0.05)
        before = before[before["t"] < from_t]
        moving = float(np.abs(before["joints"]["velocity"]).max()) if len(before) else 0.0
        self.wait_samples(lambda s: s["t"][-1] >= from_t + HALT_WITHIN_S + 0.05, 3.0)
        s = self.samples(from_t)
        s = s[s["t"] <= from_t + HALT_WITHIN_S + 0.05]
        fast = np.abs(s["joints"]["velocity"]).max(axis=1) >= MOVING_RAD_S
        if moving < MOVING_RAD_S:
            self.row(section, f"{what}: the joints halt", "FAIL",
                     f"not measurable: the joints did not move before ({moving:.3f} rad/s)")
            return
        last_fast = int(np.flatnonzero(fast)[-1]) + 1 if fast.any() else 0
        halted_s = float(s["t"][last_fast] - from_t) if last_fast < len(s) else math.inf
        ok = halted_s <= HALT_WITHIN_S
        self.row(section, f"{what}: the joints halt within {HALT_WITHIN_S * 1e3:g} ms",
                 "PASS" if ok else "FAIL",
                 f"moving at {moving:.3f} rad/s, below {MOVING_RAD_S} rad/s after "
                 f"{halted_s * 1e3:.0f} ms ({halted_s * self._rate:.0f} samples)")

    def _watchdog(self, info: DeviceInfo) -> None:
        n = len(info.joints)
        self._hold()
        start = self.ask(CommandType.START)
        if start is None or not start.accepted:
            self.row("5.3", "watchdog", "FAIL", "START refused after the e-stop was cleared")
            return
        a0 = self.latest()["joints"]["angle"].astype(float)
        mid = np.array([(j.min_rad + j.max_rad) / 2 for j in info.joints])
        drift = np.where(a0 <= mid, DRIFT_SPEED_RAD_S, -DRIFT_SPEED_RAD_S)
        last = self.ask(CommandType.SETPOINT, ALL_JOINTS,
                        [x for j in range(n) for x in (a0[j], drift[j])])
        if last is None or not last.accepted:
            self.row("5.3", "watchdog", "FAIL", "the drifting setpoint was not accepted")
            return
        limit = WATCHDOG_TIMEOUT_S + WATCHDOG_SLACK_TICKS / self._rate

        def flagged(s: np.ndarray) -> bool:
            return bool(np.any(((s["safety"] & SafetyFlag.WATCHDOG) != 0)
                               & (s["t"] > last.device_time)))

        fired = self.wait_samples(flagged, limit + 2.0)
        s = self.samples(last.device_time)
        if not fired:
            self.ask(CommandType.STOP)  # the device would drift on: stop it now
            self.row("5.3", "WATCHDOG set after the watchdog time without commands", "FAIL",
                     f"not set within {limit + 2.0:.1f} s of silence")
            return
        first_t = float(s["t"][np.flatnonzero(s["safety"] & SafetyFlag.WATCHDOG)[0]])
        silent = first_t - last.device_time
        ok = MIN_WATCHDOG_S <= silent <= limit
        self.row("5.3", f"WATCHDOG set after {MIN_WATCHDOG_S * 1e3:g}..{limit * 1e3:g} ms "
                 "without commands", "PASS" if ok else "FAIL",
                 f"after {silent * 1e3:.0f} ms ({silent * self._rate:.0f} samples)")
        self._halt_row("5.3", "watchdog hold", first_t)
        resume = self._hold()
        self._effect_rows("5.3", "a command after the watchdog", resume,
                          lambda x: not x["safety"] & SafetyFlag.WATCHDOG)

    def _stamps(self, info: DeviceInfo) -> None:
        """§5.1's stamp: a late setpoint continues the reference from its stamp, not from
        when it arrived; a stamp in the future, older than the watchdog time or before the
        reference in force's is refused, an equal one accepted."""
        rule = "a late stamped SETPOINT is extrapolated from its stamp"
        self._hold()
        start = self.ask(CommandType.START)
        if start is None or not start.accepted:
            self.row("5.1", rule, "FAIL", "START refused")
            return
        # the stamp below must lie after the hold's (unstamped: applied before START)
        self.wait_samples(lambda s: s["t"][-1] >= start.device_time + 2 * STAMP_LATE_S, 2.0)
        last = self.latest()
        a0 = last["joints"]["angle"].astype(float)
        mid = np.array([(j.min_rad + j.max_rad) / 2 for j in info.joints])
        drift = np.where(a0 <= mid, DRIFT_SPEED_RAD_S, -DRIFT_SPEED_RAD_S)
        stamp = int(last["seq"]) + 1 - round(STAMP_LATE_S * self._rate)
        late = setpoint_values(a0, drift, stamp)
        ack = self.ask(CommandType.SETPOINT, ALL_JOINTS, late)
        # at once, while the stamp is well inside any watchdog time
        same = self.send(CommandType.SETPOINT, ALL_JOINTS, late)
        behind = self.send(CommandType.SETPOINT, ALL_JOINTS, (*late[:-1], stamp - 1))
        if ack is None or not ack.accepted:
            got = "no ack" if ack is None else f"refused {ack.reason.name}: {ack.text}"
            self.row("5.1", rule, "FAIL", got)
        else:
            self._extrapolated_row(rule, ack, a0, drift, stamp)
        self.expect("5.1", "SETPOINT stamp equal to the reference in force's → accepted",
                    [("the same stamp again", same, RefusalReason.NONE)])
        now = self.next_seq()
        old = max(0, now - round(STAMP_STALE_S * self._rate))
        self.expect("5.1", "SETPOINT stamp in the future, older than the watchdog time or "
                    "before the reference in force's → OUT_OF_RANGE", [
                        ("before the reference in force's", behind, RefusalReason.OUT_OF_RANGE),
                        (f"{STAMP_AHEAD_S * 1e3:g} ms ahead", self.send(
                            CommandType.SETPOINT, ALL_JOINTS, setpoint_values(
                                a0, 0 * drift, now + round(STAMP_AHEAD_S * self._rate))),
                         RefusalReason.OUT_OF_RANGE),
                        (f"{STAMP_STALE_S * 1e3:g} ms old", self.send(
                            CommandType.SETPOINT, ALL_JOINTS,
                            setpoint_values(a0, 0 * drift, old)), RefusalReason.OUT_OF_RANGE),
                    ])
        angles = self.latest()["joints"]["angle"].astype(float)
        self.ask(CommandType.SETPOINT, ALL_JOINTS,
                 setpoint_values(angles, 0 * drift, self.next_seq()))

    def _extrapolated_row(self, rule: str, ack: AckMessage, angle: np.ndarray,
                          velocity: np.ndarray, stamp: int) -> None:
        """Each sample's setpoint from the ack's on is angle + velocity·(seq − stamp)/rate."""
        self.wait_samples(lambda s: s["t"][-1] >= ack.device_time + STAMP_WINDOW_S, 2.0)
        s = self.samples(ack.device_time)[:round(STAMP_WINDOW_S * self._rate)]
        if not len(s):
            self.row("5.1", rule, "FAIL", "no samples after its ack")
            return
        offset = (s["seq"].astype(np.int64) - stamp)[:, None] / self._rate
        error = float(np.abs(s["joints"]["setpoint"] - (angle + velocity * offset)).max())
        tolerance = STAMP_TOLERANCE_TICKS * DRIFT_SPEED_RAD_S / self._rate
        lateness = int(s["seq"][0]) - stamp
        self.row("5.1", rule, "PASS" if error <= tolerance else "FAIL",
                 f"applied {lateness} samples after its stamp; the setpoints of the next "
                 f"{len(s)} samples are {error:.2g} rad from angle + velocity·(seq − stamp)"
                 f"/rate (tolerance {tolerance:.2g} rad; from its arrival they would be "
                 f"{DRIFT_SPEED_RAD_S * lateness / self._rate:.2g} rad off)")

    # ------------------------------------------------------------------ the whole run

    def _stream_rows(self, info: DeviceInfo) -> None:
        with self._lock:
            batches = list(self._batches)
        bad = [b.error for b in batches if b.batch is None]
        layout = []
        good = [b for b in batches if b.batch is not None]
        for b in good:
            batch = b.batch
            assert batch is not None
            if batch.kind != info.kind:
                layout.append(f"kind {batch.kind.label}, info says {info.kind.label}")
            if batch.n_sensors != len(info.sensors):
                layout.append(f"S = {batch.n_sensors}, info lists {len(info.sensors)} sensors")
            if len(batch) != info.batch_size and b is not good[-1]:
                layout.append(f"N = {len(batch)}, info batch_size {info.batch_size}")
            if batch.flags & ~int(BatchFlag.STREAM_START):
                layout.append(f"reserved batch flags {batch.flags:#x}")
        self.row("4.1", "every batch decodes: prefix, J, S, N, size, finite values",
                 "FAIL" if bad else "PASS",
                 f"{len(bad)} refused, first: {bad[0]}" if bad else f"{len(batches)} batches")
        self.row("4.1", "batches match the info (kind, S = sensors, N = batch_size)",
                 "FAIL" if layout else "PASS", "; ".join(sorted(set(layout))[:3]))
        if not good:
            return
        s = np.concatenate([b.batch.samples for b in good if b.batch is not None])
        steps = np.diff(s["seq"].astype(np.int64))
        irregular = np.flatnonzero(steps != 1)
        self.row("4.2", "seq +1 per tick, within and across batches",
                 "FAIL" if len(irregular) else "PASS",
                 f"{len(irregular)} breaks, first after seq {int(s['seq'][irregular[0]])} "
                 f"(+{int(steps[irregular[0]])})" if len(irregular) else f"{len(s)} samples")
        period = 1.0 / info.control_rate_hz
        dt = np.diff(s["t"])
        off = np.flatnonzero(np.abs(dt - period) > 1e-3 * period)
        self.row("4.2", "t advances 1 / control_rate_hz per sample",
                 "FAIL" if len(off) else "PASS",
                 f"{len(off)} steps differ, first {dt[off[0]] * 1e3:.4f} ms" if len(off) else "")
        span_wall = good[-1].arrival - good[0].arrival
        span_device = float(s["t"][-1] - good[0].batch.samples["t"][-1])
        ratio = span_device / span_wall if span_wall > 0 else 0.0
        self.row("4", "real time: device seconds per wall-clock second",
                 "PASS" if abs(ratio - 1) <= RATE_TOLERANCE else "FAIL",
                 f"{ratio:.3f} over {span_wall:.1f} s", timing=True)
        flagged = [i for i, b in enumerate(good) if b.batch.flags & BatchFlag.STREAM_START]
        later = [i for i in flagged if i > 0]
        if later:
            status, detail = "FAIL", (f"set on {len(later)} later batch(es), first the "
                                      f"{later[0] + 1}th: mid-stream it reads as a restart")
        elif flagged:
            status, detail = "PASS", ""
        elif self.already_up:
            status, detail = "PASS", "first batch not observed (device already up)"
        else:
            # §1: a device publishes whether or not anyone listens, so the batches it sent
            # before this check's subscription reached it are lost; that is no fault of its
            status, detail = "SKIP", ("the first batch did not reach the check (sent before "
                                      "its subscription reached the device); no later batch "
                                      "is flagged")
        self.row("4.1", "STREAM_START on the first batch only", status, detail)

    def _ack_rows(self) -> None:
        time.sleep(DEFAULT_ACK_TIMEOUT_S)  # the last command's ack may be on its way
        with self._lock:
            sent = {seq: c for seq, c in self._sent.items() if c.ctype >= 0}
            stray = list(self._stray_acks)
        missing = [seq for seq, c in sent.items() if not c.acks]
        doubled = [seq for seq, c in sent.items() if len(c.acks) > 1]
        wrong_type = [seq for seq, c in sent.items()
                      if c.acks and int(c.acks[0].command_type) != c.ctype]
        problems = []
        if missing:
            names = sorted({_type_name(sent[s].ctype) for s in missing})
            problems.append(f"{len(missing)} without an ack ({', '.join(names)})")
        if doubled:
            problems.append(f"{len(doubled)} answered more than once")
        if wrong_type:
            problems.append(f"{len(wrong_type)} acks name another command type")
        problems += stray[:3]
        self.row("5.2", "exactly one ack per command, naming its type",
                 "FAIL" if problems else "PASS",
                 "; ".join(problems) or f"{len(sent)} commands")
        delays = [c.answered_at[0] - c.at for c in sent.values() if c.answered_at]
        late = [d for d in delays if d > DEFAULT_ACK_TIMEOUT_S]
        self.row("5.2", f"acks within the ack timeout ({DEFAULT_ACK_TIMEOUT_S * 1e3:g} ms)",
                 "FAIL" if late else "PASS",
                 f"{len(late)} late; slowest {max(delays, default=0.0) * 1e3:.0f} ms, median "
                 f"{float(np.median(delays)) * 1e3 if delays else 0.0:.1f} ms", timing=True)


def _type_name(ctype: int) -> str:
    try:
        return CommandType(ctype).name
    except ValueError:
        return f"type {ctype}"


def format_table(rows: Sequence[Row]) -> str:
    """The rows as a fixed-width table, then a one-line verdict."""
    width = max((len(r.rule) for r in rows), default=4)
    lines = [f"{'§':5s} {'rule':{width}s} result  detail"]
    lines += [f"{r.section:5s} {r.rule:{width}s} {r.status:7s} {r.detail}" for r in rows]
    counts = {s: sum(r.status == s for r in rows) for s in ("PASS", "FAIL", "WARN", "SKIP")}
    verdict = "FAILS the protocol" if counts["FAIL"] else "conforms"
    lines.append(f"\n{verdict}: " + ", ".join(f"{v} {k.lower()}" for k, v in counts.items()))
    return "\n".join(lines)


def failed(rows: Sequence[Row]) -> bool:
    return any(r.status == "FAIL" for r in rows)


def check_device(config: zenoh.Config, device_id: str, *, wait_s: float = 30.0,
                 log: Callable[[str], None] | None = None) -> list[Row]:
    """Open a Zenoh session, check `device_id`, close; returns the rows."""
    transport = ZenohTransport.open(config)
    try:
        checker = DeviceCheck(transport, device_id, log=log)
        try:
            return checker.run(wait_s)
        finally:
            checker.close()
    finally:
        transport.close()


def device_check_command(args: Any) -> int:
    """`exotwin device-check`: the table (or --json) on stdout, progress on stderr."""
    from server.config import ZenohOptions
    from server.errors import UsageError

    validate_id(args.device_id, "device id")
    if not (args.zenoh_connect or args.zenoh_listen or args.zenoh_config):
        raise UsageError("give --zenoh-connect EP or --zenoh-listen EP (or --zenoh-config)")
    config = ZenohOptions.from_args(args).config(allow_remote=args.allow_remote)

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    rows = check_device(config, args.device_id, wait_s=args.wait, log=progress)
    if args.json:
        print(json.dumps({"device_id": args.device_id, "conforms": not failed(rows),
                          "rows": [asdict(r) for r in rows]}, indent=2))
    else:
        print(format_table(rows))
    return 1 if failed(rows) else 0

