"""`exotwin serve`: the console, the session manager and the demo devices, in one command.

    Zenoh peer (loopback, no multicast) ◀── device_host processes (one simulated device per kind)
        └─ DeviceDirectory ─ DirectoryBridge ─▶ SessionManager (session thread, SQLite)
                                                    └─▶ Console (viser, 127.0.0.1:8080)

Serving beyond loopback needs `allow_remote` and prints a warning: viser has no
authentication, anyone who reaches the port drives the console (docs/console.md shows how
to put an authenticating reverse proxy in front). Ctrl-C or SIGTERM stops it cleanly:
running sessions end as 'stopped' with their telemetry and metrics, the device processes
withdraw from the network, nothing that completed is touched.
"""

from __future__ import annotations

import argparse
import contextlib
import ipaddress
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import viser
import zenoh

from fmus.devices import DEVICES, device
from server.config import ZenohOptions, db_path
from server.errors import UsageError, user_input
from server.protocol import new_opaque_id
from server.session_manager import DirectoryBridge, LocalDevice, SessionError, SessionManager
from server.transport import (
    ZenohTransport,
    free_tcp_port,
    is_loopback_endpoint,
    listen_endpoints,
    session_mode,
    tcp_endpoint,
)
from sessions import store
from sessions.demo_patient import ensure_demo_patient
from twin.console import Console

log = logging.getLogger(__name__)

DEMO_KINDS = tuple(d.kind for d in DEVICES.values() if d.demo)
DEVICE_START_TIMEOUT_S = 20.0
REMOTE_WARNING = (
    "WARNING: the console is served on {host}, beyond this machine. viser has no "
    "authentication: anyone who reaches port {port} can drive the devices and read patient "
    "data. Put an authenticating reverse proxy in front (docs/console.md)."
)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


# --------------------------------------------------------------------------- demo devices


@dataclass
class _Process:
    kind: str
    proc: subprocess.Popen[str]


@dataclass
class SimulatorProcesses:
    """The demo devices as device_host processes on our Zenoh endpoint. Before a session a
    device is restarted for the patient's body and the session's seed, so each simulated
    session starts from a fresh device."""

    endpoint: str
    bridge: DirectoryBridge
    processes: dict[str, _Process] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def launch(self, kind: str, device_id: str, patient: store.Patient | None = None,
               seed: int = 0) -> None:
        args = [sys.executable, "-m", "server.cli", "device", "--sim", kind, "--id", device_id,
                "--connect", self.endpoint, "--seed", str(seed), "--stop-on-stdin-eof"]
        if patient is not None:
            args += ["--patient-mass", str(patient.body_mass_kg),
                     "--patient-height", str(patient.height_m), "--sex", patient.sex]
        # stdin stays open as a lifeline: if this server dies, the device stops too
        proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                text=True)
        with self.lock:
            self.processes[device_id] = _Process(kind, proc)

    def wait_for(self, device_id: str, not_this: Any = None,
                 timeout_s: float = DEVICE_START_TIMEOUT_S) -> Any:
        deadline = time.monotonic() + timeout_s
        directory = self.bridge.directory
        while True:
            remote = directory.device(device_id)
            status = directory.status(device_id)
            if remote is not None and remote is not not_this and status is not None \
                    and status.samples > 0:
                return remote
            if time.monotonic() > deadline:
                raise TimeoutError(f"device {device_id} did not come up within {timeout_s} s")
            time.sleep(0.01)

    def relaunch(self, device_id: str, patient: store.Patient, seed: int) -> Any:
        """Restart `device_id` for `patient` and `seed`; returns its new RemoteDevice."""
        with self.lock:
            entry = self.processes.get(device_id)
        if entry is None:
            raise SessionError(f"{device_id} is not a device this server launched")
        self.bridge.restarting.add(device_id)
        try:
            old = self.bridge.directory.device(device_id)
            self._stop(entry.proc)
            self.launch(entry.kind, device_id, patient, seed)
            return self.wait_for(device_id, not_this=old)
        finally:
            self.bridge.restarting.discard(device_id)

    @staticmethod
    def _stop(proc: subprocess.Popen[str]) -> None:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5.0)
        with contextlib.suppress(Exception):
            proc.stdin.close()  # type: ignore[union-attr]

    def close(self) -> None:
        with self.lock:
            entries = list(self.processes.values())
            self.processes.clear()
        for entry in entries:
            self._stop(entry.proc)


# --------------------------------------------------------------------------- serve


@dataclass
class Served:
    """What a running `serve` consists of (passed to `on_ready`)."""

    url: str
    port: int
    zenoh_endpoints: list[str]
    manager: SessionManager
    console: Console
    viser_server: viser.ViserServer
    device_ids: dict[str, str]  # demo device id → kind


def serve(
    host: str = "127.0.0.1",
    port: int = 8080,
    db: str | None = None,
    *,
    allow_remote: bool = False,
    demo: bool = True,
    demo_kinds: Sequence[str] = DEMO_KINDS,
    devices: Literal["process", "thread"] = "process",
    zenoh_options: ZenohOptions | None = None,
    stop: threading.Event | None = None,
    on_ready: Callable[[Served], None] | None = None,
) -> int:
    """Run the console until `stop` is set (or SIGINT/SIGTERM in the main thread).

    host/port: where the console listens (viser moves to the next port if it is taken; the
    real one is printed and passed to `on_ready`). db: the SQLite store (default
    $EXOTWIN_DB, else exotwin.sqlite). allow_remote: permit a non-loopback host or Zenoh
    endpoint. demo: start one simulated device per kind in `demo_kinds` and create the
    demo patient if missing; `devices` says whether they run as device_host processes over
    Zenoh (the real path) or as threads in this process. zenoh_options: the Zenoh options (a
    config file, endpoints for devices elsewhere, e.g. a router); a peer listens on a free
    loopback port unless given one, and that is where the demo device processes connect.
    """
    if not is_loopback(host) and not allow_remote:
        raise UsageError(f"serving on {host!r} exposes the console beyond this machine; pass "
                         "--allow-remote (allow_remote=True) to do so deliberately")
    for kind in demo_kinds:
        with user_input():  # an unknown kind fails before anything starts
            device(kind)
    db = str(db_path(db))
    zenoh_conf = (zenoh_options or ZenohOptions()).config(allow_remote=allow_remote)
    local_endpoint = _local_endpoint(zenoh_conf, needed=demo and devices == "process")
    listen = listen_endpoints(zenoh_conf)
    stop = stop or threading.Event()
    _install_signal_handlers(stop)

    manager = SessionManager(db).start()
    transport = viser_server = console = simulators = bridge = None
    try:
        if demo:
            manager.call(ensure_demo_patient)
        transport = ZenohTransport.open(zenoh_conf)
        device_ids: dict[str, str] = {}
        if demo and devices == "process":
            bridge = DirectoryBridge(manager)
            simulators = SimulatorProcesses(str(local_endpoint), bridge)
            bridge.relaunch = simulators.relaunch
            bridge.open(transport)
            for kind in demo_kinds:
                device_id = new_opaque_id(device(kind).id_prefix)
                simulators.launch(kind, device_id)
                device_ids[device_id] = kind
            for device_id in device_ids:
                simulators.wait_for(device_id)
        else:
            bridge = DirectoryBridge(manager)
            bridge.open(transport)
            if demo:
                for kind in demo_kinds:
                    device_id = new_opaque_id(device(kind).id_prefix)
                    manager.add_device(LocalDevice(kind, device_id))
                    device_ids[device_id] = kind
        viser_server = viser.ViserServer(host=host, port=port, label="exotwin console",
                                         verbose=False)
        real_port = viser_server.get_port()
        if not is_loopback(host):
            print(REMOTE_WARNING.format(host=host, port=real_port), file=sys.stderr, flush=True)
        console = Console(viser_server, manager).start()
        url = f"http://{'127.0.0.1' if host in ('0.0.0.0', '::') else host}:{real_port}"
        print(f"exotwin console: {url}  (devices: {len(device_ids)}, store: {db})", flush=True)
        if on_ready is not None:
            on_ready(Served(url, real_port, listen, manager, console, viser_server,
                            device_ids))
        while not stop.wait(0.2):
            pass
    finally:
        # The order matters: sessions end (and record) while the devices still answer.
        if console is not None:
            console.close()
        manager.close()
        if simulators is not None:
            simulators.close()
        if bridge is not None:
            bridge.close()
        if transport is not None:
            transport.close()
        if viser_server is not None:
            viser_server.stop()
    return 0


def _local_endpoint(conf: zenoh.Config, *, needed: bool) -> str | None:
    """A loopback tcp endpoint this server listens on, for the device processes it starts
    and for devices on this machine; a free port is added when the options give none.
    A client session listens nowhere: None, or a UsageError if the demo devices need it."""
    if session_mode(conf) == "client":
        if needed:
            raise UsageError("a Zenoh client does not listen, so the demo device processes "
                             "cannot reach this server: use peer mode, --devices thread or "
                             "--no-demo")
        return None
    listen = listen_endpoints(conf)
    for endpoint in listen:
        if endpoint.startswith("tcp/") and is_loopback_endpoint(endpoint) \
                and not endpoint.endswith(":0"):
            return endpoint
    endpoint = tcp_endpoint(free_tcp_port())
    conf.insert_json5("listen/endpoints", json.dumps([*listen, endpoint]))
    return endpoint


def _install_signal_handlers(stop: threading.Event) -> None:
    if threading.current_thread() is not threading.main_thread():
        return

    def on_signal(_signum: int, _frame: object) -> None:
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)


# --------------------------------------------------------------------------- command line


def serve_command(args: argparse.Namespace) -> int:
    def ready(served: Served) -> None:
        print(json.dumps({"event": "ready", "url": served.url, "port": served.port,
                          "devices": served.device_ids, "pid": os.getpid()}), flush=True)

    return serve(args.host, args.port, args.db, allow_remote=args.allow_remote,
                 demo=args.demo, demo_kinds=(DEMO_KINDS if args.demo_kinds is None
                             else tuple(k for k in args.demo_kinds.split(",") if k)),
                 devices=args.devices, zenoh_options=ZenohOptions.from_args(args),
                 on_ready=ready)
