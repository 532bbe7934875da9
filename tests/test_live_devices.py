"""Sessions on an outside Zenoh device process (tests/external_device_emulator.py, written
from docs/device-protocol.md alone), through the server's directory, bridge and manager:
whatever a conforming device names or leaves out, the session ends truthfully."""

from __future__ import annotations

import json
import math
import signal
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from server.backend import DeviceState, Notice, SessionState
from server.directory_bridge import DirectoryBridge
from server.session_manager import SessionManager
from server.transport import ZenohTransport, free_tcp_port, tcp_endpoint, zenoh_config
from sessions import store
from sessions.device_interface import RunState
from sessions.human_torque import effort_share, estimate_human_torque
from sessions.reported_parameters import check_model_parameters, parameter_names, parameter_set
from sessions.telemetry import read_telemetry
from tests.support import Child, wait_until

EMULATOR = str(Path(__file__).resolve().parent / "external_device_emulator.py")
# One short repetition the emulator's 2 rad/s joint can follow (peak 1.6 rad/s).
ONE_REP = {"reps": 1, "period_s": 3.0, "rest_s": 0.0}
ENDED = (SessionState.COMPLETED, SessionState.STOPPED, SessionState.ABORTED)


@dataclass
class Server:
    manager: SessionManager
    notices: list[Notice]
    bridge: DirectoryBridge
    endpoint: str
    published: list[tuple[str, bytes]]


@pytest.fixture
def server(tmp_path, built_fmus) -> Iterator[Server]:
    manager = SessionManager(str(tmp_path / "exotwin.sqlite")).start()
    notices: list[Notice] = []
    manager.on_notice(notices.append)
    manager.add_patient("P-01", body_mass_kg=70.0, height_m=1.75, sex="male")
    endpoint = tcp_endpoint(free_tcp_port())
    transport = ZenohTransport.open(zenoh_config(listen=[endpoint]))
    bridge = DirectoryBridge(manager)
    bridge.open(transport)
    published: list[tuple[str, bytes]] = []
    handle = transport.subscribe("exotwin/session/*/events",
                                 lambda key, payload: published.append((key, payload)))
    yield Server(manager, notices, bridge, endpoint, published)
    del handle
    bridge.close()
    manager.close()
    transport.close()


def start_emulator(spawn, server: Server, device_id: str, *options: str) -> Child:
    child = spawn(EMULATOR, "--id", device_id, "--kind", "elbow", "--simulated", "no",
                  "--connect", server.endpoint, "--duration", "60", *options)
    child.expect("READY")
    wait_until(lambda: any(d.device_id == device_id and d.state is not DeviceState.OFFLINE
                           for d in server.manager.devices())
               and server.manager.recent(device_id).written > 200, 15,
               f"{device_id} to be discovered and stream")
    return child


def run_to_end(server: Server, device_id: str, settings: dict) -> int:
    m = server.manager
    view = m.start_session(device_id, "P-01", "elbow_assist", settings,
                           started_by="therapist A")
    wait_until(lambda: m.session(device_id).state in ENDED, 30, "the session to end")
    return view.session_id


def test_foreign_model_parameters_mean_defaults_with_a_notice_never_a_failed_end(
        spawn, server):
    reported = {"arm_mass_kg": 1.2, "tracking_time_constant_s": 0.05, "gravity": 98.1,
                "forearm_mass": 1.5}
    start_emulator(spawn, server, "el-foreign",
                   "--model-parameters", json.dumps(reported))
    notice = check_model_parameters("elbow", reported).notice()
    assert notice is not None and "arm_mass_kg, tracking_time_constant_s" in notice
    assert "gravity" in notice.split("refused")[1]  # outside its range (0..20 m/s²)
    assert any(n.device_id == "el-foreign" and notice in n.message for n in server.notices)

    session_id = run_to_end(server, "el-foreign", ONE_REP)
    assert server.manager.session("el-foreign").state is SessionState.COMPLETED
    with server.manager.reading() as conn:
        session = store.get_session(conn, session_id)
        events = store.list_events(conn, session_id)
        metrics = store.list_metrics(conn, session_id)
    assert session.status == "completed" and session.ended_at is not None
    # the record holds the twin's whole parameter set: the accepted value, defaults else
    parameters = session.model["parameters"]
    assert set(parameters) >= parameter_names("elbow")
    assert parameters["forearm_mass"] == 1.5 and parameters["gravity"] == 9.81
    assert "arm_mass_kg" not in parameters
    notices = [e for e in events if e.kind == "notice"]
    assert [(e.tick, e.message) for e in notices] == [(0, notice)]
    whole = {m.name: m.value for m in metrics if m.repetition is None}
    assert whole["repetitions"] == 1.0
    assert (events[-1].kind, events[-1].message) == (
        "finished", "session completed: Elbow assist: 1 of 1 repetitions done")


def test_a_device_without_an_effort_share_channel_gets_the_twins(spawn, server):
    start_emulator(spawn, server, "el-noshare", "--sensors", "supply_voltage_v")
    recent = server.manager.recent("el-noshare")
    assert "elbow_effort_share" in recent.index  # the console's channel, derived here
    # idle, the device holds: the torque acting then is not the wearer's
    assert math.isnan(recent.latest()[recent.index["elbow_effort_share"]])

    session_id = run_to_end(server, "el-noshare", ONE_REP)
    assert server.manager.session("el-noshare").state is SessionState.COMPLETED
    with server.manager.reading() as conn:
        session = store.get_session(conn, session_id)
        telemetry = read_telemetry(conn, session_id)
        metrics = store.list_metrics(conn, session_id)
        refused = store.list_events(conn, session_id, kind="implausible")
    ch = telemetry.channels
    assert np.isnan(ch["elbow_human_torque"]).all()  # the emulator measures none
    assert ch["supply_voltage_v"].tolist() == [1.0] * len(telemetry.ticks)
    # While it runs, the share is the twin's estimate: the same inverse dynamics as the
    # session's metrics, recomputed here from the recorded motion (the record's first
    # sample has no predecessor to differentiate from, so it is left out).
    share = ch["elbow_effort_share"]
    running = ch["run_state"] == RunState.RUNNING
    assert running.sum() > 2000 and np.isfinite(share[running]).all()
    assert np.isnan(share[~running]).all()
    human = estimate_human_torque("elbow", parameter_set("elbow", session.model["parameters"]),
                                  *(ch[f"elbow_{f}"][:, None] for f in
                                    ("angle", "velocity", "device_torque")),
                                  1e-3)[:, 0]  # the emulator runs at 1 kHz
    expected = effort_share(human, ch["elbow_device_torque"])
    assert np.allclose(share[1:][running[1:]], expected[1:][running[1:]], rtol=0, atol=1e-12)
    assert 0.0 < np.median(share[running]) < 1.0  # both push: neither all nor nothing
    whole = {m.name: m.value for m in metrics if m.repetition is None}
    assert whole["repetitions"] == 1.0
    # the session's share, from the same estimate, unless its peak is implausible for the
    # patient (the emulator's arm is not the twin's defaults), and then flagged, not stored
    if any(e.details["metric"] == "peak_human_torque_elbow" and e.details["repetition"] is None
           for e in refused):
        assert "effort_share_elbow" not in whole and "peak_human_torque_elbow" not in whole
    else:
        assert 0.0 <= whole["effort_share_elbow"] <= 1.0


def test_a_restart_with_other_sensors_re_creates_the_receiver(spawn, server):
    m = server.manager
    first = start_emulator(spawn, server, "el-restart", "--sensors", "supply_voltage_v")
    before = run_to_end(server, "el-restart", ONE_REP)
    first.proc.send_signal(signal.SIGKILL)
    first.proc.wait(timeout=10)
    wait_until(lambda: m.devices()[0].state is DeviceState.OFFLINE, 10, "the device to go")
    # the same id again, now with three sensor channels and a lower start seq
    start_emulator(spawn, server, "el-restart", "--sensors",
                   "supply_voltage_v,motor_temperature_c,cuff_pressure_kpa")
    recent = m.recent("el-restart")
    assert recent.channels[-4:] == ("supply_voltage_v", "motor_temperature_c",
                                    "cuff_pressure_kpa", "elbow_effort_share")
    assert recent.latest()[recent.index["cuff_pressure_kpa"]] == 3.0
    after = run_to_end(server, "el-restart", ONE_REP)
    assert m.session("el-restart").state is SessionState.COMPLETED
    with m.reading() as conn:
        sessions = {s: store.get_session(conn, s) for s in (before, after)}
        telemetry = read_telemetry(conn, after)
        metrics = store.list_metrics(conn, after)
        events = store.list_events(conn, after)
    assert [sessions[s].status for s in (before, after)] == ["completed", "completed"]
    assert "cuff_pressure_kpa" not in sessions[before].model["channels"]
    assert "cuff_pressure_kpa" in sessions[after].model["channels"]
    assert telemetry.channels["motor_temperature_c"].tolist() == [2.0] * len(telemetry.ticks)
    assert np.all(np.diff(telemetry.ticks) == 1)
    whole = {m.name: m.value for m in metrics if m.repetition is None}
    assert whole["repetitions"] == 1.0
    # the session on the restarted device ran as any other: nothing refused or failed
    assert not [e for e in events if e.kind in ("refused", "error", "aborted", "gap")]
    assert (events[-1].kind, events[-1].message) == (
        "finished", "session completed: Elbow assist: 1 of 1 repetitions done")


def test_gaps_and_duplicates_are_session_events_stored_and_published(spawn, server):
    m = server.manager
    skip, lost, repeat = 7000, 25, 8000  # device seqs, inside the session below
    start_emulator(spawn, server, "el-lossy", "--skip", f"{skip}:{lost}",
                   "--repeat-batch-at", str(repeat))
    view = m.start_session("el-lossy", "P-01", "elbow_assist", {**ONE_REP, "reps": 3},
                           started_by="therapist A")
    wait_until(lambda: m.session("el-lossy").state in ENDED, 40, "the session to end")
    assert m.session("el-lossy").state is SessionState.COMPLETED
    with m.reading() as conn:
        events = store.list_events(conn, view.session_id)
        telemetry = read_telemetry(conn, view.session_id)
        metrics = store.list_metrics(conn, view.session_id)
    ticks = telemetry.ticks
    base = skip - int(ticks[np.flatnonzero(np.diff(ticks) > 1)[0]]) - 1
    assert 0 < base < skip, "the session must begin before the skipped seqs"
    # ticks are the device's seqs: the lost samples are missing ticks, nothing else is
    assert np.diff(ticks).tolist().count(lost + 1) == 1
    assert (np.diff(ticks) == 1).sum() == len(ticks) - 2
    irregular = [(e.kind, e.tick, e.details) for e in events
                 if e.kind in ("gap", "duplicate")]
    assert irregular[0] == ("gap", skip - base,
                            {"first_seq": skip, "last_seq": skip + lost - 1, "count": lost})
    # the whole batch holding seq `repeat` came twice: its 10 samples were dropped once
    kind, tick, details = irregular[1]
    assert len(irregular) == 2 and kind == "duplicate" and details["count"] == 10
    assert details["first_seq"] <= repeat <= details["last_seq"] == details["first_seq"] + 9
    assert tick == details["first_seq"] - base
    published = [json.loads(p) for k, p in server.published
                 if k == f"exotwin/session/{view.session_id}/events"]
    for kind, tick, _ in irregular:
        (doc,) = [d for d in published if d["type"] == kind]
        assert doc["t"] == pytest.approx(tick / 1000.0) and doc["device"] == "el-lossy"
    whole = {m.name: m.value for m in metrics if m.repetition is None}
    assert whole["repetitions"] == 3.0


def test_a_device_lost_mid_session_aborts_it_on_the_session_clock(spawn, server):
    m = server.manager
    child = start_emulator(spawn, server, "el-gone")
    view = m.start_session("el-gone", "P-01", "elbow_assist", ONE_REP,
                           started_by="therapist A")
    wait_until(lambda: m.session("el-gone").time_s > 1.0, 10, "a second of the session")
    child.proc.send_signal(signal.SIGKILL)
    wait_until(lambda: m.session("el-gone").state in ENDED, 15, "the session to end")
    assert m.session("el-gone").state is SessionState.ABORTED
    with m.reading() as conn:
        session = store.get_session(conn, view.session_id)
        events = store.list_events(conn, view.session_id)
        recorded = len(read_telemetry(conn, view.session_id).ticks)
    assert session.status == "aborted"
    (aborted,) = [e for e in events if e.kind == "aborted"]
    assert aborted.time_s > 1.0 and aborted.tick >= recorded
    wait_until(lambda: any(json.loads(p)["type"] == "aborted" for _, p in server.published),
               5, "the aborted event on the network")
    (doc,) = [json.loads(p) for _, p in server.published if json.loads(p)["type"] == "aborted"]
    assert doc["t"] == pytest.approx(aborted.time_s)


def test_a_session_on_a_simulated_device_process_replays_bit_exactly(server):
    """The demo's own device processes (`exotwin device --sim`), relaunched for the
    patient: the record holds the patient profile and where the session began on the
    device's tick counter, and the replay reproduces every channel of every sample."""
    from server.demo_devices import SimulatorProcesses
    from server.device_launch import LaunchState
    from sessions.replay import replay_session

    m = server.manager
    m.add_patient("P-LEFT", body_mass_kg=80.0, height_m=1.80, sex="female",
                  affected_side="left")
    simulators = SimulatorProcesses(server.endpoint, server.bridge)
    server.bridge.relaunch = simulators.relaunch
    try:
        simulators.launch("elbow", "el-sim")
        assert simulators.wait("el-sim").state is LaunchState.READY
        wait_until(lambda: m.recent("el-sim").written > 200, 10, "the device to stream")
        view = m.start_session("el-sim", "P-LEFT", "elbow_assist", ONE_REP,
                               started_by="therapist A", seed=11)
        wait_until(lambda: m.session("el-sim").state in ENDED, 40, "the session to end")
    finally:
        simulators.close()
    assert m.session("el-sim").state is SessionState.COMPLETED
    with m.reading() as conn:
        session = store.get_session(conn, view.session_id)
        events = store.list_events(conn, view.session_id)
        report = replay_session(conn, view.session_id)
    profile = session.model["patient_profile"]
    assert (profile["affected_side"], profile["seed"]) == ("left", 11)
    (clock,) = [e for e in events if e.kind == "device_clock"]
    assert clock.details["tick_offset"] > 0  # the process ticked before the session
    assert report.samples > 4000 and report.divergence is None, report.summary()
    assert report.identical, report.summary()
