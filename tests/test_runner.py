"""The session runner's duties beyond the protocols' own tests."""

from __future__ import annotations

import pytest

from sessions import store
from sessions.headless import run_headless


@pytest.fixture
def conn(tmp_path):
    c = store.open_store(tmp_path / "runner.sqlite")
    store.add_patient(c, "RUN-1", body_mass_kg=60, height_m=1.65, sex="female")
    return c


def test_a_safe_stop_ends_the_protocol_and_the_session_as_stopped(conn):
    # any real motion trips the speed rule of the device's firmware
    runner = run_headless(conn, "elbow", "elbow_assist", "RUN-1", {"reps": 3, "period_s": 2},
                          device_options={"speed_cap": [0.2]})
    session = store.get_session(conn, runner.session_id)
    assert session.status == "stopped"
    events = store.list_events(conn, runner.session_id)
    kinds = [e.kind for e in events]
    assert "safe_stop" in kinds and "stopped" in kinds
    stop = next(e for e in events if e.kind == "safe_stop")
    assert "0.20 rad/s" in stop.message
    # after the stop the recording ends within the settle time, far before 3 reps
    assert runner.tick * 1e-3 < stop.time_s + 1.0
    assert store.list_metrics(conn, runner.session_id)  # metrics of what was recorded


def test_therapist_changes_are_logged_with_tick_old_new_and_who(conn):
    def change_midway(runner, dev):
        original = runner.on_batch

        def on_batch(rows):
            original(rows)
            if runner.tick == 1500:  # a batch boundary
                assert runner.change_assist_gain("elbow", 0.9, "dr-ana").accepted
                assert not runner.change_assist_gain("elbow", 1.5, "dr-ana").accepted
                assert runner.change_range_of_motion("elbow", 0.4, 1.45, "dr-luis").accepted

        runner.on_batch = on_batch

    runner = run_headless(conn, "elbow", "elbow_assist", "RUN-1", {"reps": 1, "period_s": 3},
                          on_runner=change_midway)
    changes = store.list_parameter_changes(conn, runner.session_id)
    by_name = {c.name: c for c in changes}
    gain = by_name["assist_gain.elbow"]
    assert (gain.tick, gain.old_value, gain.new_value, gain.changed_by) == (1500, 0.5, 0.9,
                                                                            "dr-ana")
    assert by_name["range_of_motion.elbow.low"].new_value == 0.4
    assert by_name["range_of_motion.elbow.high"].changed_by == "dr-luis"
    refused = [e for e in store.list_events(conn, runner.session_id) if e.kind == "refused"]
    assert len(refused) == 1 and "1.5" in refused[0].message
    assert all(c.new_value != 1.5 for c in changes)
