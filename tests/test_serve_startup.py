"""`exotwin serve` comes up whatever its demo devices do: on a machine loaded by
CPU-burning processes, and when a device cannot start (its FMU is missing), which the
page and the log then show with the device's stderr.

The server is the real command (`python -m server.cli serve`) on loopback with a port of
its own choosing and a temporary store; every wait is on a condition (a line in its
output, an answer from the console), never on a fixed sleep.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import threading
import urllib.request
from collections.abc import Iterator

import pytest
import viser
from websockets.sync.client import connect

from server.device_launch import LaunchState
from tests.support import ServeProcess, processes_naming, wait_until
from tests.viser_wire import WireClient, open_socket

KINDS = ("elbow", "knee_ankle", "sit_to_stand")


@pytest.fixture
def burners() -> Iterator[list[subprocess.Popen]]:
    """Two CPU-bound processes per core, killed whatever happens."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
             for _ in range(2 * (os.cpu_count() or 2))]
    try:
        yield procs
    finally:
        for proc in procs:
            proc.kill()
        for proc in procs:
            proc.wait(10)


def _console_answers(url: str) -> None:
    """The page's HTML over HTTP, and the GUI state over viser's websocket (the URL carries
    the access token; the page is reached through the cookie it leaves, as in a browser)."""
    browser = urllib.request.build_opener(urllib.request.HTTPCookieProcessor())
    with browser.open(url, timeout=30) as response:
        assert response.status == 200 and b"<html" in response.read().lower()
    ws_url = url.replace("http://", "ws://", 1)
    with connect(ws_url, subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
                 open_timeout=30, max_size=None) as ws:
        assert ws.recv(timeout=30)  # the first message of the GUI state


def test_the_console_comes_up_on_a_loaded_machine(tmp_path, built_fmus, burners):
    serve = ServeProcess(tmp_path, KINDS)
    try:
        url = wait_until(serve.url, 300, "the console's ready line", poll_s=0.1)
        assert url.startswith("http://127.0.0.1:")
        _console_answers(url)
        assert "failed" not in serve.device_states().values(), serve.log.read_text()
        for proc in burners:  # the load goes; the slow devices then stream
            proc.kill()
        wait_until(lambda: len(serve.device_states()) == len(KINDS), 300,
                   "every demo device to report", poll_s=0.1)
        assert set(serve.device_states().values()) == {"ready"}, serve.log.read_text()
    finally:
        code = serve.stop()
    assert code == 0, serve.log.read_text()[-3000:]
    assert "Traceback" not in serve.log.read_text()


def test_a_device_that_cannot_start_is_reported_not_a_traceback(tmp_path, built_fmus):
    """No FMUs where the devices look for them: each device process exits with its
    one-line error, which serve reports; the console stays up and serve stops cleanly."""
    empty = tmp_path / "no-fmus"
    empty.mkdir()
    serve = ServeProcess(tmp_path, KINDS, env={"EXOTWIN_FMU_DIR": str(empty)})
    try:
        url = wait_until(serve.url, 300, "the console's ready line", poll_s=0.1)
        _console_answers(url)
        wait_until(lambda: len(serve.device_states()) == len(KINDS), 300,
                   "every demo device to report", poll_s=0.1)
        failures = serve.events("device")
        assert {f["state"] for f in failures} == {"failed"}
        for failure in failures:
            assert "exited with code 2" in failure["reason"]
            assert "is not built" in failure["stderr"]  # the device's own words
        _console_answers(url)  # still serving
    finally:
        code = serve.stop()
    text = serve.log.read_text()
    assert code == 0, text[-3000:]
    assert "Traceback" not in text
    assert text.count("failed: it exited with code 2; its stderr:") == len(KINDS)  # the log


def test_the_page_shows_a_failed_device_with_its_stderr(tmp_path, built_fmus, monkeypatch,
                                                        caplog):
    """The same failure as the console's Device tab, status line and events show it."""
    from server.serve import Served, serve

    empty = tmp_path / "no-fmus"
    empty.mkdir()
    monkeypatch.setenv("EXOTWIN_FMU_DIR", str(empty))  # inherited by the device process
    stop = threading.Event()
    served: list[Served] = []
    thread = threading.Thread(target=serve, kwargs=dict(
        port=0, db=str(tmp_path / "exotwin.sqlite"), demo_kinds=("elbow",), stop=stop,
        on_ready=served.append))
    caplog.set_level(logging.WARNING, logger="server.demo_devices")
    thread.start()
    try:
        s = wait_until(lambda: served, 120, "the console")[0]
        (device_id,) = s.device_ids
        assert s.simulators is not None
        assert s.simulators.wait(device_id).state is LaunchState.FAILED
        # what a browser receives: the page is each browser's own since per-browser state
        browser = WireClient(open_socket(s.port, path=f"/?token={s.token}",
                                         headers={"Origin": f"http://127.0.0.1:{s.port}"}))
        try:
            browser.report_camera()
            table = browser.receive_until(
                lambda: next((c for c in browser.contents() if "exited with code 2" in c),
                             None), 60, "the failure in the device table")
            assert device_id in table and "is not built" in table
            browser.receive_until(
                lambda: f"{device_id} (elbow assist): failed" in browser.text(), 30,
                "the status line")
            # the events name the failure too (the Events tab lists them)
            assert browser.text().count("is not built") >= 2
        finally:
            browser.close()
    finally:
        stop.set()
        thread.join(60)
    assert not thread.is_alive()
    assert any(device_id in r.getMessage() and "is not built" in r.getMessage()
               for r in caplog.records)


def test_a_device_that_never_streams_is_stopped_and_reported(tmp_path, built_fmus,
                                                            transports):
    """A device process that runs but is never heard (here: it connects to a port nobody
    listens on) fails after the start timeout, and its process is stopped."""
    from server.demo_devices import SimulatorProcesses
    from server.directory_bridge import DirectoryBridge
    from server.session_manager import SessionManager
    from server.transport import free_tcp_port, tcp_endpoint, zenoh_config

    manager = SessionManager(str(tmp_path / "exotwin.sqlite")).start()
    bridge = DirectoryBridge(manager)
    bridge.open(transports(zenoh_config(listen=[tcp_endpoint(free_tcp_port())])))
    reports = []
    simulators = SimulatorProcesses(tcp_endpoint(free_tcp_port()), bridge,
                                    start_timeout_s=5.0, on_change=reports.append)
    try:
        simulators.launch("elbow", "el-unheard")
        launch = simulators.wait("el-unheard")
        assert launch.state is LaunchState.FAILED
        assert launch.reason == "it sent no telemetry within 5 s"
        # observers are told right after waiters wake: wait for the report, not race it
        wait_until(lambda: reports == [launch], 30, "the failure reported to the console")
        assert processes_naming("el-unheard") == []  # stopped, not left running
    finally:
        simulators.close()
        bridge.close()
        manager.close()
