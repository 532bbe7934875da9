"""A measured rate: how many times something really happened per second, over the last
seconds (what the console shows instead of a nominal frame rate)."""

from __future__ import annotations

import threading
import time
from collections import deque

WINDOW_S = 2.0


class RateMeter:
    """Counts events on the monotonic clock; `per_second()` is the rate over the last
    WINDOW_S seconds (0 before the first event). Thread-safe."""

    def __init__(self, window_s: float = WINDOW_S) -> None:
        self.window_s = window_s
        self._times: deque[float] = deque()
        self._lock = threading.Lock()
        self._since = time.monotonic()

    def tick(self) -> None:
        now = time.monotonic()
        with self._lock:
            self._times.append(now)
            self._forget(now)

    def per_second(self) -> float:
        now = time.monotonic()
        with self._lock:
            self._forget(now)
            # over the window, or over the meter's life while that is shorter
            span = min(self.window_s, now - self._since)
            return len(self._times) / span if span > 0 else 0.0

    def _forget(self, now: float) -> None:
        while self._times and now - self._times[0] > self.window_s:
            self._times.popleft()
