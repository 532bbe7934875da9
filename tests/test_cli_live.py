"""`exotwin run PROTOCOL --device-id ID`: a live session from the command line on a real
Zenoh device process (the outside emulator), with its exit code, stderr progress, Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

from server.transport import free_tcp_port, tcp_endpoint
from sessions import store
from tests.cli_support import REPO, assert_refused, exotwin
from tests.support import wait_until

EMULATOR = str(REPO / "tests" / "external_device_emulator.py")
ONE_REP = ("--set", "reps=1", "--set", "period_s=3", "--set", "rest_s=0")


def _device(spawn, device_id: str) -> str:
    endpoint = tcp_endpoint(free_tcp_port())
    child = spawn(EMULATOR, "--id", device_id, "--kind", "elbow", "--simulated", "no",
                  "--listen", endpoint, "--duration", "90")
    child.expect("READY")
    return endpoint


def _patient(db: Path) -> None:
    out = exotwin("patients", "add", "P-9", "--mass", "70", "--height", "1.75", "--sex",
                  "male", db=db)
    assert out.returncode == 0, out.stderr


def test_a_live_run_completes_with_exit_0_and_plain_progress_lines(spawn, tmp_path):
    db = tmp_path / "clinic.sqlite"
    _patient(db)
    endpoint = _device(spawn, "el-cli")
    out = exotwin("run", "elbow_assist", "--device-id", "el-cli", "--zenoh-connect", endpoint,
                  "--patient", "P-9", *ONE_REP, "--json", db=db)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["status"] == "completed" and doc["repetitions"] == 1
    assert doc["metrics"]["repetitions"]["value"] == 1.0
    assert "\r" not in out.stderr  # not a terminal: plain lines, no redrawn bar
    assert "repetition 1/1, phase sweep" in out.stderr
    assert any(e["type"] == "notice" for e in doc["events"])  # the emulator's parameters
    conn = store.open_for_reading(db)
    session = store.get_session(conn, doc["session"])
    conn.close()
    assert (session.status, session.device_id) == ("completed", "el-cli")


def test_ctrl_c_stops_the_live_session_and_the_exit_code_says_so(spawn, tmp_path):
    db = tmp_path / "clinic.sqlite"
    _patient(db)
    endpoint = _device(spawn, "el-cli-int")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "run", "elbow_assist", "--device-id",
         "el-cli-int", "--zenoh-connect", endpoint, "--patient", "P-9", "--set", "reps=5",
         "--json", "--db", str(db)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    try:
        wait_until(lambda: any("phase sweep" in line for line in lines), 30,
                   "the first repetition")
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)  # stderr is the reader's alone (communicate would race it)
        stdout = proc.stdout.read()  # type: ignore[union-attr]
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(5)
    assert proc.returncode == 3, "".join(lines)
    doc = json.loads(stdout)
    assert doc["status"] == "stopped" and doc["repetitions"] < 5
    assert any("Ctrl-C" in line for line in lines)
    conn = store.open_for_reading(db)
    session = store.get_session(conn, doc["session"])
    events = store.list_events(conn, doc["session"])
    conn.close()
    assert session.status == "stopped" and session.ended_at is not None
    assert events[-1].kind == "finished"


def test_a_live_run_on_a_device_nobody_runs_is_refused(tmp_path):
    db = tmp_path / "clinic.sqlite"
    _patient(db)
    endpoint = tcp_endpoint(free_tcp_port())
    out = exotwin("run", "elbow_assist", "--device-id", "el-nobody", "--zenoh-listen",
                  endpoint, "--patient", "P-9", "--wait", "1", db=db)
    assert_refused(out, "el-nobody", "did not answer")
