"""The session manager with real devices: an in-process virtual-device FMU paced in real time,
and a device host over Zenoh on loopback. Sessions run in real time, so the timings here
are wall-clock seconds."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from fmus.devices import device as device_spec
from server.backend import DeviceState, Notice, SessionError, SessionState
from server.device_host import run_simulated_device
from server.directory_bridge import DirectoryBridge
from server.live_devices import LocalDevice
from server.protocol import channel_names, decode_event, rows_to_samples, samples_to_rows
from server.recent_telemetry import RecentTelemetry
from server.session_manager import SessionManager
from server.transport import ZenohTransport, free_tcp_port, tcp_endpoint, zenoh_config
from sessions import store
from sessions.device_interface import RunState, SafetyFlag
from sessions.history import patient_history
from sessions.replay import replay_session
from sessions.simulated.virtual import simulated_device
from sessions.telemetry import read_telemetry
from tests.support import Therapist, processes_naming, wait_until

DEG = math.pi / 180


@pytest.fixture
def manager(tmp_path, built_fmus) -> Iterator[tuple[SessionManager, list[Notice]]]:
    m = SessionManager(str(tmp_path / "exotwin.sqlite")).start()
    notices: list[Notice] = []
    m.on_notice(notices.append)
    m.add_patient("P-01", body_mass_kg=70.0, height_m=1.75, sex="male", affected_side="left")
    therapist = Therapist(m)
    yield m, notices
    therapist.close()
    m.close()


def elbow(m: SessionManager) -> LocalDevice:
    device = LocalDevice("elbow", "el-test")
    m.add_device(device)
    wait_until(lambda: m.recent("el-test").written > 100, 5, "the device to stream")
    return device


def angle_now(m: SessionManager, device_id: str = "el-test") -> float:
    recent = m.recent(device_id)
    return float(recent.latest()[recent.index["elbow_angle"]])


# --------------------------------------------------------------------------- pure pieces


def test_samples_to_rows_inverts_the_wire_layout(built_fmus):
    device = simulated_device("knee_ankle", device_spec("knee_ankle").default_parameters())
    device.start()
    rows = np.array([device.tick().copy() for _ in range(25)])
    device.close()
    n_sensors = len(device.channels) - 3 - 6 * 2
    back = samples_to_rows(rows_to_samples(rows, 1, 2, n_sensors))
    assert back.tobytes() == rows.tobytes()  # bit for bit, NaNs included
    sensors = device.channels[3 + 12:]
    assert channel_names(device.joints, sensors) == device.channels


def test_recent_telemetry_keeps_the_last_seconds_in_time_order():
    recent = RecentTelemetry(("t", "x"), rate_hz=100.0, seconds=1.0)
    assert recent.latest() is None and len(recent.window(1.0)) == 0
    for start in range(0, 250, 30):  # 250 samples through a 100-sample ring
        t = np.arange(start, min(start + 30, 250), dtype=float)
        recent.append(np.column_stack([t, 2 * t]))
    window = recent.window(5.0)
    assert window[:, 0].tolist() == list(range(150, 250))  # at most what is kept
    assert recent.window(0.5)[:, 0].tolist() == list(range(200, 250))
    decimated = recent.window(1.0, step=7)
    assert (decimated[:, 0] % 7 == 0).all()  # anchored to the stream, not to the window
    means = recent.window(1.0, step=10, average=True)
    assert means[:, 0].tolist() == [154.5 + 10 * k for k in range(10)]
    partial = recent.window(0.95, step=10, average=True)  # starts mid-block: whole ones only
    assert partial[:, 0].tolist() == [164.5 + 10 * k for k in range(9)]
    assert recent.latest().tolist() == [249.0, 498.0]


# --------------------------------------------------------------------------- in process


def test_live_session_changes_are_acked_within_a_setpoint_period_and_logged(manager):
    m, notices = manager
    device = elbow(m)
    view = m.start_session("el-test", "P-01", "elbow_assist", {"reps": 5},
                           started_by="therapist A")
    assert (view.state, view.assist) == (SessionState.RUNNING, {"elbow": 0.5})
    assert m.devices()[0].session_id == view.session_id
    recent = m.recent("el-test")
    share = recent.index["elbow_effort_share"]

    time.sleep(2.0)
    before = recent.window(1.0)[:, share].mean()
    # The change reaches the device without the session thread, here kept busy on
    # purpose as a long SQLite commit would keep it: the ack comes while it is still
    # busy, and the session records the change once it is free. (The latency itself is
    # a timing number: exotwin bench.)
    busy, free = threading.Event(), threading.Event()
    blocker = threading.Thread(target=m.call, args=(lambda conn: (busy.set(), free.wait(30)),),
                               kwargs={"timeout_s": 40})
    blocker.start()
    try:
        assert busy.wait(10)
        gain = m.set_assist_gain("el-test", "elbow", 1.0, "therapist A")
        assert gain.accepted, gain.message
        assert not free.is_set() and device.device.assist_gain[0] == 1.0
    finally:
        free.set()
        blocker.join(40)
    wait_until(lambda: m.session("el-test").assist == {"elbow": 1.0}, 6,
               "the session to record the change")
    # the device carries all the static torque now: the patient's share falls
    wait_until(lambda: recent.window(1.0)[:, share].mean() < before - 0.1, 6,
               "the patient's effort share to fall")

    # narrow the range while the forearm is well below the new limit
    wait_until(lambda: angle_now(m) < 50 * DEG, 6, "the forearm low in its sweep")
    rom = m.set_range_of_motion("el-test", "elbow", 20 * DEG, 70 * DEG, "therapist B")
    assert rom.accepted, rom.message
    # the ack comes from the device; the session's view follows once it is recorded
    wait_until(lambda: m.session("el-test").range_of_motion["elbow"] == pytest.approx(
        (20 * DEG, 70 * DEG)), 6, "the session to record the range")
    time.sleep(2.5)  # a full sweep up to the new limit and back

    wait_until(lambda: abs(float(m.recent("el-test").latest()[
        m.recent("el-test").index["elbow_velocity"]])) > 0.3, 6, "the forearm moving")
    estop = m.emergency_stop("console test")["el-test"]
    assert estop.accepted, estop.message
    # the protocol gives up, the last motion is recorded, the session ends as stopped
    wait_until(lambda: m.session("el-test").state is SessionState.STOPPED, 3, "the session to end")
    assert m.devices()[0].session_id is None
    assert m.devices()[0].state is DeviceState.EMERGENCY_STOP  # the device stays held
    with pytest.raises(SessionError, match="no session"):
        m.resume("el-test", "therapist A")
    cleared = m.clear_emergency_stop("el-test", "therapist A")
    assert cleared.accepted, cleared.message
    wait_until(lambda: m.devices()[0].state is DeviceState.STOPPED, 2, "the e-stop to clear")

    with m.reading() as conn:
        session = store.get_session(conn, view.session_id)
        assert session.status == "stopped"
        telemetry = read_telemetry(conn, view.session_id)
        changes = store.list_parameter_changes(conn, view.session_id)
        events = [e.kind for e in store.list_events(conn, view.session_id)]
        commands = store.list_device_commands(conn, view.session_id)
        metrics = {x.name for x in store.list_metrics(conn, view.session_id)}
        # the therapist's changes and the e-stop came from other threads at arbitrary
        # moments; the record still replays exactly, each at the tick its ack named
        report = replay_session(conn, view.session_id)
    assert report.identical, report.summary()
    ticks = telemetry.ticks
    assert ticks[0] == 1 and np.all(np.diff(ticks) == 1)  # every sample, once, in order
    logged = [(c.name, c.old_value, c.new_value, c.changed_by, c.tick) for c in changes]
    assert ("assist_gain.elbow", 0.5, 1.0, "therapist A", gain.tick) in logged
    assert ("range_of_motion.elbow.high", pytest.approx(110 * DEG), pytest.approx(70 * DEG),
            "therapist B", rom.tick) in logged
    assert ("emergency_stop", 0, 1, "console test", estop.tick) in logged
    angle = telemetry.channels["elbow_angle"]
    settled = ticks > rom.tick + 300
    before_estop = ticks <= estop.tick
    assert angle[~settled & (ticks < rom.tick)].max() > 90 * DEG  # it did go higher before
    assert angle[settled & before_estop].max() < 72 * DEG  # and stops at the new limit now
    flags = telemetry.channels["safety"].astype(int)
    assert not (flags[ticks <= estop.tick] & SafetyFlag.ESTOP).any()
    held = ticks > estop.tick
    assert (flags[held] & SafetyFlag.ESTOP).all()
    assert ticks[-1] - estop.tick >= 490  # the settling half second is recorded
    velocity = telemetry.channels["elbow_velocity"]
    assert abs(velocity[ticks == estop.tick][0]) > 0.3
    halted = ticks[held & (np.abs(velocity) < 0.05)][0] - estop.tick
    assert halted <= 100  # ms: the brakes hold the forearm within a tenth of a second
    names = [c.command for c in commands]
    assert names[:3] == ["set_range_of_motion", "set_assist_gain", "start"]
    assert not any(c.command == "set_setpoint" and c.tick > estop.tick for c in commands)
    assert {"started", "estop", "stopped", "finished"} <= set(events)
    assert "refused" not in events
    assert {"effort_share_elbow", "rom_elbow"} <= metrics
    kinds = [n.kind for n in notices]
    assert "estop" in kinds and "finished" in kinds and kinds[-1] == "cleared"


def test_session_completes_by_itself_and_frees_the_device(manager):
    m, notices = manager
    elbow(m)
    view = m.start_session("el-test", "P-01", "elbow_assist",
                           {"reps": 1, "rest_s": 0.0}, started_by="therapist A")
    wait_until(lambda: m.session("el-test").state is not SessionState.RUNNING, 10,
               "the session to end")
    final = m.session("el-test")
    assert final.state is SessionState.COMPLETED and final.repetition == 1
    assert not m.has_session("el-test")
    with m.reading() as conn:
        assert store.get_session(conn, view.session_id).status == "completed"
        history = patient_history(conn, "P-01")
        # paced in real time, fed through the session thread, yet a pure function of its
        # parameters, seed and command timeline: the replay is identical, bit for bit
        report = replay_session(conn, view.session_id)
    assert report.identical, report.summary()
    assert report.samples == round(final.time_s * 1000)
    assert [s.session.id for s in history.sessions] == [view.session_id]
    assert "effort_share_elbow" in history.trends
    # the device is free again: a second session starts on it
    again = m.start_session("el-test", "P-01", "elbow_assist", {}, started_by="therapist A")
    assert again.session_id != view.session_id
    m.close()  # a running session ends as stopped at shutdown, with a reason
    with store.open_store(m.db_path) as conn:
        assert store.get_session(conn, again.session_id).status == "stopped"
        stops = store.list_events(conn, again.session_id, kind="stop")
    assert stops and "shut down" in stops[0].message


def test_a_slider_drag_is_one_logged_change_from_its_first_value_to_its_last(manager):
    m, _ = manager
    elbow(m)
    view = m.start_session("el-test", "P-01", "elbow_assist", {"reps": 20},
                           started_by="therapist A")

    def changes() -> list[store.ParameterChange]:
        with m.reading() as conn:
            return store.list_parameter_changes(conn, view.session_id)

    drag = [m.set_assist_gain("el-test", "elbow", g, "therapist A", dragging=True)
            for g in (0.45, 0.4, 0.3, 0.25, 0.2)]
    assert all(a.accepted for a in drag), [a.message for a in drag]
    # every value reached the device at once (the therapist feels the drag) ...
    wait_until(lambda: m.session("el-test").assist == {"elbow": 0.2}, 6,
               "the session to record the drag's values")
    # ... and the log gets one change once the drag has been quiet for DRAG_QUIET_S
    logged = wait_until(changes, 15, "the drag in the parameter-change log")
    assert [(c.name, c.old_value, c.new_value, c.changed_by, c.tick) for c in logged] == [
        ("assist_gain.elbow", 0.5, 0.2, "therapist A", drag[-1].tick)]
    # a committed value is logged at once, from where the drag left it
    typed = m.set_assist_gain("el-test", "elbow", 0.7, "therapist A")
    wait_until(lambda: len(changes()) == 2, 6, "the typed value in the log")
    assert (changes()[1].old_value, changes()[1].new_value, changes()[1].tick) == (
        0.2, 0.7, typed.tick)
    # a range drag still under way when the session stops is logged before it ends
    for high in (100, 90, 80):
        assert m.set_range_of_motion("el-test", "elbow", 20 * DEG, high * DEG,
                                     "therapist B", dragging=True).accepted
    m.stop("el-test", "therapist B")
    with m.reading() as conn:
        ranges = [(c.name, c.new_value, c.changed_by) for c in changes()
                  if c.name.startswith("range_of_motion")]
        commands = [c for c in store.list_device_commands(conn, view.session_id)
                    if c.command == "set_assist_gain"]
        report = replay_session(conn, view.session_id)
    assert ranges[-1] == ("range_of_motion.elbow.high", pytest.approx(80 * DEG), "therapist B")
    assert [n for n, _, _ in ranges].count("range_of_motion.elbow.high") == 1
    assert len(commands) == 1 + len(drag) + 1  # the start's, every dragged one, the typed
    assert report.identical, report.summary()


def test_bad_requests_are_refused_and_write_nothing(manager):
    m, _ = manager
    elbow(m)
    cases = [
        (("el-test", "P-01", "no_such_protocol", {}), "unknown protocol"),
        (("el-test", "P-01", "knee_ankle_assist", {}), "does not run on a elbow"),
        (("el-test", "P-01", "elbow_assist", {"reps": 0}), "reps"),
        (("el-test", "P-01", "elbow_assist", {"low_deg": 100, "high_deg": 50}), "low_deg"),
        (("el-test", "NOBODY", "elbow_assist", {}), "unknown patient"),
        (("el-404", "P-01", "elbow_assist", {}), "no device"),
    ]
    for args, message in cases:
        with pytest.raises(SessionError, match=message):
            m.start_session(*args, started_by="therapist A")
    with m.reading() as conn:
        assert store.list_sessions(conn) == []
    refused = m.set_assist_gain("el-test", "elbow", 0.3, "therapist A")
    assert not refused.accepted and "no session" in refused.message
    with pytest.raises(SessionError, match="already exists"):
        m.add_patient("P-01", body_mass_kg=70.0, height_m=1.75, sex="male")
    m.start_session("el-test", "P-01", "elbow_assist", {}, started_by="therapist A")
    with pytest.raises(SessionError, match="already runs session"):
        m.start_session("el-test", "P-01", "elbow_assist", {}, started_by="therapist B")
    refused = m.set_assist_gain("el-test", "elbow", 1.5, "therapist A")
    assert not refused.accepted and "outside [0, 1]" in refused.message


# --------------------------------------------------------------------------- over Zenoh


def test_zenoh_device_session_is_recorded_in_session_ticks(manager):
    m, notices = manager
    endpoint = tcp_endpoint(free_tcp_port())
    transport = ZenohTransport.open(zenoh_config(listen=[endpoint]))
    bridge = DirectoryBridge(m)
    bridge.open(transport)
    published = []  # what any other client sees of the session's events
    events_handle = transport.subscribe("exotwin/session/*/events",
                                        lambda key, payload: published.append((key, payload)))
    stop = threading.Event()
    host = threading.Thread(target=run_simulated_device,
                            args=("elbow", "el-zenoh", zenoh_config(connect=[endpoint])),
                            kwargs={"stop_event": stop}, daemon=True)
    host.start()
    try:
        wait_until(lambda: any(d.device_id == "el-zenoh" for d in m.devices()), 10,
                   "the device to be discovered")
        wait_until(lambda: m.recent("el-zenoh").written > 700, 5, "0.7 s of telemetry")
        device = m.devices()[0]
        assert (device.source, device.kind, device.simulated) == ("zenoh", "elbow", True)
        assert device.state is DeviceState.IDLE_HOLDING  # no session: the watchdog hold is its rest
        view = m.start_session("el-zenoh", "P-01", "elbow_assist", {},
                               started_by="therapist A")
        time.sleep(1.0)
        gain = m.set_assist_gain("el-zenoh", "elbow", 0.9, "therapist A")
        assert gain.accepted, gain.message
        time.sleep(0.3)
        estop = m.emergency_stop("console test")["el-zenoh"]
        assert estop.accepted, estop.message
        wait_until(lambda: m.session("el-zenoh").state is SessionState.STOPPED, 3,
                   "the session to end")
        wait_until(lambda: any(b"estop" in p for _, p in published), 3, "the e-stop event")
    finally:
        del events_handle
        stop.set()
        host.join(5)
        bridge.close()
        transport.close()
    with m.reading() as conn:
        telemetry = read_telemetry(conn, view.session_id)
        commands = store.list_device_commands(conn, view.session_id)
        events = store.list_events(conn, view.session_id)
    ticks = telemetry.ticks
    assert ticks[0] == 1 and np.all(np.diff(ticks) == 1)
    run_state = telemetry.channels["run_state"]
    start = next(c.tick for c in commands if c.command == "start")
    assert (run_state[ticks <= start] != RunState.RUNNING).all()
    assert run_state[ticks == start + 1][0] == RunState.RUNNING  # the ack names that sample
    gains = telemetry.channels["elbow_motor_command"]
    assert gain.tick in [c.tick for c in commands if c.command == "set_assist_gain"]
    flags = telemetry.channels["safety"].astype(int)
    assert not (flags[ticks <= estop.tick] & SafetyFlag.ESTOP).any()
    assert (flags[ticks > estop.tick] & SafetyFlag.ESTOP).all()
    estop_events = [e for e in events if e.kind == "estop"]
    assert [e.tick for e in estop_events] == [estop.tick]  # read from the safety word
    # No setpoints went to the held device, and the final STOP is accepted even though
    # the e-stop is latched (ending a session is never refused).
    refused = [e.message for e in events if e.kind == "refused"]
    assert refused == [], refused
    assert not any(c.command == "set_setpoint" and c.tick > estop.tick for c in commands)
    assert np.isfinite(gains).all()
    keys = {k for k, _ in published}
    assert keys == {f"exotwin/session/{view.session_id}/events"}
    kinds = {decode_event(p)["type"] for _, p in published}
    assert "estop" in kinds
    # a simulated device over the wire is told what its patient is asked to do
    assert any(c.command == "set_patient_cue" for c in commands)
    assert any(n.kind == "device" and "appeared" in n.message for n in notices)


def test_a_relaunched_device_takes_the_patient_and_others_keep_running(manager):
    """serve's demo devices are device_host processes, restarted for each session's
    patient; the restart happens outside the session thread, so a session already running
    on another device is not starved (its device would hold on its watchdog)."""
    from server.demo_devices import SimulatorProcesses
    from server.device_launch import LaunchState

    m, _ = manager
    m.add_patient("P-TALL", body_mass_kg=95.0, height_m=1.90, sex="male")
    elbow(m)
    running = m.start_session("el-test", "P-01", "elbow_assist", {}, started_by="therapist A")
    endpoint = tcp_endpoint(free_tcp_port())
    transport = ZenohTransport.open(zenoh_config(listen=[endpoint]))
    bridge = DirectoryBridge(m)
    simulators = SimulatorProcesses(endpoint, bridge)
    bridge.relaunch = simulators.relaunch
    bridge.open(transport)
    try:
        simulators.launch("elbow", "el-proc")
        assert simulators.wait("el-proc").state is LaunchState.READY
        before = bridge.directory.device("el-proc")
        default_mass = before.info.model_parameters["forearm_mass"]
        started = time.monotonic()
        view = m.start_session("el-proc", "P-TALL", "elbow_assist", {},
                               started_by="therapist B")
        took = time.monotonic() - started
        after = bridge.directory.device("el-proc")
        assert after is not before  # a new process
        assert after.info.model_parameters["forearm_mass"] > default_mass * 1.2
        time.sleep(0.5)
        assert m.session("el-proc").state is SessionState.RUNNING
        with m.reading() as conn:
            model = store.get_session(conn, view.session_id).model
            assert model["parameters"]["forearm_mass"] == after.info.model_parameters[
                "forearm_mass"]
            events = [e.kind for e in store.list_events(conn, running.session_id)]
        assert took > 0.5  # the restart outlasted the device watchdog (0.5 s) ...
        assert "watchdog" not in events and m.session("el-test").state is SessionState.RUNNING
        m.stop("el-proc", "therapist B")
    finally:
        simulators.close()
        bridge.close()
        transport.close()


# --------------------------------------------------------------------------- serve


def test_serve_refuses_to_leave_loopback_unless_told(tmp_path):
    from server.serve import serve

    with pytest.raises(ValueError, match="allow-remote"):
        serve(host="0.0.0.0", port=0, db=str(tmp_path / "x.sqlite"), demo=False)
    assert not (tmp_path / "x.sqlite").exists()  # refused before anything was opened


def test_serve_shuts_down_cleanly_ending_a_running_session(tmp_path, built_fmus):
    """A stop (what SIGINT/SIGTERM set) ends a running session as stopped, with its
    metrics, and the device processes go away."""
    from server.serve import Served, serve

    db = tmp_path / "exotwin.sqlite"
    stop = threading.Event()
    served: list[Served] = []
    thread = threading.Thread(target=serve, kwargs=dict(
        port=0, db=str(db), demo_kinds=("elbow",), stop=stop, on_ready=served.append))
    thread.start()
    try:
        wait_until(lambda: served, 30, "the console")
        s = served[0]
        assert s.url.startswith("http://127.0.0.1:")
        (device_id,) = s.device_ids
        assert s.simulators is not None and s.simulators.wait(device_id).state.value == "ready"
        view = s.manager.start_session(device_id, "DEMO-01", "elbow_assist", {},
                                       started_by="therapist A")
        time.sleep(1.0)
    finally:
        stop.set()
        thread.join(60)
    assert not thread.is_alive()
    with store.open_store(db) as conn:
        session = store.get_session(conn, view.session_id)
        assert session.status == "stopped"
        assert store.list_metrics(conn, view.session_id)  # computed at the stop
        assert [p.code for p in store.list_patients(conn)] == ["DEMO-01"]
    assert processes_naming(device_id) == []  # the device process exited with the server
