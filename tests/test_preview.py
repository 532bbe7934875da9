"""What-if preview (sessions/preview.py) against what really happens: the patient's model
fitted from two ordinary sessions, a change of k_g previewed, then a real simulated session
of the true patient run with the previewed settings."""

from __future__ import annotations

import json

import pytest

from server.cli import main
from sessions import store
from sessions.headless import run_headless
from sessions.preview import preview, recorded_metrics, session_source
from tests.identified_patient import WEARER, fitted, recorded

__all__ = ["fitted", "recorded"]  # the fixtures

EFFORT_TOLERANCE = 0.03  # effort share, absolute
RANGE_TOLERANCE_DEG = 5.0  # mean repetition's range; true sessions differ by ~4° by seed


def test_preview_predicts_the_session_the_change_gives(fitted: tuple[object, list[int]]
                                                       ) -> None:
    conn, ids = fitted
    sessions_before = len(store.list_sessions(conn))  # type: ignore[arg-type]
    source = session_source(conn, ids[1])  # type: ignore[arg-type]
    result = preview(conn, source, {"k_g": 0.5})  # type: ignore[arg-type]
    assert result.predicted.settings["assist_gain"] == 0.5
    assert result.current is not None and result.current.settings["assist_gain"] == 0.3
    assert result.predicted.outcome == "completed" and result.predicted.safety_events == []
    # a prediction is not a session: nothing entered the patient's file
    assert len(store.list_sessions(conn)) == sessions_before  # type: ignore[arg-type]
    actual = run_headless(conn, "elbow", "elbow_assist", "ID-1",  # type: ignore[arg-type]
                          result.predicted.settings, seed=7, wearer=WEARER)
    whole, means = recorded_metrics(conn, actual.session_id)  # type: ignore[arg-type]
    predicted = result.predicted
    assert abs(predicted.metrics["effort_share_elbow"] - whole["effort_share_elbow"]) \
        < EFFORT_TOLERANCE
    assert abs(predicted.repetition_means["rom_elbow"] - means["rom_elbow"]) \
        < RANGE_TOLERANCE_DEG
    # and the change shows the right way against the session it would change: more
    # assistance, a wider range at a smaller share of the effort
    assert predicted.repetition_means["rom_elbow"] > result.current.repetition_means[
        "rom_elbow"] + 5
    assert predicted.metrics["effort_share_elbow"] < result.current.metrics[
        "effort_share_elbow"]


def test_preview_command(fitted: tuple[object, list[int]],
                         capsys: pytest.CaptureFixture[str]) -> None:
    conn, ids = fitted
    db = conn.execute("PRAGMA database_list").fetchone()[2]  # type: ignore[attr-defined]
    assert main(["preview", str(ids[1]), "--set", "k_g=0.6", "--reps", "3", "--db", db,
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["settings"]["assist_gain"] == 0.6 and doc["settings"]["reps"] == 3
    assert set(doc["predicted"]) >= {"effort_share_elbow", "rom_elbow",
                                     "peak_human_torque_elbow", "peak_device_torque_elbow"}
    assert "max_torque_negative (elbow)" in doc["assumed"]
    # bad input: one line each, nothing run
    for argv, words in ((["preview", str(ids[1]), "--set", "k_x=1"], "no setting 'k_x'"),
                        (["preview", str(ids[1]), "--set", "k_g=1.5"], "above its maximum"),
                        (["preview", "NOPE-1/elbow_assist"], "unknown patient")):
        assert main([*argv, "--db", db]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and words in err, err
    store.add_patient(conn, "PV-2", body_mass_kg=60, height_m=1.6, sex="female")  # type: ignore[arg-type]
    store.save_plan(conn, "PV-2", "elbow", "elbow_assist", {"reps": 3})  # type: ignore[arg-type]
    assert main(["preview", "PV-2/elbow_assist", "--set", "k_g=0.5", "--db", db]) == 2
    assert "run `exotwin identify` first" in capsys.readouterr().err
