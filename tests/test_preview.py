"""What-if preview (sessions/preview.py) against what really happens: the patient's model
fitted from two ordinary sessions, a change of k_g, range, speed or protocol previewed,
then a real simulated session of the true patient (on their true device) run with the
previewed settings."""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest

from server.cli import main
from sessions import store
from sessions.headless import run_headless
from sessions.preview import Prediction, preview, recorded_metrics, session_source
from tests.identified_patient import MOTOR_FRICTION, PATIENT, WEARER, fitted, recorded

__all__ = ["fitted", "recorded"]  # the fixtures

EFFORT_TOLERANCE = 0.03  # effort share, absolute
RANGE_TOLERANCE_DEG = 5.0  # the mean repetition's range (°)


@pytest.fixture(scope="module")
def truth(tmp_path_factory: pytest.TempPathFactory) -> sqlite3.Connection:
    """A store of its own for the true sessions, so that the patient's file the others
    fit from stays as recorded."""
    conn = store.open_store(tmp_path_factory.mktemp("truth") / "store.db")
    store.add_patient(conn, "ID-1", **PATIENT)
    return conn


TRUE_SEEDS = (7, 8, 9)  # the true sessions: other seeds than the preview's (0)


def actual_sessions(conn: sqlite3.Connection, predicted: Prediction
                    ) -> tuple[dict[str, float], dict[str, float]]:
    """The true patient on their true device at the previewed settings, once per seed of
    TRUE_SEEDS (a session's range varies by ~4° with its seed: the preview predicts
    their mean): the mean of their whole-session metrics and of their repetitions'."""
    runs = [recorded_metrics(conn, run_headless(
        conn, "elbow", predicted.protocol, "ID-1", predicted.settings, seed=seed,
        wearer=WEARER, device_options={"motor_friction": MOTOR_FRICTION}).session_id)
        for seed in TRUE_SEEDS]

    def mean(part: int) -> dict[str, float]:
        names = set.intersection(*(set(run[part]) for run in runs))
        return {name: float(np.mean([run[part][name] for run in runs])) for name in names}
    return mean(0), mean(1)


def assert_predicted(predicted: Prediction, whole: dict[str, float],
                     means: dict[str, float]) -> None:
    """The stated tolerances: the effort share over the session, the mean repetition's
    range reached."""
    effort = predicted.metrics["effort_share_elbow"], whole["effort_share_elbow"]
    assert abs(effort[0] - effort[1]) < EFFORT_TOLERANCE, effort
    reached = predicted.repetition_means["rom_elbow"], means["rom_elbow"]
    assert abs(reached[0] - reached[1]) < RANGE_TOLERANCE_DEG, reached


def test_preview_predicts_the_session_the_change_gives(fitted: tuple[object, list[int]],
                                                       truth: sqlite3.Connection) -> None:
    conn, ids = fitted
    sessions_before = len(store.list_sessions(conn))  # type: ignore[arg-type]
    source = session_source(conn, ids[1])  # type: ignore[arg-type]
    result = preview(conn, source, {"k_g": 0.5})  # type: ignore[arg-type]
    assert result.predicted.settings["assist_gain"] == 0.5
    assert result.current is not None and result.current.settings["assist_gain"] == 0.3
    assert result.predicted.outcome == "completed" and result.predicted.safety_events == []
    # a prediction is not a session: nothing entered the patient's file
    assert len(store.list_sessions(conn)) == sessions_before  # type: ignore[arg-type]
    predicted = result.predicted
    assert_predicted(predicted, *actual_sessions(truth, predicted))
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


@pytest.mark.parametrize("settings", [{"high_deg": 90.0}, {"period_s": 4.0}],
                         ids=["range", "speed"])
def test_a_change_of_range_or_speed_previews_the_session_it_gives(
        fitted: tuple[object, list[int]], truth: sqlite3.Connection,
        settings: dict[str, float]) -> None:
    """From the session at k_g 50 % (range 20-110°, 6 s a repetition), where the patient
    moves."""
    conn, ids = fitted
    result = preview(conn, session_source(conn, ids[0]), settings, 6)  # type: ignore[arg-type]
    predicted = result.predicted
    assert {k: predicted.settings[k] for k in settings} == settings
    assert predicted.settings["reps"] == 6 and predicted.outcome == "completed"
    assert_predicted(predicted, *actual_sessions(truth, predicted))


def test_a_range_the_patient_starts_outside_of_is_predicted_to_stop(
        fitted: tuple[object, list[int]], truth: sqlite3.Connection) -> None:
    """The patient's elbow rests at 30°: a range from 40° stops the session at its start,
    as the true session does, and the preview says so in the device's words."""
    conn, ids = fitted
    predicted = preview(conn, session_source(conn, ids[0]), {"low_deg": 40.0},  # type: ignore[arg-type]
                        2).predicted
    assert predicted.outcome == "stopped"
    assert len(predicted.safety_events) == 1, predicted.safety_events
    assert "outside the allowed range [40.0°, 110.0°]" in predicted.safety_events[0]
    actual = run_headless(truth, "elbow", "elbow_assist", "ID-1", predicted.settings,
                          seed=7, wearer=WEARER,
                          device_options={"motor_friction": MOTOR_FRICTION})
    session = store.get_session(truth, actual.session_id)
    assert session.status == "stopped" and "outside the allowed range" in \
        session.outcome_reason


PROTOCOL_CHANGE = {"push_nm": 1.0, "speed_dps": 20.0}  # an isokinetic exercise


def test_a_change_of_protocol_previews_the_session_it_gives(
        fitted: tuple[object, list[int]], truth: sqlite3.Connection) -> None:
    """Another protocol on the same device, at its defaults with the change on top,
    predicted with the fitted model; the current column stays the session's."""
    conn, ids = fitted
    source = session_source(conn, ids[1])  # type: ignore[arg-type]
    result = preview(conn, source, PROTOCOL_CHANGE, 3, "isokinetic")  # type: ignore[arg-type]
    predicted = result.predicted
    assert predicted.protocol == "isokinetic" and result.current is not None
    assert result.current.protocol == "elbow_assist"
    assert result.previewed is not None and not result.previewed.from_plan
    assert predicted.settings["reps"] == 3 and predicted.settings["speed_dps"] == 20.0
    assert predicted.outcome == "completed", predicted.safety_events
    assert_predicted(predicted, *actual_sessions(truth, predicted))


def test_preview_command_of_another_protocol(fitted: tuple[object, list[int]],
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """`--protocol`: the patient's plan of it when they have one, `--set` on top; what
    does not fit is one line."""
    conn, ids = fitted
    db = conn.execute("PRAGMA database_list").fetchone()[2]  # type: ignore[attr-defined]
    store.save_plan(conn, "ID-1", "elbow", "cpm", {"speed_dps": 30.0, "cycles": 4})  # type: ignore[arg-type]
    assert main(["preview", str(ids[1]), "--protocol", "cpm", "--set", "high_deg=100",
                 "--db", db, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["protocol"] == "elbow_assist" and doc["predicted_protocol"] == "cpm"
    assert doc["predicted_from_plan"] is True and doc["current"]["protocol"] == "elbow_assist"
    assert doc["settings"]["speed_dps"] == 30.0 and doc["settings"]["cycles"] == 4
    assert doc["settings"]["high_deg"] == 100.0 and doc["changed"] == {"high_deg": 100.0}
    assert main(["preview", str(ids[1]), "--protocol", "cpm", "--reps", "2", "--db", db]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"preview of {ids[1]} as cpm with its settings"), out
    for argv, words in (
            (["--protocol", "knee_ankle_assist"], "does not run on elbow"),
            (["--protocol", "cpm", "--set", "period_s=3"], "cpm has no setting 'period_s'"),
            (["--protocol", "cpm", "--set", "on_spasm=jump"], "on_spasm must be one of"),
            (["--protocol", "nope"], "unknown protocol 'nope'")):
        assert main(["preview", str(ids[1]), *argv, "--db", db]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and words in err, err
