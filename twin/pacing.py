"""A thread that does one step at a fixed rate: late steps are skipped, never caught up in
a burst (a loaded machine shows fewer frames, not a backlog of stale ones)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

log = logging.getLogger(__name__)


class PacedThread:
    """Runs `step()` every `period_s` seconds on a daemon thread named `name` until
    `close()`; an exception in a step is logged and the next step runs."""

    def __init__(self, name: str, period_s: float, step: Callable[[], None]) -> None:
        self.period_s, self._step = period_s, step
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def close(self, timeout_s: float = 3.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def _run(self) -> None:
        next_step = time.monotonic()
        while not self._stop.is_set():
            try:
                self._step()
            except Exception:
                log.exception("%s: a step failed", self._thread.name)
            next_step += self.period_s
            wait = next_step - time.monotonic()
            if wait > 0:
                self._stop.wait(wait)
            else:
                next_step = time.monotonic()  # late: skip, never catch up in a burst
