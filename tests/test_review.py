"""Reviewing a patient's sessions (sessions/review.py) on real headless sessions in a real
SQLite store: the settings each session ran at, the stated baseline rule, and the angle and
torque curves of each repetition."""

from __future__ import annotations

import dataclasses

import pytest

from sessions import store
from sessions.headless import run_headless
from sessions.history import patient_history
from sessions.review import (
    BASELINE_RULE,
    CURVE_POINTS,
    repetition_curves,
    review_trend,
    session_settings,
)

CODE = "REVIEW-1"


@pytest.fixture(scope="module")
def clinic(tmp_path_factory, built_fmus):
    conn = store.open_store(tmp_path_factory.mktemp("review") / "clinic.sqlite")
    store.add_patient(conn, CODE, body_mass_kg=70.0, height_m=1.75, sex="male",
                      affected_side="left")
    for gain in (0.3, 0.5, 0.5):
        run_headless(conn, "elbow", "elbow_assist", CODE,
                     {"reps": 2, "assist_gain": gain, "low_deg": 30.0, "high_deg": 100.0})
    yield conn
    conn.close()


def test_each_session_shows_the_k_g_and_range_it_ran_at(clinic):
    history = patient_history(clinic, CODE)
    settings = [session_settings(clinic, s.session) for s in history.sessions]
    assert [s.assist for s in settings] == [{"elbow": (0.3, 0.3)}, {"elbow": (0.5, 0.5)},
                                            {"elbow": (0.5, 0.5)}]
    assert {s.range_deg for s in settings} == {(30.0, 100.0)}
    assert not settings[0].comparable(settings[1]) and settings[1].comparable(settings[2])


def test_the_baseline_is_the_first_completed_session_at_comparable_settings(clinic):
    history = patient_history(clinic, CODE)
    sessions = list(history.sessions)
    settings = {s.session.id: session_settings(clinic, s.session) for s in sessions}
    metric = "effort_share_elbow"
    trend = review_trend(sessions, settings, metric, "elbow_assist")
    first, second, third = (s.session.id for s in sessions)
    assert [p.counted for p in trend.points] == [False, True, True]
    assert trend.points[0].why_not == "other settings"
    assert trend.baseline is not None and trend.baseline.session_id == second
    assert trend.latest is not None and trend.latest.session_id == third
    assert trend.change == pytest.approx(sessions[2].metrics[metric].value
                                         - sessions[1].metrics[metric].value)
    # a later session that did not complete is shown, never counted, and does not move
    # the reference settings (the latest *completed* session's)
    stopped = dataclasses.replace(sessions[0], session=dataclasses.replace(
        sessions[0].session, id=99, status="stopped"))
    settings[99] = settings[third]
    again = review_trend([*sessions, stopped], settings, metric, "elbow_assist")
    assert again.points[-1].counted is False and "not completed" in again.points[-1].why_not
    assert again.baseline == trend.baseline and again.latest == trend.latest
    assert "first completed session of the same protocol" in BASELINE_RULE


def test_each_repetition_has_its_angle_and_torque_curves(clinic):
    session = patient_history(clinic, CODE).sessions[-1].session
    curves = repetition_curves(clinic, session)
    assert [c.repetition for c in curves] == [1, 2]
    for curve in curves:
        assert len(curve.angle_deg) == CURVE_POINTS == len(curve.human_torque_nm)
        # the sweep goes through the range set for the session (30–100°)
        assert curve.angle_deg.min() < 40.0 and curve.angle_deg.max() > 90.0
        assert abs(curve.human_torque_nm).max() > 0.1
