"""The strength results are the patient's muscles' torque, gravity-corrected by the twin
(sessions/human_torque.py): at test angles where the forearm's weight is as large as the
patient's strength, the isometric test still recovers the maximal voluntary torques
within the tolerance it has where the weight acts on nothing (90°)."""

from __future__ import annotations

import math

import pytest

from fmus import elbow
from sessions import store
from sessions.headless import run_headless
from tests.test_assessments import STRENGTH, WEAK


def test_isometric_strength_away_from_the_vertical_is_gravity_corrected(tmp_path):
    """At 60° the forearm's weight (elevation: M g L cos θ, 2.5 N·m) helps the extensors'
    1.96 N·m past what the elbow's motor holds, and at 120° the flexors' 2.8 N·m: those
    give only lower bounds. The other direction at each angle is held, and recovered."""
    conn = store.open_store(tmp_path / "clinic.sqlite")
    store.add_patient(conn, "GRAV-1", body_mass_kg=70.0, height_m=1.75, sex="male")
    runner = run_headless(conn, "elbow", "isometric_strength", "GRAV-1",
                          STRENGTH | {"angles": 2, "angle_1_deg": 60.0, "angle_2_deg": 120.0,
                                      "trials": 2, "contraction_s": 2.0, "rest_s": 1.0,
                                      "side": "right"}, seed=3, wearer=WEAK)
    session = store.get_session(conn, runner.session_id)
    assert session.status == "completed"
    r = {m.name: m.value for m in store.list_metrics(conn, session.id, whole_session_only=True)}
    weight = elbow.ElbowParameters(**runner.info.model_parameters).static_moment \
        * math.cos(math.radians(60.0))
    flexion, extension = 70 * 0.04, 70 * 0.04 * 0.7
    # a result that kept the weight would be off by more than the tolerance below
    assert weight > 0.1 * flexion
    for key, strength in (("flexion_60", flexion), ("extension_120", extension)):
        assert r[f"trials_not_held_{key}_elbow"] == 0.0, key
        assert r[f"peak_torque_{key}_elbow"] == pytest.approx(strength, rel=0.10), key
        assert r[f"peak_torque_per_kg_{key}_elbow"] == pytest.approx(
            r[f"peak_torque_{key}_elbow"] / 70.0)
        assert 0.0 < r[f"time_to_peak_{key}_elbow"] < 1.0, key
        assert 0.0 <= r[f"cv_peak_torque_{key}_elbow"] < 0.1, key
    for key, strength in (("extension_60", extension), ("flexion_120", flexion)):
        assert f"peak_torque_{key}_elbow" not in r, key
        assert r[f"trials_at_device_limit_{key}_elbow"] == 2.0, key
        assert 0.0 < r[f"at_least_peak_torque_{key}_elbow"] < strength, key
