"""The session thread's work: typed messages, taken in priority order, then in the order
they were put (so samples stay in arrival order and a quit comes after what was queued)."""

from __future__ import annotations

import itertools
import queue
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, ClassVar

import numpy as np

from sessions.device_interface import Ack
from sessions.safety import SafetyEvent


class Priority(IntEnum):
    """Lower goes first: a therapist's action reaches the device within one setpoint
    period however many samples wait to be recorded."""

    ACTION = 0  # calls into the store, settings, the e-stop's record
    DEVICE_EVENT = 1  # a safety event, before the samples that follow it
    SAMPLES = 5
    QUIT = 9  # after everything already queued


@dataclass(frozen=True)
class Call:
    """Run `fn(conn)` in the session thread; its result or exception goes to `future`."""

    priority: ClassVar[Priority] = Priority.ACTION
    fn: Callable[[Any], Any]
    future: Future[Any]


@dataclass(frozen=True)
class RecordSetting:
    """A therapist's change the caller already sent to the device (it does not wait for
    the store): record it with the device's ack."""

    priority: ClassVar[Priority] = Priority.ACTION
    device_id: str
    session_id: int  # the session it was sent in
    setting: str  # 'assist_gain.JOINT' or 'range_of_motion.JOINT'
    args: tuple[Any, ...]
    ack: Ack
    changed_by: str
    dragging: bool = False  # one value of a slider drag (logged once for the drag)


@dataclass(frozen=True)
class RecordEstop:
    """An emergency stop the caller already sent: record it with the device's ack."""

    priority: ClassVar[Priority] = Priority.ACTION
    device_id: str
    ack: Ack
    source: str


@dataclass(frozen=True)
class DeviceEvent:
    """A safety event of a device, at its tick on the device's counter."""

    priority: ClassVar[Priority] = Priority.DEVICE_EVENT
    device_id: str
    generation: int
    tick: int
    event: SafetyEvent


@dataclass(frozen=True)
class Samples:
    """Channel rows of a device for its session's runner, with their sample seqs."""

    device_id: str
    generation: int
    seqs: np.ndarray
    rows: np.ndarray


@dataclass(frozen=True)
class SamplesWaiting:
    """A device's inbox of Samples has something in it: the session thread takes all of
    it at once (one token per inbox, however many batches arrive meanwhile)."""

    priority: ClassVar[Priority] = Priority.SAMPLES
    device_id: str


@dataclass(frozen=True)
class Quit:
    priority: ClassVar[Priority] = Priority.QUIT


Message = Call | RecordSetting | RecordEstop | DeviceEvent | SamplesWaiting | Quit


class SessionQueue:
    """A priority queue of messages; thread-safe."""

    def __init__(self) -> None:
        self._queue: queue.PriorityQueue[tuple[int, int, Message]] = queue.PriorityQueue()
        self._order = itertools.count()

    def put(self, message: Message) -> None:
        self._queue.put((message.priority, next(self._order), message))

    def get(self) -> Message:
        return self._queue.get()[2]
