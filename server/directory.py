"""Server-side discovery and recording of protocol devices (docs/device-protocol.md §1).

`DeviceDirectory` watches the liveliness tokens `exotwin/alive/*` (with history, so devices
that were up before the server are found too), queries each new device's `info`, and then
subscribes to its `state` (through a `StateReceiver`: gaps, duplicates, silence) and `ack`
keys. Each present device gets a `RemoteDevice`, a proxy with the command methods of
`VirtualDevice` (sessions/simulated/virtual.py), so a session manager drives a remote
device exactly like a local one.

Threads: Zenoh delivers liveliness, state and acks on its own threads; the directory's
bookkeeping (opening and closing a device's subscriptions) runs on one worker thread, so
that no Zenoh callback ever declares or undeclares anything and no two changes interleave.
Info queries run on short-lived threads: a device that does not answer delays only itself.
"""

from __future__ import annotations

import itertools
import logging
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from server.protocol import (
    ALIVE_ALL,
    ALL_JOINTS,
    AckMessage,
    Command,
    CommandType,
    CueEffort,
    DeviceInfo,
    ProtocolError,
    RefusalReason,
    StateBatch,
    ack_key,
    command_key,
    decode_ack,
    encode_command,
    parse_alive_key,
    setpoint_values,
    state_key,
)
from server.receiver import (
    LOST_TIMEOUT_S,
    ReceiverEvent,
    ReceiverStats,
    ServerStalls,
    StateReceiver,
)
from server.transport import Handle, Transport, fetch_device_info
from sessions.device_interface import Ack, RunState

log = logging.getLogger(__name__)

DEFAULT_ACK_TIMEOUT_S = 0.5  # §5.2: a missing ack after 0.5 s is an error for the operator
DEFAULT_INFO_TIMEOUT_S = 1.0
INFO_ATTEMPTS = 3

DeviceState = Literal["connecting", "live", "lost", "gone"]


@dataclass(frozen=True)
class DirectoryEvent:
    """Something the operator (and the session log) should know about one device.

    kind: 'appeared', 'disappeared', 'info_failed', 'ack_timeout', or a receiver event kind
    ('gap', 'duplicate', 'out_of_order', 'restart', 'malformed', 'lost', 'resumed').
    `at` is on the server's monotonic clock (s).
    """

    kind: str
    device_id: str
    message: str
    at: float
    receiver_event: ReceiverEvent | None = None


@dataclass(frozen=True)
class DeviceStatus:
    """One device as the directory sees it; the counts are the connection quality."""

    device_id: str
    kind: str
    state: DeviceState
    simulated: bool
    joints: tuple[str, ...]
    run_state: RunState | None  # of the last sample (None before any)
    safety: int  # flags of the last sample
    last_sample_t: float | None  # device time of the last accepted sample, s
    last_rx_age_s: float | None  # s since the last state message arrived
    samples: int
    batches: int
    gaps: int
    missing: int
    duplicates: int
    malformed: int
    lost: int  # times the stream fell silent beyond the timeout

    @property
    def delivered_fraction(self) -> float:
        """Samples received / samples the device sent since the baseline (1.0 = no loss)."""
        total = self.samples + self.missing
        return self.samples / total if total else 1.0


# --------------------------------------------------------------------------- remote device


class _Waiter:
    __slots__ = ("event", "ack")

    def __init__(self) -> None:
        self.event = threading.Event()
        self.ack: AckMessage | None = None


class RemoteDevice:
    """A protocol device seen from the server, with VirtualDevice's command methods.

    Each method encodes one Command (seq increasing), publishes it on the device's
    `command` key and waits for the matching ack, returning a `sessions` Ack whose `tick`
    is round(device time / control period), i.e. the seq of the first sample that
    reflects the command (of the refusal time for a refused one). No ack within
    `ack_timeout_s` → Ack(False, -1, "no ack ..."); a command this side cannot encode
    (a non-finite value, a joint name the device does not have) is not sent and returns
    Ack(False, -1, reason). The wire acknowledgement with its refusal reason code is kept
    in `last_ack`. Thread-safe: commands may come from several threads at once.
    """

    def __init__(self, transport: Transport, info: DeviceInfo, *,
                 ack_timeout_s: float = DEFAULT_ACK_TIMEOUT_S,
                 on_timeout: Callable[[Command], None] | None = None) -> None:
        self.transport = transport
        self.info = info
        self.device_id = info.device_id
        self.kind = info.kind.label
        self.joints = tuple(j.name for j in info.joints)
        self.dt = 1.0 / info.control_rate_hz
        self.ack_timeout_s = ack_timeout_s
        self.last_ack: AckMessage | None = None
        self.last_seq = 0  # seq of the last sample the directory accepted from this device
        self._on_timeout = on_timeout
        self._key = command_key(info.device_id)
        self._lock = threading.Lock()
        # Seqs start at the wall clock in µs so that they keep increasing across server
        # restarts (a device may refuse a seq not above the last one it saw, §5.2).
        self._seq = itertools.count(time.time_ns() // 1000)
        self._pending: dict[int, _Waiter] = {}
        self._closed = False

    # ------------------------------------------------------------------ wire level

    def on_ack_payload(self, _key: str, payload: bytes) -> None:
        """Feed from the device's `ack` subscription."""
        try:
            ack = decode_ack(payload)
        except ProtocolError as exc:
            log.warning("%s: malformed ack dropped: %s", self.device_id, exc)
            return
        with self._lock:
            waiter = self._pending.get(ack.seq)
        if waiter is None:
            log.info("%s: ack for command %d that nobody waits for", self.device_id, ack.seq)
            return
        waiter.ack = ack
        waiter.event.set()

    def send(self, ctype: CommandType, joint: int = ALL_JOINTS,
             values: Sequence[float] = (), timeout_s: float | None = None) -> AckMessage | None:
        """Publish one command and wait for its ack; None when none came in time.

        Raises ProtocolError when the command cannot be encoded (nothing is sent).
        """
        timeout_s = self.ack_timeout_s if timeout_s is None else timeout_s
        with self._lock:
            if self._closed:
                raise ProtocolError(f"device {self.device_id} is gone")
            seq = next(self._seq)
            cmd = Command(seq, ctype, joint, tuple(float(v) for v in values))
            payload = encode_command(cmd)
            waiter = self._pending[seq] = _Waiter()
        try:
            self.transport.publish(self._key, payload)
            if not waiter.event.wait(timeout_s):
                log.warning("%s: no ack for %s (seq %d) within %.2f s", self.device_id,
                            ctype.name, seq, timeout_s)
                if self._on_timeout is not None:
                    self._on_timeout(cmd)
                return None
            if waiter.ack is not None:
                self.last_ack = waiter.ack
            return waiter.ack
        finally:
            with self._lock:
                self._pending.pop(seq, None)

    def close(self) -> None:
        """The device went away: waiting commands return at once, new ones are refused."""
        with self._lock:
            self._closed = True
            waiters = list(self._pending.values())
        for waiter in waiters:
            waiter.event.set()

    # ------------------------------------------------------------------ VirtualDevice-like

    def command(self, ctype: CommandType, joint: int = ALL_JOINTS,
                values: Sequence[float] = ()) -> Ack:
        """`send`, as the `sessions` Ack the session manager understands."""
        try:
            ack = self.send(ctype, joint, values)
        except ProtocolError as exc:
            return Ack(False, -1, f"{ctype.name.lower()} not sent: {exc}")
        if ack is None:
            gone = " (the device is gone)" if self._closed else ""
            return Ack(False, -1, f"no ack from {self.device_id} for {ctype.name} within "
                                  f"{self.ack_timeout_s:.2f} s{gone}")
        tick = round(ack.device_time / self.dt)
        if ack.accepted:
            return Ack(True, tick, ack.text)
        reason = ack.reason.name if isinstance(ack.reason, RefusalReason) else str(ack.reason)
        return Ack(False, tick, ack.text or reason)

    def _joint(self, joint: int | str) -> int | None:
        if isinstance(joint, str):
            return self.joints.index(joint) if joint in self.joints else None
        return int(joint)

    def set_setpoint(self, target: Any, velocity: Any = None, valid_from: int | None = None
                     ) -> Ack:
        """New references for all joints (rad, rad/s) at the same tick, stamped with
        `valid_from`, the seq of the first sample they are valid for (§5.1; None: from
        the tick they arrive at)."""
        target = np.atleast_1d(np.asarray(target, float))
        velocity = np.zeros_like(target) if velocity is None else np.atleast_1d(
            np.asarray(velocity, float))
        if target.shape != (len(self.joints),) or velocity.shape != target.shape:
            return Ack(False, -1, f"setpoint not sent: expected {len(self.joints)} values "
                                  "per field")
        return self.command(CommandType.SETPOINT, ALL_JOINTS,
                            setpoint_values(target, velocity, valid_from))

    def set_assist_gain(self, joint: int | str, gain: float) -> Ack:
        j = self._joint(joint)
        if j is None:
            return Ack(False, -1, f"assist gain not sent: no joint {joint!r} on {self.kind}")
        return self.command(CommandType.SET_ASSIST_GAIN, j, (gain,))

    def set_range_of_motion(self, joint: int | str, low: float, high: float) -> Ack:
        j = self._joint(joint)
        if j is None:
            return Ack(False, -1, f"range of motion not sent: no joint {joint!r} on "
                                  f"{self.kind}")
        return self.command(CommandType.SET_RANGE_OF_MOTION, j, (low, high))

    def set_mode(self, mode: Any, load_torque: Any = None) -> Ack:
        """Control mode (ASSIST, POSITION, TORQUE) and the TORQUE mode's loads (N·m)."""
        load = np.zeros(len(self.joints)) if load_torque is None else np.atleast_1d(
            np.asarray(load_torque, float))
        if load.shape != (len(self.joints),):
            return Ack(False, -1, f"mode not sent: expected {len(self.joints)} loads")
        return self.command(CommandType.SET_MODE, ALL_JOINTS, (float(int(mode)), *load))

    def set_patient_cue(self, target: Any, velocity: Any = None, push: Any = None,
                        completed: int | None = None, relaxed: bool = False,
                        maximal: bool = False) -> Ack:
        """What a simulated device's patient is asked to do (`relaxed`: nothing, a passive
        test; `maximal`: `push` is the share of their maximal voluntary torque, a strength
        test); a real device refuses it."""
        n = len(self.joints)
        parts = [np.zeros(n) if v is None else np.atleast_1d(np.asarray(v, float))
                 for v in (target, velocity, push)]
        if any(p.shape != (n,) for p in parts):
            return Ack(False, -1, f"patient cue not sent: expected {n} values per field")
        values = np.column_stack(parts).ravel()
        # the effort only when asked: a cue to follow stays the 3·J + 1 values of protocol v1
        effort = CueEffort.MAXIMAL if maximal else CueEffort.RELAXED if relaxed else None
        return self.command(CommandType.PATIENT_CUE, ALL_JOINTS,
                            (*values, float(completed or 0),
                             *(() if effort is None else (float(effort),))))

    def start(self) -> Ack:
        return self.command(CommandType.START)

    def pause(self) -> Ack:
        return self.command(CommandType.PAUSE)

    def stop(self) -> Ack:
        return self.command(CommandType.STOP)

    def emergency_stop(self, source: str = "console") -> Ack:
        """`source` is for interface parity: the wire command carries no origin (the
        server's own log records who pressed it)."""
        return self.command(CommandType.EMERGENCY_STOP)

    def clear_emergency_stop(self, source: str = "console") -> Ack:
        return self.command(CommandType.CLEAR_EMERGENCY_STOP)


# --------------------------------------------------------------------------- the directory


@dataclass
class _Entry:
    info: DeviceInfo
    remote: RemoteDevice
    receiver: StateReceiver
    handles: list[Handle] = field(default_factory=list)
    last_t: float | None = None
    last_rx: float | None = None  # monotonic time the last state message arrived
    run_state: RunState | None = None
    safety: int = 0

    def close(self) -> None:
        for handle in self.handles:
            handle.close()
        self.handles.clear()
        self.remote.close()


class DeviceDirectory:
    """The devices present on the Zenoh network, each recorded and commandable.

    on_change(status): a device appeared, disappeared, fell silent or resumed.
    on_samples(device_id, samples): accepted samples (protocol `sample_dtype` structured
      array), in strictly increasing seq, on a Zenoh thread; keep it short.
    on_event(event): every DirectoryEvent, each irregularity reported once.
    Call `check()` every ~20 ms (or pass `check_period_s` to run a timer thread) to detect
    devices whose state stopped for `timeout_s` (LOST_TIMEOUT_S) while their token stays alive.
    """

    def __init__(
        self,
        transport: Transport,
        on_change: Callable[[DeviceStatus], None] | None = None,
        on_samples: Callable[[str, np.ndarray], None] | None = None,
        on_event: Callable[[DirectoryEvent], None] | None = None,
        *,
        timeout_s: float = LOST_TIMEOUT_S,
        ack_timeout_s: float = DEFAULT_ACK_TIMEOUT_S,
        info_timeout_s: float = DEFAULT_INFO_TIMEOUT_S,
        check_period_s: float | None = None,
    ) -> None:
        self.transport = transport
        self.timeout_s = timeout_s
        self.ack_timeout_s = ack_timeout_s
        self.info_timeout_s = info_timeout_s
        self._on_change = on_change
        self._on_samples = on_samples
        self._on_event = on_event
        self._lock = threading.RLock()
        self._entries: dict[str, _Entry] = {}
        self._connecting: dict[str, int] = {}  # device id → generation of its info fetch
        self._generation = itertools.count(1)
        self._work: queue.SimpleQueue[tuple[Any, ...] | None] = queue.SimpleQueue()
        self._closed = threading.Event()
        self._worker = threading.Thread(target=self._run_worker, name="directory", daemon=True)
        self._worker.start()
        self._timer: threading.Thread | None = None
        # without the timer, whoever calls check() answers for its own lateness
        self._stalls = None if check_period_s is None else ServerStalls(check_period_s)
        if check_period_s is not None:
            self._timer = threading.Thread(target=self._run_timer, args=(check_period_s,),
                                           name="directory-check", daemon=True)
            self._timer.start()
        # Last: history replays present tokens at once, and the worker must be there for them.
        self._liveliness = transport.subscribe_liveliness(ALIVE_ALL, self._on_liveliness,
                                                          history=True)

    # ------------------------------------------------------------------ public

    def devices(self) -> list[DeviceStatus]:
        """Present devices (token alive, info known), sorted by id."""
        with self._lock:
            return [self._status(i, e) for i, e in sorted(self._entries.items())]

    def status(self, device_id: str) -> DeviceStatus | None:
        with self._lock:
            entry = self._entries.get(device_id)
            return None if entry is None else self._status(device_id, entry)

    def device(self, device_id: str) -> RemoteDevice | None:
        """The command proxy of a present device."""
        with self._lock:
            entry = self._entries.get(device_id)
            return None if entry is None else entry.remote

    def receiver_stats(self, device_id: str) -> ReceiverStats | None:
        with self._lock:
            entry = self._entries.get(device_id)
            return None if entry is None else entry.receiver.stats

    def wait_for(self, device_id: str, timeout_s: float = 5.0) -> RemoteDevice:
        """Block until `device_id` is present; TimeoutError otherwise."""
        deadline = time.monotonic() + timeout_s
        while (remote := self.device(device_id)) is None:
            if time.monotonic() > deadline:
                raise TimeoutError(f"device {device_id} did not appear within {timeout_s} s")
            time.sleep(0.005)
        return remote

    def check(self, now: float | None = None) -> list[DirectoryEvent]:
        """Silent-device detection; returns (and reports) the 'lost' events of this call."""
        now = time.monotonic() if now is None else now
        with self._lock:
            receivers = [e.receiver for e in self._entries.values()]
        events = []
        for receiver in receivers:
            ev = receiver.check(now)
            if ev is not None:
                events.append(DirectoryEvent(ev.kind, ev.device_id, ev.message, ev.at, ev))
        return events

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        self._liveliness.close()
        self._work.put(None)
        self._worker.join(5.0)
        if self._timer is not None:
            self._timer.join(5.0)
        with self._lock:
            entries = list(self._entries.values())
            self._entries.clear()
            self._connecting.clear()
        for entry in entries:
            entry.close()

    def __enter__(self) -> DeviceDirectory:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ Zenoh side

    def _on_liveliness(self, key: str, alive: bool) -> None:
        try:
            device_id = parse_alive_key(key)
        except ProtocolError as exc:
            log.warning("ignoring liveliness token %r: %s", key, exc)
            return
        self._work.put(("alive" if alive else "gone", device_id))

    def _fetch_info(self, device_id: str, generation: int) -> None:
        error = ""
        for attempt in range(INFO_ATTEMPTS):
            if self._closed.is_set():
                return
            try:
                info = fetch_device_info(self.transport, device_id, self.info_timeout_s)
            except ProtocolError as exc:
                error = str(exc)
                log.info("%s: info attempt %d failed: %s", device_id, attempt + 1, exc)
                continue
            self._work.put(("connected", device_id, generation, info))
            return
        self._work.put(("failed", device_id, generation, error))

    # ------------------------------------------------------------------ worker

    def _run_worker(self) -> None:
        while True:
            item = self._work.get()
            if item is None:
                return
            try:
                getattr(self, f"_do_{item[0]}")(*item[1:])
            except Exception:
                log.exception("directory: handling %s failed", item[:2])

    def _run_timer(self, period_s: float) -> None:
        assert self._stalls is not None
        while not self._closed.wait(period_s):
            try:
                self.check(self._stalls.woke())
            except Exception:
                log.exception("directory: check failed")

    def _do_alive(self, device_id: str) -> None:
        with self._lock:
            if device_id in self._entries or device_id in self._connecting:
                return
            generation = self._connecting[device_id] = next(self._generation)
        threading.Thread(target=self._fetch_info, args=(device_id, generation),
                         name=f"info-{device_id}", daemon=True).start()

    def _do_failed(self, device_id: str, generation: int, error: str) -> None:
        with self._lock:
            if self._connecting.get(device_id) != generation:
                return
            del self._connecting[device_id]
        self._emit(DirectoryEvent("info_failed", device_id,
                                  f"device {device_id} is alive but its info failed: {error}",
                                  time.monotonic()))

    def _do_connected(self, device_id: str, generation: int, info: DeviceInfo) -> None:
        with self._lock:
            if self._connecting.get(device_id) != generation or self._closed.is_set():
                return  # it went away (or we are closing) while we asked
            del self._connecting[device_id]
        remote = RemoteDevice(self.transport, info, ack_timeout_s=self.ack_timeout_s,
                              on_timeout=lambda cmd: self._ack_timeout(device_id, cmd))
        entry = _Entry(info, remote, None)  # type: ignore[arg-type]
        entry.receiver = StateReceiver(
            device_id, lambda batch: self._on_batch(device_id, entry, batch),
            on_event=self._on_receiver_event, timeout_s=self.timeout_s,
            stalled=self._stalled)
        def on_state(_key: str, payload: bytes) -> None:
            entry.last_rx = now = time.monotonic()
            entry.receiver.feed_payload(payload, now)

        entry.handles.append(self.transport.subscribe(state_key(device_id), on_state))
        entry.handles.append(self.transport.subscribe(ack_key(device_id),
                                                      remote.on_ack_payload))
        with self._lock:
            self._entries[device_id] = entry
        sim = "simulated " if info.simulated else ""
        self._emit(DirectoryEvent(
            "appeared", device_id,
            f"{sim}{info.kind.label} device {device_id} appeared "
            f"({len(info.joints)} joints, {info.control_rate_hz:g} Hz)", time.monotonic()))
        self._changed(device_id, entry)

    def _do_gone(self, device_id: str) -> None:
        with self._lock:
            self._connecting.pop(device_id, None)
            entry = self._entries.pop(device_id, None)
        if entry is None:
            return
        entry.close()
        st = entry.receiver.stats
        self._emit(DirectoryEvent(
            "disappeared", device_id,
            f"device {device_id} is gone (liveliness token withdrawn) after {st.samples} "
            f"samples, {st.gaps} gaps", time.monotonic()))
        if self._on_change is not None:
            status = self._status(device_id, entry)
            self._on_change(_replace_state(status, "gone"))

    # ------------------------------------------------------------------ callbacks

    def _on_batch(self, device_id: str, entry: _Entry, batch: StateBatch) -> None:
        last = batch.samples[-1]
        entry.last_t = float(last["t"])
        entry.safety = int(last["safety"])
        entry.run_state = RunState(int(last["run_state"]))
        entry.remote.last_seq = int(last["seq"])
        if self._on_samples is not None:
            self._on_samples(device_id, batch.samples)

    def _on_receiver_event(self, ev: ReceiverEvent) -> None:
        self._emit(DirectoryEvent(ev.kind, ev.device_id, ev.message, ev.at, ev))
        if ev.kind in ("lost", "resumed"):
            with self._lock:
                entry = self._entries.get(ev.device_id)
            if entry is not None:
                self._changed(ev.device_id, entry, lost=ev.kind == "lost")

    def _stalled(self) -> float:
        return 0.0 if self._stalls is None else self._stalls.total()

    def _ack_timeout(self, device_id: str, cmd: Command) -> None:
        self._emit(DirectoryEvent(
            "ack_timeout", device_id,
            f"no ack from {device_id} for {cmd.type.name} (seq {cmd.seq}) within "
            f"{self.ack_timeout_s:.2f} s", time.monotonic()))

    def _emit(self, event: DirectoryEvent) -> None:
        if event.receiver_event is None:  # the receiver logs its own
            log.info("%s", event.message)
        if self._on_event is not None:
            try:
                self._on_event(event)
            except Exception:
                log.exception("directory: on_event failed")

    def _changed(self, device_id: str, entry: _Entry, lost: bool | None = None) -> None:
        if self._on_change is None:
            return
        status = self._status(device_id, entry)
        if lost is not None:  # the receiver's flag flips after its event is emitted
            status = _replace_state(status, "lost" if lost else "live")
        try:
            self._on_change(status)
        except Exception:
            log.exception("directory: on_change failed")

    def _status(self, device_id: str, entry: _Entry) -> DeviceStatus:
        rx, st = entry.receiver, entry.receiver.stats
        age = None if entry.last_rx is None else time.monotonic() - entry.last_rx
        return DeviceStatus(
            device_id=device_id, kind=entry.info.kind.label,
            state="lost" if rx.is_lost else "live", simulated=entry.info.simulated,
            joints=tuple(j.name for j in entry.info.joints), run_state=entry.run_state,
            safety=entry.safety, last_sample_t=entry.last_t, last_rx_age_s=age,
            samples=st.samples, batches=st.batches, gaps=st.gaps, missing=st.missing,
            duplicates=st.duplicates, malformed=st.malformed, lost=st.lost,
        )


def _replace_state(status: DeviceStatus, state: DeviceState) -> DeviceStatus:
    return replace(status, state=state)
