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
from sessions.reported_parameters import check_model_parameters, parameter_names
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
    assert (events[-1].kind, events[-1].message) == ("finished", "session completed")


def test_a_device_without_an_effort_share_channel_gets_the_servers(spawn, server):
    start_emulator(spawn, server, "el-noshare", "--sensors", "supply_voltage_v")
    recent = server.manager.recent("el-noshare")
    assert "elbow_effort_share" in recent.index  # the console's channel, derived here
    # the emulator measures no human torque: the share is "not measured", not invented
    assert math.isnan(recent.latest()[recent.index["elbow_effort_share"]])

    session_id = run_to_end(server, "el-noshare", ONE_REP)
    assert server.manager.session("el-noshare").state is SessionState.COMPLETED
    with server.manager.reading() as conn:
        telemetry = read_telemetry(conn, session_id)
        metrics = store.list_metrics(conn, session_id)
    assert np.isnan(telemetry.channels["elbow_effort_share"]).all()
    assert telemetry.channels["supply_voltage_v"].tolist() == [1.0] * len(telemetry.ticks)
    whole = {m.name: m.value for m in metrics if m.repetition is None}
    # the twin's estimate gives the session's share from the recorded motion
    assert whole["repetitions"] == 1.0 and 0.0 <= whole["effort_share_elbow"] <= 1.0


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
    assert [sessions[s].status for s in (before, after)] == ["completed", "completed"]
    assert "cuff_pressure_kpa" not in sessions[before].model["channels"]
    assert "cuff_pressure_kpa" in sessions[after].model["channels"]
    assert telemetry.channels["motor_temperature_c"].tolist() == [2.0] * len(telemetry.ticks)
    assert np.all(np.diff(telemetry.ticks) == 1)
    whole = {m.name: m.value for m in metrics if m.repetition is None}
    assert whole["repetitions"] == 1.0
