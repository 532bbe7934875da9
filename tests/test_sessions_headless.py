"""Headless sessions: a process killed mid-session leaves a sound store, and a
session is a pure function of its settings and seed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from sessions import store
from sessions.headless import run_headless
from sessions.telemetry import read_telemetry

sys.path.insert(0, str(Path(__file__).resolve().parent))
import kill_child  # noqa: E402  (the child's session definitions)

CHILD = Path(__file__).resolve().parent / "kill_child.py"
RUN_BEFORE_KILL_S = 2.0


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype="<f8").view(np.uint64)


def snapshot(conn, session_id: int) -> dict:
    telemetry = read_telemetry(conn, session_id)
    return {
        "session": store.get_session(conn, session_id),
        "ticks": telemetry.ticks,
        "channels": telemetry.channels,
        "metrics": [(m.repetition, m.name, m.value, m.unit)
                    for m in store.list_metrics(conn, session_id)],
        "events": [(e.tick, e.kind, e.message) for e in store.list_events(conn, session_id)],
        "commands": store.list_device_commands(conn, session_id),
    }


class Lines:
    """The child's stdout, line by line, read by a thread."""

    def __init__(self, pipe) -> None:
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(pipe,), daemon=True)
        self._thread.start()

    def _read(self, pipe) -> None:
        for raw in iter(pipe.readline, b""):
            self.lines.append(raw.decode().strip())

    def wait_for(self, prefix: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if line.startswith(prefix):
                    return line
            time.sleep(0.01)
        raise AssertionError(f"child never said {prefix!r}; said {self.lines[-5:]}")

    def join(self) -> None:
        self._thread.join(timeout=10)


def test_sigkill_mid_session_aborts_it_and_keeps_the_rest(tmp_path, built_fmus):
    db = tmp_path / "clinic.sqlite"
    child = subprocess.Popen([sys.executable, str(CHILD), str(db)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE)
    try:
        out = Lines(child.stdout)
        done_id = int(out.wait_for("completed ", 120).split()[1])
        watcher = store.open_store(db)  # the child is alive: nothing to recover
        before = snapshot(watcher, done_id)
        assert before["session"].status == "completed" and len(before["ticks"]) > 2000
        live_id = int(out.wait_for("running ", 60).split()[1])
        began = time.monotonic()
        chunks = 0
        while time.monotonic() - began < RUN_BEFORE_KILL_S or chunks < 2:
            chunks = watcher.execute("SELECT count(*) FROM telemetry_chunks WHERE session_id = ?",
                                     (live_id,)).fetchone()[0]
            assert time.monotonic() - began < 60, "the live session wrote no telemetry"
            assert child.poll() is None, child.stderr.read().decode()
            time.sleep(0.05)
        assert store.get_session(watcher, live_id).status == "running"
        os.kill(child.pid, signal.SIGKILL)
        assert child.wait(timeout=30) == -signal.SIGKILL  # reaped: its owner is gone
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    out.join()
    reported = [int(line.split()[1]) for line in out.lines if line.startswith("a ")]
    assert "finished" not in out.lines and reported
    last_reported = reported[-1]
    watcher.close()

    conn = store.open_store(db)  # recovers the orphaned session
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    live = store.get_session(conn, live_id)
    assert live.status == "aborted"
    (aborted,) = [e for e in store.list_events(conn, live_id) if e.kind == "aborted"]
    telemetry = read_telemetry(conn, live_id)
    kept = int(telemetry.ticks[-1])
    assert aborted.details["last_tick"] == kept and "no longer running" in aborted.message
    # whole 1 s chunks, contiguous from the first sample; at most the last second lost
    np.testing.assert_array_equal(telemetry.ticks, np.arange(1, kept + 1))
    assert kept % 1000 == 0
    assert last_reported - 1000 < kept <= last_reported + kill_child.REPORT_EVERY
    assert kept >= 1000 * RUN_BEFORE_KILL_S  # it ran for a while (~20× real time)

    # the earlier session is untouched, bit for bit
    after = snapshot(conn, done_id)
    assert after["session"] == before["session"]
    np.testing.assert_array_equal(after["ticks"], before["ticks"])
    assert after["channels"].keys() == before["channels"].keys()
    for name, values in before["channels"].items():
        assert np.array_equal(bits(after["channels"][name]), bits(values)), name
    for key in ("metrics", "events", "commands"):
        assert after[key] == before[key], key

    # and what survived of the killed one is exactly what the session computes
    kind, protocol, settings, seed = kill_child.LONG
    again = run_headless(conn, kind, protocol, kill_child.PATIENT["code"], settings, seed=seed,
                         max_duration_s=kept / 1000)
    replayed = read_telemetry(conn, again.session_id)
    assert len(replayed.ticks) >= kept
    for name, values in telemetry.channels.items():
        assert np.array_equal(bits(replayed.channels[name][:kept]), bits(values)), name


CASES = {
    "isometric": ("elbow", {"reps": 1, "hold_s": 1.0, "rest_s": 0.5}),
    "isotonic": ("knee_ankle", {"reps": 1}),
    "isokinetic": ("elbow", {"reps": 1, "rest_s": 0.0}),
    "sit_to_stand": ("sit_to_stand", {"reps": 1, "erect_s": 0.5, "rest_s": 0.5}),
}


@pytest.mark.parametrize("protocol", list(CASES))
def test_a_session_is_a_function_of_its_seed(tmp_path, built_fmus, protocol):
    kind, settings = CASES[protocol]
    conn = store.open_store(tmp_path / "clinic.sqlite")
    store.add_patient(conn, "DET-1", body_mass_kg=70.0, height_m=1.75, sex="male")
    runs = [snapshot(conn, run_headless(conn, kind, protocol, "DET-1", settings,
                                        seed=seed).session_id) for seed in (4, 4, 5)]
    first, same, other = runs
    assert first["session"].status == same["session"].status == "completed"
    np.testing.assert_array_equal(first["ticks"], same["ticks"])
    for name, values in first["channels"].items():
        assert np.array_equal(bits(same["channels"][name]), bits(values)), name
    assert same["metrics"] == first["metrics"] and same["events"] == first["events"]
    # another seed: other motor noise in the patient, so other torques and motion
    differ = [name for name, values in first["channels"].items()
              if len(other["channels"][name]) != len(values)
              or not np.array_equal(bits(other["channels"][name]), bits(values))]
    joints = [c.removesuffix("_human_torque") for c in first["channels"]
              if c.endswith("_human_torque")]
    assert {f"{j}_human_torque" for j in joints} <= set(differ)
    assert {f"{j}_angle" for j in joints} <= set(differ)
    assert first["metrics"] != other["metrics"]
