"""Per-device state receiver: sequence checking, counting, silent-device detection.

The recording must be a faithful copy of what the device measured, so the receiver never
reorders or repairs: it hands on samples in strictly increasing sequence order, drops
duplicates and late arrivals, and reports every irregularity once so an operator (and the
session log) knows exactly which ticks are missing.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from server.protocol import BatchFlag, ProtocolError, StateBatch, decode_state_batch
from sessions.safety import WATCHDOG_TIMEOUT_S

log = logging.getLogger(__name__)

EventKind = Literal["gap", "duplicate", "out_of_order", "restart", "malformed", "lost", "resumed"]

# Silence after which a device is declared lost (docs/device-protocol.md §5.3): as long as
# a device's own watchdog waits before it holds, so that "lost" and the device's hold
# describe the same silence; shorter gaps happen on a loaded machine and are no alarm.
LOST_TIMEOUT_S = WATCHDOG_TIMEOUT_S

# Gaps remembered to tell a late sample (it was missing) from a duplicate (it was delivered).
_GAP_MEMORY = 256


@dataclass(frozen=True)
class ReceiverEvent:
    """One irregularity in a device's stream. `first_seq..last_seq` is inclusive."""

    kind: EventKind
    device_id: str
    message: str
    at: float  # receiver clock (the `now` given to feed/check)
    first_seq: int | None = None
    last_seq: int | None = None
    count: int = 0


@dataclass
class ReceiverStats:
    batches: int = 0
    samples: int = 0  # accepted and handed to the sink
    gaps: int = 0
    missing: int = 0  # samples never received, summed over gaps
    duplicates: int = 0
    out_of_order: int = 0
    restarts: int = 0
    malformed: int = 0
    lost: int = 0


@dataclass
class _Incident:
    """A run of dropped samples of one kind with consecutive seqs; reported once."""

    kind: EventKind
    first: int
    last: int


class StateReceiver:
    """Takes decoded batches of one device; passes accepted samples to `sink`.

    Thread-safe: Zenoh delivers on its own thread while `check` runs on a timer thread.
    `sink` and `on_event` are called with the receiver's lock held, in stream order.

    `stalled()`: seconds this server is known not to have run so far (its checks woke
    late; ServerStalls). Silence is counted only while the server ran: what a device sent
    while this process waited for the CPU is still on its way, and a late server must not
    take a device for lost.
    """

    def __init__(
        self,
        device_id: str,
        sink: Callable[[StateBatch], None],
        *,
        on_event: Callable[[ReceiverEvent], None] | None = None,
        timeout_s: float = LOST_TIMEOUT_S,
        now: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        stalled: Callable[[], float] = lambda: 0.0,
    ) -> None:
        if timeout_s <= 0:
            raise ValueError("timeout_s must be positive")
        self.device_id = device_id
        self.timeout_s = timeout_s
        self.stats = ReceiverStats()
        self._sink = sink
        self._on_event = on_event
        self._clock = clock
        self._stalled = stalled
        self._lock = threading.Lock()
        self._next_seq: int | None = None
        self._gaps: deque[tuple[int, int]] = deque(maxlen=_GAP_MEMORY)
        self._incident: _Incident | None = None
        # A device that never sends anything is as silent as one that stopped.
        self._last_rx = clock() if now is None else now
        self._stalled_at_rx = stalled()
        self._lost = False

    @property
    def next_seq(self) -> int | None:
        """The sequence number expected next (None before the first sample)."""
        return self._next_seq

    @property
    def is_lost(self) -> bool:
        return self._lost

    def feed_payload(self, payload: bytes, now: float | None = None) -> list[ReceiverEvent]:
        """Decode and feed; a malformed payload becomes a 'malformed' event, never an exception."""
        now = self._clock() if now is None else now
        try:
            batch = decode_state_batch(payload)
        except ProtocolError as exc:
            with self._lock:
                self.stats.malformed += 1
                event = ReceiverEvent("malformed", self.device_id, f"dropped payload: {exc}", now)
                self._emit(event)
            return [event]
        return self.feed(batch, now)

    def feed(self, batch: StateBatch, now: float | None = None) -> list[ReceiverEvent]:
        now = self._clock() if now is None else now
        with self._lock:
            events: list[ReceiverEvent] = []
            self.stats.batches += 1
            self._last_rx = now
            self._stalled_at_rx = self._stalled()
            if self._lost:
                self._lost = False
                events.append(
                    ReceiverEvent(
                        "resumed", self.device_id, "state received again after silence", now
                    )
                )
            seqs = batch.samples["seq"]
            restart = bool(batch.flags & BatchFlag.STREAM_START)
            if restart and self._next_seq is not None:
                self.stats.restarts += 1
                events.append(
                    ReceiverEvent(
                        "restart", self.device_id,
                        f"device restarted its stream at seq {int(seqs[0])} "
                        f"(expected {self._next_seq})", now, int(seqs[0]), int(seqs[0]),
                    )
                )
            if restart or self._next_seq is None:
                self._next_seq = int(seqs[0])
                self._gaps.clear()
                self._incident = None
            expected = np.arange(self._next_seq, self._next_seq + len(seqs), dtype=np.uint64)
            if np.array_equal(seqs, expected):
                # The normal case: one contiguous run continuing the stream.
                accept = np.ones(len(seqs), dtype=bool)
                self._next_seq += len(seqs)
                self._incident = None
            else:
                accept = self._classify(seqs, now, events)
            if accept.all():
                accepted = batch
            else:
                accepted = StateBatch(batch.kind, batch.samples[accept], batch.flags)
            self.stats.samples += len(accepted)
            for event in events:
                self._emit(event)
            if len(accepted):
                self._sink(accepted)
            return events

    def _classify(self, seqs: np.ndarray, now: float, events: list[ReceiverEvent]) -> np.ndarray:
        """Per-sample path for irregular batches (rare, so plain Python is fine)."""
        accept = np.zeros(len(seqs), dtype=bool)
        # Events in stream order; incidents become events once their extent in this batch is known.
        items: list[ReceiverEvent | _Incident] = []
        assert self._next_seq is not None
        for i, raw in enumerate(seqs):
            seq = int(raw)
            if seq >= self._next_seq:
                if seq > self._next_seq:
                    first, last = self._next_seq, seq - 1
                    n = last - first + 1
                    self._gaps.append((first, last))
                    self.stats.gaps += 1
                    self.stats.missing += n
                    items.append(
                        ReceiverEvent(
                            "gap", self.device_id,
                            f"missing {n} sample(s): seq {first}..{last}", now, first, last, n,
                        )
                    )
                accept[i] = True
                self._next_seq = seq + 1
                self._incident = None
                continue
            kind: EventKind = "out_of_order" if self._in_gap(seq) else "duplicate"
            if kind == "duplicate":
                self.stats.duplicates += 1
            else:
                self.stats.out_of_order += 1
            inc = self._incident
            if inc is not None and inc.kind == kind and inc.last + 1 == seq:
                # Same incident, perhaps begun in an earlier batch: count, do not re-report.
                inc.last = seq
            else:
                self._incident = _Incident(kind, seq, seq)
                items.append(self._incident)
        for item in items:
            if isinstance(item, _Incident):
                item = self._incident_event(item, now)
            events.append(item)
        return accept

    def _in_gap(self, seq: int) -> bool:
        return any(first <= seq <= last for first, last in self._gaps)

    def _incident_event(self, inc: _Incident, now: float) -> ReceiverEvent:
        n = inc.last - inc.first + 1
        if inc.kind == "duplicate":
            why = "already received"
        else:
            why = "arrived after later samples (their gap was already reported)"
        label = inc.kind.replace("_", "-")
        return ReceiverEvent(
            inc.kind, self.device_id,
            f"dropped {n} {label} sample(s) seq {inc.first}..{inc.last}: {why}",
            now, inc.first, inc.last, n,
        )

    def check(self, now: float | None = None) -> ReceiverEvent | None:
        """Returns a 'lost' event once when no state arrived for `timeout_s`; else None."""
        now = self._clock() if now is None else now
        with self._lock:
            stalled = self._stalled() - self._stalled_at_rx
            silent = now - self._last_rx - stalled
            if self._lost or silent < self.timeout_s:
                return None
            self._lost = True
            self.stats.lost += 1
            own = f"; this server itself stalled {stalled * 1000:.0f} ms more" if stalled else ""
            event = ReceiverEvent(
                "lost", self.device_id,
                f"no state for {silent * 1000:.0f} ms (timeout {self.timeout_s * 1000:.0f} ms"
                f"{own})", now, self._next_seq, None, 0,
            )
            self._emit(event)
            return event

    def _emit(self, event: ReceiverEvent) -> None:
        if event.kind in ("gap", "duplicate", "out_of_order", "malformed", "lost"):
            log.warning("%s: %s", event.device_id, event.message)
        else:
            log.info("%s: %s", event.device_id, event.message)
        if self._on_event is not None:
            self._on_event(event)


class ServerStalls:
    """How long this server did not run, from the lateness of a periodic wake-up: a
    check due every `period_s` that comes later than that was kept waiting (a loaded
    machine), and so was the reception of state meanwhile."""

    def __init__(self, period_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.period_s = period_s
        self._clock = clock
        self._last = clock()
        self._stalled_s = 0.0
        self._lock = threading.Lock()

    def woke(self) -> float:
        """Called at each periodic wake-up; the time now on `clock`."""
        now = self._clock()
        with self._lock:
            self._stalled_s += max(0.0, now - self._last - self.period_s)
            self._last = now
        return now

    def total(self) -> float:
        """Seconds of stall so far."""
        with self._lock:
            return self._stalled_s
