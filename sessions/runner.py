"""One therapy session: a protocol driving a device, recorded as it goes.

    device sample ─▶ record telemetry ─▶ (every 10th) protocol.step ─▶ commands ─▶ device
                                   therapist ─▶ assist gain / range ─┘

The runner sees the device only through its command methods (`DeviceLink`)
and the samples it is fed, so the same code drives an in-process simulated
device (headless runs, replay) and a device across Zenoh (the console).
Every command the device accepts is logged with the tick it took effect at;
every therapist change also goes to the parameter-change log with who made
it; refusals and safety events go to the event log with their reason.
"""

from __future__ import annotations

import dataclasses
import json
import sqlite3
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from sessions import store
from sessions.device_interface import Ack
from sessions.metrics import session_metrics
from sessions.protocols.base import Instruction, SampleView, TherapyProtocol
from sessions.safety import SafetyEvent
from sessions.telemetry import TelemetryWriter, read_telemetry

PROTOCOL_EVERY = 10  # control ticks per protocol step: 100 Hz at 1 kHz


class DeviceLink(Protocol):
    """What the runner needs of a device; SimulatedDevice and the Zenoh
    RemoteDevice both provide it."""

    def set_setpoint(self, target: Any, velocity: Any = None) -> Ack: ...
    def set_mode(self, mode: Any, load_torque: Any = None) -> Ack: ...
    def set_patient_cue(self, target: Any, velocity: Any = None, push: Any = None,
                        completed: int | None = None) -> Ack: ...
    def set_assist_gain(self, joint: int | str, gain: float) -> Ack: ...
    def set_range_of_motion(self, joint: int | str, low: float, high: float) -> Ack: ...
    def start(self) -> Ack: ...
    def pause(self) -> Ack: ...
    def stop(self) -> Ack: ...
    def emergency_stop(self, source: str = ...) -> Ack: ...
    def clear_emergency_stop(self, source: str = ...) -> Ack: ...


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.floating | np.integer):
        return value.item()
    return value


@dataclass
class SessionInfo:
    kind: str
    joints: tuple[str, ...]
    channels: tuple[str, ...]
    device_id: str
    simulated: bool
    control_rate_hz: float
    model_parameters: dict[str, float]
    patient_profile: dict[str, Any] | None = None
    # What the session should know of its device from the start (e.g. that the twin uses
    # default model parameters): each becomes a 'notice' event at tick 0.
    notices: tuple[str, ...] = ()


class SessionRunner:
    def __init__(self, conn: sqlite3.Connection, link: DeviceLink, info: SessionInfo,
                 protocol: TherapyProtocol, patient: int | str, seed: int,
                 on_event: Callable[[str, str], None] | None = None,
                 simulated_patient: bool = False) -> None:
        self.conn, self.link, self.info, self.protocol = conn, link, info, protocol
        self.on_event = on_event
        self.simulated_patient = simulated_patient
        self.dt = 1.0 / info.control_rate_hz
        self.tick = 0  # samples recorded so far
        self.assist = {j: 0.0 for j in info.joints}
        self.range_of_motion = protocol.initial_range()
        self._commands: list[store.DeviceCommand] = []
        self._view = SampleView(info.channels, info.joints, np.zeros(len(info.channels)))
        store.register_device(conn, info.device_id, info.kind, simulated=info.simulated,
                              description={"joints": list(info.joints)})
        model = {"kind": info.kind, "joints": list(info.joints), "channels": list(info.channels),
                 "parameters": info.model_parameters, "patient_profile": info.patient_profile,
                 "protocol_every": PROTOCOL_EVERY}
        params = {s.name: (protocol.params[s.name], s.unit) for s in protocol.PARAMETERS}
        self.session = store.start_session(conn, patient, info.device_id, protocol.name,
                                           seed=seed, control_rate_hz=info.control_rate_hz,
                                           model=model, parameters=params)
        self.writer = TelemetryWriter(conn, self.session.id, info.channels)
        self.finished = False

    @property
    def session_id(self) -> int:
        return self.session.id

    # ------------------------------------------------------------ sending

    def _send(self, command: str, *args: Any) -> Ack:
        ack: Ack = getattr(self.link, command)(*args)
        if ack.accepted:
            self._commands.append(store.DeviceCommand(ack.tick, command,
                                                      [_plain(a) for a in args]))
        else:
            self._record_event("refused", ack.message, {"command": command})
        return ack

    def _record_event(self, kind: str, message: str, details: dict[str, Any] | None = None
                      ) -> None:
        store.record_event(self.conn, self.session.id, self.tick, self.tick * self.dt, kind,
                           message, details)
        if self.on_event:
            self.on_event(kind, message)

    def device_event(self, tick: int, event: SafetyEvent) -> None:
        """Safety events reported by the device (supervisor). After a safe stop
        or an emergency stop the device holds, so the protocol asks no more."""
        self._record_event(event.kind, event.message, {"joint": event.joint, "tick": tick})
        if event.kind in ("safe_stop", "estop"):
            self.protocol.abort(event.message)
            for e in self.protocol.drain_events():
                self._record_event(e.kind, e.message, {"phase": e.phase,
                                                       "repetition": e.repetition})

    def begin(self) -> None:
        """Range of motion, assist gains, then start."""
        for notice in self.info.notices:
            self._record_event("notice", notice)
        for j, (low, high) in enumerate(self.range_of_motion):
            self._send("set_range_of_motion", j, float(low), float(high))
        self.protocol.range_changed(self.range_of_motion)
        for joint, gain in self.protocol.assist_gains().items():
            if self._send("set_assist_gain", joint, gain).accepted:
                self.assist[joint] = gain
        self._send("start")
        self._record_event("started", f"{self.protocol.title} started")

    def _apply(self, instruction: Instruction) -> None:
        if instruction.mode is not None:
            self._send("set_mode", int(instruction.mode), instruction.load_torque)
        if instruction.target is not None:
            self._send("set_setpoint", instruction.target, instruction.velocity)
        if self.simulated_patient and instruction.cue_target is not None:
            self._send("set_patient_cue", instruction.cue_target, instruction.cue_velocity,
                       instruction.cue_push, self.protocol.completed)

    # ------------------------------------------------------------ samples

    def on_sample(self, row: np.ndarray) -> None:
        """Record one control-period sample; step the protocol every 10th."""
        if self.finished:
            return
        # sample k covers control period k (1-based) and ends at t = k·dt
        self.tick += 1
        if self.writer.append(self.tick, row):
            self._flush_commands()
        if self.tick % PROTOCOL_EVERY == 0:
            self._protocol_step(row)

    def on_batch(self, rows: np.ndarray) -> None:
        """Record consecutive samples in one go (a device's state batch), stepping
        the protocol on every 10th as `on_sample` does."""
        if self.finished or not len(rows):
            return
        first = self.tick + 1
        if self.writer.append_block(first, rows):
            self._flush_commands()
        end = first + len(rows)
        for tick in range(-(-first // PROTOCOL_EVERY) * PROTOCOL_EVERY, end, PROTOCOL_EVERY):
            self.tick = tick
            self._protocol_step(rows[tick - first])
        self.tick = end - 1

    def _protocol_step(self, row: np.ndarray) -> None:
        if self.protocol.done:
            return
        self._view.row = row
        instruction = self.protocol.step(self.tick * self.dt, self._view)
        for e in self.protocol.drain_events():
            self._record_event(e.kind, e.message, {"phase": e.phase,
                                                   "repetition": e.repetition})
        self._apply(instruction)

    def _flush_commands(self) -> None:
        store.record_device_commands(self.conn, self.session.id, self._commands)
        self._commands = []

    # ------------------------------------------------------------ the therapist

    def change_assist_gain(self, joint: str, gain: float, changed_by: str) -> Ack:
        old = self.assist.get(joint)
        if old is None:
            ack = Ack(False, self.tick, f"assist gain refused: no joint {joint!r}")
            self._record_event("refused", ack.message, {"by": changed_by})
            return ack
        ack = self._send("set_assist_gain", joint, float(gain))
        if ack.accepted:
            self.assist[joint] = float(gain)
            store.record_parameter_change(self.conn, self.session.id, ack.tick, ack.tick * self.dt,
                                          f"assist_gain.{joint}", old, float(gain), changed_by)
        return ack

    def change_range_of_motion(self, joint: str, low: float, high: float, changed_by: str
                               ) -> Ack:
        if joint not in self.info.joints:
            ack = Ack(False, self.tick, f"range of motion refused: no joint {joint!r}")
            self._record_event("refused", ack.message, {"by": changed_by})
            return ack
        j = self.info.joints.index(joint)
        old = tuple(float(v) for v in self.range_of_motion[j])
        ack = self._send("set_range_of_motion", j, float(low), float(high))
        if ack.accepted:
            self.range_of_motion[j] = (low, high)
            self.protocol.range_changed(self.range_of_motion)
            for end, before, after in (("low", old[0], low), ("high", old[1], high)):
                if before != after:
                    store.record_parameter_change(
                        self.conn, self.session.id, ack.tick, ack.tick * self.dt,
                        f"range_of_motion.{joint}.{end}", before, float(after), changed_by)
        return ack

    def emergency_stop(self, source: str) -> Ack:
        ack = self._send("emergency_stop", source)
        store.record_parameter_change(self.conn, self.session.id, ack.tick, ack.tick * self.dt,
                                      "emergency_stop", 0, 1, source)
        return ack

    def clear_emergency_stop(self, source: str) -> Ack:
        return self._send("clear_emergency_stop", source)

    def pause(self) -> Ack:
        return self._send("pause")

    def resume(self) -> Ack:
        return self._send("start")

    # ------------------------------------------------------------ the end

    def finish(self, status: str = "completed") -> store.Session:
        """Stop the device, store the rest of the telemetry and the metrics."""
        if self.finished:
            return store.get_session(self.conn, self.session.id)
        self._send("stop")
        self.writer.close()
        self._flush_commands()
        self.finished = True
        telemetry = read_telemetry(self.conn, self.session.id)
        events = store.list_events(self.conn, self.session.id)
        metrics = session_metrics(self.info.kind, self.info.joints, telemetry.channels,
                                  self.dt, events, self.info.model_parameters)
        for repetition, values in metrics.items():
            store.record_metrics(self.conn, self.session.id, values, repetition=repetition)
        self._record_event("finished", f"session {status}")
        return store.end_session(self.conn, self.session.id, status)


def model_parameters(parameters: Any) -> dict[str, float]:
    return {k: float(v) for k, v in dataclasses.asdict(parameters).items()}


def profile_dict(profile: Any) -> dict[str, Any]:
    return json.loads(json.dumps(dataclasses.asdict(profile)))
