"""Run one simulated device as a Zenoh device that speaks only the device protocol.

A simulated device (a virtual-device FMU: plant, firmware with its controller and safety
supervisor, and a simulated wearer) is paced to real time and wrapped in exactly what a real
exoskeleton's firmware does on the network (docs/device-protocol.md §9): an `info`
queryable, a `command` subscriber, `state` and `ack` publishers, then the liveliness token.
The server cannot tell it from hardware.

Three threads, so that the network can never stall control:
- the **control loop** (the caller's thread) wakes once per state batch against absolute
  deadlines t_k = t0 + k·10 ms on the monotonic clock, drains the command queue, and steps
  the batch with one fmi3DoStep (the firmware inside runs the 10 ticks); so any command,
  the emergency stop included, takes effect at the first tick of the next batch (≤ one
  batch, 10 ms). A late wake-up steps the missed batches back to back: device time stays
  exact, and the lateness is counted. (A kind still on the Python loop wakes every tick.)
- a **state publisher** thread turns rows of channels into protocol batches and publishes
  them (state is BLOCK congestion control: a put may wait for the network);
- an **ack publisher** thread, separate so that an ack never waits behind queued telemetry.
Commands arrive on Zenoh's own callback thread, are validated there (§5.1 order) and handed
to the control loop through a queue.

    exotwin device --sim elbow --id e1 --connect tcp/127.0.0.1:7447
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from fmus.anthropometry import Patient
from fmus.devices import device as device_spec
from fmus.virtual_device import BATCH
from server.config import ZenohOptions
from server.errors import UsageError, user_input
from server.precise_sleep import sleep_until, tighten_timer_slack
from server.protocol import (
    ALL_JOINTS,
    COMMAND_HEADER_SIZE,
    AckMessage,
    AckStatus,
    BatchFlag,
    Command,
    CommandType,
    CueEffort,
    DeviceInfo,
    DeviceKind,
    JointInfo,
    ProtocolError,
    RefusalReason,
    StateEncoder,
    ack_key,
    alive_key,
    command_key,
    decode_command,
    decode_command_header,
    encode_ack,
    encode_info,
    info_key,
    split_setpoint,
    state_key,
    validate_id,
)
from server.transport import Transport, ZenohTransport
from sessions.device_interface import JOINT_FIELDS, RunState
from sessions.simulated.virtual import VirtualDevice, simulated_device
from sessions.simulated_patient import PatientProfile, with_wearer

log = logging.getLogger(__name__)

DEFAULT_BATCH_SIZE = 10
# Refused with FAULT while a safe stop is latched (§5.1): they would move the joints.
MOTION_COMMANDS = frozenset({CommandType.SETPOINT, CommandType.SET_MODE,
                             CommandType.PATIENT_CUE, CommandType.START})
# A control loop further behind than this (the process was suspended, the machine froze)
# re-anchors its deadlines instead of bursting through thousands of ticks at full speed.
MAX_BACKLOG_S = 0.5
# Batches waiting for the network: 1000 × 10 ms = 10 s of telemetry. Beyond that the
# network is gone for good; dropping (and counting) keeps control running.
STATE_QUEUE_BATCHES = 1000
FIRMWARE = "exotwin simulated device (server.device_host)"
OVERRUN_BIN_S = 1e-4
OVERRUN_BINS = 500  # 0..50 ms


@dataclass
class HostStats:
    """What the host measured about itself (times in s on the monotonic clock)."""

    ticks: int = 0
    missed_deadlines: int = 0  # ticks whose sample was ready after the end of their period
    max_lateness_s: float = 0.0  # worst (tick start − its deadline t0 + k·dt)
    max_overrun_s: float = 0.0  # worst (sample ready − end of its period), 0 if never late
    resyncs: int = 0  # deadline re-anchors after a backlog > MAX_BACKLOG_S
    batches_queued: int = 0
    batches_published: int = 0
    batches_dropped: int = 0  # state queue full (network stalled for > 10 s)
    encode_errors: int = 0  # a batch the protocol refuses (e.g. a non-finite angle)
    commands: int = 0  # answered commands
    refused: int = 0
    unanswered: int = 0  # commands whose header could not be trusted (§5.2)
    acks_published: int = 0
    max_command_delay_ticks: int = 0  # ticks started between receipt and application
    max_command_delay_s: float = 0.0  # wall time from receipt to application
    elapsed_s: float = 0.0
    cpu_s: float = 0.0  # CPU time of the whole process (all its threads) over the run
    # overrun_histogram[i]: ticks whose sample was ready i·0.1 ms .. (i+1)·0.1 ms after the
    # end of their period (the last bin collects everything later)
    overrun_histogram: list[int] = dataclasses.field(
        default_factory=lambda: [0] * OVERRUN_BINS)

    @property
    def missed_fraction(self) -> float:
        return self.missed_deadlines / self.ticks if self.ticks else 0.0

    @property
    def cpu_share(self) -> float:
        """Share of one core the process used over the run."""
        return self.cpu_s / self.elapsed_s if self.elapsed_s else 0.0

    def fraction_later_than(self, seconds: float) -> float:
        """Share of ticks whose sample was ready more than `seconds` after its period ended
        (0 → `missed_fraction`; 0.01 → later than one 10-sample batch)."""
        if not self.ticks:
            return 0.0
        first = min(OVERRUN_BINS - 1, int(seconds / OVERRUN_BIN_S))
        return sum(self.overrun_histogram[first:]) / self.ticks

    def as_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        del d["overrun_histogram"]
        return {**d, "missed_fraction": self.missed_fraction, "cpu_share": self.cpu_share,
                "later_than_1ms_fraction": self.fraction_later_than(1e-3),
                "later_than_10ms_fraction": self.fraction_later_than(1e-2)}


@dataclass
class _PendingCommand:
    command: Command
    received_tick: int  # the host's ticks-started counter at receipt
    received_at: float  # monotonic


@dataclass
class _Outcome:
    accepted: bool
    reason: RefusalReason = RefusalReason.NONE
    text: str = ""


def _refused(reason: RefusalReason, text: str) -> _Outcome:
    return _Outcome(False, reason, text)


def validate_command(payload: bytes, n_joints: int) -> tuple[int, int, Command | None, _Outcome]:
    """(seq, type byte, command or None, outcome) per the refusal order of §5.1.

    Raises ProtocolError when the command cannot be answered at all (too short, wrong
    magic or version: its seq cannot be trusted).
    """
    seq, ctype = decode_command_header(payload)
    joint, n = payload[17], payload[18]
    if len(payload) != COMMAND_HEADER_SIZE + 8 * n:
        return seq, ctype, None, _refused(
            RefusalReason.MALFORMED,
            f"command is {len(payload)} bytes, {n} values need {COMMAND_HEADER_SIZE + 8 * n}")
    if ctype not in CommandType._value2member_map_:
        return seq, ctype, None, _refused(RefusalReason.UNKNOWN_COMMAND,
                                          f"unknown command type {ctype}")
    if joint != ALL_JOINTS and joint >= n_joints:
        return seq, ctype, None, _refused(
            RefusalReason.BAD_JOINT, f"joint {joint}: this device has joints 0..{n_joints - 1}")
    try:
        cmd = decode_command(payload)
    except ProtocolError as exc:
        return seq, ctype, None, _refused(RefusalReason.MALFORMED, str(exc))
    problem = _shape_problem(cmd, n_joints)
    if problem:
        return seq, ctype, None, _refused(RefusalReason.MALFORMED, problem)
    return seq, ctype, cmd, _Outcome(True)


def _shape_problem(cmd: Command, n_joints: int) -> str:
    """What makes a decoded command malformed for a device with `n_joints` joints ('' if
    nothing): the value counts that depend on J, and the integers carried as f64."""
    n = len(cmd.values)
    if cmd.type == CommandType.SETPOINT and cmd.joint == ALL_JOINTS and \
            n not in (2 * n_joints, 2 * n_joints + 1):
        return (f"SETPOINT for all joints needs {2 * n_joints} values, or {2 * n_joints + 1} "
                f"with the stamp, got {n}")
    if cmd.type == CommandType.SET_MODE:
        if n != 1 + n_joints:
            return f"SET_MODE needs the mode and {n_joints} loads, got {n} values"
        if not float(cmd.values[0]).is_integer():
            return f"SET_MODE: mode {cmd.values[0]!r} is not an integer"
    if cmd.type == CommandType.PATIENT_CUE:
        if n not in (3 * n_joints + 1, 3 * n_joints + 2):
            return (f"PATIENT_CUE needs {3 * n_joints + 1} values (or {3 * n_joints + 2} with "
                    f"the effort), got {n}")
        if not float(cmd.values[3 * n_joints]).is_integer():
            return (f"PATIENT_CUE: completed repetitions {cmd.values[3 * n_joints]!r} is not an "
                    "integer")
        if n == 3 * n_joints + 2 and cmd.values[-1] not in tuple(map(float, CueEffort)):
            return (f"PATIENT_CUE: effort {cmd.values[-1]!r} is not 0 (follow), 1 (relaxed) "
                    "or 2 (maximal)")
    return ""


def _cue_effort(cmd: Command, n_joints: int) -> CueEffort:
    """A well-formed PATIENT_CUE's effort (FOLLOW when the value is absent)."""
    return (CueEffort(int(cmd.values[-1])) if len(cmd.values) == 3 * n_joints + 2
            else CueEffort.FOLLOW)


def device_info(device: VirtualDevice, device_id: str,
                batch_size: int = DEFAULT_BATCH_SIZE) -> DeviceInfo:
    """The info document (§6) of a simulated device: mechanical limits and speed limits from
    its supervisor, what its actuators deliver, its plant parameters as floats (SI), its
    extra channels as sensors."""
    limits = device.limits
    unit = device.command_unit
    joints = tuple(
        JointInfo(name, float(lo), float(hi), unit, float(torque), float(speed))
        for name, (lo, hi), torque, speed in zip(
            limits.joints, limits.mechanical_range, device.torque_capacity,
            limits.speed_cap, strict=True)
    )
    params = {
        name: float(value) for name, value in dataclasses.asdict(device.parameters).items()
        if isinstance(value, int | float | np.floating) and not isinstance(value, bool)
        and math.isfinite(float(value))
    }
    return DeviceInfo(
        device_id=device_id, kind=DeviceKind.parse(device.kind), joints=joints,
        control_rate_hz=1.0 / device.dt, batch_size=batch_size, model_parameters=params,
        sensors=sensor_names(device), simulated=True, firmware=FIRMWARE,
    )


def sensor_names(device: VirtualDevice) -> tuple[str, ...]:
    """The protocol's extra channels: everything after the per-joint fields."""
    return device.channels[3 + len(JOINT_FIELDS) * len(device.joints):]


class DeviceHost:
    """One virtual device (its FMU: plant, firmware and wearer) on a transport, speaking
    the device protocol.

    `open()` declares the protocol entities (token last), `run()` runs the paced control
    loop in the calling thread until the duration or `stop_event`, `close()` flushes and
    withdraws everything. `stats` may be read at any time.
    """

    def __init__(self, device: VirtualDevice, device_id: str, transport: Transport, *,
                 batch_size: int = DEFAULT_BATCH_SIZE, owns_transport: bool = False) -> None:
        if not 1 <= batch_size <= 4096:
            raise ValueError(f"batch_size must be 1..4096, got {batch_size}")
        self.device = device
        self.device_id = validate_id(device_id, "device id")
        self.transport = transport
        self.batch_size = batch_size
        self.kind = DeviceKind.parse(device.kind)
        self.n_joints = len(device.joints)
        self.sensors = sensor_names(device)
        self.info = device_info(device, device_id, batch_size)
        self._encoder = StateEncoder(self.kind, self.n_joints, len(self.sensors))
        self.stats = HostStats()
        self._stats_lock = threading.Lock()
        self.t0_monotonic: float | None = None
        self._owns_transport = owns_transport
        self._commands: queue.SimpleQueue[_PendingCommand] = queue.SimpleQueue()
        # SimpleQueue (C, no condition variable): the control loop puts 100 batches a
        # second; only it puts, so its qsize() bounds the queue exactly enough
        self._state_q: queue.SimpleQueue[tuple[int, np.ndarray, int] | None] = \
            queue.SimpleQueue()
        self._ack_q: queue.SimpleQueue[AckMessage | None] = queue.SimpleQueue()
        self._ticks_started = 0
        self._first_batch = True
        self._handles: list[Any] = []
        self._threads: list[threading.Thread] = []
        self._opened = False
        self._closed = False
        self._keys = {"state": state_key(device_id), "ack": ack_key(device_id)}

    # ------------------------------------------------------------------ network side

    def open(self) -> None:
        """Declare info, command, publishers and, last, the liveliness token (§1)."""
        if self._opened:
            return
        self._opened = True
        for target, name in ((self._publish_states, "state"), (self._publish_acks, "ack")):
            thread = threading.Thread(target=target, name=f"{self.device_id}-{name}",
                                      daemon=True)
            thread.start()
            self._threads.append(thread)
        info_payload = encode_info(self.info)
        self._handles.append(self.transport.declare_queryable(
            info_key(self.device_id), lambda _selector: info_payload))
        self._handles.append(self.transport.subscribe(command_key(self.device_id),
                                                      self._on_command))
        publisher = getattr(self.transport, "publisher", None)
        if publisher is not None:  # declare now: the first batch must not pay for it
            publisher(self._keys["state"])
            publisher(self._keys["ack"])
        self._handles.append(self.transport.declare_token(alive_key(self.device_id)))

    def _publish_states(self) -> None:
        while True:
            item = self._state_q.get()
            if item is None:
                return
            first_seq, rows, flags = item
            try:
                payload = self._encoder.encode(rows, first_seq, flags)
            except ProtocolError as exc:
                self.stats.encode_errors += 1
                log.error("%s: batch at seq %d not sent: %s", self.device_id, first_seq, exc)
                continue
            try:
                self.transport.publish(self._keys["state"], payload)
                self.stats.batches_published += 1
            except Exception:  # a closed session at shutdown; keep draining
                log.exception("%s: publishing state failed", self.device_id)

    def _publish_acks(self) -> None:
        while True:
            ack = self._ack_q.get()
            if ack is None:
                return
            try:
                self.transport.publish(self._keys["ack"], encode_ack(ack))
                self.stats.acks_published += 1
            except Exception:
                log.exception("%s: publishing ack %d failed", self.device_id, ack.seq)

    def _on_command(self, _key: str, payload: bytes) -> None:
        """Zenoh's thread: validate the wire format; the control loop applies it."""
        try:
            seq, ctype, cmd, outcome = validate_command(payload, self.n_joints)
        except ProtocolError as exc:
            self.stats.unanswered += 1
            log.warning("%s: command not answered: %s", self.device_id, exc)
            return
        if cmd is None:
            # Refused on its format: answer now, at the time of refusal.
            self._answer(seq, ctype, outcome, self.device.tick_count * self.device.dt)
            return
        self._commands.put(_PendingCommand(cmd, self._ticks_started, time.monotonic()))

    def _answer(self, seq: int, ctype: int, outcome: _Outcome, device_time: float) -> None:
        with self._stats_lock:  # both the control loop and Zenoh's thread answer
            self.stats.commands += 1
            if not outcome.accepted:
                self.stats.refused += 1
        status = AckStatus.ACCEPTED if outcome.accepted else AckStatus.REFUSED
        reason = RefusalReason.NONE if outcome.accepted else outcome.reason
        text = outcome.text.encode("utf-8")[:1024].decode("utf-8", "ignore")
        self._ack_q.put(AckMessage(seq, ctype, status, device_time, reason, text))

    # ------------------------------------------------------------------ control side

    def _drain_commands(self) -> None:
        if self._commands.empty():  # most batches: no exception raised for nothing
            return
        dev = self.device
        while True:
            try:
                pending = self._commands.get_nowait()
            except queue.Empty:
                return
            outcome = self._apply(pending.command)
            delay_ticks = self._ticks_started - pending.received_tick
            delay_s = time.monotonic() - pending.received_at
            st = self.stats
            st.max_command_delay_ticks = max(st.max_command_delay_ticks, delay_ticks)
            st.max_command_delay_s = max(st.max_command_delay_s, delay_s)
            # Accepted: the first sample reflecting it is the one this tick produces.
            # Refused: now, the time of the last sample.
            tick = dev.tick_count + 1 if outcome.accepted else dev.tick_count
            self._answer(pending.command.seq, pending.command.type, outcome, tick * dev.dt)

    def _apply(self, cmd: Command) -> _Outcome:
        """Device-state checks of §5.1, then the virtual device's own command method."""
        dev = self.device
        ctype = cmd.type
        if ctype == CommandType.EMERGENCY_STOP:
            outcome = self._from_ack(dev.emergency_stop("a protocol command"), ctype)
            dev.stop()  # §5.1: latch ESTOP *and* run state → stopped
            return outcome
        if ctype == CommandType.CLEAR_EMERGENCY_STOP:
            return self._from_ack(dev.clear_emergency_stop("a protocol command"), ctype)
        if dev.estop and ctype != CommandType.STOP:  # stopping is always allowed
            return _refused(RefusalReason.ESTOP_ACTIVE,
                            f"{ctype.name} refused: the emergency stop is latched; clear it first")
        joints = range(self.n_joints) if cmd.joint == ALL_JOINTS else (cmd.joint,)
        beyond = self._beyond_bounds(cmd)
        if beyond:
            return _refused(RefusalReason.OUT_OF_RANGE, beyond)
        if ctype == CommandType.SETPOINT:
            pairs, stamp = split_setpoint(cmd)
            # The device extrapolates every joint's reference linearly from its last
            # setpoint's stamp; a one-joint setpoint restarts that clock for all joints,
            # so the others continue from where their extrapolation is at its stamp.
            target, velocity = dev.reference(stamp)
            # A setpoint beyond the range of motion is accepted and clamped by the
            # supervisor (ROM_LIMIT flag), as on every device: a protocol whose
            # range was just narrowed must not lose its whole reference.
            for j, (angle, rate) in zip(joints, pairs, strict=True):
                target[j], velocity[j] = angle, rate
            return self._from_ack(dev.set_setpoint(target, velocity, stamp), ctype)
        if ctype == CommandType.SET_ASSIST_GAIN:
            gain = cmd.values[0]
            if not 0.0 <= gain <= 1.0:
                return _refused(RefusalReason.OUT_OF_RANGE,
                                f"assist gain {gain} is outside [0, 1] (0-100 %)")
            for j in joints:
                outcome = self._from_ack(dev.set_assist_gain(j, gain), ctype)
                if not outcome.accepted:
                    return outcome
            return _Outcome(True)
        if ctype == CommandType.SET_RANGE_OF_MOTION:
            low, high = cmd.values
            for j in joints:
                mech_lo, mech_hi = dev.limits.mechanical_range[j]
                if low < mech_lo or high > mech_hi:
                    return _refused(RefusalReason.OUT_OF_RANGE,
                                    f"range [{low:.4f}, {high:.4f}] rad for {dev.joints[j]} is "
                                    f"outside the mechanical limits [{mech_lo:.4f}, "
                                    f"{mech_hi:.4f}] rad")
            texts = []
            for j in joints:
                outcome = self._from_ack(dev.set_range_of_motion(j, low, high), ctype)
                if not outcome.accepted:
                    return outcome
                texts.append(outcome.text)
            return _Outcome(True, text="; ".join(t for t in texts if t))
        if ctype == CommandType.START:
            return self._from_ack(dev.start(), ctype)
        if ctype == CommandType.PAUSE:
            if dev.run_state != RunState.RUNNING:
                return _refused(RefusalReason.INVALID_STATE,
                                f"pause refused: the device is {dev.run_state.name.lower()}, "
                                "not running")
            return self._from_ack(dev.pause(), ctype)
        if ctype == CommandType.STOP:
            return self._from_ack(dev.stop(), ctype)
        n = self.n_joints
        if ctype == CommandType.SET_MODE:
            return self._from_ack(dev.set_mode(int(cmd.values[0]), np.array(cmd.values[1:])),
                                  ctype)
        if ctype == CommandType.PATIENT_CUE:
            cue = np.array(cmd.values[:3 * n]).reshape(n, 3)
            effort = _cue_effort(cmd, n)
            return self._from_ack(dev.set_patient_cue(
                cue[:, 0], cue[:, 1], cue[:, 2], int(cmd.values[3 * n]),
                relaxed=effort == CueEffort.RELAXED, maximal=effort == CueEffort.MAXIMAL), ctype)
        return _refused(RefusalReason.UNKNOWN_COMMAND, f"command {ctype.name} not supported")

    def _beyond_bounds(self, cmd: Command) -> str:
        """Why a wearer's push is beyond what the device's actuators deliver ('' if not):
        refused on the wire, so that an absurd but finite number never reaches the simulated
        wearer. Setpoint velocities and loads are the firmware's to refuse (the device's
        own speed caps and torque capacity, which the info document states, §6)."""
        if cmd.type != CommandType.PATIENT_CUE:
            return ""
        maximal = _cue_effort(cmd, self.n_joints) == CueEffort.MAXIMAL
        torque = [j.max_torque_nm for j in self.info.joints]
        for j in range(self.n_joints):
            push = cmd.values[3 * j + 2]
            # a maximal effort asks for a share of the patient's own maximum: the device
            # holds what it can, and the test notices when it cannot (docs/assessments.md)
            if maximal and abs(push) > 1.0:
                return (f"maximal effort share {push:.4g} at the {self.device.joints[j]} is "
                        "outside [-1, 1]")
            if not maximal and abs(push) > torque[j]:
                return (f"push {push:.4g} N·m at the {self.device.joints[j]} is beyond its "
                        f"actuator capacity ({float(torque[j]):.4g} N·m)")
        return ""

    def _from_ack(self, ack: Any, ctype: CommandType) -> _Outcome:
        if ack.accepted:
            return _Outcome(True, text=ack.message)
        state_commands = (CommandType.START, CommandType.PAUSE, CommandType.STOP,
                          CommandType.CLEAR_EMERGENCY_STOP)
        if self.device.fault is not None and ctype in MOTION_COMMANDS:
            reason = RefusalReason.FAULT  # the firmware refuses motion after a safe stop
        elif ctype in state_commands:
            reason = (RefusalReason.FAULT if self.device.fault is not None
                      else RefusalReason.INVALID_STATE)
        else:
            reason = RefusalReason.OUT_OF_RANGE
        return _refused(reason, ack.message)

    def _emit_batch(self, rows: np.ndarray, first_seq: int, owned: bool = False) -> None:
        """Hand a batch to the publisher thread; `owned`: the rows are not reused (a
        virtual device's batch), so they need no copy."""
        flags = BatchFlag.STREAM_START if self._first_batch else 0
        self._first_batch = False
        if self._state_q.qsize() >= STATE_QUEUE_BATCHES:
            self.stats.batches_dropped += 1
            return
        self._state_q.put((first_seq, rows if owned else rows.copy(), int(flags)))
        self.stats.batches_queued += 1

    def run(self, duration_s: float | None = None, stop_event: threading.Event | None = None,
            *, realtime: bool = True) -> HostStats:
        """The control loop, in the calling thread, until `duration_s` (device time) or
        `stop_event`. Real time: a virtual device (firmware in its FMU) wakes once per
        state batch, at the end of the batch's period (so that no sample is ahead of real
        time), steps the batch with one fmi3DoStep and hands it to the publisher thread;
        a Python device loop wakes at the start of each tick. The k-th wake-up is no
        earlier than its place on the absolute grid t0 + k·period and a late loop catches
        up back to back on the same grid, so device time never drifts from the monotonic
        clock (except after a backlog > MAX_BACKLOG_S, counted as a resync); a step is
        late when it ends more than one period after its wake-up time. `realtime=False`
        runs as fast as the CPU allows (replay, benchmarks)."""
        self.open()
        batched = hasattr(self.device, "step_batch") and self.batch_size == BATCH
        ticks_per_step = self.batch_size if batched else 1
        dev, st = self.device, self.stats
        period = dev.dt * ticks_per_step
        lag = 1 if batched else 0  # a batch is stepped once its period has passed
        n_ticks = None if duration_s is None else max(0, round(duration_s / dev.dt))
        rows = np.empty((self.batch_size, len(dev.channels)))
        filled = 0
        first_seq = dev.tick_count + 1
        clock = time.monotonic
        tighten_timer_slack()
        t0 = clock()
        cpu0 = time.process_time()
        self.t0_monotonic = t0
        k = 0
        try:
            done = 0
            while n_ticks is None or done < n_ticks:
                if stop_event is not None and stop_event.is_set():
                    break
                if realtime:
                    deadline = t0 + (k + lag) * period
                    now = clock()
                    if now < deadline:
                        sleep_until(deadline)
                        now = clock()
                    late = now - deadline
                    if late > MAX_BACKLOG_S:
                        st.resyncs += 1
                        t0 += late
                        deadline = now
                        late = 0.0
                    if late > st.max_lateness_s:
                        st.max_lateness_s = late
                if batched and n_ticks is not None:  # a duration that ends inside a batch
                    ticks_per_step = min(BATCH, n_ticks - done)
                # commands apply from the step's first tick: count it as started first
                self._ticks_started += 1
                self._drain_commands()
                self._ticks_started += ticks_per_step - 1
                if batched:
                    self._emit_batch(dev.step_batch(ticks_per_step), first_seq, owned=True)
                    first_seq += ticks_per_step
                else:
                    rows[filled] = dev.tick()
                    filled += 1
                    if filled == self.batch_size:
                        self._emit_batch(rows, first_seq)
                        first_seq += filled
                        filled = 0
                k += 1
                done += ticks_per_step
                st.ticks += ticks_per_step
                if realtime:
                    overrun = clock() - (deadline + period)
                    if overrun > 0:  # every tick of a late step missed its deadline
                        st.missed_deadlines += ticks_per_step
                        st.overrun_histogram[min(OVERRUN_BINS - 1,
                                                 int(overrun / OVERRUN_BIN_S))] += \
                            ticks_per_step
                        if overrun > st.max_overrun_s:
                            st.max_overrun_s = overrun
        finally:
            if filled:
                self._emit_batch(rows[:filled], first_seq)
            st.elapsed_s = clock() - t0
            st.cpu_s = time.process_time() - cpu0
        return st

    def close(self, timeout_s: float = 5.0) -> None:
        """Publish what is queued, then withdraw the token and every entity."""
        if self._closed:
            return
        self._closed = True
        self._state_q.put(None)
        self._ack_q.put(None)
        for thread in self._threads:
            thread.join(timeout_s)
        for handle in reversed(self._handles):
            handle.close()
        self._handles.clear()
        self.device.close()
        if self._owns_transport:
            self.transport.close()


def make_device(kind: str, *, patient: Patient | None = None,
                profile: PatientProfile | None = None, parameters: Any | None = None,
                **options: Any) -> Any:
    """The simulated device of `kind` (its virtual-device FMU where it has one) from a
    patient, explicit parameters, or the defaults."""
    if parameters is None:
        spec = device_spec(kind)
        parameters = spec.for_patient(patient) if patient else spec.default_parameters()
    return simulated_device(kind, parameters, profile, options)


def run_simulated_device(
    kind: str,
    device_id: str,
    transport_config: zenoh.Config | Transport,
    *,
    patient: Patient | None = None,
    profile: PatientProfile | None = None,
    duration_s: float | None = None,
    batch_size: int = DEFAULT_BATCH_SIZE,
    stop_event: threading.Event | None = None,
    on_ready: Callable[[DeviceHost], None] | None = None,
    realtime: bool = True,
    options: Mapping[str, Any] | None = None,
) -> HostStats:
    """Run a simulated `kind` device as protocol device `device_id` until `duration_s`
    (s of device time) or `stop_event`; returns the host's statistics.

    `transport_config` is a zenoh.Config (a session is opened and closed here) or an open
    Transport (shared, e.g. several devices in one process; left open). `on_ready` is
    called once the liveliness token is declared, before the first tick. `options`: the
    simulated device's (the side it is worn on).
    """
    owns = isinstance(transport_config, zenoh.Config)
    transport: Transport = (ZenohTransport.open(transport_config) if owns
                            else transport_config)  # type: ignore[assignment]
    device = make_device(kind, patient=patient, profile=profile, **dict(options or {}))
    host = DeviceHost(device, device_id, transport, batch_size=batch_size, owns_transport=owns)
    try:
        host.open()
        if on_ready is not None:
            on_ready(host)
        return host.run(duration_s, stop_event, realtime=realtime)
    finally:
        host.close()


# --------------------------------------------------------------------------- command line


def unchecked_listener(config: zenoh.Config, listen: list[str]) -> list[str]:
    """The endpoints of `--zenoh-listen` that accept peers without checking who connects:
    a device's file from `exotwin zenoh-credentials` holds no dictionary (it would carry
    the server's password), so only a device that connects out is protected by logins."""
    checked = (json.loads(config.get_json("transport/auth/usrpwd/dictionary_file") or "null")
               or json.loads(config.get_json("transport/link/tls/enable_mtls") or "false"))
    return [] if checked else list(listen)


def device_command(args: argparse.Namespace) -> int:
    """`exotwin device --sim KIND --id ID ...`: prints one JSON line when ready and one
    with the statistics when it stops (SIGINT/SIGTERM, --duration or stdin EOF)."""
    patient = None
    if args.patient_mass is not None or args.patient_height is not None:
        if args.patient_mass is None or args.patient_height is None:
            raise UsageError("give both --patient-mass and --patient-height")
        with user_input():  # the body's range check
            patient = Patient(body_mass=args.patient_mass, height=args.patient_height,
                              sex=args.sex)
    validate_id(args.id, "device id")
    from server.cli_sessions import parse_settings  # the CLI's NAME=VALUE pairs

    with user_input():  # the profile's range checks
        profile = with_wearer(PatientProfile(strength=args.strength,
                                             affected_side=args.affected_side, seed=args.seed),
                              parse_settings(args.wearer, "--wearer"))
    config = ZenohOptions.from_args(args).config(allow_remote=args.allow_remote)
    open_listener = unchecked_listener(config, args.zenoh_listen)
    if open_listener:
        print(f"warning: this device listens on {', '.join(open_listener)} and checks no "
              "login (no user/password dictionary, no mutual TLS in its Zenoh config): any "
              "peer that reaches it can command it; connect out to the server instead, or "
              "see docs/zenoh-routers.md", file=sys.stderr, flush=True)
    stop = threading.Event()

    def on_signal(_signum: int, _frame: object) -> None:
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    if args.stop_on_stdin_eof:
        def watch_stdin() -> None:
            sys.stdin.read()
            stop.set()

        threading.Thread(target=watch_stdin, daemon=True).start()

    def ready(host: DeviceHost) -> None:
        print(json.dumps({"event": "ready", "device_id": host.device_id, "kind": args.sim,
                          "sensors": list(host.sensors)}), flush=True)

    batch_size = DEFAULT_BATCH_SIZE if args.batch_size is None else args.batch_size
    stats = run_simulated_device(
        args.sim, args.id, config, patient=patient, profile=profile,
        duration_s=args.duration, batch_size=batch_size, stop_event=stop, on_ready=ready,
        options={"side": args.side})
    print(json.dumps({"event": "stopped", "device_id": args.id, "stats": stats.as_dict()}),
          flush=True)
    return 0
