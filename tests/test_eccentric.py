"""Reactive eccentric exercise: the device drives, the simulated patient resists, and the
eccentric work and power are reported (issue 15)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sessions import store
from sessions.assessments.record import phase_windows
from sessions.headless import run_headless
from sessions.telemetry import read_telemetry


def test_eccentric_work_and_power_of_a_resisting_patient(tmp_path):
    conn = store.open_store(tmp_path / "clinic.sqlite")
    store.add_patient(conn, "ECC-1", body_mass_kg=70.0, height_m=1.75, sex="male")
    settings = {"reps": 2, "push_nm": 1.0, "low_deg": 30.0, "high_deg": 110.0,
                "speed_dps": 30.0}
    runner = run_headless(conn, "elbow", "eccentric", "ECC-1", settings, seed=1,
                          wearer={"noise_torque": 0.05})
    session = store.get_session(conn, runner.session_id)
    assert session.status == "completed"
    r = {m.name: m.value for m in store.list_metrics(conn, session.id, whole_session_only=True)}
    # the same measure from the wearer's own torque channel, which a real device lacks:
    # the twin's estimate recovers it
    ch = read_telemetry(conn, session.id).channels
    true, velocity = ch["elbow_human_torque"], ch["elbow_velocity"]
    work = seconds = 0.0
    for phase, _, sl in phase_windows(store.list_events(conn, session.id), len(ch["t"])):
        if phase in ("flexion", "extension"):  # the elbow's working strokes: both
            work += float(np.maximum(0.0, -true[sl] * velocity[sl]).sum() * 1e-3)
            seconds += (sl.stop - sl.start) * 1e-3
    assert r["eccentric_work_elbow"] == pytest.approx(work, rel=0.05)
    assert r["eccentric_power_elbow"] == pytest.approx(work / seconds, rel=0.05)
    # and physically: at most the 1 N·m push over the 4 strokes of 80°; the wearer's
    # adaptation (their integral) takes back part of a push held long
    path = 4 * math.radians(80.0)
    assert 0.6 * path < r["eccentric_work_elbow"] < 1.0 * path
    assert r["human_work_elbow"] < 0  # the patient's net work: negative, eccentric
