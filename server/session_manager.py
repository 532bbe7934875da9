"""Live sessions: which device runs which session, and the one thread that writes them down.

    device ─ samples ─▶ SessionManager.feed ─▶ RecentTelemetry (ring buffer the console reads)
      │  (LocalDevice: an in-process          └─▶ session queue ─▶ session thread:
      │   SimulatedDevice paced in a thread;                        LiveRunner.on_sample → SQLite
      │   RemoteLiveDevice: a Zenoh device
      │   through the DeviceDirectory)
      ◀─── commands ── SessionLink ◀── LiveRunner ◀── session queue ◀── console actions
    runner events, device safety events, directory events ─▶ Notice ─▶ every listener

One thread, the session thread, owns the SQLite connection and every SessionRunner (a
sqlite3 connection belongs to its thread). It takes work from a priority queue: the
therapist's actions first, then samples in arrival order, so a change of assist or range
reaches the device within one setpoint period however busy recording is. Slider drags send
many values: changes to the same setting coalesce and the device gets the latest one.
The emergency stop does not wait for the queue: it goes to the device from the caller's
thread at once, and the session thread records it afterwards with the device's ack.

Reading the store for the console (patients, history, exports) opens a short-lived
connection in the caller's thread (WAL lets readers run beside the writer), so a long
export never stalls a live session.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import queue
import secrets
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import Future
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from server.protocol import DeviceInfo
from sessions import store
from sessions.device_interface import JOINT_FIELDS, Ack, RunState, SafetyFlag
from sessions.headless import SETTLE_S, simulated_device_for
from sessions.protocols import PROTOCOLS, protocol_class
from sessions.protocols.base import Protocol as TherapyProtocol
from sessions.protocols.base import ProtocolError
from sessions.runner import SessionInfo, SessionRunner, model_parameters, profile_dict
from sessions.safety import SafetyEvent
from sessions.simulated.device import SimulatedDevice

log = logging.getLogger(__name__)

BATCH_TICKS = 10  # a paced local device delivers 10 ticks (10 ms) at a time, like device_host
RECENT_S = 20.0  # seconds of telemetry kept per device for the live view
MAX_BACKLOG_S = 0.5  # a local device further behind than this re-anchors its clock
ACTION_TIMEOUT_S = 5.0
START_TIMEOUT_S = 30.0  # preparing a simulated device may restart its process
MOTION_COMMANDS = ("set_setpoint", "set_patient_cue", "set_mode")


class SessionError(RuntimeError):
    """A session action that cannot be done; the message says why, in the therapist's words."""


# --------------------------------------------------------------------------- wire samples


def channel_names(joints: tuple[str, ...], sensors: tuple[str, ...]) -> tuple[str, ...]:
    """The runner's channels of a device: the same order as SimulatedDevice.channels."""
    per_joint = tuple(f"{j}_{f}" for j in joints for f in JOINT_FIELDS)
    return ("t", "safety", "run_state") + per_joint + tuple(sensors)


def samples_to_rows(samples: np.ndarray) -> np.ndarray:
    """Protocol samples (server.protocol.sample_dtype) as float64 channel rows: t, safety,
    run_state, the joint fields joint by joint, then the sensors — the inverse of
    server.device_host.rows_to_samples, so a remote simulated device's rows are bit for bit
    those of the same device in process. Returns an (N, 3 + 6·J + S) array."""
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


# --------------------------------------------------------------------------- recent telemetry


class RecentTelemetry:
    """The last seconds of one device's samples, written by its feed, read by the console."""

    def __init__(self, channels: tuple[str, ...], rate_hz: float, seconds: float = RECENT_S):
        self.channels = channels
        self.index = {c: i for i, c in enumerate(channels)}
        self.rate_hz = rate_hz
        self.capacity = max(1, round(rate_hz * seconds))
        self._data = np.zeros((self.capacity, len(channels)))
        self._written = 0  # samples ever appended since the last clear
        self._lock = threading.Lock()

    def append(self, rows: np.ndarray) -> None:
        rows = rows[-self.capacity:]
        n = len(rows)
        with self._lock:
            i = self._written % self.capacity
            first = min(n, self.capacity - i)
            self._data[i:i + first] = rows[:first]
            self._data[:n - first] = rows[first:]
            self._written += n

    def clear(self) -> None:
        with self._lock:
            self._written = 0

    @property
    def written(self) -> int:
        return self._written

    def latest(self) -> np.ndarray | None:
        with self._lock:
            if not self._written:
                return None
            return self._data[(self._written - 1) % self.capacity].copy()

    def window(self, seconds: float, step: int = 1, average: bool = False) -> np.ndarray:
        """The last `seconds` (at most what is kept), every `step`-th sample counted from the
        start of the stream, so that a plot's points do not shift from one frame to the next;
        with `average`, the mean of each block of `step` samples instead (a display filter)."""
        with self._lock:
            n = min(self._written, self.capacity, round(seconds * self.rate_hz))
            if n <= 0:
                return np.zeros((0, len(self.channels)))
            first = self._written - n
            first += (-first) % step
            if not average:
                absolute = np.arange(first, self._written, step)
                return self._data[absolute % self.capacity].copy()
            blocks = (self._written - first) // step
            absolute = np.arange(first, first + blocks * step)
            rows = self._data[absolute % self.capacity]
        return rows.reshape(blocks, step, len(self.channels)).mean(axis=1)


# --------------------------------------------------------------------------- public views


@dataclass(frozen=True)
class Notice:
    """Something every console should show: what happened and what the system did."""

    kind: str  # runner/safety/protocol event kind, or 'device' / 'connection'
    message: str
    device_id: str | None = None
    session_id: int | None = None
    time_s: float | None = None  # session time of the event (device clock)


@dataclass(frozen=True)
class DeviceView:
    device_id: str  # opaque: never derived from patient data
    kind: str
    joints: tuple[str, ...]
    channels: tuple[str, ...]
    simulated: bool
    source: str  # 'in-process' or 'zenoh'
    state: str  # idle, running, paused, stopped, emergency stop, safe stop, watchdog hold, ...
    connection: str  # how well its telemetry arrives, in words
    mechanical_range: tuple[tuple[float, float], ...]  # rad per joint
    control_rate_hz: float
    session_id: int | None
    patient_id: int | None  # of the session it runs, if any


@dataclass(frozen=True)
class SessionView:
    session_id: int
    device_id: str
    kind: str
    patient_id: int
    patient_code: str
    protocol: str
    title: str
    parameters: dict[str, float | str]
    seed: int
    assist: dict[str, float]  # joint → k_g (0–1), as the device confirmed it
    range_of_motion: dict[str, tuple[float, float]]  # rad, as the device confirmed it
    state: str  # running, paused, emergency stop, completed, stopped, aborted
    phase: str
    repetition: int
    time_s: float  # session time of the last recorded sample
    samples: int


# --------------------------------------------------------------------------- devices


class LiveDevice(Protocol):
    """A device the manager can run sessions on: an in-process SimulatedDevice or a Zenoh
    device. It pushes samples into `manager.feed(device_id, generation, first_seq, rows)`."""

    device_id: str
    kind: str
    joints: tuple[str, ...]
    channels: tuple[str, ...]
    simulated: bool
    source: str
    dt: float
    mechanical_range: np.ndarray
    has_patient_cue: bool  # a simulated patient that can be told what to do
    reports_events: bool  # safety events with their reasons (else read from the flags)
    # Sample seq k is the sample that ends control period k (1-based), as the runner counts.
    # An ack's tick is the device's tick counter when it applied the command (the command
    # acts on sample tick + 1) plus `ack_lead`: 0 for SimulatedDevice, 1 over the wire,
    # whose acks name the first sample that reflects the command.
    ack_lead: int

    def link(self) -> Any: ...
    def model_parameters(self) -> dict[str, float]: ...
    def patient_profile(self) -> dict[str, Any] | None: ...
    def prepare(self, conn: sqlite3.Connection, patient: store.Patient, seed: int,
                plant: Mapping[str, float]) -> None: ...
    def release(self) -> None: ...
    def connection(self) -> str: ...
    def attach(self, manager: SessionManager) -> None: ...
    def close(self) -> None: ...


class _LockedLink:
    """SimulatedDevice's command methods, serialised with its control ticks. Nothing else
    touches the device during a session, so its command timeline replays it exactly."""

    def __init__(self, owner: LocalDevice) -> None:
        self._owner = owner

    def __getattr__(self, name: str) -> Callable[..., Ack]:
        def call(*args: Any) -> Ack:
            with self._owner.lock:
                ack: Ack = getattr(self._owner.device, name)(*args)
                return ack
        return call


class LocalDevice:
    """A SimulatedDevice in this process, paced to real time by its own thread.

    It ticks in batches of 10 control periods against absolute deadlines and hands each
    batch to the manager; commands take the device lock, so they land between two ticks
    (≤ one control period late). Before a session it is rebuilt for the patient (body
    measures, affected side, seed), so every simulated session starts from a fresh device,
    as a replay does.
    """

    source = "in-process"
    simulated = True
    has_patient_cue = True
    reports_events = True
    ack_lead = 0

    def __init__(self, kind: str, device_id: str, device: SimulatedDevice | None = None
                 ) -> None:
        self.kind = kind
        self.device_id = device_id
        self.lock = threading.RLock()
        self.device = device or SimulatedDevice.for_patient(kind)
        self.joints = self.device.joints
        self.channels = self.device.channels
        self.dt = self.device.dt
        self.mechanical_range = np.array(self.device.supervisor.limits.mechanical_range)
        self.generation = 0
        self.resyncs = 0
        self._held = False
        self._manager: SessionManager | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wire(self.device)

    def _wire(self, device: SimulatedDevice) -> None:
        device.on_event = lambda tick, event: self._on_event(tick, event)

    def _on_event(self, tick: int, event: SafetyEvent) -> None:
        if self._manager is not None:
            self._manager.device_event(self.device_id, self.generation, tick, event)

    def attach(self, manager: SessionManager) -> None:
        self._manager = manager
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=f"device-{self.device_id}",
                                            daemon=True)
            self._thread.start()

    def link(self) -> _LockedLink:
        return _LockedLink(self)

    def model_parameters(self) -> dict[str, float]:
        return model_parameters(self.device.parameters)

    def patient_profile(self) -> dict[str, Any] | None:
        return profile_dict(self.device.profile)

    def connection(self) -> str:
        late = f", {self.resyncs} clock re-anchors" if self.resyncs else ""
        return f"in-process{late}"

    def prepare(self, conn: sqlite3.Connection, patient: store.Patient, seed: int,
                plant: Mapping[str, float]) -> None:
        """A fresh device for this patient (and the protocol's plant parameters, e.g. the
        chair height); it does not tick until `release()`."""
        fresh = simulated_device_for(conn, self.kind, patient.id, seed, plant=dict(plant))
        with self.lock:
            self._held = True
            old, self.device = self.device, fresh
            self.generation += 1
            self._wire(fresh)
        old.close()
        if self._manager is not None:
            self._manager.recent(self.device_id).clear()

    def release(self) -> None:
        with self.lock:
            self._held = False

    def _run(self) -> None:
        rows = np.empty((BATCH_TICKS, len(self.channels)))
        deadline = time.monotonic()
        while not self._stop.is_set():
            with self.lock:
                held, device, generation = self._held, self.device, self.generation
                first_seq = device.tick_count + 1
            n = 0
            if not held:
                for n in range(1, BATCH_TICKS + 1):
                    with self.lock:
                        if self.device is not device:
                            n -= 1
                            break
                        if self._manager is not None and not self._manager.has_session(
                                self.device_id):
                            device.keep_alive()  # idle: no session to fall silent
                        rows[n - 1] = device.tick()
                if n and self._manager is not None:
                    self._manager.feed(self.device_id, generation, first_seq, rows[:n])
            deadline += BATCH_TICKS * self.dt
            wait = deadline - time.monotonic()
            if wait > 0:
                self._stop.wait(wait)
            elif wait < -MAX_BACKLOG_S or held:
                deadline = time.monotonic()
                self.resyncs += 0 if held else 1

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        with self.lock:
            self.device.close()


class RemoteLiveDevice:
    """A device on the Zenoh network, through the DeviceDirectory's RemoteDevice proxy.

    Samples arrive from the directory (`on_samples`); seq is the device's sample counter,
    and the RemoteDevice's acks name the seq of the first sample that reflects a command.
    A simulated device that this server launched can be relaunched for the patient before a
    session (`relaunch(device_id, patient, seed)` returns the new proxy); any other device
    runs as it is.
    """

    source = "zenoh"
    reports_events = False  # protocol v1 carries the safety word, not the reasons
    ack_lead = 1

    def __init__(self, remote: Any, info: DeviceInfo, status: Callable[[], Any],
                 relaunch: Callable[[str, store.Patient, int], Any] | None = None) -> None:
        self.remote = remote
        self.info = info
        self.device_id = info.device_id
        self.kind = info.kind.label
        self.joints = tuple(j.name for j in info.joints)
        self.channels = channel_names(self.joints, tuple(info.sensors))
        self.simulated = info.simulated
        # PATIENT_CUE reaches a simulated device's patient; a real patient hears the therapist
        self.has_patient_cue = info.simulated
        self.dt = 1.0 / info.control_rate_hz
        self.mechanical_range = np.array([(j.min_rad, j.max_rad) for j in info.joints])
        self.generation = 0
        self._status = status
        self._relaunch = relaunch
        self._manager: SessionManager | None = None

    def attach(self, manager: SessionManager) -> None:
        self._manager = manager

    def link(self) -> Any:
        return self.remote

    def model_parameters(self) -> dict[str, float]:
        return dict(self.info.model_parameters)

    def patient_profile(self) -> dict[str, Any] | None:
        return None

    def connection(self) -> str:
        st = self._status()
        if st is None:
            return "gone"
        age = ("" if st.last_rx_age_s is None
               else f", last state {st.last_rx_age_s * 1e3:.0f} ms ago")
        share = 100.0 * st.delivered_fraction
        return f"{st.state}, {share:.1f} % of samples delivered, {st.gaps} gaps{age}"

    def replace_remote(self, remote: Any, info: DeviceInfo) -> None:
        self.remote, self.info = remote, info
        self.generation += 1

    def prepare(self, conn: sqlite3.Connection, patient: store.Patient, seed: int,
                plant: Mapping[str, float]) -> None:
        # A device over the wire is built as it is; protocol v1 cannot set plant parameters
        # (a simulated chair height stays the device's own).
        if self._relaunch is None:
            return
        remote = self._relaunch(self.device_id, patient, seed)
        if remote is not self.remote:
            self.replace_remote(remote, remote.info)
        if self._manager is not None:
            self._manager.recent(self.device_id).clear()

    def release(self) -> None:
        pass

    def on_samples(self, samples: np.ndarray) -> None:
        if self._manager is not None and len(samples):
            self._manager.feed(self.device_id, self.generation, int(samples["seq"][0]),
                               samples_to_rows(samples), seqs=samples["seq"].astype(np.int64))

    def close(self) -> None:
        pass


# --------------------------------------------------------------------------- the runner's view


class SessionLink:
    """The device as one session's runner sees it.

    - Ticks in the session's numbering: tick 0 is the first sample fed to the runner. The
      first accepted ack fixes where that is on the device's own counter (`base`); samples
      before it are not part of the session.
    - The emergency stop the console already sent: the runner records that ack instead of
      sending a second command.
    - A device without a simulated patient (over Zenoh) is not sent patient cues.
    """

    def __init__(self, device: Any, ack_lead: int) -> None:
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

    def __getattr__(self, name: str) -> Callable[..., Ack]:
        method = getattr(self.device, name, None)

        def call(*args: Any) -> Ack:
            if name == "emergency_stop" and self.pending_estop is not None:
                ack, self.pending_estop = self.pending_estop, None
                return ack
            if method is None:
                return Ack(False, -1, f"{name.replace('_', ' ')} not sent: this device has no "
                                      "such command")
            ack = self._session_tick(method(*args))
            if name == "start":
                self.last_start = ack
            return ack
        return call

    def translate(self, ack: Ack) -> Ack:
        """An ack of a command sent to the device directly (the emergency stop)."""
        return self._session_tick(ack)


class LiveRunner(SessionRunner):
    """SessionRunner that sends no motion commands (setpoints, cues, modes) from the moment
    the console sends its emergency stop: the runner stops the protocol only when the
    device reports the stop, a batch later over the wire, and a held device refuses motion
    commands meanwhile. Checked at each command, so at most one can be on its way."""

    holding = False

    def _send(self, command: str, *args: Any) -> Ack:
        if self.holding and command in MOTION_COMMANDS:
            return Ack(False, self.tick, f"{command} not sent: the device holds")
        return super()._send(command, *args)


@dataclass
class _Live:
    """A running session. `runner` and `link` belong to the session thread."""

    device_id: str
    generation: int
    runner: LiveRunner
    link: SessionLink
    patient: store.Patient
    seed: int
    state: str = "running"
    settle: int = 0  # samples still to record once the protocol is done
    # Device events waiting for the sample they belong to: the runner records an event at
    # its own tick, so it must hear of it when it has recorded just the samples before it.
    events: list[tuple[int, SafetyEvent]] = field(default_factory=list)


@dataclass
class _Pending:
    """The latest value of one setting while it waits for the session thread."""

    args: tuple[Any, ...]
    changed_by: str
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
        self._queue: queue.PriorityQueue[tuple[int, int, str, Any]] = queue.PriorityQueue()
        self._order = itertools.count()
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
            self._put(0, "call", (lambda conn: self._finish_all(reason), done))
            with contextlib.suppress(Exception):
                done.result(60.0)
            self._put(9, "quit", None)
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
            self._put(0, "call", (lambda conn: self._abort(device_id, message), Future()))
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
        state = "offline" if offline else device_state(latest)
        if live is None and state == "watchdog hold":
            state = "idle (holding)"
        if device_id in self._preparing:
            state = "preparing a session"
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
            self._put(5, "rows", (device_id, generation, seqs, rows.copy()))

    def _flag_events(self, device_id: str, generation: int, first_seq: int,
                     previous: np.ndarray | None, rows: np.ndarray) -> None:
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
                    self.device_event(device_id, generation, first_seq + int(i) - 1,
                                      SafetyEvent(kind, text))
            if off & (SafetyFlag.ESTOP | SafetyFlag.FAULT):
                self.device_event(device_id, generation, first_seq + int(i) - 1,
                                  SafetyEvent("cleared", "emergency stop and faults cleared: "
                                                         "the device may move again"))

    def device_event(self, device_id: str, generation: int, tick: int,
                     event: SafetyEvent) -> None:
        """A safety event from the device's supervisor (any thread)."""
        if device_id in self._live:
            self._put(1, "device_event", (device_id, generation, tick, event))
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

    def call(self, fn: Callable[[sqlite3.Connection], Any], timeout_s: float = ACTION_TIMEOUT_S
             ) -> Any:
        """Run `fn(conn)` in the session thread (writes to the store go this way)."""
        future: Future[Any] = Future()
        self._put(0, "call", (fn, future))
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
                    device.prepare(conn, record, seed, cls.plant_parameters(settings))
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

    def set_assist_gain(self, device_id: str, joint: str, gain: float, changed_by: str) -> Ack:
        """k_g of one joint (0–1) in the running session; the device's ack."""
        return self._coalesced(device_id, f"assist_gain.{joint}", (joint, float(gain)),
                               changed_by)

    def set_range_of_motion(self, device_id: str, joint: str, low: float, high: float,
                            changed_by: str) -> Ack:
        """The allowed range (rad) of one joint in the running session; the device's ack."""
        return self._coalesced(device_id, f"range_of_motion.{joint}",
                               (joint, float(low), float(high)), changed_by)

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
            return self._finish(live, "stopped")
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
                self._put(0, "estop", (dev_id, ack, source))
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

    def _put(self, priority: int, kind: str, payload: Any) -> None:
        self._queue.put((priority, next(self._order), kind, payload))

    def _blocking(self, fn: Callable[[sqlite3.Connection], Any],
                  timeout_s: float = ACTION_TIMEOUT_S) -> Any:
        future: Future[Any] = Future()
        self._put(0, "call", (fn, future))
        try:
            return future.result(timeout_s)
        except TimeoutError:
            raise SessionError("the session thread did not answer in time") from None

    def _coalesced(self, device_id: str, setting: str, args: tuple[Any, ...],
                   changed_by: str) -> Ack:
        future: Future[Ack] = Future()
        key = (device_id, setting, "")
        with self._lock:
            pending = self._pending.get(key)
            if pending is None:
                pending = self._pending[key] = _Pending(args, changed_by)
                self._put(0, "setting", key)
            pending.args, pending.changed_by = args, changed_by
            pending.futures.append(future)
        try:
            return future.result(ACTION_TIMEOUT_S)
        except TimeoutError:
            raise SessionError("the session thread did not answer in time") from None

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
            while True:
                _, _, kind, payload = self._queue.get()
                if kind == "quit":
                    return
                try:
                    self._handle(conn, kind, payload)
                except Exception:
                    log.exception("session thread: %s failed", kind)
        finally:
            conn.close()

    def _handle(self, conn: sqlite3.Connection, kind: str, payload: Any) -> None:
        if kind == "rows":
            self._feed_runner(*payload)
        elif kind == "call":
            fn, future = payload
            try:
                future.set_result(fn(conn))
            except BaseException as exc:
                future.set_exception(exc)
        elif kind == "setting":
            self._apply_setting(payload)
        elif kind == "device_event":
            device_id, generation, tick, event = payload
            live = self._live.get(device_id)
            if live is None or live.generation != generation:
                if event.kind != "refused":
                    self._notify(Notice(event.kind, event.message, device_id))
                return
            if event.kind != "refused":  # the runner records refusals of its own commands
                self._on_device_event(live, live.link.session_tick(tick), event)
        elif kind == "estop":
            self._record_estop(*payload)

    def _on_device_event(self, live: _Live, tick: int, event: SafetyEvent) -> None:
        """Record a safety event (at its tick). After a safe stop or an e-stop the runner
        stops the protocol and the session ends as stopped once its last motion is recorded;
        the device stays held until the therapist clears it."""
        runner = live.runner
        live.events.append((tick, event))
        self._record_due_events(live)
        if event.kind in ("estop", "safe_stop"):
            if not runner.holding and event.kind == "safe_stop":
                runner.pause()
            runner.holding = True
            live.state = "emergency stop" if event.kind == "estop" else "safe stop"
        else:
            return
        self._update_view(live)
        self._changed()

    def _record_due_events(self, live: _Live) -> None:
        runner = live.runner
        due = [e for e in live.events if e[0] <= runner.tick]
        if due:
            live.events = [e for e in live.events if e[0] > runner.tick]
            for tick, event in due:
                runner.device_event(tick, event)

    def _feed_runner(self, device_id: str, generation: int, seqs: np.ndarray,
                     rows: np.ndarray) -> None:
        live = self._live.get(device_id)
        if live is None or live.generation != generation or live.link.base is None:
            return
        runner = live.runner
        keep = seqs > live.link.base + runner.tick
        for row in rows[keep]:
            if live.events:
                self._record_due_events(live)
            runner.on_sample(row)
        if runner.protocol.done:
            # done, or given up after a safe stop or an e-stop: record the last motion, end
            live.settle -= int(keep.sum())
            if live.settle <= 0:
                self._finish(live, "stopped" if runner.protocol.aborted else "completed")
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
        if state in ("emergency stop", "safe stop"):
            raise SessionError(f"{device_id} is in {state}: clear it first")
        try:
            patient = store.get_patient(conn, patient_ref)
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
                               patient_profile=device.patient_profile())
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

    def _apply_setting(self, key: tuple[str, str, str]) -> None:
        with self._lock:
            pending = self._pending.pop(key)
        device_id, setting, _ = key
        live = self._live.get(device_id)
        if live is None:
            ack = Ack(False, -1, f"{setting.replace('_', ' ')} not changed: no session is "
                                 f"running on {device_id}")
        elif setting.startswith("assist_gain."):
            ack = live.runner.change_assist_gain(*pending.args, changed_by=pending.changed_by)
        else:
            ack = live.runner.change_range_of_motion(*pending.args,
                                                     changed_by=pending.changed_by)
        if live is not None:
            self._update_view(live)
        for future in pending.futures:
            future.set_result(ack)
        if live is not None and ack.accepted:
            self._changed()

    def _run_state(self, conn: sqlite3.Connection, device_id: str, action: str,
                   changed_by: str) -> Ack:
        live = self._require(device_id)
        runner = live.runner
        if action == "resume" and runner.holding:
            return Ack(False, runner.tick, f"resume refused: the device is in {live.state}; "
                                           "clear it first")
        ack = runner.pause() if action == "pause" else runner.resume()
        if ack.accepted:
            live.state = "paused" if action == "pause" else "running"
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
        live.runner.emergency_stop(source)
        live.runner.holding = ack.accepted  # not confirmed: the exercise may go on
        if ack.accepted:
            live.state = "emergency stop"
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

    def _finish(self, live: _Live, status: str) -> SessionView:
        """End a session (in the session thread): stop the device, store metrics."""
        runner = live.runner
        try:
            if runner.tick == 0:
                raise SessionError("no sample was recorded")
            runner.finish(status)
        except Exception as exc:
            # The record must not stay 'running': end it without metrics, saying why.
            log.warning("session %s: finishing normally failed (%s)", runner.session_id, exc)
            if not runner.finished:
                with contextlib.suppress(Exception):
                    runner.link.stop()
                runner.writer.close()
                runner.finished = True
                store.record_event(runner.conn, runner.session_id, runner.tick,
                                   runner.tick * runner.dt, "finished",
                                   f"session {status}; no metrics: {exc}")
                store.end_session(runner.conn, runner.session_id, status)
        finally:
            live.state = status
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
            store.record_event(runner.conn, runner.session_id, runner.tick,
                               runner.tick * runner.dt, "aborted", why)
            runner.writer.close()
            store.end_session(runner.conn, runner.session_id, "aborted")
            runner.finished = True
            self._notify(Notice("aborted", f"session {runner.session_id} aborted: {why}",
                                device_id, runner.session_id))
        finally:
            live.state = "aborted"
            self._update_view(live)
            with self._lock:
                self._live.pop(device_id, None)
            self._changed()

    def _finish_all(self, reason: str) -> None:
        for live in list(self._live.values()):
            try:
                store.record_event(live.runner.conn, live.runner.session_id, live.runner.tick,
                                   live.runner.tick * live.runner.dt, "stop", reason)
                self._finish(live, "stopped")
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
            time_s=runner.tick * runner.dt, samples=runner.tick)
        with self._lock:
            self._views[live.device_id] = view


# --------------------------------------------------------------------------- Zenoh devices


class DirectoryBridge:
    """Every device a DeviceDirectory finds becomes a RemoteLiveDevice of the manager.

    `relaunch(device_id, patient, seed)`, when given, restarts a simulated device this
    server launched, for the patient, and returns its new RemoteDevice; while it runs the
    device's disappearance is expected and not reported as a lost device.
    """

    def __init__(self, manager: SessionManager,
                 relaunch: Callable[[str, store.Patient, int], Any] | None = None) -> None:
        self.manager = manager
        self.relaunch = relaunch
        self.directory: Any = None
        self.restarting: set[str] = set()
        self._devices: dict[str, RemoteLiveDevice] = {}
        self._shadows: dict[str, Any] = {}  # device id -> ShadowService, real devices only
        self._transport: Any = None
        self._lock = threading.Lock()

    def open(self, transport: Any, **options: Any) -> Any:
        from server.directory import DeviceDirectory

        options.setdefault("check_period_s", 0.02)
        self._transport = transport
        self.manager.shadow_source = self.predicted
        self.manager.on_notice(self._publish_session_event)
        self.directory = DeviceDirectory(transport, on_change=self.on_change,
                                         on_samples=self.on_samples, on_event=self.on_event,
                                         **options)
        return self.directory

    def close(self) -> None:
        if self.directory is not None:
            self.directory.close()
        for shadow in self._shadows.values():
            shadow.close()

    def _publish_session_event(self, notice: Notice) -> None:
        """Every session's events also go out on exotwin/session/<id>/events, for any
        other client (a second console, a logger at another site)."""
        if notice.session_id is None or self._transport is None:
            return
        from server.protocol import encode_event, session_events_key

        event = {"type": notice.kind, "t": notice.time_s or 0.0, "message": notice.message,
                 "device": notice.device_id}
        try:
            self._transport.publish(session_events_key(str(notice.session_id)),
                                    encode_event(event))
        except Exception:  # a publishing failure must never disturb the session
            log.exception("session %s: event not published", notice.session_id)

    def predicted(self, device_id: str) -> np.ndarray | None:
        shadow = self._shadows.get(device_id)
        return None if shadow is None else shadow.predicted_angles

    def _shadow_for(self, info: Any) -> None:
        """Shadow mode: a device not simulated here gets its twin, which publishes what
        the hardware cannot measure (human torque share, model mismatch)."""
        if info.simulated or info.device_id in self._shadows or self._transport is None:
            return
        from server.shadow import ShadowService

        def flagged(event: Any) -> None:
            self.manager.notify_device(info.device_id, event.message, kind="shadow")

        try:
            self._shadows[info.device_id] = ShadowService(self._transport, info,
                                                          on_event=flagged)
        except (ValueError, RuntimeError) as exc:
            log.warning("%s: no shadow twin: %s", info.device_id, exc)

    def on_change(self, status: Any) -> None:
        device_id = status.device_id
        if status.state == "gone":
            if device_id not in self.restarting:
                self.manager.device_gone(device_id, f"device {device_id} left the network")
            return
        if status.state != "live":
            return
        remote = self.directory.device(device_id)
        if remote is None:
            return
        with self._lock:
            live = self._devices.get(device_id)
            if live is None:
                live = self._devices[device_id] = RemoteLiveDevice(
                    remote, remote.info, lambda: self.directory.status(device_id),
                    self.relaunch if remote.info.simulated else None)
            elif live.remote is not remote:
                live.replace_remote(remote, remote.info)
            self._shadow_for(remote.info)
        self.manager.add_device(live)

    def on_samples(self, device_id: str, samples: np.ndarray) -> None:
        live = self._devices.get(device_id)
        if live is not None and live.remote is self.directory.device(device_id):
            live.on_samples(samples)
        shadow = self._shadows.get(device_id)
        if shadow is not None:
            shadow.feed(samples)

    def on_event(self, event: Any) -> None:
        if event.kind in ("appeared", "disappeared") and event.device_id in self.restarting:
            return
        if event.kind in ("appeared", "disappeared", "info_failed"):
            self.manager.notify_device(event.device_id, event.message)
        elif event.kind in ("lost", "resumed", "gap", "ack_timeout", "restart"):
            self.manager.notify_device(event.device_id, event.message, kind="connection")
            if event.kind == "lost" and self.manager.has_session(event.device_id):
                # Pause the session: the device holds by its own watchdog if it cannot
                # hear us either. Off the Zenoh thread, since pausing waits for an ack.
                threading.Thread(target=self._pause_lost, args=(event.device_id,),
                                 name=f"lost-{event.device_id}", daemon=True).start()

    def _pause_lost(self, device_id: str) -> None:
        try:
            ack = self.manager.pause(device_id, "connection watchdog")
            if not ack.accepted:
                log.warning("%s: lost; pause not confirmed: %s", device_id, ack.message)
        except SessionError as exc:
            log.warning("%s: lost; %s", device_id, exc)


# --------------------------------------------------------------------------- helpers


# What a safety flag coming on means, for devices that do not send the reason.
_FLAG_EVENTS = (
    (SafetyFlag.ESTOP, "estop", "emergency stop: the device holds"),
    (SafetyFlag.FAULT, "safe_stop", "safe stop (range exceeded, over-speed or sensor fault): "
                                    "the device holds"),
    (SafetyFlag.WATCHDOG, "watchdog", "the device heard nothing from the session in time: "
                                      "it holds the joints where they are"),
)


def device_state(latest: np.ndarray | None) -> str:
    """A device's state in the therapist's words, from its last sample."""
    if latest is None:
        return "connecting"
    flags, run = int(latest[1]), int(latest[2])
    if flags & SafetyFlag.ESTOP:
        return "emergency stop"
    if flags & SafetyFlag.FAULT:
        return "safe stop"
    if flags & SafetyFlag.WATCHDOG:
        return "watchdog hold"
    return {RunState.IDLE: "idle", RunState.RUNNING: "running", RunState.PAUSED: "paused",
            RunState.STOPPED: "stopped"}.get(RunState(run), "unknown")


def protocols_for(kind: str) -> list[str]:
    """Names of the protocols that run on a device kind."""
    return [name for name, cls in PROTOCOLS.items() if kind in cls.kinds]
