"""Simulated devices over the device protocol, and the server's directory of devices.

The process tests run `python -m server.cli device` (`exotwin device`) as a separate
process on 127.0.0.1 (scouting off, explicit ports) and talk to it only through
`DeviceDirectory`, as the server does with hardware. Device processes stop when the test
closes their stdin and after a hard --duration whatever happens.
"""

from __future__ import annotations

import os
import signal
import struct
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from server.device_host import DeviceHost, device_info, make_device, validate_command
from server.directory import DeviceDirectory, DirectoryEvent, RemoteDevice
from server.protocol import (
    ALL_JOINTS,
    BatchFlag,
    Command,
    CommandType,
    ProtocolError,
    RefusalReason,
    SafetyFlag,
    ack_key,
    command_key,
    decode_ack,
    decode_info,
    decode_state_batch,
    encode_command,
    encode_info,
    state_key,
)
from server.transport import (
    InMemoryTransport,
    ZenohTransport,
    free_tcp_port,
    tcp_endpoint,
    zenoh_config,
)
from sessions.device_interface import ControlMode, RunState
from tests.support import Child, wait_until

REPO = Path(__file__).resolve().parents[1]
DEVICE_LIFETIME_S = 30.0


@pytest.fixture
def spawn_device(spawn: Callable[..., Child]) -> Callable[..., Child]:
    """`exotwin device ...` as a child process; it stops when its stdin closes, and after
    DEVICE_LIFETIME_S whatever happens."""
    def start(*args: str) -> Child:
        return spawn("-m", "server.cli", "device", *args, "--stop-on-stdin-eof",
                     "--duration", str(DEVICE_LIFETIME_S))

    return start


def stop_device(device: Child) -> dict:
    """Close its stdin (a clean stop) and return its final statistics."""
    device.close_stdin()
    doc = device.expect_event("stopped", 10.0)
    device.proc.wait(timeout=5)
    return doc["stats"]


class Recorder:
    """What a DeviceDirectory reports, collected thread-safely."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.events: list[DirectoryEvent] = []
        self.chunks: dict[str, list[np.ndarray]] = {}

    def on_event(self, event: DirectoryEvent) -> None:
        with self.lock:
            self.events.append(event)

    def on_samples(self, device_id: str, samples: np.ndarray) -> None:
        with self.lock:
            self.chunks.setdefault(device_id, []).append(samples.copy())

    def kinds(self, device_id: str) -> list[str]:
        with self.lock:
            return [e.kind for e in self.events if e.device_id == device_id]

    def samples(self, device_id: str) -> np.ndarray:
        with self.lock:
            return np.concatenate(self.chunks[device_id])

    def count(self, device_id: str) -> int:
        with self.lock:
            return sum(len(c) for c in self.chunks.get(device_id, []))


def open_directory(config, recorder: Recorder) -> tuple[ZenohTransport, DeviceDirectory]:
    transport = ZenohTransport.open(config)
    directory = DeviceDirectory(transport, on_samples=recorder.on_samples,
                                on_event=recorder.on_event, check_period_s=0.02)
    return transport, directory


def replay(kind: str, timeline: list[tuple[int, Command]], last_seq: int) -> np.ndarray:
    """Samples 1..last_seq of a local device given each command at the tick its remote ack
    named: a simulated device is a pure function of its commands' timeline."""
    transport = InMemoryTransport()
    batches = []
    transport.subscribe(state_key("twin"), lambda _k, p: batches.append(decode_state_batch(p)))
    device = make_device(kind)
    host = DeviceHost(device, "twin", transport)
    for tick, cmd in sorted(timeline, key=lambda item: item[0]):
        # applied at the top of the tick that produces sample `tick`
        host.run(duration_s=(tick - 1 - device.tick_count) * device.dt, realtime=False)
        transport.publish(command_key("twin"), encode_command(cmd))
    host.run(duration_s=(last_seq - device.tick_count) * device.dt, realtime=False)
    host.close()
    return np.concatenate([b.samples for b in batches])


# --------------------------------------------------------------------------- in-process


def test_batches_are_the_device_channels_bit_for_bit_and_flag_stream_start_once():
    transport = InMemoryTransport()
    batches = []
    transport.subscribe(state_key("sts-1"), lambda _k, p: batches.append(decode_state_batch(p)))
    host = DeviceHost(make_device("sit_to_stand"), "sts-1", transport, batch_size=10)
    twin = make_device("sit_to_stand")  # same parameters and seed: a deterministic copy
    host.run(duration_s=0.055, realtime=False)
    host.close()  # flushes the last, partial batch
    rows = np.array([twin.tick().copy() for _ in range(55)])

    assert [len(b) for b in batches] == [10] * 5 + [5]
    assert [b.flags for b in batches] == [BatchFlag.STREAM_START] + [0] * 5
    s = np.concatenate([b.samples for b in batches])
    np.testing.assert_array_equal(s["seq"], np.arange(1, 56))
    np.testing.assert_array_equal(s["t"], rows[:, 0])  # t = seq · dt, the same floats
    ch = {name: i for i, name in enumerate(twin.channels)}
    for j, joint in enumerate(twin.joints):
        for f in ("angle", "velocity", "setpoint", "device_torque", "human_torque",
                  "motor_command"):
            np.testing.assert_array_equal(s["joints"][f][:, j], rows[:, ch[f"{joint}_{f}"]])
    info = device_info(twin, "sts-1")
    for i, name in enumerate(info.sensors):
        np.testing.assert_array_equal(s["sensors"][:, i], rows[:, ch[name]])
    assert info.sensors[-3:] == ("ankle_effort_share", "knee_effort_share", "hip_effort_share")


def test_info_document_states_mechanical_limits_parameters_and_sensors():
    device = make_device("knee_ankle")
    info = decode_info(encode_info(device_info(device, "ka-1")))
    assert info.kind.label == "knee_ankle" and info.simulated
    assert info.control_rate_hz == 1000.0 and info.batch_size == 10
    limits = device.limits.mechanical_range
    assert [(j.name, j.min_rad, j.max_rad) for j in info.joints] == [
        ("ankle", limits[0][0], limits[0][1]), ("knee", limits[1][0], limits[1][1])]
    assert {j.motor_command_unit for j in info.joints} == {"N"}
    assert info.model_parameters["shank_length"] == device.parameters.shank_length
    assert all(isinstance(v, float) for v in info.model_parameters.values())
    assert info.sensors[0] == "ankle_spring_deflection"
    assert len(info.sensors) == len(device.channels) - 3 - 6 * 2


def test_commands_are_refused_in_the_documented_order():
    def payload(ctype: int, joint: int, values: tuple[float, ...]) -> bytes:
        head = struct.pack("<4sHBBQBBBBI", b"EXOT", 1, 2, 0, 7, ctype, joint, len(values), 0, 0)
        return head + struct.pack(f"<{len(values)}d", *values)

    def reason(raw: bytes) -> RefusalReason:
        return validate_command(raw, n_joints=2)[3].reason

    assert reason(payload(2, 0, (0.5,))[:-1]) == RefusalReason.MALFORMED  # length ≠ 24 + 8n
    assert reason(payload(99, 0, (0.5,))) == RefusalReason.UNKNOWN_COMMAND
    assert reason(payload(2, 2, (0.5,))) == RefusalReason.BAD_JOINT
    assert reason(payload(99, 2, ())) == RefusalReason.UNKNOWN_COMMAND  # type before joint
    assert reason(payload(2, 0, (0.5, 0.5))) == RefusalReason.MALFORMED  # n wrong for type
    assert reason(payload(4, 0, ())) == RefusalReason.MALFORMED  # START needs joint 255
    assert reason(payload(3, 0, (1.0, 0.5))) == RefusalReason.MALFORMED  # min > max
    assert reason(payload(1, ALL_JOINTS, (1.0, 0.0))) == RefusalReason.MALFORMED  # 2·J values
    assert reason(payload(2, 1, (float("nan"),))) == RefusalReason.MALFORMED
    seq, ctype, cmd, ok = validate_command(payload(2, 1, (0.5,)), n_joints=2)
    assert (seq, ctype, ok.accepted) == (7, 2, True)
    assert cmd == Command(7, CommandType.SET_ASSIST_GAIN, 1, (0.5,))
    with pytest.raises(ProtocolError):  # too short to trust its seq: not answered at all
        validate_command(payload(2, 0, (0.5,))[:20], n_joints=2)


def test_device_state_refusals_and_effective_times():
    transport = InMemoryTransport()
    acks = {}
    transport.subscribe(ack_key("ka-2"), lambda _k, p: acks.setdefault(decode_ack(p).seq,
                                                                       decode_ack(p)))
    batches = []
    transport.subscribe(state_key("ka-2"), lambda _k, p: batches.append(decode_state_batch(p)))
    host = DeviceHost(make_device("knee_ankle"), "ka-2", transport)
    host.open()

    def send(seq: int, ctype: CommandType, joint: int = ALL_JOINTS, values=()) -> None:
        transport.publish(command_key("ka-2"), encode_command(Command(seq, ctype, joint, values)))

    host.run(duration_s=0.02, realtime=False)
    send(1, CommandType.PAUSE)  # idle: nothing to pause
    send(2, CommandType.SETPOINT, 0, (3.0, 0.0))  # outside the range: accepted, then clamped
    send(3, CommandType.SET_RANGE_OF_MOTION, 1, (0.1, 1.0))  # below the knee's stop (0.6)
    send(4, CommandType.START)
    host.run(duration_s=0.01, realtime=False)
    send(5, CommandType.EMERGENCY_STOP)
    send(6, CommandType.SET_ASSIST_GAIN, 0, (0.5,))
    host.run(duration_s=0.005, realtime=False)
    send(7, CommandType.CLEAR_EMERGENCY_STOP)
    host.run(duration_s=0.005, realtime=False)
    host.close()
    reasons = {seq: ack.reason for seq, ack in acks.items()}
    assert reasons == {1: RefusalReason.INVALID_STATE, 2: RefusalReason.NONE,
                       3: RefusalReason.OUT_OF_RANGE, 4: RefusalReason.NONE,
                       5: RefusalReason.NONE, 6: RefusalReason.ESTOP_ACTIVE,
                       7: RefusalReason.NONE}
    assert "mechanical" in acks[3].text
    s = np.concatenate([b.samples for b in batches])
    running = s["run_state"] == RunState.RUNNING
    # the 3 rad ankle setpoint is held at the range's upper end, flagged
    hi = make_device("knee_ankle").range_of_motion[0, 1]
    assert np.all(s["joints"]["setpoint"][running, 0] == hi)
    assert np.all(s["safety"][running] & SafetyFlag.ROM_LIMIT)
    # Accepted: effective from the next tick's sample; refused: at the last sample's time.
    assert acks[4].device_time == pytest.approx(0.021)
    assert acks[1].device_time == pytest.approx(0.020)
    first_running = s["t"][np.flatnonzero(s["run_state"] == RunState.RUNNING)[0]]
    assert first_running == acks[4].device_time
    estop = (s["safety"] & SafetyFlag.ESTOP) != 0
    np.testing.assert_array_equal(s["t"][estop], [a * 1e-3 for a in range(31, 36)])
    assert acks[5].device_time == s["t"][estop][0] and acks[7].device_time == pytest.approx(0.036)
    # The protocol's e-stop also stops the run: STOPPED from the same sample on.
    assert (s["run_state"][estop] == RunState.STOPPED).all()
    assert host.stats.max_command_delay_ticks <= 1


def test_values_beyond_physical_bounds_and_fractional_integers_are_refused_before_a_fault():
    """Issue 13: 1e308 is finite, but no joint moves that fast and no actuator delivers that
    torque; a mode or a repetition count of 0.5 is not an integer."""
    transport = InMemoryTransport()
    acks = {}
    transport.subscribe(ack_key("ka-b"), lambda _k, p: acks.setdefault(decode_ack(p).seq,
                                                                       decode_ack(p)))
    batches = []
    transport.subscribe(state_key("ka-b"), lambda _k, p: batches.append(decode_state_batch(p)))
    device = make_device("knee_ankle")
    host = DeviceHost(device, "ka-b", transport)
    host.open()
    speed = device.limits.speed_cap
    torque = device.torque_capacity

    def send(seq: int, ctype: CommandType, values=()) -> None:
        transport.publish(command_key("ka-b"),
                          encode_command(Command(seq, ctype, ALL_JOINTS, values)))

    send(1, CommandType.START)
    send(2, CommandType.SETPOINT, (1.5, 0.0, 1.5, 1e308))  # knee velocity
    send(3, CommandType.SETPOINT, (1.5, speed[0], 1.5, 0.0))  # at the limit: accepted
    send(4, CommandType.SET_MODE, (2.0, 1e308, 0.0))  # load
    send(5, CommandType.SET_MODE, (0.5, 0.0, 0.0))  # not an integer
    send(6, CommandType.SET_MODE, (7.0, 0.0, 0.0))  # no such mode
    send(7, CommandType.PATIENT_CUE, (1.5, 0.0, 1e308, 1.5, 0.0, 0.0, 2.0))  # ankle push
    send(8, CommandType.PATIENT_CUE, (1.5, 0.0, 0.0, 1.5, 1e3, 0.0, 2.0))  # cue velocity
    send(9, CommandType.PATIENT_CUE, (1.5, 0.0, 0.0, 1.5, 0.0, 0.0, 2.5))  # repetitions
    send(10, CommandType.SET_MODE, (2.0, 0.9 * torque[0], 0.0))
    send(11, CommandType.SET_MODE, (0.0, 0.0, 0.0))
    send(12, CommandType.PATIENT_CUE, (1.5, 0.0, 0.0, 1.5, 0.0, 0.0, 2.0, 0.5))  # relaxed
    send(13, CommandType.PATIENT_CUE, (1.5, 0.0, 0.0, 1.5, 0.0, 0.0, 2.0, 1.0))
    # a maximal effort's push is a share of the patient's own maximum, in [-1, 1]
    send(14, CommandType.PATIENT_CUE, (1.5, 0.0, 1.0, 1.5, 0.0, -0.5, 2.0, 2.0))
    send(15, CommandType.PATIENT_CUE, (1.5, 0.0, 1.5, 1.5, 0.0, 0.0, 2.0, 2.0))
    send(16, CommandType.PATIENT_CUE, (1.5, 0.0, 0.0, 1.5, 0.0, 0.0, 2.0, 3.0))  # effort
    # back to following before the full-strength patient's maximum reaches the joints
    send(17, CommandType.PATIENT_CUE, (1.5, 0.0, 0.0, 1.5, 0.0, 0.0, 2.0, 0.0))
    host.run(duration_s=0.3, realtime=False)
    host.close()
    reasons = {seq: ack.reason for seq, ack in acks.items()}
    assert reasons == {1: RefusalReason.NONE, 2: RefusalReason.OUT_OF_RANGE,
                       3: RefusalReason.NONE, 4: RefusalReason.OUT_OF_RANGE,
                       5: RefusalReason.MALFORMED, 6: RefusalReason.OUT_OF_RANGE,
                       7: RefusalReason.OUT_OF_RANGE, 8: RefusalReason.OUT_OF_RANGE,
                       9: RefusalReason.MALFORMED, 10: RefusalReason.NONE,
                       11: RefusalReason.NONE, 12: RefusalReason.MALFORMED,
                       13: RefusalReason.NONE, 14: RefusalReason.NONE,
                       15: RefusalReason.OUT_OF_RANGE, 16: RefusalReason.MALFORMED,
                       17: RefusalReason.NONE}
    assert "ankle" in acks[15].text and "outside [-1, 1]" in acks[15].text
    assert "knee" in acks[2].text and "speed limit" in acks[2].text
    assert "ankle" in acks[7].text and "actuator capacity" in acks[7].text
    s = np.concatenate([b.samples for b in batches])
    assert not (s["safety"] & SafetyFlag.FAULT).any()  # nothing absurd reached the device
    info = device_info(device, "ka-b")
    assert [j.max_velocity_rad_s for j in info.joints] == list(speed)
    assert [j.max_torque_nm for j in info.joints] == torque.tolist()


def test_paced_loop_never_runs_ahead_of_real_time():
    host = DeviceHost(make_device("elbow"), "e-pace", InMemoryTransport())
    stats = host.run(duration_s=0.5)
    host.close()
    assert stats.ticks == 500
    # Absolute deadlines: tick k never starts before t0 + k·dt, so 500 ticks take at least
    # 0.5 s of wall time. How close to 0.5 s (drift, missed deadlines) depends on the
    # machine's load and is a benchmark number (server/bench_telemetry.py), not a test.
    assert stats.elapsed_s >= 0.499, stats.as_dict()
    assert stats.max_lateness_s >= 0.0 and stats.missed_deadlines <= stats.ticks


def test_remote_device_mirrors_the_simulated_device_methods():
    transport = InMemoryTransport()
    device = make_device("knee_ankle")
    host = DeviceHost(device, "ka-3", transport)
    host.open()
    remote = RemoteDevice(transport, host.info, ack_timeout_s=2.0)
    transport.subscribe(ack_key("ka-3"), remote.on_ack_payload)
    stop = threading.Event()
    runner = threading.Thread(target=host.run, kwargs={"duration_s": 10.0, "stop_event": stop})
    runner.start()
    try:
        rom = remote.set_range_of_motion("knee", 0.7, 1.5)
        assert rom.accepted and rom.tick > 0, rom.message
        assert remote.set_setpoint([1.0, 1.2], [0.0, 0.1]).accepted
        beyond = remote.set_setpoint([1.0, 1.6])  # knee above its new range: clamped
        assert beyond.accepted
        assert "not sent" in remote.set_setpoint([1.0, float("nan")]).message
        assert remote.set_setpoint([1.0]).accepted is False  # wrong shape, not sent
        assert remote.set_assist_gain("hip", 0.5).tick == -1  # no such joint, not sent
        assert remote.set_mode(ControlMode.ASSIST).accepted
        assert remote.set_mode(ControlMode.POSITION).accepted
        assert device.mode == ControlMode.POSITION
        assert not remote.set_mode(ControlMode.TORQUE, [0.0, 500.0]).accepted  # over capacity
        assert remote.set_patient_cue([1.0, 1.0], [0.0, 0.1], [0.0, 2.0], 3).accepted
        assert device.repetitions_done == 3
        assert remote.pause().accepted is False and remote.start().accepted
        assert remote.pause().accepted and remote.stop().accepted
    finally:
        stop.set()
        runner.join()
        host.close()
    assert device.range_of_motion[1].tolist() == [0.7, 1.5]
    assert device.run_state == RunState.STOPPED

    timeouts = []
    silent = RemoteDevice(InMemoryTransport(), host.info, ack_timeout_s=0.05,
                          on_timeout=timeouts.append)
    ack = silent.start()
    assert (ack.accepted, ack.tick) == (False, -1) and "no ack" in ack.message
    assert [c.type for c in timeouts] == [CommandType.START]


# --------------------------------------------------------------------------- over Zenoh


def test_discovered_device_streams_without_gaps_and_obeys_commands(spawn_device):
    endpoint = tcp_endpoint(free_tcp_port())
    rec = Recorder()
    transport, directory = open_directory(zenoh_config(listen=[endpoint]), rec)
    try:
        proc = spawn_device("--sim", "elbow", "--id", "el-1", "--connect", endpoint)
        proc.expect_event("ready")
        remote = directory.wait_for("el-1", timeout_s=10)
        status = directory.status("el-1")
        assert status is not None and (status.kind, status.simulated) == ("elbow", True)
        assert remote.joints == ("elbow",)
        assert remote.info.joints[0].max_rad == pytest.approx(150 * np.pi / 180)

        wait_until(lambda: rec.count("el-1") >= 1000, 5, "1 s of samples")
        s = rec.samples("el-1")
        np.testing.assert_array_equal(np.diff(s["seq"].astype(np.int64)), 1)
        np.testing.assert_allclose(s["t"], s["seq"] / 1000.0, rtol=0, atol=1e-12)
        stats = directory.receiver_stats("el-1")
        assert (stats.gaps, stats.missing, stats.duplicates, stats.malformed) == (0, 0, 0, 0)

        start = remote.start()
        assert start.accepted, start.message
        gain = remote.set_assist_gain(0, 0.8)
        assert gain.accepted, gain.message
        assert gain.tick > start.tick
        wait_until(lambda: rec.samples("el-1")["seq"][-1] >= gain.tick + 100, 3, "samples")
        s = rec.samples("el-1")
        first_running = s["seq"][np.flatnonzero(s["run_state"] == RunState.RUNNING)[0]]
        assert first_running == start.tick  # the ack's time is the first sample reflecting it
        # The remote samples are those of a local twin given the same commands at the
        # ticks the acks named, bit for bit; without the gain command they differ from
        # exactly that tick on.
        last = gain.tick + 100
        timeline = [(start.tick, Command(1, CommandType.START)),
                    (gain.tick, Command(2, CommandType.SET_ASSIST_GAIN, 0, (0.8,)))]
        twin = replay("elbow", timeline, last)
        no_gain = replay("elbow", timeline[:1], last)
        seen = s[s["seq"] <= last]
        assert seen.tobytes() == twin[seen["seq"] - 1].tobytes()
        u, u0 = twin["joints"]["motor_command"][:, 0], no_gain["joints"]["motor_command"][:, 0]
        changed = np.flatnonzero(u != u0)
        assert changed[0] + 1 == gain.tick and len(changed) > 90

        refused = remote.set_assist_gain(0, 1.5)
        assert not refused.accepted and "[0, 1]" in refused.message
        assert remote.last_ack.reason == RefusalReason.OUT_OF_RANGE
        assert remote.set_assist_gain(3, 0.5).accepted is False
        assert remote.last_ack.reason == RefusalReason.BAD_JOINT

        estop = remote.emergency_stop()
        assert estop.accepted, estop.message
        wait_until(lambda: rec.samples("el-1")["seq"][-1] >= estop.tick + 50, 3, "samples")
        s = rec.samples("el-1")
        flagged = (s["safety"] & SafetyFlag.ESTOP) != 0
        assert not flagged[s["seq"] < estop.tick].any()
        assert flagged[s["seq"] >= estop.tick].all()
        assert (s["run_state"][s["seq"] >= estop.tick] == RunState.STOPPED).all()
        blocked = remote.set_assist_gain(0, 0.5)
        assert not blocked.accepted and remote.last_ack.reason == RefusalReason.ESTOP_ACTIVE

        final = stop_device(proc)
        # Every command was applied at the first tick that started after it arrived.
        assert final["commands"] == 6 and final["max_command_delay_ticks"] <= 1
        assert final["batches_dropped"] == 0 and final["encode_errors"] == 0
        wait_until(lambda: "disappeared" in rec.kinds("el-1"), 5, "clean exit noticed")
        assert rec.kinds("el-1").count("appeared") == 1
    finally:
        directory.close()
        transport.close()


def test_kill_malformed_payload_and_server_restart(spawn_device):
    device_ep = tcp_endpoint(free_tcp_port())
    proc = spawn_device("--sim", "knee_ankle", "--id", "ka-7", "--listen", device_ep)
    proc.expect_event("ready")

    rec = Recorder()
    transport, directory = open_directory(zenoh_config(connect=[device_ep]), rec)
    try:
        directory.wait_for("ka-7", timeout_s=10)
        wait_until(lambda: rec.count("ka-7") >= 200, 5, "samples")
        transport.publish(state_key("ka-7"), b"EXOT\x01\x00\x01\x01 not a state batch")
        before = rec.count("ka-7")
        wait_until(lambda: rec.count("ka-7") >= before + 300, 5, "samples after the garbage")
        assert rec.kinds("ka-7").count("malformed") == 1
        stats = directory.receiver_stats("ka-7")
        assert (stats.malformed, stats.gaps) == (1, 0)
    finally:
        directory.close()
        transport.close()

    # A new server process would find the device by liveliness history and record on.
    rec2 = Recorder()
    transport, directory = open_directory(zenoh_config(connect=[device_ep]), rec2)
    try:
        directory.wait_for("ka-7", timeout_s=10)
        wait_until(lambda: rec2.count("ka-7") >= 300, 5, "samples after the restart")
        s = rec2.samples("ka-7")
        np.testing.assert_array_equal(np.diff(s["seq"].astype(np.int64)), 1)
        assert s["seq"][0] > rec.samples("ka-7")["seq"][-1]  # the device never restarted
        assert [d.device_id for d in directory.devices()] == ["ka-7"]

        killed = time.monotonic()
        os.kill(proc.proc.pid, signal.SIGKILL)
        proc.proc.wait(timeout=5)
        wait_until(lambda: "disappeared" in rec2.kinds("ka-7"), 5, "the kill noticed")
        noticed = time.monotonic() - killed
        time.sleep(0.3)  # room for a second report, which must not come
        kinds = rec2.kinds("ka-7")
        assert kinds.count("disappeared") == 1 and kinds.count("lost") <= 1
        assert kinds.count("appeared") == 1
        assert directory.devices() == [] and directory.device("ka-7") is None
        print(f"\nSIGKILL noticed after {noticed * 1e3:.0f} ms")
    finally:
        directory.close()
        transport.close()


def test_a_device_process_with_a_fault_refuses_motion_until_cleared(spawn_device):
    """Issue 13: after a safe stop (FAULT), setpoints are no longer acked as accepted."""
    endpoint = tcp_endpoint(free_tcp_port())
    rec = Recorder()
    transport, directory = open_directory(zenoh_config(listen=[endpoint]), rec)
    try:
        proc = spawn_device("--sim", "elbow", "--id", "el-f", "--connect", endpoint)
        proc.expect_event("ready")
        remote = directory.wait_for("el-f", timeout_s=10)
        assert remote.start().accepted
        assert remote.set_setpoint([0.6], [0.0]).accepted
        # A range of motion the arm is far outside of: the supervisor latches a safe stop.
        assert remote.set_range_of_motion(0, 1.5, 2.5).accepted
        wait_until(lambda: rec.count("el-f") and rec.samples("el-f")["safety"][-1]
                   & SafetyFlag.FAULT, 5, "the safe stop")
        refused = {
            "setpoint": remote.send(CommandType.SETPOINT, ALL_JOINTS, (1.6, 0.0)),
            "mode": remote.send(CommandType.SET_MODE, ALL_JOINTS, (1.0, 0.0)),
            "cue": remote.send(CommandType.PATIENT_CUE, ALL_JOINTS, (1.6, 0.0, 0.0, 0.0)),
            "start": remote.send(CommandType.START),
        }
        assert {name: (a.accepted, a.reason) for name, a in refused.items()} == {
            name: (False, RefusalReason.FAULT) for name in refused}
        assert "outside the allowed range" in refused["setpoint"].text
        # Stopping and setting the range are not motion: the therapist can still do both.
        assert remote.stop().accepted
        assert remote.set_range_of_motion(0, 0.0, 2.5).accepted
        assert remote.clear_emergency_stop().accepted  # releases the latched safe stop
        wait_until(lambda: not rec.samples("el-f")["safety"][-1] & SafetyFlag.FAULT, 5,
                   "the fault cleared")
        assert remote.set_setpoint([0.6], [0.0]).accepted
        assert remote.start().accepted
    finally:
        directory.close()
        transport.close()


def test_a_device_process_holding_for_silence_accepts_start(spawn_device):
    """§5.3: an idle device that nobody talks to holds (WATCHDOG); START is the session
    speaking, so the device process accepts it, and its firmware clears WATCHDOG and runs
    from the tick the ack names."""
    endpoint = tcp_endpoint(free_tcp_port())
    rec = Recorder()
    transport, directory = open_directory(zenoh_config(listen=[endpoint]), rec)
    try:
        proc = spawn_device("--sim", "elbow", "--id", "el-w", "--connect", endpoint)
        proc.expect_event("ready")
        remote = directory.wait_for("el-w", timeout_s=10)
        wait_until(lambda: rec.count("el-w") and rec.samples("el-w")["safety"][-1]
                   & SafetyFlag.WATCHDOG, 10, "the watchdog hold of an idle device")
        start = remote.start()
        assert start.accepted and remote.last_ack.reason == RefusalReason.NONE, start.message
        wait_until(lambda: rec.samples("el-w")["seq"][-1] >= start.tick, 5, "the START tick")
        s = rec.samples("el-w")
        at = s[s["seq"] == start.tick][0]
        before = s[s["seq"] == start.tick - 1][0]
        assert before["safety"] & SafetyFlag.WATCHDOG and before["run_state"] != RunState.RUNNING
        assert not at["safety"] & SafetyFlag.WATCHDOG and at["run_state"] == RunState.RUNNING
        stop_device(proc)
    finally:
        directory.close()
        transport.close()
