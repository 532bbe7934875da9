"""Assist-as-needed (sessions/assist_as_needed.py) on the elbow's virtual-device FMU with
a weak simulated patient: one who grows stronger over the session gets less assistance,
one who tires more, never outside the therapist's bounds nor by more than the largest
change per repetition; the reasons state the recorded repetitions' numbers; a therapist's
change wins and pauses it; the adaptive session replays bit for bit."""

from __future__ import annotations

import math
import sqlite3
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from server.backend import SessionError
from server.directory_bridge import DirectoryBridge
from server.session_manager import SessionManager
from server.transport import ZenohTransport, free_tcp_port, tcp_endpoint, zenoh_config
from sessions import assist_as_needed as aan
from sessions import store
from sessions.headless import run_headless
from sessions.metrics import repetition_windows
from sessions.replay import replay_session
from sessions.telemetry import read_telemetry
from tests.support import Child, wait_until

# Weak patients whose muscles lose torque with the speed of shortening (Hill): how well
# they keep up with the sweep depends on their strength and on k_g, smoothly. (Without
# it the elbow's patient either lifts the forearm or not at all.) The one who grows
# stronger gains 12 % of their strength per repetition, the one who tires loses 7 %.
HILL = {"reaction_delay": 0.1, "max_shortening_velocity_dps": 120.0}
GROWING = HILL | {"strength": 0.07, "fatigue_per_repetition": -0.12}
TIRING = HILL | {"strength": 0.12, "fatigue_per_repetition": 0.07}
SETTINGS = {"reps": 10, "period_s": 3.0, "rest_s": 0.5}
BOUNDS = (0.3, 0.8)
ADAPT = aan.AdaptationSettings("tracking_error", 15.0, {"elbow": BOUNDS[0]},
                               {"elbow": BOUNDS[1]}, max_step=0.05, window=2)


@pytest.fixture(scope="module")
def conn(tmp_path_factory: pytest.TempPathFactory, built_fmus: dict[str, Path]
         ) -> sqlite3.Connection:
    conn = store.open_store(tmp_path_factory.mktemp("aan") / "store.db")
    store.add_patient(conn, "AAN-1", body_mass_kg=75, height_m=1.75, sex="female")
    return conn


START_GAIN = {"growing": 0.6, "tiring": 0.5}


def adaptive(conn: sqlite3.Connection, who: str) -> int:
    return run_headless(conn, "elbow", "elbow_assist", "AAN-1",
                        SETTINGS | {"assist_gain": START_GAIN[who]}, seed=1,
                        wearer=GROWING if who == "growing" else TIRING,
                        adaptation=ADAPT).session_id


@pytest.fixture(scope="module")
def growing(conn: sqlite3.Connection) -> int:
    return adaptive(conn, "growing")


@pytest.fixture(scope="module")
def tiring(conn: sqlite3.Connection) -> int:
    return adaptive(conn, "tiring")


def gains(conn: sqlite3.Connection, session_id: int) -> list[float]:
    """k_g from the start through every automatic change, from the parameter log."""
    changes = [c for c in store.list_parameter_changes(conn, session_id)
               if c.name == "assist_gain.elbow" and c.changed_by == aan.BY]
    start = store.get_protocol_parameters(conn, session_id)["assist_gain"].value
    return [float(start), *(float(c.new_value) for c in changes)]


def aan_count(n: int) -> str:
    return "repetition" if n == 1 else f"{n} repetitions"


def check_bounded(steps: list[float]) -> None:
    assert all(BOUNDS[0] <= g <= BOUNDS[1] for g in steps), steps
    assert all(abs(b - a) <= ADAPT.max_step + 1e-12
               for a, b in zip(steps, steps[1:], strict=False)), steps


def test_a_patient_who_grows_stronger_gets_less_assistance(conn: sqlite3.Connection,
                                                           growing: int) -> None:
    steps = gains(conn, growing)
    check_bounded(steps)
    assert len(steps) > 2 and steps[-1] < steps[0], steps


def test_a_patient_who_tires_gets_more_assistance(conn: sqlite3.Connection,
                                                  tiring: int) -> None:
    steps = gains(conn, tiring)
    check_bounded(steps)
    assert len(steps) > 2 and steps[-1] > steps[0], steps


def test_the_reasons_state_the_recorded_repetitions(conn: sqlite3.Connection,
                                                    growing: int, tiring: int) -> None:
    for sid in (growing, tiring):
        per_rep: dict[int, dict[str, float]] = {}
        for m in store.list_metrics(conn, sid):
            if m.repetition is not None:
                per_rep.setdefault(m.repetition, {})[m.name] = m.value
        events = store.list_events(conn, sid)
        telemetry = read_telemetry(conn, sid)
        windows = repetition_windows(events, len(telemetry.ticks))
        setpoint = telemetry.channels["elbow_setpoint"]
        changes = [e for e in events if e.kind == aan.CHANGE_EVENT]
        assert changes
        for e in changes:
            reps = e.details["repetitions"]
            asked = [math.degrees(np.ptp(setpoint[windows[r]])) for r in reps]
            reached = float(np.mean([per_rep[r]["rom_elbow"] / a
                                     for r, a in zip(reps, asked, strict=True)]))
            share = float(np.mean([per_rep[r]["effort_share_elbow"] for r in reps]))
            error = float(np.mean([per_rep[r]["tracking_error_rms_elbow"] for r in reps]))
            assert e.details["measured"] == {"range_reached": reached, "effort_share": share,
                                             "tracking_error_deg": error}
            before, after = e.details["before"], e.details["after"]
            assert e.message == (
                f"elbow k_g {aan.percent(before)} -> {aan.percent(after)} %: the last "
                f"{aan_count(len(reps))} reached {100 * reached:.0f} % of the range at "
                f"effort share {share:.2f} with {error:.1f} deg RMS tracking error, "
                f"{'below' if error < 15 else 'above'} the tracking error 15.0 deg RMS "
                "target")
            # and the way it moved is the way the numbers say: worse tracking, more help
            assert (after > before) == (error > ADAPT.target_value)


def test_the_changes_follow_from_the_record_alone(conn: sqlite3.Connection,
                                                  growing: int) -> None:
    """The adaptation rerun on the stored repetitions' metrics and telemetry makes the
    very changes the session logged: it used nothing that was not recorded (replay checks
    the same on the replayed record)."""
    per_rep: dict[int | None, dict[str, float]] = {}
    for m in store.list_metrics(conn, growing):
        if m.repetition is not None:
            per_rep.setdefault(m.repetition, {})[m.name] = m.value
    events = store.list_events(conn, growing)
    made = aan.rerun(events, per_rep, read_telemetry(conn, growing).channels, ("elbow",),
                     SETTINGS["reps"])
    logged = [(e.message, e.details) for e in events if e.kind == aan.CHANGE_EVENT]
    assert len(made) > 2 and made == logged
    # and a record that says otherwise is told apart: the rerun is not the log read back
    assert aan.rerun(events, per_rep | {1: per_rep[1] | {"tracking_error_rms_elbow": 1.0}},
                     read_telemetry(conn, growing).channels, ("elbow",),
                     SETTINGS["reps"])[0] != logged[0]


def test_the_adaptive_session_replays_bit_for_bit(conn: sqlite3.Connection,
                                                  growing: int, tmp_path: Path) -> None:
    report = replay_session(conn, growing)
    assert report.identical, report.summary()
    # a log whose automatic change the record does not explain does not replay
    altered = store.open_store(tmp_path / "altered.db")
    conn.backup(altered)
    first = store.list_events(altered, growing, kind=aan.CHANGE_EVENT)[0]
    with store.transaction(altered):
        altered.execute("UPDATE events SET message = 'elbow k_g 60 -> 70 %' WHERE id = ?",
                        (first.id,))
    report = replay_session(altered, growing)
    assert not report.identical and list(report.metric_differences) == [
        "assist_as_needed[1]"], report.summary()


def test_a_therapists_change_wins_and_pauses_the_adaptation(conn: sqlite3.Connection
                                                            ) -> None:
    holder: dict[str, object] = {}
    done: list[str] = []

    def on_progress(_t: float, _limit: float) -> None:
        runner = holder["runner"]
        if runner.protocol.completed >= 3 and "override" not in done:  # type: ignore[attr-defined]
            done.append("override")
            ack = runner.change_assist_gain("elbow", 0.65, "therapist T")  # type: ignore[attr-defined]
            assert ack.accepted

    sid = run_headless(conn, "elbow", "elbow_assist", "AAN-1",
                       SETTINGS | {"assist_gain": 0.6}, seed=2, wearer=GROWING,
                       adaptation=ADAPT,
                       on_runner=lambda r, _dev: holder.update(runner=r),
                       progress=on_progress).session_id
    assert done == ["override"]
    changes = store.list_parameter_changes(conn, sid)
    therapist = next(c for c in changes if c.changed_by == "therapist T")
    assert therapist.new_value == 0.65
    # no automatic change after it: the therapist's k_g held to the end
    assert all(c.changed_by != aan.BY for c in changes if c.tick > therapist.tick)
    paused = [e for e in store.list_events(conn, sid, kind=aan.SWITCH_EVENT)
              if e.details.get("paused")]
    assert len(paused) == 1 and "therapist T set k_g of elbow to 65 %" in paused[0].message
    assert any(c.changed_by == aan.BY and c.tick < therapist.tick for c in changes)


def test_settings_that_do_not_fit_are_refused_in_one_line(conn: sqlite3.Connection) -> None:
    sessions_before = len(store.list_sessions(conn))
    outside = aan.AdaptationSettings("range", 0.9, {"elbow": 0.6}, {"elbow": 0.8})
    with pytest.raises(ValueError, match=r"^k_g of elbow is 50 %, outside the bounds "
                                         r"60-80 %: set it within them first$"):
        run_headless(conn, "elbow", "elbow_assist", "AAN-1", SETTINGS | {"assist_gain": 0.5},
                     adaptation=outside)
    with pytest.raises(ValueError, match="target 'speed' is not one of"):
        aan.AdaptationSettings("speed", 1.0, {"elbow": 0.2}, {"elbow": 0.8}).check(
            "elbow", {"elbow": 0.5})
    assert len(store.list_sessions(conn)) == sessions_before


def test_over_a_real_zenoh_device(tmp_path: Path, built_fmus: dict[str, Path],
                                  spawn: Callable[..., Child]) -> None:
    """Switched on in a live session on an `exotwin device` process: a healthy patient
    sweeps the whole range, so k_g comes down step by step, logged, within its bounds.
    (A live session's simulated patient is the device process's: its record holds no
    profile to replay it with.)"""
    endpoint = tcp_endpoint(free_tcp_port())
    manager = SessionManager(str(tmp_path / "clinic.sqlite")).start()
    transport = ZenohTransport.open(zenoh_config(listen=[endpoint]))
    bridge = DirectoryBridge(manager)
    bridge.open(transport)
    try:
        manager.add_patient("P-01", body_mass_kg=70.0, height_m=1.75, sex="male")
        spawn("-m", "server.cli", "device", "--sim", "elbow", "--id", "el-aan",
              "--zenoh-connect", endpoint, "--duration", "300", "--stop-on-stdin-eof")
        wait_until(lambda: any(d.device_id == "el-aan" for d in manager.devices()), 60,
                   "the device to be discovered")
        wait_until(lambda: manager.recent("el-aan").written > 500, 30, "the device's data")
        view = manager.start_session("el-aan", "P-01", "elbow_assist",
                                     {"reps": 3, "period_s": 2.0, "rest_s": 0.5,
                                      "assist_gain": 0.6}, started_by="T")
        with pytest.raises(SessionError, match="outside the bounds 10-50 %"):
            manager.set_assist_as_needed("el-aan", aan.AdaptationSettings(
                "range", 0.9, {"elbow": 0.1}, {"elbow": 0.5}), "T")
        settings = aan.AdaptationSettings("range", 0.9, {"elbow": 0.45}, {"elbow": 0.7},
                                          max_step=0.05, window=1)
        manager.set_assist_as_needed("el-aan", settings, "T")
        shown = manager.session("el-aan").assist_as_needed
        assert shown is not None and shown.settings == settings and not shown.paused
        wait_until(lambda: manager.session("el-aan").state.ended, 120, "the session's end")
        with manager.reading() as conn:
            changes = [c for c in store.list_parameter_changes(conn, view.session_id)
                       if c.changed_by == aan.BY]
            events = store.list_events(conn, view.session_id)
        # the switch reaches the session thread behind the samples already waiting: it
        # adapts after each repetition that ended after it, but the last
        switched = next(e.id for e in events if e.kind == aan.SWITCH_EVENT)
        adapted = [e.details["repetition"] for e in events
                   if e.kind == "repetition_end" and e.id > switched
                   and e.details["repetition"] < 3]
        reasons = [e.message.split(":")[0] for e in events if e.kind == aan.CHANGE_EVENT]
        expected = [round(0.6 - 0.05 * k, 2) for k in range(len(adapted) + 1)]
        assert adapted and [0.6, *(float(c.new_value) for c in changes)] == \
            pytest.approx(expected), reasons
        assert reasons == [f"elbow k_g {aan.percent(a)} -> {aan.percent(b)} %"
                           for a, b in zip(expected, expected[1:], strict=False)]
    finally:
        manager.close()
        bridge.close()
        transport.close()
