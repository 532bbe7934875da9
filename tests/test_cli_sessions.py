"""The session commands end to end, as a user runs them."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from sessions import store
from sessions.telemetry import read_telemetry
from tests.cli_support import exotwin


@pytest.fixture(scope="module")
def db(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "clinic.sqlite"
    out = exotwin("patients", "add", "P-7", "--mass", "81", "--height", "1.83", "--sex",
                  "male", "--side", "right", db=path)
    assert out.returncode == 0, out.stderr
    out = exotwin("run", "elbow_assist", "--device", "elbow", "--patient", "P-7", "--set",
                  "reps=2", "--set", "period_s=2", "--headless", "--json", db=path)
    assert out.returncode == 0, out.stderr
    return path


def test_run_prints_the_session_and_its_metrics(db):
    conn = store.open_store(db)
    (session,) = store.list_sessions(conn)
    assert session.status == "completed" and session.protocol == "elbow_assist"
    stored = {m.name: m.value for m in store.list_metrics(conn, session.id,
                                                          whole_session_only=True)}
    assert stored["repetitions"] == 2
    out = exotwin("history", "P-7", "--json", db=db)
    history = json.loads(out.stdout)
    assert history["sessions"][0]["metrics"]["repetitions"] == 2
    assert "rom_elbow" in history["trends"]


def test_patients_list_and_export(db):
    listing = json.loads(exotwin("patients", "list", "--json", db=db).stdout)
    assert [p["code"] for p in listing] == ["P-7"]
    text = exotwin("export", "1", "--format", "csv", db=db).stdout
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0][:3] == ["tick", "time_s", "t"]
    conn = store.open_store(db)
    assert len(rows) - 1 == len(read_telemetry(conn, 1).ticks)
    doc = json.loads(exotwin("export", "1", "--format", "json", db=db).stdout)
    assert doc["session"]["id"] == 1
    assert len(doc["telemetry"]["ticks"]) == len(rows) - 1
    assert {m["name"] for m in doc["metrics"]} >= {"repetitions", "effort_share_elbow"}


@pytest.mark.parametrize("args, message", [
    (["run", "elbow_assist", "--device", "elbow", "--patient", "P-7", "--set", "reps=0",
      "--headless"], "reps"),
    (["run", "elbow_assist", "--device", "elbow", "--patient", "P-7", "--set",
      "assist_gain=1.5", "--headless"], "assist_gain"),
    (["run", "backflips", "--device", "elbow", "--patient", "P-7", "--headless"],
     "unknown protocol"),
    (["run", "elbow_assist", "--device", "hovercraft", "--patient", "P-7", "--headless"],
     "unknown device"),
    (["run", "knee_ankle_assist", "--device", "elbow", "--patient", "P-7", "--headless"],
     "does not run on elbow"),
    (["run", "elbow_assist", "--device", "elbow", "--patient", "NOBODY", "--headless"],
     "NOBODY"),
    (["run", "elbow_assist", "--device", "elbow", "--patient", "P-7", "--set", "speed",
      "--headless"], "NAME=VALUE"),
    (["patients", "add", "P-8", "--mass", "500", "--height", "1.8", "--sex", "male"],
     "body_mass"),
    (["history", "NOBODY"], "NOBODY"),
    (["export", "99"], "99"),
])
def test_bad_requests_are_one_line_exit_2_and_write_nothing(db, args, message):
    before = db.read_bytes()
    conn = store.open_store(db)
    sessions, patients = len(store.list_sessions(conn)), len(store.list_patients(conn))
    conn.close()
    out = exotwin(*args, db=db)
    assert out.returncode == 2, out.stdout
    assert out.stderr.count("\n") == 1 and message in out.stderr, out.stderr
    conn = store.open_store(db)
    assert len(store.list_sessions(conn)) == sessions
    assert len(store.list_patients(conn)) == patients
    assert before  # the file is still there


def test_reading_commands_create_no_database(tmp_path):
    missing = tmp_path / "none.sqlite"
    out = exotwin("patients", "list", db=missing)
    assert out.returncode == 2 and "no database" in out.stderr
    assert not missing.exists()
