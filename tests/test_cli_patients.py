"""One patient per identifier on the command line (issue 13): `--patient X` is always the
code X, an id is `#3` or `--patient-id 3`; codes are plain characters, unique without regard
to case; what `patients list` prints cannot drive the terminal."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from cli_support import assert_refused, exotwin, store_state

from sessions import store

ADD = ["--mass", "60", "--height", "1.6", "--sex", "female"]
ISOMETRIC = ["run", "isometric", "--device", "elbow", "--headless", "--json"]


@pytest.fixture(scope="module")
def clinic(tmp_path_factory) -> Path:
    """DEMO-01 is id 1 (with session 1); the patient coded "1" is id 2."""
    db = tmp_path_factory.mktemp("patients") / "clinic.sqlite"
    first = exotwin(*ISOMETRIC, "--demo-patient", db=db)
    assert first.returncode == 0, first.stderr
    added = exotwin("patients", "add", "1", *ADD, db=db)
    assert added.returncode == 0 and added.stdout.strip() == "2", added.stderr
    return db


def _patient_of_session(db: Path, session_id: int) -> store.Patient:
    conn = store.open_for_reading(db)
    try:
        return store.get_patient(conn, store.get_session(conn, session_id).patient_id)
    finally:
        conn.close()


def test_patient_1_is_the_patient_coded_1_not_id_1(clinic):
    """The issue's case: after `patients add 1`, `run --patient 1` records the session for
    the patient coded "1", not for DEMO-01 (id 1)."""
    demo_sessions = _sessions_of(clinic, 1)
    out = exotwin("run", "isometric", "--device", "elbow", "--patient", "1", "--headless",
                  "--json", db=clinic)
    assert out.returncode == 0, out.stderr
    patient = _patient_of_session(clinic, json.loads(out.stdout)["session"])
    assert (patient.code, patient.id) == ("1", 2)
    assert _sessions_of(clinic, 1) == demo_sessions  # nothing recorded against DEMO-01
    assert store_state(clinic).integrity == "ok"


def _sessions_of(db: Path, patient_id: int) -> list[int]:
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as conn:
        return [r[0] for r in conn.execute(
            "SELECT id FROM sessions WHERE patient_id = ? ORDER BY id", (patient_id,))]


@pytest.mark.parametrize("who", [["--patient", "#1"], ["--patient-id", "1"],
                                 ["--patient", "demo-01"]])
def test_an_id_is_addressed_as_hash_or_patient_id(clinic, who):
    out = exotwin(*ISOMETRIC, *who, db=clinic)
    assert out.returncode == 0, out.stderr
    patient = _patient_of_session(clinic, json.loads(out.stdout)["session"])
    assert (patient.code, patient.id) == ("DEMO-01", 1)


@pytest.mark.parametrize("who, code", [
    (["1"], "1"), (["#1"], "DEMO-01"), (["--patient-id", "2"], "1"), (["DEMO-01"], "DEMO-01"),
])
def test_history_takes_the_same_identifiers(clinic, who, code):
    out = exotwin("history", *who, "--json", db=clinic)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["patient"]["code"] == code


@pytest.mark.parametrize("args, message", [
    (["patients", "add", "P\x1b[31mRED", *ADD], r"'P\x1b[31mRED'"),
    (["patients", "add", "P\u202e1", *ADD], r"'P\u202e1'"),
    (["patients", "add", "P1\nP2", *ADD], "patient code must be 1 to 32 of"),
    (["patients", "add", "x" * 10_000, *ADD], "(10000 characters)"),
    (["patients", "add", "#7", *ADD], "A-Z a-z 0-9 . _ -"),
    (["patients", "add", "demo-01", *ADD], "'demo-01' already exists as 'DEMO-01'"),
    (["patients", "add", "P-2", *ADD, "--name", "Ann\x1b]0;owned\x07"], "display_name"),
    (["patients", "add", "P-2", *ADD, "--name", "Ann\u202eenoj"], "display_name"),
    (["run", "isometric", "--device", "elbow", "--patient", "#one", "--headless"], "#ID"),
    (["run", "isometric", "--device", "elbow", "--patient", "#9", "--headless"],
     "unknown patient id 9"),
    (["run", "isometric", "--device", "elbow", "--patient", "9", "--headless"],
     "unknown patient code '9'"),
    (["history", "#0x1"], "#ID"),
    (["history"], "say which patient"),
])
def test_bad_identifiers_are_refused_and_change_nothing(clinic, args, message):
    before = store_state(clinic)
    out = exotwin(*args, db=clinic)
    assert_refused(out, message)
    assert "\x1b" not in out.stderr and "\u202e" not in out.stderr
    assert store_state(clinic) == before and before.integrity == "ok"


def test_patients_list_marks_ids_and_escapes_codes_stored_before_validation(clinic, tmp_path):
    db = tmp_path / "old.sqlite"
    db.write_bytes(clinic.read_bytes())
    raw = sqlite3.connect(db)
    raw.execute("INSERT INTO patients (code, body_mass_kg, height_m, sex, affected_side,"
                " created_at) VALUES ('OLD\x1b[2J\u202e', 70, 1.7, 'male', 'none',"
                " '2024-01-01T00:00:00+00:00')")
    raw.commit()
    raw.close()
    out = exotwin("patients", "list", db=db)
    assert out.returncode == 0, out.stderr
    assert "\x1b" not in out.stdout and "\u202e" not in out.stdout
    assert "OLD\\x1b[2J\\u202e" in out.stdout
    rows = {line.split()[0]: line.split()[1] for line in out.stdout.splitlines()}
    assert rows["#1"] == "DEMO-01" and rows["#2"] == "1"
