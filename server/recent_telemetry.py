"""The last seconds of a device's telemetry, kept for the live view (a ring buffer).

The device's feed writes, the console's view thread reads; each reader gets a copy.
"""

from __future__ import annotations

import threading

import numpy as np

RECENT_S = 20.0  # seconds of telemetry kept per device for the live view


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
