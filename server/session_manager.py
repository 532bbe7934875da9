"""Live sessions: which device runs which session, and the one thread that writes them down.

    device ─ samples ─▶ SessionManager.feed ─▶ RecentTelemetry (ring buffer the console reads)
      │  (LocalDevice: an in-process          └─▶ session queue ─▶ session thread:
      │   virtual device paced in a thread;                         LiveRunner.on_sample → SQLite
      │   RemoteLiveDevice: a Zenoh device
      │   through the DeviceDirectory)
      ◀─── commands ── SessionLink ◀── LiveRunner ◀── session queue ◀── console actions
    runner events, device safety events, directory events ─▶ Notice ─▶ every listener

One thread, the session thread, owns the SQLite connection and every SessionRunner (a
sqlite3 connection belongs to its thread). It takes work from a priority queue: the
therapist's actions first, then samples in arrival order. A change of assist or range and
the emergency stop do not wait for that thread at all (it may be inside a commit): they go
to the device from the caller's thread at once, and the session thread records them
afterwards with the device's ack. Slider drags send many values: while one is on its way,
later changes to the same setting coalesce and the device gets the latest one.

Reading the store for the console (patients, history, exports) opens a short-lived
connection in the caller's thread (WAL lets readers run beside the writer), so a long
export never stalls a live session.
"""

from __future__ import annotations

import contextlib
import logging
import math
import secrets
import sqlite3
import threading
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import Future
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from server.backend import (
    AdaptationView,
    DeviceState,
    DeviceView,
    Notice,
    SessionError,
    SessionState,
    SessionView,
)
from server.live_devices import LiveDevice
from server.recent_telemetry import RECENT_S, RecentTelemetry
from server.session_queue import (
    Call,
    DeviceEvent,
    Message,
    Quit,
    RecordEstop,
    RecordSetting,
    Samples,
    SamplesWaiting,
    SessionQueue,
)
from sessions import store
from sessions.assist_as_needed import AdaptationSettings
from sessions.device_interface import Ack, RunState, SafetyFlag
from sessions.headless import SETTLE_S
from sessions.lifecycle import SIGNAL_LOSS_LIMIT_S, HoldCause, Outcome, signal_loss_outcome
from sessions.protocols import protocol_class
from sessions.protocols.base import ProtocolError, TherapyProtocol, parse_parameters
from sessions.replay import DEVICE_CLOCK_EVENT, TICK_OFFSET
from sessions.runner import DeviceLink, SessionInfo, SessionRunner
from sessions.safety import SafetyEvent

log = logging.getLogger(__name__)

ACTION_TIMEOUT_S = 5.0
START_TIMEOUT_S = 30.0  # preparing a simulated device may restart its process
MOTION_COMMANDS = ("set_setpoint", "set_patient_cue", "set_mode")
# Superseded by the next protocol step's: while one is on its way, only the latest of a
# kind follows it (the command log records what was sent and when the device applied it).
LATEST_ONLY = ("set_setpoint", "set_patient_cue")
# A slider drag is one change in the parameter-change log: it is over once this long of
# the session's (device's) time passed without a new value of that setting. Longer than
# the gaps between a drag's values that a loaded browser and server leave (the issue saw
# stalls of up to 1.6 s), short enough that the log catches up while the therapist looks.
DRAG_QUIET_S = 2.0


class SessionLink:
    """The device as one session's runner sees it.

    - Ticks in the session's numbering: tick 0 is the first sample fed to the runner. The
      first accepted ack fixes where that is on the device's own counter (`base`); samples
      before it are not part of the session.
    - The emergency stop the console already sent: the runner records that ack instead of
      sending a second command.
    """

    def __init__(self, device: DeviceLink, ack_lead: int) -> None:
        self.device = device
        self.ack_lead = ack_lead
        self.base: int | None = None  # the device's tick counter at session tick 0
        self.pending_estop: Ack | None = None
        self.last_start: Ack | None = None

    def _session_tick(self, ack: Ack) -> Ack:
        if ack.accepted and ack.tick >= 0 and self.base is None:
            self.base = ack.tick - self.ack_lead
        if self.base is None or ack.tick < 0:
            return replace(ack, tick=0) if ack.accepted else ack
        return replace(ack, tick=max(0, ack.tick - self.ack_lead - self.base))

    def session_tick(self, device_tick: int) -> int:
        """A device tick counter value (an event's) in the session's numbering."""
        return device_tick if self.base is None else max(0, device_tick - self.base)

    def set_setpoint(self, target: Any, velocity: Any = None, valid_from: int | None = None
                     ) -> Ack:
        """`valid_from` in the session's ticks, sent on the device's (unstamped before
        the first ack fixed where the session began on them)."""
        stamp = None if valid_from is None or self.base is None else valid_from + self.base
        return self._session_tick(self.device.set_setpoint(target, velocity, stamp))

    def set_mode(self, mode: Any, load_torque: Any = None) -> Ack:
        return self._session_tick(self.device.set_mode(mode, load_torque))

    def set_patient_cue(self, target: Any, velocity: Any = None, push: Any = None,
                        completed: int | None = None, relaxed: bool = False,
                        maximal: bool = False) -> Ack:
        return self._session_tick(self.device.set_patient_cue(target, velocity, push,
                                                              completed, relaxed, maximal))

    def set_assist_gain(self, joint: int | str, gain: float) -> Ack:
        return self._session_tick(self.device.set_assist_gain(joint, gain))

    def set_range_of_motion(self, joint: int | str, low: float, high: float) -> Ack:
        return self._session_tick(self.device.set_range_of_motion(joint, low, high))

    def start(self) -> Ack:
        self.last_start = self._session_tick(self.device.start())
        return self.last_start

    def pause(self) -> Ack:
        return self._session_tick(self.device.pause())

    def stop(self) -> Ack:
        return self._session_tick(self.device.stop())

    def emergency_stop(self, source: str = "console") -> Ack:
        if self.pending_estop is not None:
            ack, self.pending_estop = self.pending_estop, None
            return ack
        return self._session_tick(self.device.emergency_stop(source))

    def clear_emergency_stop(self, source: str = "console") -> Ack:
        return self._session_tick(self.device.clear_emergency_stop(source))

    def translate(self, ack: Ack) -> Ack:
        """An ack of a command sent to the device directly (the emergency stop)."""
        return self._session_tick(ack)


class _Sender:
    """Sends a session's setpoints and cues on a thread of its own, the latest of each:
    a device applies a command at the start of its next state batch and only then acks
    it, so waiting for each ack in the session thread (a setpoint and a cue per 10 ms
    protocol step) kept it recording half as fast as the device sent, further behind each
    second, and an ack that did not come held it for the whole ack timeout, the device's
    watchdog time. While one command waits for its ack, newer ones replace older ones of
    the same kind. The acks come back through `results()`, for the session thread to log."""

    def __init__(self, link: DeviceLink, holding: Callable[[], bool], name: str) -> None:
        self._link = link
        self._holding = holding
        self._cond = threading.Condition()
        self._latest: dict[str, tuple[Any, ...]] = {}
        # what was sent and its ack; None: not sent, the device holds (no refusal of its)
        self._done: list[tuple[str, tuple[Any, ...], Ack | None]] = []
        self._busy = False
        self._closed = False
        threading.Thread(target=self._run, name=name, daemon=True).start()

    def put(self, command: str, args: tuple[Any, ...]) -> None:
        with self._cond:
            self._latest[command] = args
            self._cond.notify_all()

    def idle(self) -> None:
        """Wait until what was put has been sent and answered (each send is bounded by
        the link's ack timeout): a command sent next comes after it, in order."""
        with self._cond:
            self._cond.wait_for(lambda: self._closed or not (self._latest or self._busy))

    def results(self) -> list[tuple[str, tuple[Any, ...], Ack | None]]:
        with self._cond:
            done, self._done = self._done, []
        return done

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._closed or self._latest)
                if self._closed:
                    return
                command = next(iter(self._latest))
                args = self._latest.pop(command)
                self._busy = True
            ack: Ack | None = None
            if not self._holding():
                try:
                    ack = getattr(self._link, command)(*args)
                except Exception as exc:  # the session thread records it as a refusal
                    ack = Ack(False, -1, f"{command} not sent: {exc}")
            with self._cond:
                self._done.append((command, args, ack))
                self._busy = False
                self._cond.notify_all()


class LiveRunner(SessionRunner):
    """SessionRunner for a device across the network.

    - It sends no motion commands (setpoints, cues, modes) from the moment the console
      sends its emergency stop: the runner stops the protocol only when the device reports
      the stop, a batch later over the wire, and a held device refuses motion commands
      meanwhile. Checked at each command, so at most one can be on its way.
    - Setpoints and cues go out through a _Sender, without waiting; every other command
      waits until they are answered, so the device gets them in the order they were asked.
    """

    holding = False

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._sender = _Sender(self.link, lambda: self.holding,
                               f"setpoints-{self.info.device_id}")

    def _send(self, command: str, *args: Any) -> Ack:
        if command in LATEST_ONLY and not self.holding:
            self._sender.put(command, args)
            self._log_sent()
            return Ack(True, self.tick, f"{command} on its way")
        self._sender.idle()
        self._log_sent()
        if self.holding and command in MOTION_COMMANDS:
            return Ack(False, self.tick, f"{command} not sent: the device holds")
        return super()._send(command, *args)

    def _log_sent(self) -> None:
        """Log the setpoints and cues the device answered since the last call."""
        for command, args, ack in self._sender.results():
            if ack is not None:
                self._log(command, args, ack)

    def finish(self, outcome: Outcome | None = None, stopped_by: str = "") -> store.Session:
        try:
            return super().finish(outcome, stopped_by)
        finally:
            self._sender.close()

    def abort(self, why: str) -> store.Session:
        self._sender.close()
        return super().abort(why)


@dataclass
class _Live:
    """A running session. `runner` and `link` belong to the session thread."""

    device_id: str
    generation: int
    runner: LiveRunner
    link: SessionLink
    patient: store.Patient
    seed: int
    state: SessionState = SessionState.RUNNING
    settle: int = 0  # samples still to record once the protocol is done
    # Device events waiting for the sample they belong to: the runner records an event at
    # its own tick, so it must hear of it when it has recorded just the samples before it.
    # (tick, event, whether the console's e-stop was on its way when the event came)
    events: list[tuple[int, SafetyEvent, bool]] = field(default_factory=list)
    drags: dict[str, _Drag] = field(default_factory=dict)  # setting → the drag under way


@dataclass
class _Drag:
    """A slider drag under way: who, the value before it, the latest and its ack tick."""

    changed_by: str
    before: tuple[float, ...]
    latest: tuple[float, ...]
    tick: int


@dataclass
class _Pending:
    """The latest value of one setting while it waits for the session thread."""

    args: tuple[Any, ...]
    changed_by: str
    dragging: bool = False
    futures: list[Future[Ack]] = field(default_factory=list)


# --------------------------------------------------------------------------- the manager


class SessionManager:
    """Devices, their recent telemetry, and the sessions that run on them.

    Thread-safe: every public method may be called from any thread (viser runs callbacks in
    a thread pool). Methods that act on a session block until the device acknowledged.
    """

    def __init__(self, db_path: str, *, recent_s: float = RECENT_S) -> None:
        # shadow mode: device id -> the twin's pose, set by the DirectoryBridge
        self.shadow_source: Callable[[str], np.ndarray | None] | None = None
        self.db_path = str(db_path)
        self.recent_s = recent_s
        self._lock = threading.RLock()
        self._devices: dict[str, LiveDevice] = {}
        self._recent: dict[str, RecentTelemetry] = {}
        self._offline: set[str] = set()
        self._live: dict[str, _Live] = {}  # device id → running session (session thread writes)
        self._views: dict[str, SessionView] = {}  # device id → last view of its session
        self._outcomes: dict[str, str] = {}  # device id → its last session's outcome reason
        self._lost: set[str] = set()  # devices whose state batches stopped coming
        # device id → its Samples not yet taken by the session thread (one SamplesWaiting
        # in the queue while it is not empty)
        self._inbox: dict[str, list[Samples]] = {}
        self.signal_loss_limit_s = SIGNAL_LOSS_LIMIT_S
        self._queue = SessionQueue()
        self._pending: dict[tuple[str, str, str], _Pending] = {}
        self._preparing: set[str] = set()
        self._notice_listeners: list[Callable[[Notice], None]] = []
        self._state_listeners: list[Callable[[], None]] = []
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._closed = False
        self._start_error: BaseException | None = None

    # ------------------------------------------------------------------ life

    def start(self) -> SessionManager:
        self._thread = threading.Thread(target=self._run, name="session-thread", daemon=True)
        self._thread.start()
        self._ready.wait(30.0)
        if self._start_error is not None:
            raise self._start_error
        return self

    def close(self, reason: str = "the server was shut down") -> None:
        """Stop every running session (recorded as stopped, with its metrics), then the
        devices this manager owns and the session thread."""
        if self._closed:
            return
        self._closed = True
        if self._thread is not None and self._thread.is_alive():
            done: Future[None] = Future()
            self._queue.put(Call(lambda conn: self._finish_all(reason), done))
            with contextlib.suppress(Exception):
                done.result(60.0)
            self._queue.put(Quit())
            self._thread.join(10.0)
        with self._lock:
            devices = list(self._devices.values())
        for device in devices:
            with contextlib.suppress(Exception):
                device.close()

    def __enter__(self) -> SessionManager:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ listeners

    def on_notice(self, listener: Callable[[Notice], None]) -> None:
        """Called (from the session thread or a device thread) for every event to show."""
        self._notice_listeners.append(listener)

    def on_state(self, listener: Callable[[], None]) -> None:
        """Called when a session starts, ends, pauses, or a device appears or goes."""
        self._state_listeners.append(listener)

    def _notify(self, notice: Notice) -> None:
        for listener in list(self._notice_listeners):
            try:
                listener(notice)
            except Exception:
                log.exception("notice listener failed")

    def notify_device(self, device_id: str, message: str, kind: str = "device") -> None:
        """News about a device ('device': it came or went; 'connection': its telemetry)."""
        self._notify(Notice(kind, message, device_id))
        self._changed()

    def connection_event(self, device_id: str, kind: str, message: str,
                         first_seq: int | None = None,
                         details: Mapping[str, Any] | None = None) -> None:
        """A connection irregularity of a device (one of CONNECTION_EVENTS; `first_seq`:
        the device seq it begins at, when known). During a session an event of its record,
        stored and announced on the session's clock; otherwise news of the device."""
        if device_id not in self._live:
            self.notify_device(device_id, message, kind="connection")
            return
        self._queue.put(Call(lambda conn: self._record_connection_event(
            device_id, kind, message, first_seq, dict(details or {})), Future()))

    def _record_connection_event(self, device_id: str, kind: str, message: str,
                                 first_seq: int | None, details: dict[str, Any]) -> None:
        live = self._live.get(device_id)
        if live is None:  # the session ended meanwhile
            self.notify_device(device_id, message, kind="connection")
            return
        runner = live.runner
        tick = runner.tick
        if first_seq is not None and live.link.base is not None:
            tick = live.link.session_tick(first_seq)  # the first sample it concerns
        store.record_event(runner.conn, runner.session_id, tick, tick * runner.dt, kind,
                           message, details)
        self._notify(Notice(kind, message, device_id, runner.session_id, tick * runner.dt))

    def _changed(self) -> None:
        for listener in list(self._state_listeners):
            try:
                listener()
            except Exception:
                log.exception("state listener failed")

    # ------------------------------------------------------------------ devices

    def add_device(self, device: LiveDevice) -> None:
        with self._lock:
            self._devices[device.device_id] = device
            self._offline.discard(device.device_id)
            recent = self._recent.get(device.device_id)
            if recent is None or recent.channels != device.channels:
                self._recent[device.device_id] = RecentTelemetry(
                    device.channels, 1.0 / device.dt, self.recent_s)
        device.attach(self)
        self._changed()

    def device_gone(self, device_id: str, message: str) -> None:
        """The device left the network: its session, if any, ends as aborted."""
        with self._lock:
            if device_id not in self._devices:
                return
            self._offline.add(device_id)
        self._notify(Notice("device", message, device_id))
        if device_id in self._live:
            self._queue.put(Call(lambda conn: self._abort(device_id, message), Future()))
        self._changed()

    def device(self, device_id: str) -> LiveDevice:
        with self._lock:
            if device_id not in self._devices:
                raise SessionError(f"no device {device_id!r}")
            return self._devices[device_id]

    def recent(self, device_id: str) -> RecentTelemetry:
        with self._lock:
            return self._recent[device_id]

    def predicted_pose(self, device_id: str) -> np.ndarray | None:
        """Shadow mode: the twin's pose of a device not simulated here (rad), or None."""
        source = self.shadow_source
        return None if source is None else source(device_id)

    def has_session(self, device_id: str) -> bool:
        return device_id in self._live

    def devices(self) -> list[DeviceView]:
        with self._lock:
            items = sorted(self._devices.items())
            offline = set(self._offline)
        return [self._device_view(i, d, i in offline) for i, d in items]

    def _device_view(self, device_id: str, device: LiveDevice, offline: bool) -> DeviceView:
        live = self._live.get(device_id)
        latest = self._recent[device_id].latest()
        state = DeviceState.OFFLINE if offline else device_state(latest)
        if live is None and state is DeviceState.WATCHDOG_HOLD:
            state = DeviceState.IDLE_HOLDING
        if device_id in self._preparing:
            state = DeviceState.PREPARING
        return DeviceView(
            device_id=device_id, kind=device.kind, joints=device.joints,
            channels=device.channels, simulated=device.simulated, source=device.source,
            state=state, connection="gone" if offline else device.connection(),
            mechanical_range=tuple((float(lo), float(hi)) for lo, hi in device.mechanical_range),
            control_rate_hz=1.0 / device.dt,
            session_id=None if live is None else live.runner.session_id,
            patient_id=None if live is None else live.patient.id)

    # ------------------------------------------------------------------ samples and events

    def feed(self, device_id: str, generation: int, first_seq: int, rows: np.ndarray,
             seqs: np.ndarray | None = None) -> None:
        """A device's new samples (from its own thread): kept for the live view, and queued
        for its session's runner. `seqs` when they may skip (a lossy network)."""
        recent = self._recent.get(device_id)
        if recent is not None:
            previous = recent.latest()
            recent.append(rows)
            device = self._devices.get(device_id)
            if device is not None and not device.reports_events:
                self._flag_events(device_id, generation, first_seq, previous, rows)
        if device_id in self._live:
            if seqs is None:
                seqs = np.arange(first_seq, first_seq + len(rows), dtype=np.int64)
            with self._lock:
                inbox = self._inbox.setdefault(device_id, [])
                inbox.append(Samples(device_id, generation, seqs, rows.copy()))
                first = len(inbox) == 1
            if first:
                self._queue.put(SamplesWaiting(device_id))

    def _flag_events(self, device_id: str, generation: int, first_seq: int,
                     previous: np.ndarray | None, rows: np.ndarray) -> None:
        device = self._devices.get(device_id)
        """Safety events of a device that sends only its safety word: each flag that comes
        on (or the e-stop or fault going off) becomes an event at the sample it shows in."""
        flags = rows[:, 1].astype(np.int64)
        before = np.concatenate([[int(previous[1]) if previous is not None else 0], flags[:-1]])
        for i in np.flatnonzero(flags != before):
            on, off = int(flags[i]) & ~int(before[i]), int(before[i]) & ~int(flags[i])
            for flag, kind, text in _FLAG_EVENTS:
                if flag == SafetyFlag.WATCHDOG and flags[i] & SafetyFlag.ESTOP:
                    continue  # an e-stopped device is silent on purpose
                if on & flag:
                    joint = ""
                    if flag == SafetyFlag.FAULT and device is not None:
                        joint, text = fault_message(device.joints, device.channels,
                                                    device.mechanical_range, rows[i])
                    self.device_event(device_id, generation, first_seq + int(i) - 1,
                                      SafetyEvent(kind, text, joint))
            if off & (SafetyFlag.ESTOP | SafetyFlag.FAULT):
                self.device_event(device_id, generation, first_seq + int(i) - 1,
                                  SafetyEvent("cleared", "emergency stop and faults cleared: "
                                                         "the device may move again"))

    def device_event(self, device_id: str, generation: int, tick: int,
                     event: SafetyEvent) -> None:
        """A safety event from the device's supervisor (any thread)."""
        if device_id in self._live:
            self._queue.put(DeviceEvent(device_id, generation, tick, event))
        elif event.kind not in ("refused", "watchdog", "cleared") or (
                event.kind == "cleared" and "emergency" in event.message):
            # an idle device holding for want of a session is no news
            self._notify(Notice(event.kind, event.message, device_id))

    # ------------------------------------------------------------------ reading the store

    @contextlib.contextmanager
    def reading(self) -> Iterator[sqlite3.Connection]:
        """A connection of the caller's own for reading (patients, history, exports)."""
        conn = store.open_store(self.db_path, recover=False)
        try:
            yield conn
        finally:
            conn.close()

    def patients(self) -> list[store.Patient]:
        with self.reading() as conn:
            return store.list_patients(conn)

    def add_patient(self, code: str, *, body_mass_kg: float, height_m: float, sex: str,
                    affected_side: str = "none", display_name: str | None = None,
                    notes: str = "") -> store.Patient:
        def add(conn: sqlite3.Connection) -> store.Patient:
            return store.add_patient(conn, code, body_mass_kg=body_mass_kg, height_m=height_m,
                                     sex=sex, affected_side=affected_side,
                                     display_name=display_name or None, notes=notes)
        try:
            return self.call(add)
        except store.StoreError as exc:
            raise SessionError(str(exc)) from None

    def update_patient(self, patient_id: int, changed_by: str, **changes: Any
                       ) -> store.Patient:
        """Change fields of a patient's file (store.update_patient's), audited."""
        return self._patient_write(lambda conn: store.update_patient(
            conn, patient_id, changed_by=changed_by, **changes))

    def archive_patient(self, patient_id: int, changed_by: str, archived: bool = True
                        ) -> store.Patient:
        """Archive (or restore) a patient, audited; their sessions stay."""
        return self._patient_write(lambda conn: store.archive_patient(
            conn, patient_id, changed_by=changed_by, archived=archived))

    def patient_changes(self, patient_id: int) -> list[store.PatientChange]:
        with self.reading() as conn:
            return store.list_patient_changes(conn, patient_id)

    def save_plan(self, patient_id: int, kind: str, protocol: str,
                  settings: Mapping[str, Any]) -> store.Plan:
        """Save (or replace) the patient's plan of `protocol` on `kind`: the settings
        their next session of it starts from (docs/assessments.md, Plans), checked
        against the protocol first."""
        try:
            cls = protocol_class(protocol)
            if kind not in cls.kinds:
                raise SessionError(f"{cls.title} does not run on a {kind} device")
            parsed = parse_parameters(cls.PARAMETERS, settings)
            return self.call(lambda conn: store.save_plan(
                conn, patient_id, kind, protocol, {k: parsed[k] for k in settings}))
        except (store.StoreError, ProtocolError, ValueError) as exc:
            raise SessionError(str(exc)) from None

    def _patient_write(self, fn: Callable[[sqlite3.Connection], store.Patient]
                       ) -> store.Patient:
        try:
            return self.call(fn)
        except store.StoreError as exc:
            raise SessionError(str(exc)) from None

    def call(self, fn: Callable[[sqlite3.Connection], Any], timeout_s: float = ACTION_TIMEOUT_S
             ) -> Any:
        """Run `fn(conn)` in the session thread (writes to the store go this way)."""
        future: Future[Any] = Future()
        self._queue.put(Call(fn, future))
        return future.result(timeout_s)

    # ------------------------------------------------------------------ sessions

    def session(self, device_id: str) -> SessionView | None:
        """The session on this device: running, or the last one it ran."""
        with self._lock:
            return self._views.get(device_id)

    def start_session(self, device_id: str, patient: int | str, protocol: str,
                      settings: Mapping[str, Any], *, started_by: str,
                      seed: int | None = None) -> SessionView:
        """Validate, prepare the device for the patient, record, and start the protocol.

        Preparing a simulated device may restart its process (a second or so): that runs
        here, in the caller's thread, so that the session thread goes on serving the other
        devices' sessions meanwhile."""
        seed = secrets.randbelow(2**31) if seed is None else seed
        settings = dict(settings)
        with self._lock:
            if device_id in self._preparing:
                raise SessionError(f"{device_id} is being prepared for another session")
            self._preparing.add(device_id)
        self._changed()
        device = None
        try:
            with self.reading() as conn:
                device, record, cls = self._check_start(conn, device_id, patient, protocol,
                                                        settings)
                try:
                    device.prepare(conn, record, seed, cls.plant_parameters(settings),
                                   cls.simulated_options(settings))
                except Exception as exc:
                    log.exception("preparing %s failed", device_id)
                    raise SessionError(f"could not prepare {device_id} for {record.code}: "
                                       f"{exc}") from None

            def begin(conn: sqlite3.Connection) -> SessionView:
                return self._begin(conn, device, record, cls, settings, seed)
            return self._blocking(begin, START_TIMEOUT_S)
        finally:
            if device is not None:
                device.release()
            with self._lock:
                self._preparing.discard(device_id)
            self._changed()

    def set_assist_gain(self, device_id: str, joint: str, gain: float, changed_by: str,
                        *, dragging: bool = False) -> Ack:
        """k_g of one joint (0–1) in the running session; the device's ack. `dragging`:
        one value of a slider drag, sent at once (the therapist feels it) and logged with
        the drag's others as one change, first value to last, once the drag is over
        (DRAG_QUIET_S without a new value, another's change, a committed value, the
        e-stop or the session's end)."""
        return self._coalesced(device_id, f"assist_gain.{joint}", (joint, float(gain)),
                               changed_by, dragging)

    def set_range_of_motion(self, device_id: str, joint: str, low: float, high: float,
                            changed_by: str, *, dragging: bool = False) -> Ack:
        """The allowed range (rad) of one joint in the running session; the device's ack.
        `dragging` as for set_assist_gain."""
        return self._coalesced(device_id, f"range_of_motion.{joint}",
                               (joint, float(low), float(high)), changed_by, dragging)

    def set_assist_as_needed(self, device_id: str, settings: AdaptationSettings | None,
                             changed_by: str) -> None:
        """Assist-as-needed on with `settings` (again after a therapist's change paused
        it), or off (None), in the running session; SessionError saying why settings
        do not fit."""
        def switch(conn: sqlite3.Connection) -> None:
            live = self._require(device_id)
            try:
                live.runner.switch_adaptation(settings, changed_by)
            except ValueError as exc:
                raise SessionError(str(exc)) from None
            self._update_view(live)
        self._blocking(switch)
        self._changed()

    def pause(self, device_id: str, changed_by: str) -> Ack:
        return self._blocking(lambda conn: self._run_state(conn, device_id, "pause",
                                                           changed_by))

    def resume(self, device_id: str, changed_by: str) -> Ack:
        return self._blocking(lambda conn: self._run_state(conn, device_id, "resume",
                                                           changed_by))

    def stop(self, device_id: str, changed_by: str) -> SessionView:
        """End the session as stopped (its telemetry and metrics are kept)."""
        def stop(conn: sqlite3.Connection) -> SessionView:
            live = self._require(device_id)
            store.record_event(conn, live.runner.session_id, live.runner.tick,
                               live.runner.tick * live.runner.dt, "stop",
                               f"session stopped by {changed_by}", {"by": changed_by})
            return self._finish(live, stopped_by=changed_by)
        return self._blocking(stop, 60.0)

    def emergency_stop(self, source: str, device_id: str | None = None) -> dict[str, Ack]:
        """Hold every device (or one) now. The command goes to the devices from this thread,
        in parallel; their sessions record it afterwards with the device's ack."""
        with self._lock:
            targets = [d for i, d in self._devices.items()
                       if (device_id is None or i == device_id) and i not in self._offline]
        acks: dict[str, Ack] = {}
        for d in targets:
            live = self._live.get(d.device_id)
            if live is not None:
                # before the command goes out: the session thread sends no setpoint from
                # now on (a held device would refuse it); at most one already on its way
                live.runner.holding = True

        def stop_one(device: LiveDevice) -> None:
            acks[device.device_id] = device.link().emergency_stop(source)

        threads = [threading.Thread(target=stop_one, args=(d,)) for d in targets]
        for t in threads:
            t.start()
        for t in threads:
            t.join(2.0)
        for d in targets:
            dev_id = d.device_id
            ack = acks.get(dev_id) or Ack(False, -1, "no answer within 2 s")
            live = self._live.get(dev_id)
            if live is not None:
                acks[dev_id] = ack = live.link.translate(ack)  # in the session's ticks
                self._queue.put(RecordEstop(dev_id, ack, source))
            if not ack.accepted:
                acks[dev_id] = ack
                self._notify(Notice("refused", f"emergency stop of {dev_id} NOT confirmed: "
                                               f"{ack.message}", dev_id))
        return acks

    def clear_emergency_stop(self, device_id: str, source: str) -> Ack:
        """Release the device's e-stop (and latched faults). The device stays stopped: a
        session held by an e-stop has ended; motion needs a new session."""
        if device_id not in self._live:
            ack = self.device(device_id).link().clear_emergency_stop(source)
            if ack.accepted:
                self._notify(Notice("cleared", f"emergency stop of {device_id} cleared by "
                                               f"{source}", device_id))
            self._changed()
            return ack
        return self._blocking(lambda conn: self._clear(device_id, source))

    # ------------------------------------------------------------------ queue plumbing

    def _blocking(self, fn: Callable[[sqlite3.Connection], Any],
                  timeout_s: float = ACTION_TIMEOUT_S) -> Any:
        future: Future[Any] = Future()
        self._queue.put(Call(fn, future))
        try:
            return future.result(timeout_s)
        except TimeoutError:
            raise SessionError("the session thread did not answer in time") from None

    def _coalesced(self, device_id: str, setting: str, args: tuple[Any, ...],
                   changed_by: str, dragging: bool) -> Ack:
        """Send a therapist's change to the device from this thread, so it never waits
        behind the session thread's store writes; that thread records it afterwards with
        the device's ack. While one value of a setting is on its way, later ones coalesce:
        the device gets the latest, and every caller meanwhile its ack."""
        future: Future[Ack] = Future()
        key = (device_id, setting, "")
        with self._lock:
            pending = self._pending.get(key)
            sender = pending is None
            if sender:
                pending = self._pending[key] = _Pending(args, changed_by)
            assert pending is not None
            pending.args, pending.changed_by, pending.dragging = args, changed_by, dragging
            pending.futures.append(future)
        if sender:
            self._send_setting(key, pending)
        try:
            return future.result(ACTION_TIMEOUT_S)
        except TimeoutError:
            raise SessionError("the device did not answer in time") from None

    def _send_setting(self, key: tuple[str, str, str], pending: _Pending) -> None:
        device_id, setting, _ = key
        while True:
            with self._lock:
                args, changed_by, futures = pending.args, pending.changed_by, pending.futures
                dragging = pending.dragging
                pending.futures = []
                if not futures:
                    del self._pending[key]
                    return
            live = self._live.get(device_id)
            try:
                if live is None:
                    ack = Ack(False, -1, f"{setting.split('.')[0].replace('_', ' ')} not "
                                         f"changed: no session is running on {device_id}")
                else:
                    ack = live.runner.send_setting(setting, args)
                    self._queue.put(RecordSetting(device_id, live.runner.session_id, setting,
                                                  args, ack, changed_by, dragging))
            except Exception as exc:  # the caller hears of it; later values still go
                for f in futures:
                    f.set_exception(exc)
                continue
            for f in futures:
                f.set_result(ack)

    # ------------------------------------------------------------------ the session thread

    def _run(self) -> None:
        try:
            conn = store.open_store(self.db_path)
        except BaseException as exc:
            self._start_error = exc
            self._ready.set()
            return
        self._ready.set()
        try:
            while not isinstance(message := self._queue.get(), Quit):
                try:
                    self._handle(conn, message)
                except Exception:
                    log.exception("session thread: %s failed", type(message).__name__)
        finally:
            conn.close()

    def _handle(self, conn: sqlite3.Connection, message: Message) -> None:
        match message:
            case SamplesWaiting(device_id):
                with self._lock:
                    batches = self._inbox.pop(device_id, [])
                self._feed_batches(device_id, batches)
            case Call(fn, future):
                try:
                    future.set_result(fn(conn))
                except BaseException as exc:
                    future.set_exception(exc)
            case RecordSetting(device_id, session_id, setting, args, ack, changed_by,
                               dragging):
                self._record_setting(device_id, session_id, setting, args, ack, changed_by,
                                     dragging)
            case DeviceEvent(device_id, generation, tick, event):
                live = self._live.get(device_id)
                if live is None or live.generation != generation:
                    if event.kind != "refused":
                        self._notify(Notice(event.kind, event.message, device_id))
                    return
                if event.kind != "refused":  # the runner records refusals of its own commands
                    self._on_device_event(live, live.link.session_tick(tick), event)
            case RecordEstop(device_id, ack, source):
                self._record_estop(device_id, ack, source)

    def _on_device_event(self, live: _Live, tick: int, event: SafetyEvent) -> None:
        """A safety event, recorded at its tick (once the samples before it are): the
        session is held from there. After a safe stop or an e-stop the runner stops the
        protocol and the session ends as stopped once its last motion is recorded; the
        device stays held until the therapist clears it."""
        runner = live.runner
        # a holding device refuses motion: none is sent from now on
        sent_by_console = runner.holding
        if event.kind in ("estop", "safe_stop"):
            runner.holding = True
        live.events.append((tick, event, sent_by_console))
        self._record_due_events(live)

    def _record_due_events(self, live: _Live) -> None:
        runner = live.runner
        due = [e for e in live.events if e[0] <= runner.tick]
        if not due:
            return
        live.events = [e for e in live.events if e[0] > runner.tick]
        for tick, event, sent_by_console in due:
            runner.device_event(tick, event)  # records it and holds the session
            self._react(live, event, sent_by_console)

    def _react(self, live: _Live, event: SafetyEvent, sent_by_console: bool) -> None:
        runner = live.runner
        if event.kind in ("estop", "safe_stop"):
            if not sent_by_console and event.kind == "safe_stop":
                runner.pause("the safe stop")  # a weaker hold: the safe stop's stays
            live.state = (SessionState.EMERGENCY_STOP if event.kind == "estop"
                          else SessionState.SAFE_STOP)
        elif event.kind == "watchdog" and live.state is not SessionState.NO_DATA:
            hold = runner.lifecycle.hold
            if hold is None or hold.cause is not HoldCause.WATCHDOG:
                return  # the protocol is over, or a stronger hold is in force
            self._hold_for_signal_loss(live)
        else:
            return
        self._update_view(live)
        self._changed()

    def _feed_batches(self, device_id: str, batches: list[Samples]) -> None:
        """Every batch that waited, in order."""
        live = self._live.get(device_id)
        for batch in batches:
            if live is None or self._live.get(device_id) is not live:
                return  # it ended
            self._feed_runner(device_id, batch.generation, batch.seqs, batch.rows)

    def _feed_runner(self, device_id: str, generation: int, seqs: np.ndarray,
                     rows: np.ndarray) -> None:
        live = self._live.get(device_id)
        if live is None or live.generation != generation or live.link.base is None:
            return
        runner = live.runner
        keep = seqs > live.link.base + runner.tick
        for seq, row in zip(seqs[keep], rows[keep], strict=True):
            if live.events:
                self._record_due_events(live)
            # ticks are the device's seqs: samples lost on the way stay missing ticks
            runner.tick = int(seq) - live.link.base - 1
            runner.on_sample(row)
        if live.drags:
            self._end_quiet_drags(live)
        if runner.protocol.done:
            # done, given up, or stopped by a safe stop or an e-stop: record the last
            # motion, end with the protocol's outcome
            live.settle -= int(keep.sum())
            if live.settle <= 0:
                self._finish(live)
                return
        self._update_view(live)

    def _require(self, device_id: str) -> _Live:
        live = self._live.get(device_id)
        if live is None:
            raise SessionError(f"no session is running on {device_id}")
        return live

    def _check_start(self, conn: sqlite3.Connection, device_id: str, patient_ref: int | str,
                     protocol_name: str, settings: dict[str, Any]
                     ) -> tuple[LiveDevice, store.Patient, type[TherapyProtocol]]:
        """Everything a start needs, checked before anything is touched or written."""
        device = self.device(device_id)
        if device_id in self._offline:
            raise SessionError(f"{device_id} is offline")
        if device_id in self._live:
            raise SessionError(f"{device_id} already runs session "
                               f"{self._live[device_id].runner.session_id}; stop it first")
        state = device_state(self._recent[device_id].latest())
        if state.held:
            raise SessionError(f"{device_id} is in {state.label}: clear it first")
        try:
            patient = store.require_active(store.get_patient(conn, patient_ref))
            cls = protocol_class(protocol_name)
            if device.kind not in cls.kinds:
                raise SessionError(f"{cls.title} does not run on a {device.kind} device")
            cls(device.kind, device.joints, settings, device.mechanical_range)  # validate only
        except (store.StoreError, ProtocolError, ValueError) as exc:
            raise SessionError(str(exc)) from None
        return device, patient, cls

    def _begin(self, conn: sqlite3.Connection, device: LiveDevice, patient: store.Patient,
               cls: type[TherapyProtocol], settings: dict[str, Any], seed: int) -> SessionView:
        """In the session thread: record the session and start the protocol."""
        device_id = device.device_id
        if device_id in self._live:  # checked before, but a start may have raced this one
            raise SessionError(f"{device_id} already runs session "
                               f"{self._live[device_id].runner.session_id}")
        try:
            protocol = cls(device.kind, device.joints, settings, device.mechanical_range)
            info = SessionInfo(kind=device.kind, joints=device.joints, channels=device.channels,
                               device_id=device_id, simulated=device.simulated,
                               control_rate_hz=1.0 / device.dt,
                               model_parameters=device.model_parameters(),
                               patient_profile=device.patient_profile(),
                               device_options=device.device_options(),
                               notices=device.notices())
            link = SessionLink(device.link(), device.ack_lead)
            holder: dict[str, LiveRunner] = {}

            def on_event(kind: str, message: str) -> None:
                r = holder.get("runner")
                self._notify(Notice(kind, message, device_id,
                                    None if r is None else r.session_id,
                                    None if r is None else r.tick * r.dt))

            runner = LiveRunner(conn, link, info, protocol, patient.id, seed, on_event=on_event,
                                simulated_patient=device.has_patient_cue)
            holder["runner"] = runner
            live = _Live(device_id, device.generation, runner, link, patient, seed,
                         settle=round(SETTLE_S / device.dt))
            with self._lock:
                self._live[device_id] = live
            runner.begin()
            if link.base:  # the device ticked before the session: a replay must too
                store.record_event(conn, runner.session_id, 0, 0.0, DEVICE_CLOCK_EVENT,
                                   f"session tick 0 is the device's tick {link.base}",
                                   {TICK_OFFSET: link.base})
        finally:
            device.release()
        start = link.last_start
        if start is None or not start.accepted:
            why = "no answer" if start is None else start.message
            self._abort(device_id, f"the device refused to start: {why}")
            raise SessionError(f"{device_id} refused to start: {why}")
        self._update_view(live)
        self._changed()
        return self._views[device_id]

    def _record_setting(self, device_id: str, session_id: int, setting: str,
                        args: tuple[Any, ...], ack: Ack, changed_by: str,
                        dragging: bool) -> None:
        live = self._live.get(device_id)
        if live is None or live.runner.session_id != session_id:
            # ended meanwhile: the change reached the device, not a session to record in
            return
        runner = live.runner
        drag = live.drags.get(setting)
        if drag is not None and (drag.changed_by != changed_by or not ack.accepted):
            self._end_drag(live, setting)  # another's change, or a refusal, ends it
            drag = None
        if not ack.accepted or (drag is None and not dragging):
            runner.record_setting(setting, args, ack, changed_by)
        else:
            before = runner.setting_value(setting)
            runner.record_setting(setting, args, ack, changed_by, log_change=False)
            if drag is None:
                drag = live.drags[setting] = _Drag(changed_by, before, before, ack.tick)
            drag.latest, drag.tick = runner.setting_value(setting), ack.tick
            if not dragging:  # a committed value ends the drag it follows
                self._end_drag(live, setting)
        self._update_view(live)
        if ack.accepted:
            self._changed()

    def _end_drag(self, live: _Live, setting: str) -> None:
        """The drag's one entry in the parameter-change log: from the value before it to
        the last, in force from the last one's tick (each value sent is in the device
        command log). Nothing when it ended where it began."""
        drag = live.drags.pop(setting)
        if drag.latest != drag.before:
            live.runner.log_change(setting, drag.before, drag.latest, drag.tick,
                                   drag.changed_by)

    def _end_quiet_drags(self, live: _Live, every: bool = False) -> None:
        """End the drags with no new value for DRAG_QUIET_S of session time (`every`: all,
        before an e-stop or the session's end is recorded)."""
        runner = live.runner
        quiet = round(DRAG_QUIET_S / runner.dt)
        for setting in [s for s, d in live.drags.items()
                        if every or runner.tick - d.tick >= quiet]:
            self._end_drag(live, setting)

    def _run_state(self, conn: sqlite3.Connection, device_id: str, action: str,
                   changed_by: str) -> Ack:
        live = self._require(device_id)
        runner = live.runner
        if action == "resume" and runner.holding:
            return Ack(False, runner.tick, f"resume refused: the device is in {live.state.label}; "
                                           "clear it first")
        ack = (runner.pause(changed_by) if action == "pause"
               else runner.resume(changed_by, signal_back=self._data_flows(device_id)))
        if ack.accepted:
            live.state = SessionState.PAUSED if action == "pause" else SessionState.RUNNING
            store.record_event(conn, runner.session_id, ack.tick, ack.tick * runner.dt,
                               "paused" if action == "pause" else "resumed",
                               f"session {action}d by {changed_by}", {"by": changed_by})
            self._notify(Notice("paused" if action == "pause" else "resumed",
                                f"session {action}d by {changed_by}", device_id,
                                runner.session_id, ack.tick * runner.dt))
            self._update_view(live)
            self._changed()
        return ack

    def _record_estop(self, device_id: str, ack: Ack, source: str) -> None:
        live = self._live.get(device_id)
        if live is None:
            return
        live.link.pending_estop = ack
        self._end_quiet_drags(live, every=True)
        live.runner.emergency_stop(source)
        live.runner.holding = ack.accepted  # not confirmed: the exercise may go on
        if ack.accepted:
            live.state = SessionState.EMERGENCY_STOP
        self._update_view(live)
        self._changed()

    def _clear(self, device_id: str, source: str) -> Ack:
        live = self._live.get(device_id)
        if live is None:  # the session ended meanwhile: clear the device itself
            return self.device(device_id).link().clear_emergency_stop(source)
        ack = live.runner.clear_emergency_stop(source)
        self._update_view(live)
        self._changed()
        return ack

    def _data_flows(self, device_id: str) -> bool:
        """The device's samples arrive (it is not lost, nor gone)."""
        with self._lock:
            return device_id not in self._offline and device_id not in self._lost

    def device_lost(self, device_id: str, message: str) -> None:
        """No state batch from the device for the lost-device time (any thread): its
        session, if any, is held (the protocol's clock stops) until the therapist resumes
        it once the data flow again, or ends incomplete after signal_loss_limit_s."""
        with self._lock:
            self._lost.add(device_id)
        if device_id in self._live:
            self._queue.put(Call(lambda conn: self._lost_hold(device_id, message), Future()))

    def device_back(self, device_id: str) -> None:
        """The device's state batches arrive again: its session may be resumed."""
        with self._lock:
            self._lost.discard(device_id)
        self._changed()

    def _lost_hold(self, device_id: str, message: str) -> None:
        live = self._live.get(device_id)
        if live is None or live.runner.protocol.done:
            return
        if live.runner.hold(HoldCause.LOST_DEVICE, message):
            self._hold_for_signal_loss(live)

    def _hold_for_signal_loss(self, live: _Live) -> None:
        """The session waits for data; a timer ends it if they do not come back in time."""
        live.state = SessionState.NO_DATA
        hold = live.runner.lifecycle.hold
        timer = threading.Timer(self.signal_loss_limit_s, lambda: self._queue.put(Call(
            lambda conn: self._signal_loss_expired(live, hold), Future())))
        timer.daemon = True
        timer.start()
        self._update_view(live)
        self._changed()

    def _signal_loss_expired(self, live: _Live, hold: Any) -> None:
        runner = live.runner
        if self._live.get(live.device_id) is not live or runner.lifecycle.hold is not hold:
            return  # resumed, or ended, meanwhile
        outcome = signal_loss_outcome(hold, self.signal_loss_limit_s, runner.protocol)
        self._finish(live, outcome=outcome)

    def _finish(self, live: _Live, stopped_by: str = "", outcome: Outcome | None = None
                ) -> SessionView:
        """End a session (in the session thread): stop the device, store metrics and the
        outcome (the runner's: a failure on the way ends it aborted, never running)."""
        runner = live.runner
        try:
            self._end_quiet_drags(live, every=True)
            session = runner.finish(outcome, stopped_by=stopped_by)
            live.state = SessionState(session.status)
            self._outcomes[live.device_id] = session.outcome_reason
        finally:
            self._update_view(live)
            with self._lock:
                self._live.pop(live.device_id, None)
            self._changed()
        return self._views[live.device_id]

    def _abort(self, device_id: str, why: str) -> None:
        live = self._live.get(device_id)
        if live is None:
            return
        runner = live.runner
        try:
            with contextlib.suppress(Exception):  # the abort is recorded whatever this does
                self._end_quiet_drags(live, every=True)
            runner.abort(why)
            self._outcomes[device_id] = why
            self._notify(Notice("aborted", f"session {runner.session_id} aborted: {why}",
                                device_id, runner.session_id, runner.tick * runner.dt))
        finally:
            live.state = SessionState.ABORTED
            self._update_view(live)
            with self._lock:
                self._live.pop(device_id, None)
            self._changed()

    def _finish_all(self, reason: str) -> None:
        for live in list(self._live.values()):
            try:
                store.record_event(live.runner.conn, live.runner.session_id, live.runner.tick,
                                   live.runner.tick * live.runner.dt, "stop", reason)
                self._finish(live, stopped_by=reason)
            except Exception:
                log.exception("stopping session %s at shutdown failed",
                              live.runner.session_id)

    def _update_view(self, live: _Live) -> None:
        runner = live.runner
        protocol = runner.protocol
        view = SessionView(
            session_id=runner.session_id, device_id=live.device_id, kind=runner.info.kind,
            patient_id=live.patient.id, patient_code=live.patient.code,
            protocol=protocol.name, title=protocol.title, parameters=dict(protocol.params),
            seed=live.seed, assist={j: float(g) for j, g in runner.assist.items()},
            range_of_motion={j: (float(lo), float(hi)) for j, (lo, hi)
                             in zip(runner.info.joints, runner.range_of_motion, strict=True)},
            state=live.state, phase=protocol.phase, repetition=protocol.repetition,
            time_s=runner.tick * runner.dt, samples=runner.tick, completed=protocol.completed,
            assist_as_needed=None if runner.adaptation is None else AdaptationView(
                runner.adaptation.settings, runner.adaptation.paused),
            outcome_reason=self._outcomes.get(live.device_id, "") if live.state.ended else "")
        with self._lock:
            self._views[live.device_id] = view


# --------------------------------------------------------------------------- helpers


# What a safety flag coming on means, for devices that do not send the reason.
_FLAG_EVENTS = (
    (SafetyFlag.ESTOP, "estop", "emergency stop: the device holds"),
    (SafetyFlag.FAULT, "safe_stop", "safe stop (range exceeded, over-speed or sensor fault): "
                                    "the device holds"),
    (SafetyFlag.WATCHDOG, "watchdog", "the device heard nothing from the session in time: "
                                      "it holds the joints where they are"),
)


def fault_message(joints: tuple[str, ...], channels: tuple[str, ...],
                  mechanical_range: np.ndarray, row: np.ndarray) -> tuple[str, str]:
    """(joint, message) of a safe stop from a device that sends only its safety word:
    the joint outside its mechanical range at the sample the fault shows in, with its
    angle and the range; else each joint's angle and speed then, for the therapist to
    judge (the device did not say which rule it applied)."""
    index = {c: k for k, c in enumerate(channels)}
    found = []
    for j, name in enumerate(joints):
        if f"{name}_angle" not in index or f"{name}_velocity" not in index:
            continue
        angle = float(row[index[f"{name}_angle"]])
        lo, hi = (float(v) for v in mechanical_range[j])
        if not lo <= angle <= hi:
            return name, (f"safe stop: the {name} at {math.degrees(angle):.1f}° is outside its "
                          f"mechanical range [{math.degrees(lo):.1f}°, {math.degrees(hi):.1f}°]"
                          "; the device holds")
        found.append(f"{name} {math.degrees(angle):.1f}° at "
                     f"{abs(float(row[index[f'{name}_velocity']])):.2f} rad/s")
    return "", ("safe stop (the device sent no reason: range, speed or a sensor fault; at that "
                f"sample {', '.join(found)}); the device holds")


def device_state(latest: np.ndarray | None) -> DeviceState:
    """A device's state, from its last sample."""
    if latest is None:
        return DeviceState.CONNECTING
    flags, run = int(latest[1]), int(latest[2])
    if flags & SafetyFlag.ESTOP:
        return DeviceState.EMERGENCY_STOP
    if flags & SafetyFlag.FAULT:
        return DeviceState.SAFE_STOP
    if flags & SafetyFlag.WATCHDOG:
        return DeviceState.WATCHDOG_HOLD
    return {RunState.IDLE: DeviceState.IDLE, RunState.RUNNING: DeviceState.RUNNING,
            RunState.PAUSED: DeviceState.PAUSED, RunState.STOPPED: DeviceState.STOPPED,
            }.get(RunState(run), DeviceState.UNKNOWN)
