"""The session lifecycle (sessions/lifecycle.py): holds stop the protocol's clock and
counting, held samples are not the patient's, outcomes say what happened and why."""

from __future__ import annotations

import dataclasses
import re
from types import SimpleNamespace

import numpy as np
import pytest

from sessions import store
from sessions.headless import run_headless
from sessions.lifecycle import HoldCause, Lifecycle, Stage, held_mask
from sessions.metrics import HUMAN_METRICS, refuse_implausible
from sessions.telemetry import read_telemetry

PATIENT = "LC-1"


@pytest.fixture
def conn(tmp_path, built_fmus):
    c = store.open_store(tmp_path / "clinic.sqlite")
    store.add_patient(c, PATIENT, body_mass_kg=62.0, height_m=1.68, sex="female")
    return c


def test_holds_stop_the_clock_and_a_stronger_cause_takes_over():
    life = Lifecycle()
    life.start()
    assert life.stage is Stage.RUNNING and life.active_ticks(100) == 100
    assert life.begin_hold(HoldCause.THERAPIST, 100, "paused by T")
    assert life.stage is Stage.HELD and life.active_ticks(150) == 100
    assert not life.begin_hold(HoldCause.THERAPIST, 120, "again")  # no weaker or equal
    assert life.begin_hold(HoldCause.WATCHDOG, 130, "no command")  # stronger: takes over
    assert life.hold is not None and life.hold.cause is HoldCause.WATCHDOG
    assert life.signal_lost_for(330, 0.001) == pytest.approx(0.2)
    released = life.release(200)
    assert released is not None and released.cause is HoldCause.WATCHDOG
    assert life.stage is Stage.RUNNING and life.active_ticks(300) == 200  # 100 ticks held


def test_held_mask_comes_from_the_stored_events():
    events = [SimpleNamespace(kind="held", tick=10), SimpleNamespace(kind="released", tick=20),
              SimpleNamespace(kind="held", tick=40)]
    mask = held_mask(events, 50)
    assert mask[10:20].all() and mask[40:].all()
    assert not mask[:10].any() and not mask[20:40].any()


def test_implausible_human_torques_are_refused_not_stored():
    metrics = {None: {"peak_human_torque_knee": (467.0, "N.m"),
                      "mean_human_torque_knee": (120.0, "N.m"),
                      "effort_share_knee": (0.5, "1"), "rom_knee": (80.0, "deg"),
                      "peak_human_torque_hip": (60.0, "N.m")}}
    refused = refuse_implausible(metrics, ("knee", "hip"), 62.0)
    ((repetition, name, value, bound),) = refused
    assert (repetition, name, value) == (None, "peak_human_torque_knee", 467.0)
    assert bound == pytest.approx(1.5 * 200.0 * 62.0 / 75.0)
    kept = metrics[None]
    assert not any(f"{m}_knee" in kept for m in HUMAN_METRICS)
    assert kept["rom_knee"] == (80.0, "deg") and "peak_human_torque_hip" in kept


def test_a_therapist_hold_stops_the_protocol_clock_and_is_left_out_of_human_torque(conn):
    """Elbow assist on the in-process simulated device, paused by the therapist for
    about 2 s in its first repetition: the second repetition starts that much later,
    both are counted, the outcome says so, and the human-torque metrics skip the hold."""
    marks: dict[str, float] = {}

    def progress(t_s: float, _limit: float) -> None:
        runner = holder["runner"]
        if "paused" not in marks and t_s >= 2.0:
            assert runner.pause("T").accepted
            marks["paused"] = runner.tick * runner.dt
        elif "resumed" not in marks and "paused" in marks and t_s >= 4.0:
            assert runner.resume("T").accepted
            marks["resumed"] = runner.tick * runner.dt

    holder: dict[str, object] = {}
    settings = {"reps": 2, "period_s": 2.0, "rest_s": 1.0}
    runner = run_headless(conn, "elbow", "elbow_assist", PATIENT, settings, seed=2,
                          progress=progress, on_runner=lambda r, _d: holder.update(runner=r))
    session = store.get_session(conn, runner.session_id)
    events = store.list_events(conn, session.id)
    held = [e for e in events if e.kind == "held"]
    released = [e for e in events if e.kind == "released"]
    assert held and released and held[0].details["cause"] == "therapist"
    held_s = (released[-1].tick - held[0].tick) * runner.dt
    assert held_s == pytest.approx(marks["resumed"] - marks["paused"], abs=1e-9)
    starts = [e for e in events if e.kind == "repetition_start"]
    assert [e.details["repetition"] for e in starts] == [1, 2]
    # the protocol's clock stood still while held: one cycle plus the hold apart
    assert starts[1].time_s - starts[0].time_s == pytest.approx(3.0 + held_s, abs=0.011)
    assert session.status == "completed"
    assert session.outcome_reason == "Elbow assist: 2 of 2 repetitions done"
    metrics = {m.name: m for m in store.list_metrics(conn, session.id,
                                                     whole_session_only=True)}
    assert metrics["repetitions"].value == 2
    # human torque only over the samples not held: the peak is outside the hold
    telemetry = read_telemetry(conn, session.id)
    mask = held_mask(events, len(telemetry.ticks))
    assert mask.sum() == round(held_s / runner.dt)
    assert metrics["time_of_peak_human_torque_elbow"].value <= (
        (~mask).sum() * runner.dt)


def test_a_stalled_sit_to_stand_is_incomplete_with_its_phase_joint_and_values(conn):
    # the device alone, its ankle actuators at 20 N·m, cannot lift the patient (at their
    # 60 N·m it now lifts this 62 kg patient on its own)
    runner = run_headless(conn, "sit_to_stand", "sit_to_stand", PATIENT,
                          {"reps": 2, "rest_s": 0.5}, seed=1, strength=0.0,
                          device_options={"ankle_torque_limit": 20.0})
    session = store.get_session(conn, runner.session_id)
    assert session.status == "incomplete"
    reason = session.outcome_reason
    # the phase that stalled, the joint furthest off, its angle, the goal, the limit
    assert re.fullmatch(r"(legs|hip|up) did not reach its posture within \d+\.\d s: the "
                        r"(ankle|knee|hip) is at -?\d+\.\d°, \d+\.\d° from -?\d+\.\d° "
                        r"\(tolerance 5\.0°\) \(phase \1, repetition 1; 0 of 2 "
                        r"repetitions done\)", reason), reason
    metrics = {m.name: m.value for m in store.list_metrics(conn, session.id)}
    assert metrics["repetitions"] == 0 and "stand_up_duration" not in metrics
    assert all(v >= 0 for k, v in metrics.items() if k.endswith("_duration"))
    for e in store.list_events(conn, session.id, kind="implausible"):
        assert e.details["metric"] not in metrics  # flagged, never stored
    (finished,) = [e for e in store.list_events(conn, session.id, kind="finished")
                   if e.message.startswith("session ")]
    assert finished.message == f"session incomplete: {reason}"


def test_a_failure_while_finishing_ends_the_session_aborted_with_the_error(conn):
    def break_metrics(runner, _device):
        # metrics asked for a joint the telemetry does not have: finishing fails
        runner.info = dataclasses.replace(runner.info, joints=(*runner.info.joints, "wrist"))

    runner = run_headless(conn, "elbow", "isometric", PATIENT, {"reps": 1},
                          on_runner=break_metrics)
    session = store.get_session(conn, runner.session_id)
    assert session.status == "aborted"
    assert session.outcome_reason == "finishing the session failed: KeyError: 'wrist_angle'"
    (error,) = store.list_events(conn, session.id, kind="error")
    assert error.message == session.outcome_reason
    assert np.all(np.diff(read_telemetry(conn, session.id).ticks) == 1)
