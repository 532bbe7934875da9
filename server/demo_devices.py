"""The demo devices of `exotwin serve`: one `exotwin device` process per kind on the
server's Zenoh endpoint, started without waiting for them.

Each launch is *starting* until its first telemetry arrives (*ready*), or *failed* when
its process exits or sends nothing within `start_timeout_s`; a failure carries the exit
code and the last lines the process wrote to stderr. A slow machine therefore delays a
device, never the console. Before a session a device is restarted for the patient's body
and the session's seed, so each simulated session starts from a fresh device.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from server.backend import SessionError
from server.device_launch import DeviceLaunch, LaunchState
from server.directory_bridge import DirectoryBridge
from sessions import store
from sessions.headless import patient_profile

log = logging.getLogger(__name__)

# A device process on a loaded 2-core machine has taken more than 20 s to stream; beyond
# two minutes it is not coming.
START_TIMEOUT_S = 120.0
STDERR_LINES_KEPT = 30
WATCH_PERIOD_S = 0.05
STOP_WAIT_S = 5.0


@dataclass
class _Process:
    kind: str
    proc: subprocess.Popen[str]
    started_at: float  # monotonic
    not_this: Any = None  # the RemoteDevice of the process this one replaces
    state: LaunchState = LaunchState.STARTING
    reason: str = ""
    stopping: bool = False  # stopped by us: its exit is no failure
    stderr: collections.deque[str] = field(
        default_factory=lambda: collections.deque(maxlen=STDERR_LINES_KEPT))
    reader: threading.Thread | None = None


class SimulatorProcesses:
    """The demo devices as device processes connecting to `endpoint`, watched through the
    bridge's directory. `on_change(launch)` is called (on the watcher thread) whenever a
    launch becomes ready or fails."""

    def __init__(self, endpoint: str, bridge: DirectoryBridge, *,
                 start_timeout_s: float = START_TIMEOUT_S,
                 on_change: Callable[[DeviceLaunch], None] | None = None,
                 zenoh_config_for: Callable[[str], Path] | None = None) -> None:
        self.endpoint = endpoint
        self.zenoh_config_for = zenoh_config_for  # a device id's own credentials, if any
        self.bridge = bridge
        self.start_timeout_s = start_timeout_s
        self.on_change = on_change
        self._processes: dict[str, _Process] = {}
        self._changed = threading.Condition()
        self._closed = False
        self._watcher = threading.Thread(target=self._watch, name="demo-devices", daemon=True)
        self._watcher.start()

    # ------------------------------------------------------------------ launching

    def launch(self, kind: str, device_id: str, patient: store.Patient | None = None,
               seed: int = 0, *, options: Mapping[str, Any] | None = None,
               not_this: Any = None) -> None:
        """Start the device process and return at once; its state says how it went.
        `options`: the simulated device's, of a session (the side it is worn on)."""
        args = [sys.executable, "-m", "server.cli", "device", "--sim", kind, "--id", device_id,
                "--connect", self.endpoint, "--seed", str(seed), "--stop-on-stdin-eof"]
        if options and "side" in options:
            args += ["--side", str(options["side"])]
        if self.zenoh_config_for is not None:
            args += ["--zenoh-config", str(self.zenoh_config_for(device_id))]
        if patient is not None:
            profile = patient_profile(patient, seed)
            args += ["--patient-mass", str(patient.body_mass_kg),
                     "--patient-height", str(patient.height_m), "--sex", patient.sex,
                     "--affected-side", profile.affected_side,
                     "--strength", repr(profile.strength)]
        # stdin stays open as a lifeline: if this server dies, the device stops too
        proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        entry = _Process(kind, proc, time.monotonic(), not_this)
        entry.reader = threading.Thread(target=self._read_stderr,
                                        args=(device_id, entry, proc.stderr),
                                        name=f"{device_id}-stderr", daemon=True)
        entry.reader.start()
        with self._changed:
            self._processes[device_id] = entry
            self._changed.notify_all()

    @staticmethod
    def _read_stderr(device_id: str, entry: _Process, stream: IO[str] | None) -> None:
        """Keep the last lines for a failure report and pass every line on to our stderr,
        where the device's own log went before it was captured."""
        assert stream is not None
        for line in stream:
            entry.stderr.append(line.rstrip("\n"))
            sys.stderr.write(f"{device_id}: {line}")

    def launches(self) -> list[DeviceLaunch]:
        with self._changed:
            return [self._view(device_id, entry) for device_id, entry in self._processes.items()]

    @staticmethod
    def _view(device_id: str, entry: _Process) -> DeviceLaunch:
        return DeviceLaunch(device_id, entry.kind, entry.state, entry.reason,
                            "\n".join(entry.stderr) if entry.state is LaunchState.FAILED
                            else "")

    def wait(self, device_id: str, timeout_s: float | None = None) -> DeviceLaunch:
        """Block until the launch of `device_id` is ready or failed (or `timeout_s`)."""
        with self._changed:
            self._changed.wait_for(
                lambda: self._closed
                or self._processes[device_id].state is not LaunchState.STARTING, timeout_s)
            if self._closed:
                raise SessionError("the server is stopping")
            return self._view(device_id, self._processes[device_id])

    def relaunch(self, device_id: str, patient: store.Patient, seed: int,
                 options: Mapping[str, Any] | None = None) -> Any:
        """Restart `device_id` for `patient`, `seed` and `options` (the side it is worn
        on); returns its new RemoteDevice. SessionError if it does not come back (with the
        process's reason and stderr)."""
        with self._changed:
            entry = self._processes.get(device_id)
        if entry is None:
            raise SessionError(f"{device_id} is not a device this server launched")
        unknown = sorted(set(options or {}) - {"side"})
        if unknown:  # before stopping it: the device stays as it was
            raise SessionError(f"{device_id} cannot be launched with {', '.join(unknown)}")
        self.bridge.restarting.add(device_id)
        try:
            old = self.bridge.directory.device(device_id)
            self._stop(entry)
            self.launch(entry.kind, device_id, patient, seed, options=options, not_this=old)
            launch = self.wait(device_id)
            if launch.state is not LaunchState.READY:
                raise SessionError(f"{device_id} did not restart: {launch.reason}"
                                   + (f": {launch.stderr.splitlines()[-1]}"
                                      if launch.stderr else ""))
            return self.bridge.directory.device(device_id)
        finally:
            self.bridge.restarting.discard(device_id)

    # ------------------------------------------------------------------ watching

    def _watch(self) -> None:
        while True:
            with self._changed:
                if self._closed:
                    return
                entries = list(self._processes.items())
            for device_id, entry in entries:
                try:
                    self._check(device_id, entry)
                except Exception:  # the watcher must outlive any one device
                    log.exception("%s: checking the device process failed", device_id)
            time.sleep(WATCH_PERIOD_S)

    def _check(self, device_id: str, entry: _Process) -> None:
        if entry.stopping or entry.state is LaunchState.FAILED:
            return
        code = entry.proc.poll()
        if code is not None:
            self._join_reader(entry)
            running = " while streaming" if entry.state is LaunchState.READY else ""
            self._settle(device_id, entry, LaunchState.FAILED,
                         f"it exited with code {code}{running}")
            return
        if entry.state is LaunchState.READY:
            return
        directory = self.bridge.directory
        if directory is None:  # the bridge is not open yet
            return
        remote = directory.device(device_id)
        status = directory.status(device_id)
        if remote is not None and remote is not entry.not_this and status is not None \
                and status.samples > 0:
            self._settle(device_id, entry, LaunchState.READY)
        elif time.monotonic() - entry.started_at > self.start_timeout_s:
            self._stop(entry)
            self._join_reader(entry)
            self._settle(device_id, entry, LaunchState.FAILED,
                         f"it sent no telemetry within {self.start_timeout_s:.0f} s")

    def _settle(self, device_id: str, entry: _Process, state: LaunchState,
                reason: str = "") -> None:
        with self._changed:
            entry.state, entry.reason = state, reason
            launch = self._view(device_id, entry)
            self._changed.notify_all()
        if state is LaunchState.READY:
            log.info("%s (%s) is streaming", device_id, entry.kind)
        else:
            log.warning("demo device %s (%s) failed: %s; its stderr:\n%s", device_id,
                        entry.kind, reason, launch.stderr or "(empty)")
        if self.on_change is not None:
            self.on_change(launch)

    @staticmethod
    def _join_reader(entry: _Process) -> None:
        """Wait for the stderr reader to reach the end: the report has the last lines."""
        if entry.reader is not None:
            entry.reader.join(STOP_WAIT_S)

    # ------------------------------------------------------------------ stopping

    @staticmethod
    def _stop(entry: _Process) -> None:
        entry.stopping = True
        proc = entry.proc
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(STOP_WAIT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(STOP_WAIT_S)
        with contextlib.suppress(Exception):
            proc.stdin.close()  # type: ignore[union-attr]

    def close(self) -> None:
        with self._changed:
            self._closed = True
            entries = list(self._processes.values())
            self._processes.clear()
            self._changed.notify_all()
        self._watcher.join(STOP_WAIT_S)
        for entry in entries:
            self._stop(entry)
