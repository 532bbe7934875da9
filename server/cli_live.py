"""`exotwin run PROTOCOL --device-id ID …`: one live session on a Zenoh device, without a
browser. The same session manager as the console's runs it in real time; the command
waits for the device, runs the protocol, and follows it with a progress bar on stderr (a
redrawn bar on a terminal, one plain line per phase or repetition otherwise).

Ctrl-C (SIGINT) stops the session the controlled way, as the console's Stop does: the
device is told to stop and the telemetry so far and its metrics are kept.

Exit codes (the outcome of the session): 0 completed; 3 ended without reaching its goal
(stopped by Ctrl-C, a safe stop or an emergency stop); 4 aborted (the device was lost, or
finishing failed); 2 what was asked cannot be done (no such device, patient or setting).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any, TextIO

from server.backend import (
    DeviceState,
    DeviceView,
    Notice,
    SessionError,
    SessionState,
    SessionView,
)
from server.config import ZenohOptions, db_path
from server.errors import UsageError

EXIT_COMPLETED, EXIT_NOT_COMPLETED, EXIT_ABORTED = 0, 3, 4
DISCOVERY_TIMEOUT_S = 15.0  # how long to wait for the device to answer (--wait)
REDRAW_S = 0.2  # the progress bar's refresh period (display only)
_WAITING = (DeviceState.CONNECTING, DeviceState.OFFLINE, DeviceState.PREPARING)


def exit_code(state: SessionState) -> int:
    if state is SessionState.COMPLETED:
        return EXIT_COMPLETED
    return EXIT_ABORTED if state is SessionState.ABORTED else EXIT_NOT_COMPLETED


class LiveProgress:
    """The session's progress on stderr: a bar on a terminal, plain lines otherwise."""

    def __init__(self, stream: TextIO, reps: int | None) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.reps = reps
        self._last: tuple[str, int] | None = None

    def show(self, view: SessionView) -> None:
        of = f"/{self.reps}" if self.reps else ""
        if self.tty:
            width = 30
            frac = min(view.repetition / self.reps, 1.0) if self.reps else 0.0
            bar = "#" * int(frac * width)
            self.stream.write(f"\r{view.protocol} [{bar:<{width}}] rep {view.repetition}{of} "
                              f"{view.phase:<12s} {view.time_s:7.1f} s")
            self.stream.flush()
        elif (view.phase, view.repetition) != self._last:
            self.stream.write(f"t = {view.time_s:.1f} s: repetition {view.repetition}{of}, "
                              f"phase {view.phase}\n")
            self.stream.flush()
        self._last = (view.phase, view.repetition)

    def line(self, text: str) -> None:
        if self.tty:
            self.stream.write("\r\033[K")
        self.stream.write(text + "\n")
        self.stream.flush()


@contextlib.contextmanager
def _interrupts() -> Iterator[threading.Event]:
    """SIGINT sets the event instead of raising KeyboardInterrupt mid-session."""
    pressed = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda _sig, _frame: pressed.set())
    try:
        yield pressed
    finally:
        signal.signal(signal.SIGINT, previous)


def _wait_for_device(manager: Any, device_id: str, timeout_s: float) -> DeviceView:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        view = next((d for d in manager.devices() if d.device_id == device_id), None)
        if view is not None and view.state not in _WAITING:
            return view
        time.sleep(0.05)
    raise UsageError(f"device {device_id} did not answer within {timeout_s:g} s "
                     "(check --zenoh-connect/--zenoh-listen and that it runs)")


def live_run_command(args: argparse.Namespace, patient: int | str,
                     settings: dict[str, Any]) -> int:
    from server.cli_sessions import with_plan
    from server.directory_bridge import DirectoryBridge
    from server.session_manager import SessionManager
    from server.transport import ZenohTransport

    config = ZenohOptions.from_args(args).config(allow_remote=args.allow_remote)
    manager = SessionManager(str(db_path(args.db))).start()
    progress = LiveProgress(sys.stderr, None)

    def on_notice(notice: Notice) -> None:
        if notice.session_id is not None and notice.kind not in ("started", "finished"):
            at = "" if notice.time_s is None else f"t = {notice.time_s:.2f} s: "
            progress.line(f"{at}{notice.kind}: {notice.message}")

    manager.on_notice(on_notice)
    transport = ZenohTransport.open(config)
    bridge = DirectoryBridge(manager)
    try:
        bridge.open(transport)
        device = _wait_for_device(manager, args.device_id, args.wait)
        with manager.reading() as conn:  # the patient's plan for this kind, --set on top
            settings = with_plan(conn, patient, device.kind, args.protocol, settings)
        with _interrupts() as pressed:
            try:
                view = manager.start_session(args.device_id, patient, args.protocol, settings,
                                             started_by="command line", seed=args.seed)
            except SessionError as exc:
                raise UsageError(str(exc)) from None
            reps = view.parameters.get("reps")
            progress.reps = int(reps) if isinstance(reps, int | float) else None
            stopping = False
            while manager.has_session(args.device_id):
                if pressed.is_set() and not stopping:
                    stopping = True
                    progress.line("Ctrl-C: stopping the session")
                    with contextlib.suppress(SessionError):  # it may have just ended
                        manager.stop(args.device_id, "command line (Ctrl-C)")
                current = manager.session(args.device_id)
                if current is not None:
                    progress.show(current)
                pressed.wait(REDRAW_S)
        final = manager.session(args.device_id)
        assert final is not None
    finally:
        bridge.close()
        manager.close()
        transport.close()
    progress.line(f"session {final.session_id} {final.state.label}")
    _report(args, final)
    return exit_code(final.state)


def _report(args: argparse.Namespace, view: SessionView) -> None:
    from sessions import store

    conn = store.open_for_reading(db_path(args.db))
    try:
        session = store.get_session(conn, view.session_id)
        metrics = {m.name: {"value": m.value, "unit": m.unit} for m in
                   store.list_metrics(conn, view.session_id, whole_session_only=True)}
        events = [{"t": e.time_s, "type": e.kind, "message": e.message}
                  for e in store.list_events(conn, view.session_id)]
    finally:
        conn.close()
    if args.json:
        print(json.dumps({"session": session.id, "status": session.status,
                          "protocol": session.protocol, "device_id": view.device_id,
                          "kind": view.kind, "time_s": view.time_s,
                          "repetitions": view.repetition, "metrics": metrics,
                          "events": events}, indent=2))
    else:
        print(f"session {session.id} ({session.status}): {session.protocol} on "
              f"{view.device_id}, {view.time_s:.2f} s")
        for name, m in metrics.items():
            print(f"  {name:40s} {m['value']:12.4g} {m['unit']}")
