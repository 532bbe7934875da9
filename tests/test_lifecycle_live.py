"""The session lifecycle on real Zenoh device processes (`exotwin device --sim KIND`):
silence mid-session (the process stopped with SIGSTOP), resumed by the therapist or
ended after the stated time; a sit-to-stand its patient cannot do; one e-stop for three
devices, each cleared on its own."""

from __future__ import annotations

import os
import re
import signal
from collections.abc import Callable, Iterator

import pytest

from server.backend import DeviceState, SessionState, SessionView
from server.directory_bridge import DirectoryBridge
from server.session_manager import SessionManager
from server.transport import ZenohTransport, free_tcp_port, tcp_endpoint, zenoh_config
from sessions import store
from sessions.lifecycle import held_mask
from sessions.metrics import plausible_human_torque_nm
from sessions.telemetry import read_telemetry
from tests.support import Child, wait_until

SETTINGS = {"reps": 3, "period_s": 2.0, "rest_s": 0.5}


@pytest.fixture
def live(tmp_path, built_fmus, spawn) -> Iterator[tuple[SessionManager, Callable[..., Child]]]:
    """A manager that discovers devices on a Zenoh endpoint, and `device(kind, id)` to
    start an `exotwin device` process there."""
    endpoint = tcp_endpoint(free_tcp_port())
    manager = SessionManager(str(tmp_path / "clinic.sqlite")).start()
    manager.add_patient("P-01", body_mass_kg=70.0, height_m=1.75, sex="male")
    transport = ZenohTransport.open(zenoh_config(listen=[endpoint]))
    bridge = DirectoryBridge(manager)
    bridge.open(transport)

    def device(kind: str, device_id: str, *options: str) -> Child:
        child = spawn("-m", "server.cli", "device", "--sim", kind, "--id", device_id,
                      "--zenoh-connect", endpoint, "--duration", "300",
                      "--stop-on-stdin-eof", *options)
        wait_until(lambda: any(d.device_id == device_id for d in manager.devices()), 60,
                   f"{device_id} to be discovered")
        wait_until(lambda: manager.recent(device_id).written > 500, 30,
                   f"telemetry from {device_id}")
        return child

    try:
        yield manager, device
    finally:
        manager.close()  # the device processes are stopped by `spawn` after this
        bridge.close()
        transport.close()


def _events(m: SessionManager, session_id: int) -> list[store.Event]:
    with m.reading() as conn:
        return store.list_events(conn, session_id)


def _resume_until_ended(m: SessionManager, device_id: str) -> SessionView:
    """What a therapist does: resume a session held for want of data, until it ends."""
    def ended_or_resumed() -> SessionView | None:
        view = m.session(device_id)
        if view.state is SessionState.NO_DATA:
            m.resume(device_id, "T")  # refused while the data have not come back
        return view if view.state.ended else None
    return wait_until(ended_or_resumed, 120, f"the session on {device_id} to end")


def test_silence_mid_session_holds_it_until_the_therapist_resumes(live):
    m, device = live
    child = device("elbow", "el-quiet")
    view = m.start_session("el-quiet", "P-01", "elbow_assist", SETTINGS, started_by="T")
    wait_until(lambda: m.session("el-quiet").repetition >= 1, 30, "the first repetition")
    os.kill(child.proc.pid, signal.SIGSTOP)
    try:
        held = wait_until(lambda: m.session("el-quiet").state is SessionState.NO_DATA, 30,
                          "the session to be held for want of data")
        assert held
        # while there are no data the therapist cannot resume
        refused = m.resume("el-quiet", "T")
        assert not refused.accepted and "no data" in refused.message
    finally:
        os.kill(child.proc.pid, signal.SIGCONT)
    # data flow again: the session stays held, counting nothing, until the therapist acts
    wait_until(lambda: m.session("el-quiet").samples > view.samples + 2000, 30,
               "samples again after the silence")
    during = m.session("el-quiet")
    assert during.state is SessionState.NO_DATA
    # the therapist resumes it; on a loaded machine the stream may fall silent again
    # (the lost-device time is 500 ms), and each time the session waits for the same
    final = _resume_until_ended(m, "el-quiet")
    assert final.state is SessionState.COMPLETED
    assert final.outcome_reason == "Elbow assist: 3 of 3 repetitions done"
    events = _events(m, view.session_id)
    holds = [e for e in events if e.kind == "held"]
    assert holds and holds[0].details["cause"] in ("lost_device", "watchdog")
    assert any(e.kind == "released" and e.details["by"] == "T" for e in events)
    # the protocol's clock stood still: no repetition started or ended while held
    with m.reading() as conn:
        n = len(read_telemetry(conn, view.session_id).ticks)
    held = held_mask(events, n)
    assert held.any()
    assert not [e for e in events if e.kind.startswith("repetition_")
                and held[e.tick - 1] and held[e.tick]]
    with m.reading() as conn:
        session = store.get_session(conn, view.session_id)
        metrics = {x.name: x.value for x in store.list_metrics(conn, view.session_id)
                   if x.repetition is None}
    assert (session.status, session.outcome_reason) == ("completed", final.outcome_reason)
    assert metrics["repetitions"] == 3


def test_silence_that_outlasts_the_limit_ends_the_session_incomplete(live):
    m, device = live
    m.signal_loss_limit_s = 1.0
    child = device("elbow", "el-gone")
    view = m.start_session("el-gone", "P-01", "elbow_assist", SETTINGS, started_by="T")
    wait_until(lambda: m.session("el-gone").repetition >= 1, 30, "the first repetition")
    os.kill(child.proc.pid, signal.SIGSTOP)
    try:
        final = wait_until(lambda: (s := m.session("el-gone")).state.ended and s, 60,
                           "the session to end")
    finally:
        os.kill(child.proc.pid, signal.SIGCONT)
    assert final.state is SessionState.INCOMPLETE
    assert final.outcome_reason.startswith("no data for 1 s (no state for ")
    assert "the session ended at that limit (phase " in final.outcome_reason
    assert "of 3 repetitions done" in final.outcome_reason
    with m.reading() as conn:
        session = store.get_session(conn, view.session_id)
        metrics = {x.name: x.value for x in store.list_metrics(conn, view.session_id)
                   if x.repetition is None}
    assert (session.status, session.outcome_reason) == ("incomplete", final.outcome_reason)
    done = [e for e in _events(m, view.session_id) if e.kind == "repetition_end"]
    assert metrics["repetitions"] == len(done) < 3


def test_one_estop_holds_three_devices_and_each_is_cleared_on_its_own(live):
    m, device = live
    ids = {"elbow": "el-3", "knee_ankle": "ka-3", "sit_to_stand": "st-3"}
    for kind, device_id in ids.items():
        device(kind, device_id)
    view = m.start_session("el-3", "P-01", "elbow_assist", SETTINGS, started_by="T")
    wait_until(lambda: m.session("el-3").samples > 500, 30, "the session to record")
    acks = m.emergency_stop("the console (T)")
    assert set(acks) == set(ids.values()) and all(a.accepted for a in acks.values()), acks
    for device_id in ids.values():
        wait_until(lambda d=device_id: next(
            x for x in m.devices() if x.device_id == d).state is DeviceState.EMERGENCY_STOP,
            10, f"{device_id} to show its e-stop")
    final = wait_until(lambda: (s := m.session("el-3")).state.ended and s, 30,
                       "the session to end")
    assert final.state is SessionState.STOPPED
    # the device's own words (this one sends only its safety word), where and how far
    assert final.outcome_reason.startswith("emergency stop")
    assert "the device holds (phase " in final.outcome_reason
    assert final.outcome_reason.endswith(f"{final.completed} of 3 repetitions done)")
    # clearing one releases that one only; the others stay held, and say so
    cleared = m.clear_emergency_stop("el-3", "T")
    assert cleared.accepted, cleared.message
    wait_until(lambda: next(x for x in m.devices() if x.device_id == "el-3").state
               is not DeviceState.EMERGENCY_STOP, 10, "el-3 released")
    assert {d.device_id for d in m.devices() if d.state is DeviceState.EMERGENCY_STOP} == {
        "ka-3", "st-3"}
    for device_id in ("ka-3", "st-3"):
        assert m.clear_emergency_stop(device_id, "T").accepted
    wait_until(lambda: not any(d.state.held for d in m.devices()), 10, "every device released")
    events = _events(m, view.session_id)
    assert [e.kind for e in events if e.kind in ("estop", "held")][:2] in (
        ["held", "estop"], ["estop", "held"])
    assert next(e for e in events if e.kind == "held").details["cause"] == "estop"
    with m.reading() as conn:
        session = store.get_session(conn, view.session_id)
    assert (session.status, session.outcome_reason) == ("stopped", final.outcome_reason)


def test_a_stalled_sit_to_stand_on_a_device_process_is_incomplete_with_its_values(live):
    """A patient without the strength to rise (the device process's simulated patient,
    --strength 0): the session ends incomplete, saying where it stalled, with no negative
    duration and no implausible torque among its results."""
    m, device = live
    device("sit_to_stand", "st-weak", "--strength", "0.0")
    view = m.start_session("st-weak", "P-01", "sit_to_stand", {"reps": 2, "rest_s": 0.5},
                           started_by="T")
    final = _resume_until_ended(m, "st-weak")
    assert final.state is SessionState.INCOMPLETE, final.outcome_reason
    reason = final.outcome_reason
    # the phase that stalled, the joint furthest off, its angle, the goal, the limit
    assert re.fullmatch(r"(legs|hip|up) did not reach its posture within \d+\.\d s: the "
                        r"(ankle|knee|hip) is at -?\d+\.\d°, \d+\.\d° from -?\d+\.\d° "
                        r"\(tolerance 5\.0°\) \(phase \1, repetition 1; 0 of 2 "
                        r"repetitions done\)", reason), reason
    assert final.completed == 0
    events = _events(m, view.session_id)
    with m.reading() as conn:
        session = store.get_session(conn, view.session_id)
        metrics = {x.name: x.value for x in store.list_metrics(conn, view.session_id)
                   if x.repetition is None}
    assert (session.status, session.outcome_reason) == ("incomplete", reason)
    assert metrics["repetitions"] == 0 and "stand_up_duration" not in metrics
    assert all(v >= 0 for k, v in metrics.items() if k.endswith("_duration"))
    for joint in ("hip", "knee", "ankle"):
        peak = metrics.get(f"peak_human_torque_{joint}")
        assert peak is None or peak <= plausible_human_torque_nm(joint, 70.0)
    for e in events:
        if e.kind == "implausible":
            assert e.details["metric"] not in metrics  # flagged, never stored
    assert not [e for e in events if e.kind == "repetition_end"]
    assert (events[-1].kind, events[-1].message) == ("finished", f"session incomplete: {reason}")
