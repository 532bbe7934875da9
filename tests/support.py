"""Helpers the tests share (the fixtures built on them live in tests/conftest.py).

Waiting is on conditions: `wait_until` polls until the condition holds and fails with what
it waited for, and `Child.expect` waits for a line; their timeouts only bound a test that
would otherwise hang."""

from __future__ import annotations

import ctypes
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")
REPO = Path(__file__).resolve().parents[1]
_LIBC = ctypes.CDLL(None, use_errno=True)
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def stop_with_the_tests() -> None:
    """`preexec_fn` for the tests' servers and devices: SIGTERM (a clean stop) when the
    test process dies, so that a killed pytest leaves no console or device running. The
    signal follows the thread that started the child: start them from the main thread."""
    _LIBC.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def wait_until(condition: Callable[[], T], timeout_s: float, what: str,
               poll_s: float = 0.005) -> T:
    """The first truthy value of `condition()`; AssertionError naming `what` after
    `timeout_s` seconds."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(poll_s)


def processes_naming(text: str) -> list[int]:
    """Pids of the processes whose command line holds `text` (e.g. a device id)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().decode(errors="replace")
            except OSError:  # gone meanwhile
                continue
            if text in cmdline:
                pids.append(int(entry.name))
    return pids


class Child:
    """A subprocess of the checkout whose stdout lines are read on a thread, so that
    waiting for a line can fail instead of hanging. Its stdin stays open: the helper
    processes of the tests stop when it closes."""

    def __init__(self, argv: Sequence[str]) -> None:
        env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(list(argv), stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, env=env, cwd=REPO,
                                     preexec_fn=stop_with_the_tests)
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.strip())

    def expect(self, prefix: str, timeout_s: float = 10.0) -> str:
        """The next line that starts with `prefix` (earlier lines are dropped)."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                line = self.lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"{self.proc.args[1:3]} did not print {prefix!r} "
                                     f"(exit {self.proc.poll()})") from None
            if line.startswith(prefix):
                return line

    def expect_event(self, event: str, timeout_s: float = 15.0) -> dict[str, Any]:
        """The next JSON line whose "event" is `event`."""
        deadline = time.monotonic() + timeout_s
        while True:
            line = self.expect("{", max(0.0, deadline - time.monotonic()))
            doc = json.loads(line)
            if doc.get("event") == event:
                return doc

    def close_stdin(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()

    def stop(self, timeout_s: float = 3.0) -> None:
        """Close stdin (a clean stop) and wait; kill what does not stop."""
        if self.proc.poll() is None:
            try:
                self.close_stdin()
                self.proc.wait(timeout=timeout_s)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(timeout=timeout_s)


class ServeProcess:
    """The real `exotwin serve` on a port of its choosing, its store and its output (a file,
    not a pipe: a full pipe would stall the server) in `tmp`."""

    def __init__(self, tmp: Path, kinds: Sequence[str],
                 env: dict[str, str] | None = None, extra: Sequence[str] = ()) -> None:
        self.db = tmp / "exotwin.sqlite"
        self.log = tmp / "serve.log"
        self.kinds = tuple(kinds)
        with open(self.log, "w") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "server.cli", "serve", "--port", "0",
                 "--db", str(self.db), "--demo-kinds", ",".join(kinds), *extra],
                stdout=out, stderr=subprocess.STDOUT, text=True, cwd=REPO,
                env={**os.environ, **(env or {})}, preexec_fn=stop_with_the_tests)

    def events(self, kind: str) -> list[dict[str, Any]]:
        """Its JSON lines of this "event" kind so far ("ready", "device")."""
        docs = []
        for line in self.log.read_text().splitlines():
            if line.startswith("{") and line.endswith("}"):
                doc = json.loads(line)
                if doc.get("event") == kind:
                    docs.append(doc)
        return docs

    def url(self) -> str | None:
        """The console's URL once it is up; AssertionError if serve exited."""
        assert self.proc.poll() is None, f"serve exited: {self.log.read_text()[-3000:]}"
        ready = self.events("ready")
        return ready[0]["url"] if ready else None

    def device_states(self) -> dict[str, str]:
        """Demo device id → "ready" or "failed", for those that reported."""
        return {d["device_id"]: d["state"] for d in self.events("device")}

    def wait_ready(self) -> str:
        """The console's URL once it and every demo device are up (the console comes up
        first; a device shows as starting until it streams); AssertionError if one fails."""
        def ready() -> str | None:
            url, devices = self.url(), self.device_states()
            assert set(devices.values()) <= {"ready"}, self.events("device")
            return url if len(devices) == len(self.kinds) else None

        return wait_until(ready, 300, "the server and its devices to be ready")

    def stop(self) -> int | None:
        """SIGTERM, as a service manager stops it; its exit code (None: it had to be
        killed)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                return self.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
                return None
        return self.proc.returncode


class Therapist:
    """Resumes every session the manager holds for want of data, as the therapist at the
    console would once the data flow again: a stall of this loaded machine beyond the
    device's watchdog time holds a live session (sessions/lifecycle.py), and a test about
    something else must not wait for a click. The hold stays in the session's record."""

    def __init__(self, manager: Any) -> None:
        self.manager = manager
        self.resumed = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="therapist", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from server.backend import SessionError, SessionState

        while not self._stop.wait(0.02):
            for device in self.manager.devices():
                view = self.manager.session(device.device_id)
                if view is None or view.state is not SessionState.NO_DATA:
                    continue
                try:
                    if self.manager.resume(device.device_id, "the test's therapist").accepted:
                        self.resumed += 1
                except SessionError:
                    pass  # ended meanwhile

    def close(self) -> None:
        self._stop.set()
        self._thread.join(10)
