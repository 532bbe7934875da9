"""`exotwin serve` ports, tokens and signals, run for real as a subprocess on a temporary store: a
bad or taken port, or an unusable token, is a one-line error with exit code 2 that names
it, and leaves no database behind; only `--port 0` picks a free port; SIGTERM and SIGINT
stop the server, also while it is still starting its demo device."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
from collections.abc import Iterator, Sequence
from pathlib import Path

import pytest

from tests.cli_support import assert_refused, exotwin, make_clinic, store_state
from tests.support import ServeProcess, wait_until


def refused(tmp_path: Path, *args: str) -> str:
    """Run a serve that must be refused; return its one-line message."""
    done = exotwin("serve", *args, db=tmp_path / "exotwin.sqlite")
    assert done.returncode == 2, (done.stdout, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("exotwin: error: "), done.stderr
    assert "exotwin console" not in done.stdout  # it never served
    assert sorted(p.name for p in tmp_path.iterdir()) == [], "a refused serve wrote files"
    return lines[0]


@pytest.mark.parametrize("port", ["99999", "-1"])
def test_a_port_out_of_range_is_refused(tmp_path, port):
    assert f"--port {port}: not a TCP port" in refused(tmp_path, "--port", port)


def test_a_taken_port_is_refused_not_moved(tmp_path):
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        message = refused(tmp_path, "--port", str(port))
    assert f"port {port} on 127.0.0.1 is already in use" in message
    assert "--port 0" in message  # says how to get any free port


def test_a_refused_serve_leaves_an_existing_store_unchanged(tmp_path):
    db = make_clinic(tmp_path / "clinic.sqlite")
    before, files = store_state(db), sorted(p.name for p in tmp_path.iterdir())
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        done = exotwin("serve", "--port", str(port), db=db)
    assert_refused(done, f"port {port} on 127.0.0.1 is already in use")
    assert store_state(db) == before and before.integrity == "ok"
    assert sorted(p.name for p in tmp_path.iterdir()) == files  # no credentials folder either


@pytest.mark.parametrize("args, says", [
    (("--token", "short"), "--token: an access token needs at least 16 characters"),
    (("--token", "x" * 20 + "/?"), "--token: an access token may hold only"),
    (("--token-file", "/nonexistent/token"), "--token-file /nonexistent/token: cannot read"),
])
def test_an_unusable_token_is_refused(tmp_path, args, says):
    assert says in refused(tmp_path, "--port", "0", *args)


def test_a_host_beyond_loopback_without_the_flag_is_refused(tmp_path):
    assert "--allow-remote" in refused(tmp_path, "--host", "0.0.0.0", "--port", "0")


# --------------------------------------------------------------------------- stopping


@pytest.fixture
def start(tmp_path) -> Iterator:
    """Start `exotwin serve` (ServeProcess); kill it at the end whatever the test did."""
    started: list[ServeProcess] = []

    def run(kinds: Sequence[str], *extra: str) -> ServeProcess:
        started.append(ServeProcess(tmp_path, kinds, extra=extra))
        return started[-1]

    yield run
    for serve in started:
        if serve.proc.poll() is None:
            serve.proc.kill()
            serve.proc.wait(10)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_sigint_stop_a_running_server(start, sig):
    serve = start([], "--no-demo")
    wait_until(serve.url, 60, "the console")
    port = serve.events("ready")[0]["port"]
    assert port != 0  # --port 0: a free port, the real one reported
    serve.proc.send_signal(sig)
    assert serve.proc.wait(30) == 0, serve.log.read_text()
    assert "Traceback" not in serve.log.read_text()
    with pytest.raises(OSError):  # the port is released
        socket.create_connection(("127.0.0.1", port), timeout=5).close()


def device_processes(pid: int) -> list[int]:
    """The children of `pid` that are `exotwin device` processes (others come and go:
    libraries run helper programs while they load)."""
    path = Path(f"/proc/{pid}/task/{pid}/children")
    found = []
    for child in path.read_text().split() if path.exists() else ():
        with contextlib.suppress(OSError):
            if b"device\0--sim" in Path(f"/proc/{child}/cmdline").read_bytes():
                found.append(int(child))
    return found


def test_sigterm_stops_a_server_that_is_still_starting(start, built_fmus):
    """The demo device's process is frozen (SIGSTOP) as soon as it exists, so it never
    reports a state and stays 'starting'; SIGTERM must end the server anyway, cleanly, and
    the device must not outlive it (the server stops it, or, if the signal came while the
    process was being launched, its lifeline, the server's end of its stdin, is gone)."""
    serve = start(["elbow"])
    proc, log = serve.proc, serve.log
    device = wait_until(lambda: device_processes(proc.pid), 60, "the demo device's process")[0]
    os.kill(device, signal.SIGSTOP)
    try:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 0, log.read_text()
        assert "Traceback" not in log.read_text()
        with contextlib.suppress(ProcessLookupError):
            os.kill(device, signal.SIGCONT)
        wait_until(lambda: not alive(device), 60, "the device process to end")
    finally:
        if alive(device):
            os.kill(device, signal.SIGKILL)


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"
