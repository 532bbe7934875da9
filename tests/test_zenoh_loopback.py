"""Real Zenoh sessions on 127.0.0.1: streaming at 1 kHz, liveliness, a router, an outside device.

Multicast scouting is off and every endpoint is an explicit loopback port, so the tests
neither see nor disturb anything else on the network. Helper processes run this same file
with a role argument (see `_main`); they exit when the test closes their stdin, and after
30 s whatever happens.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from server.protocol import (
    ALIVE_ALL,
    ALL_JOINTS,
    AckMessage,
    AckStatus,
    BatchFlag,
    Command,
    CommandType,
    DeviceInfo,
    DeviceKind,
    JointInfo,
    RefusalReason,
    SafetyFlag,
    StateBatch,
    ack_key,
    alive_key,
    command_key,
    decode_ack,
    decode_command,
    empty_samples,
    encode_ack,
    encode_command,
    encode_info,
    encode_state_batch,
    info_key,
    parse_alive_key,
    state_key,
)
from server.receiver import ReceiverEvent, StateReceiver
from server.transport import (
    ZenohTransport,
    fetch_device_info,
    free_tcp_port,
    tcp_endpoint,
    zenoh_config,
)
from tests.support import wait_until

REPO = Path(__file__).resolve().parents[1]
EMULATOR = REPO / "tests" / "external_device_emulator.py"
HELPER_LIFETIME_S = 30.0
BLOCK = zenoh.CongestionControl.BLOCK
HERE = str(Path(__file__))  # the helper processes' roles (see `_main`)


def ka_info(device_id: str) -> DeviceInfo:
    return DeviceInfo(
        device_id=device_id,
        kind=DeviceKind.KNEE_ANKLE,
        joints=(JointInfo("ankle", 0.785, 1.571, "N"), JointInfo("knee", 0.785, 1.571, "N")),
        control_rate_hz=1000.0,
        batch_size=10,
        simulated=True,
    )


# --------------------------------------------------------------------------- 1 kHz, two peers


def test_two_peers_stream_state_at_1khz_without_loss(transports):
    device_id = "ka-loop"
    ticks = 2000
    port = free_tcp_port()
    server = transports(zenoh_config(listen=[tcp_endpoint(port)]))
    device = transports(zenoh_config(connect=[tcp_endpoint(port)]))

    latencies: list[np.ndarray] = []

    def sink(batch: StateBatch) -> None:
        latencies.append(time.perf_counter() - batch.samples["t"])

    events: list[ReceiverEvent] = []
    rx = StateReceiver(device_id, sink, on_event=events.append)
    server.subscribe(state_key(device_id), lambda k, p: rx.feed_payload(p))

    # The control path runs at the same time, as in a session: setpoints at 100 Hz, acked.
    def on_command(key: str, payload: bytes) -> None:
        cmd = decode_command(payload)
        ack = AckMessage(cmd.seq, cmd.type, AckStatus.ACCEPTED, time.perf_counter())
        device.publish(ack_key(device_id), encode_ack(ack))

    acks: list[AckMessage] = []
    sent_at: dict[int, float] = {}
    round_trips: list[float] = []

    def on_ack(key: str, payload: bytes) -> None:
        ack = decode_ack(payload)
        round_trips.append(time.perf_counter() - sent_at[ack.seq])
        acks.append(ack)

    device.subscribe(command_key(device_id), on_command)
    server.subscribe(ack_key(device_id), on_ack)

    assert device.publisher(state_key(device_id)).congestion_control == BLOCK
    assert server.publisher(command_key(device_id)).congestion_control == BLOCK
    assert device.publisher(ack_key(device_id)).congestion_control == BLOCK
    wait_until(
        lambda: device.has_subscribers(state_key(device_id))
        and server.has_subscribers(command_key(device_id))
        and device.has_subscribers(ack_key(device_id)),
        10, "the two sessions to know each other's subscribers",
    )

    sample = empty_samples(DeviceKind.KNEE_ANKLE, 1)
    sample["joints"]["angle"] = 1.2
    start = time.perf_counter()
    for k in range(ticks):
        delay = start + k / 1000 - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        sample["seq"] = k
        sample["t"] = time.perf_counter()  # same process: the receiver's clock too
        flags = BatchFlag.STREAM_START if k == 0 else 0
        device.publish(state_key(device_id), encode_state_batch(
            StateBatch(DeviceKind.KNEE_ANKLE, sample, flags)))
        if k % 10 == 0:
            cmd = Command(k // 10 + 1, CommandType.SETPOINT, ALL_JOINTS, (1.2, 0.0, 1.3, 0.0))
            sent_at[cmd.seq] = time.perf_counter()
            server.publish(command_key(device_id), encode_command(cmd))
    sent_s = time.perf_counter() - start

    wait_until(lambda: rx.stats.samples == ticks and len(acks) == ticks // 10, 10,
               "every sample and ack")
    lat = np.concatenate(latencies) * 1e3
    rtt = np.array(round_trips) * 1e3
    print(
        f"\n1 kHz loopback: {ticks} batches in {sent_s:.3f} s ({ticks / sent_s:.0f} msg/s), "
        f"received {rx.stats.samples}, gaps {rx.stats.gaps}, duplicates {rx.stats.duplicates}; "
        f"latency ms p50 {np.percentile(lat, 50):.3f} p99 {np.percentile(lat, 99):.3f} "
        f"max {lat.max():.3f}; acks {len(acks)}/{ticks // 10}, command round trip ms "
        f"p50 {np.percentile(rtt, 50):.3f} p99 {np.percentile(rtt, 99):.3f}"
    )
    assert rx.stats.gaps == 0 and rx.stats.duplicates == 0 and rx.stats.out_of_order == 0
    assert rx.stats.malformed == 0 and events == []
    assert [a.seq for a in acks] == list(range(1, ticks // 10 + 1))  # in order, none lost


# --------------------------------------------------------------------------- liveliness


def test_liveliness_token_appears_and_vanishes_when_its_process_is_killed(spawn, transports):
    port = free_tcp_port()
    endpoint = tcp_endpoint(port)
    server = transports(zenoh_config(listen=[endpoint]))
    seen: queue.Queue[tuple[str, bool, float]] = queue.Queue()
    server.subscribe_liveliness(ALIVE_ALL, lambda k, a: seen.put((k, a, time.monotonic())))

    helper = spawn(HERE, "token", endpoint, "ka-doomed")
    helper.expect("READY")
    key, alive, _ = seen.get(timeout=5)
    assert (parse_alive_key(key), alive) == ("ka-doomed", True)

    late: queue.Queue[tuple[str, bool]] = queue.Queue()
    server.subscribe_liveliness(ALIVE_ALL, lambda k, a: late.put((k, a)), history=True)
    assert late.get(timeout=5) == (alive_key("ka-doomed"), True)  # history: already present

    killed_at = time.monotonic()
    os.kill(helper.proc.pid, signal.SIGKILL)
    helper.proc.wait(timeout=5)
    key, alive, at = seen.get(timeout=5)
    assert (parse_alive_key(key), alive) == ("ka-doomed", False)
    print(f"\nliveliness DELETE {1e3 * (at - killed_at):.1f} ms after SIGKILL")


# --------------------------------------------------------------------------- router only


def test_clients_reach_each_other_only_through_a_router(spawn, transports):
    router_ep = tcp_endpoint(free_tcp_port())
    router = spawn(HERE, "router", router_ep)
    router.expect("READY")
    device = spawn(HERE, "device", router_ep, "ka-routed")
    line = device.expect("READY")
    assert "routers=1 peers=0" in line, line

    server = transports(zenoh_config(connect=[router_ep], mode="client"))
    assert len(server.session.info.routers_zid()) == 1
    assert list(server.session.info.peers_zid()) == []

    present: list[str] = []
    server.subscribe_liveliness(ALIVE_ALL, lambda k, a: a and present.append(parse_alive_key(k)))
    wait_until(lambda: "ka-routed" in present, 5, "the device's liveliness token")
    assert fetch_device_info(server, "ka-routed", timeout_s=3) == ka_info("ka-routed")

    batches: list[StateBatch] = []
    rx = StateReceiver("ka-routed", batches.append)
    server.subscribe(state_key("ka-routed"), lambda k, p: rx.feed_payload(p))
    acks: queue.Queue[AckMessage] = queue.Queue()
    server.subscribe(ack_key("ka-routed"), lambda k, p: acks.put(decode_ack(p)))
    wait_until(lambda: len(batches) >= 3, 5, "state batches through the router")
    assert rx.stats.gaps == 0 and batches[-1].kind == DeviceKind.KNEE_ANKLE

    wait_until(lambda: server.has_subscribers(command_key("ka-routed")), 5,
               "the device's command subscriber")
    server.publish(command_key("ka-routed"), encode_command(Command(41, CommandType.START)))
    ack = acks.get(timeout=5)
    assert (ack.seq, ack.command_type, ack.accepted) == (41, CommandType.START, True)


def test_router_refuses_clients_with_wrong_credentials(tmp_path):
    users = tmp_path / "zenoh-users.txt"
    users.write_text("ka-3f9c2a1b7d04:correct horse\n")
    endpoint = tcp_endpoint(free_tcp_port())

    def credentials(user: str, password: str) -> dict[str, str]:
        return {"transport/auth/usrpwd/user": json.dumps(user),
                "transport/auth/usrpwd/password": json.dumps(password)}

    router = zenoh.open(zenoh_config(
        listen=[endpoint], mode="router",
        extra={"transport/auth/usrpwd/dictionary_file": json.dumps(str(users))},
    ))
    try:
        with zenoh.open(zenoh_config(connect=[endpoint], mode="client",
                                     extra=credentials("ka-3f9c2a1b7d04", "correct horse"))) as s:
            assert len(s.info.routers_zid()) == 1
        for extra in (credentials("ka-3f9c2a1b7d04", "wrong"), {}):
            with pytest.raises(zenoh.ZError):
                zenoh.open(zenoh_config(connect=[endpoint], mode="client", extra=extra))
    finally:
        router.close()


# --------------------------------------------------------------------------- outside device


def test_device_written_from_the_document_alone(spawn, transports):
    """The emulator knows only docs/device-protocol.md; the server uses the project's code."""
    endpoint = tcp_endpoint(free_tcp_port())
    server = transports(zenoh_config(listen=[endpoint]))
    device_id = "ext-emu-1"

    liveliness: queue.Queue[tuple[str, bool]] = queue.Queue()
    server.subscribe_liveliness(ALIVE_ALL, lambda k, a: liveliness.put((parse_alive_key(k), a)))
    batches: list[StateBatch] = []
    events: list[ReceiverEvent] = []
    rx = StateReceiver(device_id, batches.append, on_event=events.append, timeout_s=0.1)
    server.subscribe(state_key(device_id), lambda k, p: rx.feed_payload(p))
    acks: queue.Queue[AckMessage] = queue.Queue()
    server.subscribe(ack_key(device_id), lambda k, p: acks.put(decode_ack(p)))

    emulator = spawn(str(EMULATOR), "--id", device_id, "--connect", endpoint, "--duration",
                     "20")
    emulator.expect("READY")
    assert liveliness.get(timeout=5) == (device_id, True)  # discovered

    info = fetch_device_info(server, device_id, timeout_s=3)
    assert info.kind == DeviceKind.KNEE_ANKLE and [j.name for j in info.joints] == ["ankle", "knee"]
    assert info.batch_size == 10 and info.control_rate_hz == 1000.0 and info.simulated
    assert info.sensors == ("supply_voltage_v",)

    seq = iter(range(1, 100))

    def command(ctype: CommandType, joint: int = ALL_JOINTS, values=()) -> AckMessage:
        cmd = Command(next(seq), ctype, joint, tuple(values))
        server.publish(command_key(device_id), encode_command(cmd))
        ack = acks.get(timeout=3)
        assert ack.seq == cmd.seq and ack.command_type == ctype
        return ack

    wait_until(lambda: server.has_subscribers(command_key(device_id)), 5,
               "the emulator's command subscriber")
    assert command(CommandType.START).accepted
    ack = command(CommandType.SETPOINT, 0, (1.3, 0.0))
    assert ack.accepted and ack.reason == RefusalReason.NONE

    time.sleep(1.0)  # record a second of 1 kHz samples
    assert rx.check() is None and rx.stats.samples >= 800
    assert rx.stats.gaps == 0 and rx.stats.duplicates == 0 and rx.stats.malformed == 0
    seqs = np.concatenate([b.samples["seq"] for b in batches])
    assert np.array_equal(seqs, np.arange(seqs[0], seqs[0] + len(seqs)))
    assert batches[0].flags & BatchFlag.STREAM_START

    # The setpoint took effect at the acked device time and the joint tracks it.
    samples = np.concatenate([b.samples for b in batches])
    after = samples[samples["t"] >= ack.device_time]
    assert np.all(after["joints"]["setpoint"][:, 0] == 1.3)
    assert abs(after["joints"]["angle"][-1, 0] - 1.3) < 0.01
    assert np.isnan(after["joints"]["human_torque"]).all()  # "not measured" on this device

    assert command(CommandType.SETPOINT, 1, (3.0, 0.0)).accepted  # beyond the range: clamped
    bad = command(CommandType.SETPOINT, 1, (1.3, 50.0))  # faster than the joint may move
    assert not bad.accepted and bad.reason == RefusalReason.OUT_OF_RANGE and "velocity" in bad.text
    stop = command(CommandType.EMERGENCY_STOP)
    assert stop.accepted
    refused = command(CommandType.START)
    assert refused.reason == RefusalReason.ESTOP_ACTIVE
    wait_until(lambda: batches[-1].samples["t"][-1] > stop.device_time, 2, "state after e-stop")
    samples = np.concatenate([b.samples for b in batches])
    flagged = samples[samples["t"] >= stop.device_time]["safety"] & SafetyFlag.ESTOP
    assert flagged.all() and not (samples[samples["t"] < stop.device_time]["safety"] & 1).any()
    assert command(CommandType.CLEAR_EMERGENCY_STOP).accepted

    emulator.proc.send_signal(signal.SIGKILL)
    emulator.proc.wait(timeout=5)
    assert liveliness.get(timeout=5) == (device_id, False)
    time.sleep(0.15)
    lost = rx.check()
    assert lost is not None and lost.kind == "lost"
    assert rx.stats.gaps == 0 and [e.kind for e in events] == ["lost"]


# --------------------------------------------------------------------------- helper roles


def _exit_when_parent_goes() -> None:
    # Stop with the test: when it closes our stdin (or dies), or after a hard cap.
    threading.Timer(HELPER_LIFETIME_S, lambda: os._exit(3)).start()
    sys.stdin.read()
    os._exit(0)


def _role_router(endpoint: str) -> None:
    # No router on PyPI: a Python session in router mode relays the clients.
    session = zenoh.open(zenoh_config(listen=[endpoint], mode="router"))
    print("READY router", session.zid(), flush=True)
    _exit_when_parent_goes()


def _role_token(endpoint: str, device_id: str) -> None:
    transport = ZenohTransport.open(zenoh_config(connect=[endpoint]))
    transport.declare_token(alive_key(device_id))
    print("READY token", flush=True)
    _exit_when_parent_goes()


def _role_device(router_endpoint: str, device_id: str) -> None:
    transport = ZenohTransport.open(zenoh_config(connect=[router_endpoint], mode="client"))

    def on_command(key: str, payload: bytes) -> None:
        cmd = decode_command(payload)
        ack = AckMessage(cmd.seq, cmd.type, AckStatus.ACCEPTED, time.monotonic())
        transport.publish(ack_key(device_id), encode_ack(ack))

    transport.declare_queryable(info_key(device_id), lambda selector: encode_info(
        ka_info(device_id)))
    transport.subscribe(command_key(device_id), on_command)
    transport.declare_token(alive_key(device_id))
    info = transport.session.info
    print(f"READY device routers={len(info.routers_zid())} peers={len(info.peers_zid())}",
          flush=True)

    def stream() -> None:
        samples = empty_samples(DeviceKind.KNEE_ANKLE, 10)
        samples["joints"]["angle"] = 1.0
        for k in range(100_000):
            samples["seq"] = np.arange(10 * k, 10 * k + 10)
            samples["t"] = samples["seq"] / 1000.0
            flags = BatchFlag.STREAM_START if k == 0 else 0
            batch = StateBatch(DeviceKind.KNEE_ANKLE, samples, flags)
            transport.publish(state_key(device_id), encode_state_batch(batch))
            time.sleep(0.01)

    threading.Thread(target=stream, daemon=True).start()
    _exit_when_parent_goes()


def _main(argv: list[str]) -> None:
    roles = {"router": _role_router, "token": _role_token, "device": _role_device}
    roles[argv[0]](*argv[1:])


if __name__ == "__main__":
    _main(sys.argv[1:])
