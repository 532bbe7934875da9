"""A passive-stiffness record whose stretches did not happen as planned claims no
stiffness, damping, neutral angle or reflex, and its session says why (it had completed
with 633 N·m/rad and a damping of -13.5 N·m·s/rad fitted to a forearm that never left
the device's stop)."""

from __future__ import annotations

import math

import numpy as np

from sessions import store
from sessions.assessments.passive_stiffness import passive_stiffness_assessment
from sessions.headless import run_headless
from sessions.telemetry import read_telemetry
from tests.test_assessments import TISSUE

# what the stretches' fit claims: none of it may be stored for stretches that did not
# happen
FITTED = ("passive_stiffness", "passive_damping", "passive_neutral_angle", "residual_rms",
          "reflex_detected", "catches_", "catch_angle", "reflex_")


def _patient(tmp_path):
    conn = store.open_store(tmp_path / "clinic.sqlite")
    store.add_patient(conn, "P1", body_mass_kg=70.0, height_m=1.75, sex="male")
    return conn


def _results(conn, session_id: int) -> dict[str, float]:
    return {m.name: m.value for m in store.list_metrics(conn, session_id)
            if m.repetition is None}


def test_a_relaxed_forearm_the_device_cannot_lift_gets_no_stiffness_and_the_reason(tmp_path):
    """The default simulated wearer of a healthy 70 kg man has no tissue to carry their
    relaxed forearm: its weight with the device's bar (about 5 N·m level) is beyond the
    elbow motor's 4.19 N·m, so the joint lies at its stop while the setpoints stretch."""
    conn = _patient(tmp_path)
    runner = run_headless(conn, "elbow", "passive_stiffness", "P1",
                          {"stretches": 1, "rest_s": 0.0})
    session = store.get_session(conn, runner.session_id)
    r = _results(conn, session.id)
    assert session.status == "incomplete"
    assert "not determined" in session.outcome_reason
    assert "the device reached its torque limit (4.19 N·m)" in session.outcome_reason
    assert "of the planned 90 °/s" in session.outcome_reason  # the medium, furthest short
    assert "of the planned 70°" in session.outcome_reason
    assert not [name for name in r if name.startswith(FITTED)]
    # what happened is stored: stretches far below their planned speeds
    assert r["stretch_speed_medium_elbow"] < 0.5 * 90.0
    assert r["stretch_speed_slow_elbow"] < 0.5 * 10.0
    events = store.list_events(conn, session.id)
    assert any("not determined" in e.message for e in events if e.kind == "finished")


def test_a_known_patient_s_stretches_are_determined(tmp_path):
    conn = _patient(tmp_path)
    runner = run_headless(conn, "elbow", "passive_stiffness", "P1", {"stretches": 1},
                          seed=3, wearer=TISSUE)
    session = store.get_session(conn, runner.session_id)
    r = _results(conn, session.id)
    assert session.status == "completed" and "not determined" not in session.outcome_reason
    assert abs(r["passive_stiffness_elbow"] - 1.5) < 0.15
    assert r["stretch_speed_medium_elbow"] > 0.5 * 90.0


def test_a_fit_giving_a_negative_damping_is_not_a_result(tmp_path):
    """The known patient's record with 0.5 N·m·s/rad of the device's torque taken off
    along the motion: the twin's patient torque then aids the motion by that much more,
    and the fit gives 0.2 - 0.5 = -0.3 N·m·s/rad, which no tissue has."""
    conn = _patient(tmp_path)
    runner = run_headless(conn, "elbow", "passive_stiffness", "P1", {"stretches": 1},
                          seed=3, wearer=TISSUE)
    channels = dict(read_telemetry(conn, runner.session_id).channels)
    events = store.list_events(conn, runner.session_id)
    protocol = runner.protocol
    planned = (protocol.speeds, abs(protocol.end - protocol.start))

    def judged(device_torque: np.ndarray) -> tuple[dict, str, str]:
        return passive_stiffness_assessment(
            "elbow", runner.info.joints, "elbow", channels | {
                "elbow_device_torque": device_torque}, events, runner.dt,
            runner.info.model_parameters, -1.0, *planned)

    recorded = channels["elbow_device_torque"]
    out, why, notes = judged(recorded)
    assert why == notes == "" and out["passive_damping_elbow"][0] > 0
    kept = out["passive_stiffness_elbow"][0]
    out, why, notes = judged(recorded - 0.5 * channels["elbow_velocity"])
    assert why == ""  # the stretches were as planned
    assert notes.startswith("passive damping not determined: the fit gave -0.")
    assert notes.endswith("N·m·s/rad, which no tissue has")
    assert "passive_damping_elbow" not in out
    # the elastic part is not what was changed: it stands
    assert math.isclose(out["passive_stiffness_elbow"][0], kept, rel_tol=0.05)
