"""A patient's protocol plans: saved settings that their next session starts from."""

from __future__ import annotations

import json

from sessions import store
from tests.cli_support import exotwin


def _patient_with_a_plan(db, code: str) -> str:
    """A patient whose elbow_assist plan on the elbow is 1 repetition of 2.5 s; what
    `plan save` said."""
    assert exotwin("patients", "add", code, "--mass", "70", "--height", "1.7", "--sex",
                   "female", db=db).returncode == 0
    saved = exotwin("plan", "save", code, "elbow_assist", "--device", "elbow", "--set",
                    "reps=1", "--set", "period_s=2.5", db=db)
    assert saved.returncode == 0, saved.stderr
    return saved.stdout


def _recorded_settings(db) -> dict:
    """The settings the store's one session ran with."""
    conn = store.open_for_reading(db)
    (session,) = store.list_sessions(conn)
    assert session.status == "completed", session
    return {n: p.value for n, p in store.get_protocol_parameters(conn, session.id).items()}


def test_the_next_session_starts_from_the_patient_s_plan(tmp_path):
    db = tmp_path / "clinic.sqlite"
    saved = _patient_with_a_plan(db, "PLAN-1")
    assert "elbow_assist on elbow, period_s=2.5, reps=1" in saved
    plans = json.loads(exotwin("plan", "show", "PLAN-1", "--json", db=db).stdout)
    assert [(p["protocol"], p["kind"], p["settings"]) for p in plans] == [
        ("elbow_assist", "elbow", {"reps": 1, "period_s": 2.5})]
    # --set on top of the plan
    run = exotwin("run", "elbow_assist", "--device", "elbow", "--patient", "PLAN-1", "--set",
                  "rest_s=0.5", "--headless", db=db)
    assert run.returncode == 0, run.stderr
    assert "settings from the patient's plan" in run.stderr
    recorded = _recorded_settings(db)
    assert (recorded["reps"], recorded["period_s"], recorded["rest_s"]) == (1, 2.5, 0.5)


def test_a_bad_plan_is_refused_in_one_line_and_nothing_is_saved(tmp_path):
    db = tmp_path / "clinic.sqlite"
    exotwin("patients", "add", "PLAN-2", "--mass", "70", "--height", "1.7", "--sex", "male",
            db=db)
    for args, expected in (
            (["elbow_assist", "--device", "elbow", "--set", "reps=0"], "reps"),
            (["elbow_assist", "--device", "elbow", "--set", "speed=9"], "unknown parameter"),
            (["sit_to_stand", "--device", "elbow"], "does not run on elbow"),
            (["no_such_protocol", "--device", "elbow"], "unknown protocol")):
        result = exotwin("plan", "save", "PLAN-2", *args, db=db)
        assert result.returncode != 0 and expected in result.stderr, (args, result.stderr)
        assert len(result.stderr.strip().splitlines()) == 1
    assert exotwin("plan", "show", "PLAN-2", db=db).stdout == ""


def test_a_live_session_starts_from_the_plan_for_its_device_s_kind(tmp_path, built_fmus,
                                                                   spawn):
    """`exotwin run --device-id`: the device's kind is known once it answers over Zenoh,
    and the patient's plan for that kind is the session's settings, --set on top."""
    from server.transport import free_tcp_port, tcp_endpoint

    db = tmp_path / "clinic.sqlite"
    _patient_with_a_plan(db, "PLAN-3")
    endpoint = tcp_endpoint(free_tcp_port())
    device = spawn("-m", "server.cli", "device", "--sim", "elbow", "--id", "el-plan",
                   "--zenoh-listen", endpoint, "--duration", "300", "--stop-on-stdin-eof")
    device.expect_event("ready", 60)
    run = exotwin("run", "elbow_assist", "--device-id", "el-plan", "--zenoh-connect", endpoint,
                  "--patient", "PLAN-3", "--set", "rest_s=0.5", "--json", db=db)
    assert run.returncode == 0, run.stderr
    assert "settings from the patient's plan" in run.stderr
    recorded = _recorded_settings(db)
    assert (recorded["reps"], recorded["period_s"], recorded["rest_s"]) == (1, 2.5, 0.5)
