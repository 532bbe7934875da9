"""`exotwin serve`: the console, the session manager and the demo devices, in one command.

    Zenoh peer (loopback, no multicast) ◀── device_host processes (one simulated device per kind)
        └─ DeviceDirectory ─ DirectoryBridge ─▶ SessionManager (session thread, SQLite)
                                                    └─▶ Console (viser, 127.0.0.1:8080)

The console's port is bound first, so a bad or taken port is refused before anything is
written; only `port=0` picks a free one. Every request to it passes the access gate
(server/console_access.py, server/console_gate.py): the token printed in the URL, the
Host allow-list and the Origin check. Serving beyond loopback needs `allow_remote` and
prints a warning. Ctrl-C or SIGTERM stops it cleanly, also while it is still starting:
running sessions end as 'stopped' with their telemetry and metrics, the device processes
withdraw from the network, nothing that completed is touched; a second signal ends the
process at once.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import viser
import zenoh

from fmus.devices import DEVICES, device
from server.config import ZenohOptions, db_path
from server.console_access import AccessPolicy, checked_token, new_token, read_token_file
from server.console_gate import Routes, bind_listener, start_gated_viser
from server.demo_devices import SimulatorProcesses
from server.device_launch import DeviceLaunch, LaunchState
from server.directory_bridge import DirectoryBridge
from server.errors import UsageError, user_input
from server.live_devices import LocalDevice
from server.protocol import new_opaque_id
from server.session_manager import SessionManager
from server.transport import (
    ZenohTransport,
    free_tcp_port,
    is_loopback_endpoint,
    listen_endpoints,
    session_mode,
    tcp_endpoint,
)
from server.zenoh_credentials import (
    credentials_folder_for,
    ensure_credentials,
    require_credentials,
)
from sessions.demo_patient import ensure_demo_patient
from twin.console import Console

log = logging.getLogger(__name__)

DEMO_KINDS = tuple(d.kind for d in DEVICES.values() if d.demo)
REMOTE_WARNING = (
    "WARNING: the console is served on {host}, beyond this machine, over plain HTTP: the "
    "access token and the patient data cross the network unencrypted, and anyone holding "
    "the token drives the devices. Put a TLS reverse proxy in front (docs/console.md)."
)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


# --------------------------------------------------------------------------- serve


@dataclass
class Served:
    """What a running `serve` consists of (passed to `on_ready`)."""

    url: str  # with the access token: the address to open
    port: int
    zenoh_endpoints: list[str]
    manager: SessionManager
    console: Console
    viser_server: viser.ViserServer
    device_ids: dict[str, str]  # demo device id → kind (processes: maybe still starting)
    simulators: SimulatorProcesses | None  # the demo device processes, if any
    token: str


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
    on_device: Callable[[DeviceLaunch], None] | None = None,
    token: str | None = None,
    allow_hosts: Sequence[str] = (),
) -> int:
    """Run the console until `stop` is set (or SIGINT/SIGTERM in the main thread).

    host/port: where the console listens; a taken or invalid port is an error (UsageError),
    port 0 picks a free one (the real one is printed and passed to `on_ready`). db: the
    SQLite store (default $EXOTWIN_DB, else exotwin.sqlite). allow_remote: permit a
    non-loopback host or Zenoh endpoint. token: the console's access token (default: a new
    random one); allow_hosts: names besides loopback the console may be reached under (the
    Host header). demo: start one simulated device per kind in `demo_kinds` and create the
    demo patient if missing; `devices` says whether they run as device_host processes over
    Zenoh (the real path) or as threads in this process. zenoh_options: the Zenoh options (a
    config file, endpoints for devices elsewhere, e.g. a router); a peer listens on a free
    loopback port unless given one, and that is where the demo device processes connect.

    The console comes up without waiting for the demo device processes: each shows as
    starting until it streams; one that fails is reported on the page and in the log with
    its stderr, and `on_device` hears of each that becomes ready or fails.
    """
    if not is_loopback(host) and not allow_remote:
        raise UsageError(f"serving on {host!r} exposes the console beyond this machine; pass "
                         "--allow-remote (allow_remote=True) to do so deliberately")
    for kind in demo_kinds:
        with user_input():  # an unknown kind fails before anything starts
            device(kind)
    db = str(db_path(db))
    zenoh_options = zenoh_options or ZenohOptions()
    zenoh_conf = zenoh_options.config(allow_remote=allow_remote)
    local_endpoint = _local_endpoint(zenoh_conf, needed=demo and devices == "process")
    listen = listen_endpoints(zenoh_conf)
    with user_input():
        listener = bind_listener(host, port)  # before anything is written
    try:
        with user_input():
            policy = AccessPolicy.create(new_token() if token is None else token,
                                         listener.getsockname()[1], allow_remote=allow_remote,
                                         extra_hosts=allow_hosts)
    except UsageError:
        listener.close()
        raise
    stop = stop or threading.Event()
    starting = threading.Event()
    starting.set()
    restore_signals = _install_signal_handlers(stop, starting)
    manager = transport = viser_server = console = simulators = bridge = None
    try:
        manager = SessionManager(db).start()
        if demo:
            manager.call(ensure_demo_patient)
        # the ids first: each demo device gets its own login and access rules
        device_ids = {new_opaque_id(device(kind).id_prefix): kind
                      for kind in (demo_kinds if demo else ())}
        device_config = None
        if zenoh_options.config_file is None:  # ours: the default is authenticated
            credentials = ensure_credentials(
                credentials_folder_for(Path(db)),
                demo=device_ids if devices == "process" else ())
            require_credentials(zenoh_conf, credentials)
            device_config = credentials.device_config
        transport = ZenohTransport.open(zenoh_conf)
        bridge = DirectoryBridge(manager)
        bridge.open(transport)
        if demo and devices == "process":
            simulators = SimulatorProcesses(str(local_endpoint), bridge,
                                            zenoh_config_for=device_config,
                                            on_change=_reporter(manager, on_device))
            bridge.relaunch = simulators.relaunch
            for device_id, kind in device_ids.items():
                simulators.launch(kind, device_id)
        else:
            for device_id, kind in device_ids.items():
                manager.add_device(LocalDevice(kind, device_id))
        routes = Routes()  # the console's own pages beside viser's (the patient screen)
        viser_server = start_gated_viser(listener, policy, "exotwin", routes)
        real_port = viser_server.get_port()
        if not is_loopback(host):
            print(REMOTE_WARNING.format(host=host), file=sys.stderr, flush=True)
        console = Console(viser_server, manager,
                          launches=simulators.launches if simulators else None,
                          routes=routes).start()
        where = "127.0.0.1" if host in ("0.0.0.0", "::") else host
        url = f"http://{where}:{real_port}/?token={policy.token}"
        print(f"exotwin console: {url}  (devices: {len(device_ids)}, store: {db})", flush=True)
        if on_ready is not None:
            on_ready(Served(url, real_port, listen, manager, console, viser_server,
                            device_ids, simulators, policy.token))
        starting.clear()
        while not stop.wait(0.2):
            pass
    except _StoppedWhileStarting:
        pass
    finally:
        starting.clear()
        # The order matters: sessions end (and record) while the devices still answer.
        if console is not None:
            console.close()
        if manager is not None:
            manager.close()
        if simulators is not None:
            simulators.close()
        if bridge is not None:
            bridge.close()
        if transport is not None:
            transport.close()
        if viser_server is not None:
            viser_server.stop()
        else:
            listener.close()
        restore_signals()
    return 0


def _reporter(manager: SessionManager, on_device: Callable[[DeviceLaunch], None] | None
              ) -> Callable[[DeviceLaunch], None]:
    """A demo device's news for the page (a notice) and for the caller."""
    def report(launch: DeviceLaunch) -> None:
        if launch.state is LaunchState.FAILED:
            last = launch.stderr.splitlines()[-1:] or ["(nothing on stderr)"]
            manager.notify_device(launch.device_id, f"failed: {launch.reason}: "
                                  f"{last[0]}")
        if on_device is not None:
            on_device(launch)

    return report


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


class _StoppedWhileStarting(BaseException):
    """SIGINT/SIGTERM arrived before the console was up: unwind whatever start-up step
    was waiting (the store, Zenoh, viser) instead of finishing it first."""


def _install_signal_handlers(stop: threading.Event,
                             starting: threading.Event) -> Callable[[], None]:
    """SIGINT and SIGTERM set `stop`; during start-up they also interrupt it. After the
    first signal the default handlers are back, so a second one ends the process at once
    whatever the shutdown is waiting for. Returns the function that restores the previous
    handlers."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.getsignal(sig) for sig in signals}

    def on_signal(_signum: int, _frame: object) -> None:
        stop.set()
        for sig in signals:
            signal.signal(sig, signal.SIG_DFL)
        if starting.is_set():
            starting.clear()
            raise _StoppedWhileStarting

    for sig in signals:
        signal.signal(sig, on_signal)

    def restore() -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

    return restore


# --------------------------------------------------------------------------- command line


def serve_command(args: argparse.Namespace) -> int:
    def ready(served: Served) -> None:
        print(json.dumps({"event": "ready", "url": served.url, "port": served.port,
                          "devices": served.device_ids, "pid": os.getpid()}), flush=True)

    def device_news(launch: DeviceLaunch) -> None:
        print(json.dumps({"event": "device", "device_id": launch.device_id,
                          "kind": launch.kind, "state": launch.state.value,
                          "reason": launch.reason, "stderr": launch.stderr}), flush=True)

    return serve(args.host, args.port, args.db, allow_remote=args.allow_remote,
                 demo=args.demo, demo_kinds=(DEMO_KINDS if args.demo_kinds is None
                             else tuple(k for k in args.demo_kinds.split(",") if k)),
                 devices=args.devices, zenoh_options=ZenohOptions.from_args(args),
                 on_ready=ready, on_device=device_news, token=console_token(args),
                 allow_hosts=args.allow_host)


def console_token(args: argparse.Namespace) -> str | None:
    """--token, or the first line of --token-file; None: a new random one."""
    with user_input():
        if args.token_file is not None:
            return read_token_file(args.token_file)
        return None if args.token is None else checked_token(args.token)
