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

import contextlib
import dataclasses
import inspect
import json
import math
import sqlite3
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from sessions import assist_as_needed as aan
from sessions import store
from sessions.device_interface import Ack
from sessions.lifecycle import (
    HoldCause,
    Lifecycle,
    Outcome,
    failure_outcome,
    protocol_outcome,
)
from sessions.metrics import refuse_implausible, session_metrics
from sessions.protocols.base import Instruction, SampleView, TherapyProtocol
from sessions.safety import SafetyEvent
from sessions.telemetry import TelemetryWriter, read_telemetry

PROTOCOL_EVERY = 10  # control ticks per protocol step: 100 Hz at 1 kHz
# A setpoint applied this long (s) after the sample it was for left the device on its own
# linear extrapolation of the reference for that long; beyond it a stroke's speed ramps
# (0.2 s up to 180 °/s) carry the extrapolation a degree or more off the protocol's
# reference, so an assessment over such a link says its results are uncertain.
LATE_SETPOINT_S = 0.05


class DeviceLink(Protocol):
    """What the runner needs of a device; the VirtualDevice and the Zenoh
    RemoteDevice both provide it."""

    # valid_from: the sample the reference is valid for (docs/device-protocol.md §5.1)
    def set_setpoint(self, target: Any, velocity: Any = None, valid_from: int | None = None
                     ) -> Ack: ...
    def set_mode(self, mode: Any, load_torque: Any = None) -> Ack: ...
    def set_patient_cue(self, target: Any, velocity: Any = None, push: Any = None,
                        completed: int | None = None) -> Ack: ...  # relaxed, maximal: optional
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


def _as_applied(args: tuple[Any, ...], ack: Ack) -> tuple[Any, ...]:
    """A setpoint's arguments as its command log keeps them: the stamp only when it is not
    the sample after the tick the setpoint took effect at, where no stamp means the same
    (so that a setpoint on time is logged as before stamps, and a late one with its stamp,
    which a replay needs to extrapolate it as the device did)."""
    if len(args) > 2 and (args[2] is None or args[2] == ack.tick + 1):
        return args[:2]
    return args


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
    # options the simulated device was built with (the side it is worn on, a lower speed
    # cap): a replay rebuilds it with them
    device_options: dict[str, Any] | None = None


class SessionRunner:
    def __init__(self, conn: sqlite3.Connection, link: DeviceLink, info: SessionInfo,
                 protocol: TherapyProtocol, patient: int | str, seed: int,
                 on_event: Callable[[str, str], None] | None = None,
                 simulated_patient: bool = False) -> None:
        self.conn, self.link, self.info, self.protocol = conn, link, info, protocol
        self.on_event = on_event
        self.simulated_patient = simulated_patient
        # whether the device can tell its simulated patient to relax (in-process devices,
        # and over the device protocol the patient cue's relaxed field)
        cue = getattr(link, "set_patient_cue", None)
        self._can_relax = cue is not None and "relaxed" in inspect.signature(cue).parameters
        # and ask them for a maximal effort (a strength test; the cue's `maximal`)
        self._can_max = cue is not None and "maximal" in inspect.signature(cue).parameters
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
                 **({"device_options": info.device_options} if info.device_options else {}),
                 "protocol_every": PROTOCOL_EVERY}
        params = {s.name: (protocol.params[s.name], s.unit) for s in protocol.PARAMETERS}
        self.session = store.start_session(conn, patient, info.device_id, protocol.name,
                                           seed=seed, control_rate_hz=info.control_rate_hz,
                                           model=model, parameters=params,
                                           category=protocol.category)
        self.writer = TelemetryWriter(conn, self.session.id, info.channels)
        self.body_mass_kg = store.get_patient(conn, patient).body_mass_kg
        self.lifecycle = Lifecycle()
        self._last_target: np.ndarray | None = None  # rad, the protocol's last setpoint
        self.finished = False
        self.adaptation: aan.AssistAsNeeded | None = None  # assist-as-needed, when on
        self._repetition_start = 0  # sample index the repetition under way began at
        self._adapted_at: dict[str, int] = {}  # joint → tick of its last automatic k_g
        # the latest a setpoint was applied after the sample it was for: (ticks, at tick),
        # and how many were later than LATE_SETPOINT_S
        self._latest_setpoint: tuple[int, int] | None = None
        self._late_setpoints = 0

    @property
    def session_id(self) -> int:
        return self.session.id

    # ------------------------------------------------------------ sending

    def _send(self, command: str, *args: Any) -> Ack:
        ack: Ack = getattr(self.link, command)(*args)
        self._log(command, args, ack)
        return ack

    def _log(self, command: str, args: tuple[Any, ...], ack: Ack) -> None:
        if ack.accepted:
            if command == "set_setpoint":
                self._note_lateness(args, ack)
                args = _as_applied(args, ack)
            self._commands.append(store.DeviceCommand(ack.tick, command,
                                                      [_plain(a) for a in args]))
        else:
            self._record_event("refused", ack.message, {"command": command})
            if command == "set_patient_cue" and self.protocol.category == "assessment":
                # the test's effort never reached its simulated patient: a result would
                # be of something else (over the wire a push beyond the actuator's
                # capacity is refused, §5.1), so the assessment ends here, saying why
                self.protocol.give_up(f"the device refused the patient's cue "
                                      f"({ack.message}), so the test's effort never "
                                      "reached the patient")
                self._record_protocol_events()

    def _note_lateness(self, args: tuple[Any, ...], ack: Ack) -> None:
        if len(args) < 3 or args[2] is None:
            return
        late = ack.tick + 1 - int(args[2])
        if late * self.dt > LATE_SETPOINT_S:
            self._late_setpoints += 1
        if late > 0 and (self._latest_setpoint is None or late > self._latest_setpoint[0]):
            self._latest_setpoint = (late, ack.tick)

    def _record_lateness(self) -> None:
        """How late the setpoints that came late were, for the record (not announced):
        the device extrapolated its reference from their stamps meanwhile."""
        if self._latest_setpoint is None:
            return
        late, tick = self._latest_setpoint
        message = (f"setpoints reached the device up to {late * self.dt * 1e3:.0f} ms late "
                   f"({self._late_setpoints} later than {LATE_SETPOINT_S * 1e3:.0f} ms); it "
                   "extrapolated its reference from their stamps meanwhile")
        untrusted = bool(self._late_setpoints) and self.protocol.category == "assessment"
        if untrusted:
            message += ("; this assessment's motion was the device's extrapolation that long, "
                        "so its results are uncertain: repeat it over a link that keeps up")
        self._record_event("setpoint_lateness", message,
                           {"worst_s": late * self.dt, "at_tick": tick,
                            "later_than_s": LATE_SETPOINT_S, "count": self._late_setpoints,
                            "results_trusted": not untrusted}, notify=False)

    def _record_event(self, kind: str, message: str, details: dict[str, Any] | None = None,
                      notify: bool = True) -> None:
        store.record_event(self.conn, self.session.id, self.tick, self.tick * self.dt, kind,
                           message, details)
        if self.on_event and notify:
            self.on_event(kind, message)

    def device_event(self, tick: int, event: SafetyEvent) -> None:
        """Safety events reported by the device (supervisor). After a safe stop
        or an emergency stop the device holds, so the protocol asks no more."""
        # Once the protocol is over it sends nothing more while the last motion is
        # recorded, so the device's watchdog holding then is its rest, not news.
        resting = event.kind == "watchdog" and self.protocol.done
        self._record_event(event.kind, event.message, {"joint": event.joint, "tick": tick},
                           notify=not resting)
        if resting:
            return
        if event.kind in ("safe_stop", "estop"):
            self.hold(HoldCause(event.kind), event.message)
            self.protocol.abort(event.message)
            self._record_protocol_events()
        elif event.kind == "watchdog":
            self.hold(HoldCause.WATCHDOG, event.message)

    def _record_protocol_events(self) -> None:
        for e in self.protocol.drain_events():
            self._record_event(e.kind, e.message, {"phase": e.phase,
                                                   "repetition": e.repetition})
            if e.kind == "repetition_start":
                self._repetition_start = self.tick
            elif e.kind == "repetition_end" and self.adaptation is not None \
                    and not self.protocol.done \
                    and self.protocol.completed < self.protocol.params.get("reps", math.inf):
                self._adapt(e.repetition)  # (after the last one nothing is left to adapt)

    # ------------------------------------------------------------ assist-as-needed

    def switch_adaptation(self, settings: aan.AdaptationSettings | None, by: str) -> None:
        """Assist-as-needed on with `settings` (again after a pause), or off (None);
        logged. A one-line ValueError for settings that do not fit (AdaptationSettings.
        check)."""
        if settings is None:
            if self.adaptation is not None:
                self.adaptation = None
                self._record_event(aan.SWITCH_EVENT, f"assist-as-needed switched off by {by}",
                                   {"on": False, "by": by})
            return
        aan.check_adaptable(self.protocol)
        settings.check(self.info.kind, self.assist)
        self.adaptation = aan.AssistAsNeeded(settings)
        self._record_event(aan.SWITCH_EVENT, f"assist-as-needed switched on by {by}: "
                           f"{settings.describe()}",
                           {"on": True, "by": by, "settings": settings.as_dict(),
                            "gains": dict(self.assist)})

    def _adapt(self, repetition: int) -> None:
        """After a repetition: its measures from the recorded telemetry (committed first),
        then each joint's change of k_g, sent and logged with its reason."""
        assert self.adaptation is not None
        self.writer.flush()
        measures = aan.measure_repetition(
            self.conn, self.session.id, self.info.kind, self.info.joints, self.dt,
            self.info.model_parameters, self.body_mass_kg,
            slice(self._repetition_start, self.tick))
        for change in self.adaptation.after_repetition(repetition, measures, self.assist):
            setting = f"assist_gain.{change.joint}"
            args = (change.joint, change.after)
            ack = self.send_setting(setting, args)
            if ack.accepted:
                self._adapted_at[change.joint] = ack.tick
                self._record_event(aan.CHANGE_EVENT, change.reason, change.details())
            self.record_setting(setting, args, ack, aan.BY)

    def hold(self, cause: HoldCause, message: str) -> bool:
        """Hold the session from this tick: the protocol's clock and counting stop.
        False when a hold as strong is already in force."""
        if not self.lifecycle.begin_hold(cause, self.tick, message):
            return False
        self._record_event("held", f"session held ({cause.value}): {message}",
                           {"cause": cause.value})
        return True

    def release(self, by: str) -> None:
        hold = self.lifecycle.release(self.tick)
        if hold is not None:
            self._record_event("released", f"{hold.cause.value} hold released by {by} after "
                               f"{(self.tick - hold.start_tick) * self.dt:.2f} s",
                               {"cause": hold.cause.value, "by": by})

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
        if self._send("start").accepted:
            self.lifecycle.start()
        self._record_event("started", f"{self.protocol.title} started")

    def _apply(self, instruction: Instruction) -> None:
        if instruction.mode is not None:
            self._send("set_mode", int(instruction.mode), instruction.load_torque)
        if instruction.target is not None:
            self._last_target = np.array(instruction.target, dtype=float)
            # for the sample after the one the protocol just saw: on time, the tick the
            # device applies it at; late, it still continues the reference from there
            self._send("set_setpoint", instruction.target, instruction.velocity,
                       self.tick + 1)
        if self.simulated_patient and instruction.cue_target is not None:
            if instruction.cue_relaxed and not self._can_relax:
                # a passive test whose simulated patient keeps pushing would record
                # their effort as their tissue: it ends here, incomplete, saying why
                self.protocol.give_up("this device cannot tell its simulated patient to "
                                      "relax, so a passive motion would not be passive")
                self._record_protocol_events()
                return
            if instruction.cue_maximal and not self._can_max:
                # a strength test whose patient cannot be asked for their maximum would
                # book a followed cue as their strength
                self.protocol.give_up("this device cannot ask its simulated patient for a "
                                      "maximal effort, so a strength test would not measure "
                                      "their strength")
                self._record_protocol_events()
                return
            effort = ((False, True) if instruction.cue_maximal
                      else (True,) if instruction.cue_relaxed else ())
            self._send("set_patient_cue", instruction.cue_target, instruction.cue_velocity,
                       instruction.cue_push, self.protocol.completed, *effort)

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
        hold = self.lifecycle.hold
        if hold is not None:
            # the protocol stands still; the session keeps speaking to a device that
            # may move again (a held setpoint each step keeps its watchdog quiet)
            if not hold.cause.latching and self._last_target is not None:
                self._send("set_setpoint", self._last_target, np.zeros(len(self._last_target)),
                           self.tick + 1)
            return
        self._view.row = row
        instruction = self.protocol.step(self.lifecycle.active_ticks(self.tick) * self.dt,
                                         self._view)
        self._record_protocol_events()
        self._apply(instruction)

    def _flush_commands(self) -> None:
        store.record_device_commands(self.conn, self.session.id, self._commands)
        self._commands = []

    # ------------------------------------------------------------ the therapist

    def change_assist_gain(self, joint: str, gain: float, changed_by: str) -> Ack:
        return self._change(f"assist_gain.{joint}", (joint, float(gain)), changed_by)

    def change_range_of_motion(self, joint: str, low: float, high: float, changed_by: str
                               ) -> Ack:
        return self._change(f"range_of_motion.{joint}", (joint, float(low), float(high)),
                            changed_by)

    def _change(self, setting: str, args: tuple[Any, ...], changed_by: str) -> Ack:
        ack = self.send_setting(setting, args)
        self.record_setting(setting, args, ack, changed_by)
        return ack

    def send_setting(self, setting: str, args: tuple[Any, ...]) -> Ack:
        """Send a therapist's change ('assist_gain.JOINT' with (joint, gain), or
        'range_of_motion.JOINT' with (joint, low, high)) to the device; refused for a
        joint it does not have. Records nothing and reads nothing another thread writes,
        so it may run in the caller's thread (record_setting follows in the runner's)."""
        name, joint = setting.split(".", 1)
        if joint not in self.info.joints:
            return Ack(False, self.tick, f"{name.replace('_', ' ')} refused: no joint "
                                         f"{joint!r}")
        if name == "assist_gain":
            return self.link.set_assist_gain(joint, args[1])
        return self.link.set_range_of_motion(self.info.joints.index(joint), *args[1:])

    def record_setting(self, setting: str, args: tuple[Any, ...], ack: Ack,
                       changed_by: str, *, log_change: bool = True) -> None:
        """Record a therapist's change with the device's ack: the command at the tick it
        took effect, the parameter-change log with who made it, or the refusal. The
        device may have been sent it from another thread (the live console does, so a
        change never waits for the store). `log_change` False: the value is one of a
        slider drag's, whose one entry in the parameter-change log (first value to last)
        the caller writes with `log_change` once the drag is over."""
        name, joint = setting.split(".", 1)
        if not ack.accepted:
            self._record_event("refused", ack.message, {"command": f"set_{name}",
                                                        "by": changed_by})
            return
        before = self.setting_value(setting)
        if name == "assist_gain":
            self._log("set_assist_gain", (joint, args[1]), ack)
            self.assist[joint] = float(args[1])
            if changed_by != aan.BY and self.adaptation and not self.adaptation.paused:
                # the therapist's change wins: no automatic one until they switch it on
                self.adaptation.paused = True
                self._record_event(aan.SWITCH_EVENT, f"assist-as-needed paused: {changed_by} "
                                   f"set k_g of {joint} to {aan.percent(float(args[1]))} %; "
                                   "it adapts again when switched on again",
                                   {"on": False, "paused": True, "by": changed_by})
                if self._adapted_at.get(joint, -1) > ack.tick:
                    # an automatic change reached the device after theirs (the live
                    # console sends from its own thread): theirs again
                    self._change(setting, args, changed_by)
        else:
            j = self.info.joints.index(joint)
            low, high = float(args[1]), float(args[2])
            self._log("set_range_of_motion", (j, low, high), ack)
            self.range_of_motion[j] = (low, high)
            self.protocol.range_changed(self.range_of_motion)
        if log_change:
            self.log_change(setting, before, self.setting_value(setting), ack.tick,
                            changed_by)

    def setting_value(self, setting: str) -> tuple[float, ...]:
        """The value in force of 'assist_gain.JOINT' (gain,) or 'range_of_motion.JOINT'
        (low, high) rad."""
        name, joint = setting.split(".", 1)
        if name == "assist_gain":
            return (float(self.assist[joint]),)
        return tuple(float(v) for v in self.range_of_motion[self.info.joints.index(joint)])

    def log_change(self, setting: str, old: tuple[float, ...], new: tuple[float, ...],
                   tick: int, changed_by: str) -> None:
        """The parameter-change log's entry for a setting that went from `old` to `new`
        (setting_value's), in force from `tick`; a range's ends are logged apart, each
        only if it moved."""
        if setting.startswith("assist_gain."):
            store.record_parameter_change(self.conn, self.session.id, tick, tick * self.dt,
                                          setting, old[0], new[0], changed_by)
            return
        for end, old_value, new_value in zip(("low", "high"), old, new, strict=True):
            if old_value != new_value:
                store.record_parameter_change(
                    self.conn, self.session.id, tick, tick * self.dt,
                    f"{setting}.{end}", old_value, new_value, changed_by)

    def emergency_stop(self, source: str) -> Ack:
        ack = self._send("emergency_stop", source)
        store.record_parameter_change(self.conn, self.session.id, ack.tick, ack.tick * self.dt,
                                      "emergency_stop", 0, 1, source)
        return ack

    def clear_emergency_stop(self, source: str) -> Ack:
        return self._send("clear_emergency_stop", source)

    def pause(self, by: str = "the therapist") -> Ack:
        ack = self._send("pause")
        if ack.accepted:
            self.hold(HoldCause.THERAPIST, f"paused by {by}")
        return ack

    def resume(self, by: str = "the therapist", signal_back: bool = True) -> Ack:
        """End a therapist's, watchdog or lost-device hold. `signal_back`: the device's
        data flow again (a signal-loss hold resumes only then). A safe stop or an
        emergency stop is cleared on the device, never resumed."""
        hold = self.lifecycle.hold
        if hold is not None and hold.cause.latching:
            return Ack(False, self.tick, f"resume refused: the device holds after "
                                         f"{hold.message}; clear it first")
        if hold is not None and hold.cause.signal_loss and not signal_back:
            return Ack(False, self.tick, "resume refused: no data from the device yet "
                                         f"({hold.message})")
        ack = self._send("start")
        if ack.accepted:
            self.release(by)
        return ack

    # ------------------------------------------------------------ the end

    def finish(self, outcome: Outcome | None = None, stopped_by: str = "") -> store.Session:
        """Stop the device, store the rest of the telemetry and the metrics, end the
        record with its outcome (by default what the protocol reports). A failure on the
        way ends it aborted, the error stored as an event: never left running."""
        if self.finished:
            return store.get_session(self.conn, self.session.id)
        outcome = outcome or protocol_outcome(self.protocol, stopped_by)
        try:
            self._send("stop")
            self.writer.close()
            self._flush_commands()
            self.finished = True
            telemetry = read_telemetry(self.conn, self.session.id)
            events = store.list_events(self.conn, self.session.id)
            metrics = session_metrics(self.info.kind, self.info.joints, telemetry.channels,
                                      self.dt, events, self.info.model_parameters)
            metrics[None] |= self.protocol.results(telemetry.channels, events, self.dt,
                                                   self.info.model_parameters,
                                                   self.body_mass_kg)
            why = getattr(self.protocol, "not_determined", "")
            if why and outcome.status == "completed":
                # the protocol ran its course but its record vouches for no finding: a
                # plain 'completed' would read as a determined result
                outcome = Outcome("incomplete", f"{self.protocol.title}: {why}")
            if notes := getattr(self.protocol, "result_notes", ""):
                outcome = Outcome(outcome.status, f"{outcome.reason}; {notes}")
            for repetition, name, value, bound in refuse_implausible(
                    metrics, self.info.joints, self.body_mass_kg):
                of = "the session" if repetition is None else f"repetition {repetition}"
                self._record_event("implausible", f"{name} of {of} not stored: {value:.1f} "
                                   f"N·m is beyond the {bound:.0f} N·m plausible for a "
                                   f"{self.body_mass_kg:g} kg patient",
                                   {"metric": name, "repetition": repetition,
                                    "value": value, "bound": bound})
            for repetition, values in metrics.items():
                store.record_metrics(self.conn, self.session.id, values, repetition=repetition)
            self._record_lateness()
            self._record_event("finished", f"session {outcome.status}: {outcome.reason}",
                               {"status": outcome.status})
            self.lifecycle.end(outcome)
            return store.end_session(self.conn, self.session.id, outcome.status,
                                     reason=outcome.reason)
        except Exception as exc:
            return self.fail("finishing the session", exc)

    def fail(self, what: str, exc: BaseException) -> store.Session:
        """End the session aborted because `what` failed, the error stored as an event."""
        outcome = failure_outcome(what, exc)
        self.finished = True
        with contextlib.suppress(Exception):
            self.writer.close()
        self._record_event("error", outcome.reason, {"error": type(exc).__name__})
        self.lifecycle.end(outcome)
        session = store.get_session(self.conn, self.session.id)
        if session.status != "running":
            return session
        return store.end_session(self.conn, self.session.id, outcome.status,
                                 reason=outcome.reason)

    def abort(self, why: str) -> store.Session:
        """End the session aborted (the device left, refused to start); not announced
        through on_event: the caller says which session ended and why."""
        outcome = Outcome("aborted", why)
        self.finished = True
        with contextlib.suppress(Exception):
            self.writer.close()
        self._record_event("aborted", why, notify=False)  # the caller announces it
        self.lifecycle.end(outcome)
        return store.end_session(self.conn, self.session.id, outcome.status, reason=why)


def model_parameters(parameters: Any) -> dict[str, float]:
    return {k: float(v) for k, v in dataclasses.asdict(parameters).items()}


def profile_dict(profile: Any) -> dict[str, Any]:
    return json.loads(json.dumps(dataclasses.asdict(profile)))
