"""The twins' pose stream: each browser's 3D twin drawn at POSE_HZ from the newest
telemetry sample, on one thread of its own, every scene message queued on viser's event
loop.

    RecentTelemetry.latest() ─▶ (pose thread, POSE_HZ) TwinScene.frame, per browser
        ─▶ loop.call_soon_threadsafe ─▶ (viser's event loop) TwinScene.apply ─▶ its browser
    RateMeter per browser: the poses really queued for it, per second (shown, not nominal)

Why the event loop: viser's message buffer sets an asyncio.Event from the thread that queues
a message, and asyncio's Event is not thread-safe; a pose queued from another thread while
the loop registered a waiter once raised "deque mutated during iteration" (from
twin/scene.py). Every message of a twin (building, moving, removing it) is therefore queued
on the loop. A batch still waiting there when the next is due is not doubled: the next
is made as soon as the loop has sent it (within that period; a period later would halve
the rate whenever the loop is a little late), so a slow loop shows fewer poses instead of
a growing delay, and the rate shown counts what was really sent. A scene is sent only what
changed in it (twin/scene.py), so a loaded loop has less to do per pose. Why its own
thread: the console's view thread also refreshes controls and reads the store, and the
twin must not wait for them (a browser received 13 poses/s with gaps of 1.6 s when it
did).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from fmus.anthropometry import Patient
from server.backend import ConsoleBackend
from twin.pacing import PacedThread
from twin.rate import RateMeter
from twin.scene import TwinFrame, TwinPose, TwinScene, pose_from_row

log = logging.getLogger(__name__)

POSE_HZ = 40.0  # above the 30 poses/s a browser must receive, for a loaded machine's dips


@dataclass(frozen=True)
class Shown:
    """What one twin draws: which device (and its joints) for which patient. The twin is
    rebuilt when `key` changes (device, kind, patient, session)."""

    device_id: str
    kind: str
    joints: tuple[str, ...]
    patient: Patient | None
    key: tuple[Any, ...]


@dataclass
class _Twin:
    target: viser.ViserServer | viser.ClientHandle  # whose scene: a browser's, or all
    shown: Shown | None = None
    scene: TwinScene | None = None
    range: np.ndarray | None = None
    last_sample: float | None = None
    rate: RateMeter | None = None


class PoseStream:
    """The twins of the console, one per key (a browser's client id). `show` picks what a
    twin draws, `set_range` its green arcs, `forget` drops it; any thread may call them."""

    def __init__(self, server: viser.ViserServer, manager: ConsoleBackend,
                 hz: float = POSE_HZ) -> None:
        self.server, self.manager, self.period = server, manager, 1.0 / hz
        self.loop = server.get_event_loop()
        self._twins: dict[int, _Twin] = {}
        self._lock = threading.Lock()
        self._free = threading.Event()  # no batch queued on the loop, waiting to be applied
        self._free.set()
        self._thread = PacedThread("twin-poses", self.period, self._step)

    def start(self) -> PoseStream:
        self._thread.start()
        return self

    def close(self) -> None:
        self._thread.close()

    # ------------------------------------------------------------------ inputs (any thread)

    def show(self, key: int, target: viser.ViserServer | viser.ClientHandle,
             shown: Shown | None) -> None:
        """Twin `key` draws `shown` (None: nothing) in `target`'s scene from the next frame."""
        with self._lock:
            twin = self._twins.setdefault(key, _Twin(target, rate=RateMeter()))
            if shown is not None and twin.shown is not None and shown.key == twin.shown.key:
                return
            twin.shown, twin.last_sample = shown, None
        self._on_loop(lambda: self._rebuild(twin, shown))

    def set_range(self, key: int, range_of_motion: np.ndarray) -> None:
        """The allowed range per joint (rad, telemetry angles) twin `key` draws."""
        with self._lock:
            twin = self._twins.get(key)
            if twin is None:
                return
            twin.range = np.array(range_of_motion, dtype=float)
            scene = twin.scene
        if scene is not None and len(scene.joints) == len(twin.range):
            scene.set_range(twin.range)  # numbers only: read at the next frame

    def forget(self, key: int) -> None:
        """Drop twin `key` (its browser left); its scene goes with its connection."""
        with self._lock:
            self._twins.pop(key, None)

    def last_pose(self, key: int) -> TwinPose | None:
        twin = self._twins.get(key)
        return None if twin is None or twin.scene is None else twin.scene.last_pose

    def rate(self, key: int) -> float:
        """Poses sent to twin `key` per second, measured."""
        twin = self._twins.get(key)
        return 0.0 if twin is None or twin.rate is None else twin.rate.per_second()

    # ------------------------------------------------------------------ the thread

    def _step(self) -> None:
        if not self._free.wait(self.period):
            return  # the loop has not sent the last batch within a period: skip this one
        with self._lock:
            twins = list(self._twins.values())
        batch: list[tuple[_Twin, TwinScene, TwinFrame, np.ndarray | None]] = []
        latest: dict[str, tuple[Any, ...]] = {}  # device → (row, index, ghost), read once
        for twin in twins:
            shown, scene = twin.shown, twin.scene
            if shown is None or scene is None or scene.kind != shown.kind:
                continue
            if shown.device_id not in latest:
                recent = self.manager.recent(shown.device_id)
                latest[shown.device_id] = (recent.latest(), recent.index,
                                           self.manager.predicted_pose(shown.device_id))
            row, index, ghost = latest[shown.device_id]
            if row is None:
                continue
            sample = float(row[index["t"]])
            if sample == twin.last_sample:
                continue  # no new telemetry: the same pose again would tell nothing
            twin.last_sample = sample
            batch.append((twin, scene, scene.frame(pose_from_row(shown.kind, shown.joints,
                                                                 index, row)), ghost))
        if not batch:
            return
        self._free.clear()
        if not self._on_loop(lambda: self._apply(batch)):
            self._free.set()

    # ------------------------------------------------------------------ on viser's loop

    def _on_loop(self, work: Callable[[], None]) -> bool:
        try:
            self.loop.call_soon_threadsafe(work)
        except RuntimeError:  # the loop is closed: the server is stopping
            return False
        return True

    def _apply(self, batch: list[tuple[_Twin, TwinScene, TwinFrame, np.ndarray | None]]
               ) -> None:
        try:
            for twin, scene, frame, ghost in batch:
                if scene is twin.scene:  # not one replaced meanwhile
                    scene.apply(frame)
                    scene.set_ghost(ghost)
                    if twin.rate is not None:
                        twin.rate.tick()
        except Exception:
            log.exception("twin pose update failed")
        finally:
            self._free.set()

    def _rebuild(self, twin: _Twin, shown: Shown | None) -> None:
        try:
            if twin.scene is not None:
                twin.scene.remove()
                twin.scene = None
            if shown is not None and shown is twin.shown:  # not superseded meanwhile
                scene = TwinScene(twin.target, shown.kind, shown.joints, shown.patient)
                if twin.range is not None and len(twin.range) == len(shown.joints):
                    scene.set_range(twin.range)
                twin.scene = scene
        except Exception:
            log.exception("twin rebuild failed")
