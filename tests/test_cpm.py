"""Continuous passive motion reverses on a spasm (issue 15): headless sessions on the
elbow's virtual device with a simulated patient whose elbow flexors are spastic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sessions import store
from sessions.headless import run_headless
from sessions.telemetry import read_telemetry

# stretched by extension faster than 10°/s past 80°, the flexors resist with 2 N·m per
# rad/s above that: 0.7 N·m at CPM's 30°/s, over the 0.5 N·m the device takes as a spasm
SPASTIC = dict(spastic_joint="elbow", spastic_stretch="extension", reflex_catch_deg=80.0,
               reflex_threshold_dps=10.0, reflex_gain=2.0, noise_torque=0.1)
CPM = {"low_deg": 40.0, "high_deg": 120.0, "speed_dps": 30.0, "cycles": 2,
       "resistance_nm": 0.5}


@pytest.fixture
def conn(tmp_path):
    conn = store.open_store(tmp_path / "clinic.sqlite")
    store.add_patient(conn, "CPM-1", body_mass_kg=70.0, height_m=1.75, sex="female")
    return conn


def test_cpm_reverses_on_a_spasm_and_logs_it(conn):
    runner = run_headless(conn, "elbow", "cpm", "CPM-1", CPM | {"spasm_limit": 2}, seed=2,
                          wearer=SPASTIC)
    session = store.get_session(conn, runner.session_id)
    spasms = [e for e in store.list_events(conn, session.id) if e.kind == "spasm"]
    assert len(spasms) == 2
    assert "reverses" in spasms[0].message and "holds" in spasms[1].message
    # the second spasm in one cycle ends the session for the therapist
    assert session.status == "incomplete" and "2 spasms in one cycle" in session.outcome_reason
    ch = read_telemetry(conn, session.id).channels
    angle, velocity = np.degrees(ch["elbow_angle"]), ch["elbow_velocity"]
    at = spasms[0].tick
    # caught on the way down just past the catch angle (one reflex delay and the
    # detection's 30 ms later), the joint then went back up, never reaching 40°
    assert 70.0 < angle[at] < 80.0
    assert velocity[at - 50] < -0.3
    assert np.any(velocity[at:at + 600] > 0.3)
    assert angle[at:spasms[1].tick].min() > 70.0


def test_cpm_pauses_instead_when_asked(conn):
    runner = run_headless(conn, "elbow", "cpm", "CPM-1",
                          CPM | {"on_spasm": "pause", "pause_s": 1.0, "spasm_limit": 1},
                          seed=2, wearer=SPASTIC)
    session = store.get_session(conn, runner.session_id)
    (spasm,) = [e for e in store.list_events(conn, session.id) if e.kind == "spasm"]
    assert "holds" in spasm.message
    assert session.status == "incomplete"


def test_cpm_without_spasms_moves_through_every_cycle(conn):
    runner = run_headless(conn, "elbow", "cpm", "CPM-1", CPM, seed=2,
                          wearer={"noise_torque": 0.1})
    session = store.get_session(conn, runner.session_id)
    assert session.status == "completed"
    events = store.list_events(conn, session.id)
    assert not [e for e in events if e.kind == "spasm"]
    first_up = next(e.tick for e in events if e.kind == "phase" and e.message == "phase up")
    angle = np.degrees(read_telemetry(conn, session.id).channels["elbow_angle"])[first_up:]
    assert angle.max() == pytest.approx(120.0, abs=3.0)
    assert angle.min() == pytest.approx(40.0, abs=3.0)
    assert math.isclose(runner.protocol.completed, 2)
