"""Zenoh user/password authentication on loopback: the credentials `exotwin
zenoh-credentials` writes, a real device process that listens, and the real `exotwin serve`.

A rogue peer with no credentials, and one with a wrong password, connect to the listening
side, subscribe to the device's state and acks and put an emergency stop: they get no
session, so no state batch, and the device never acks their command, while the peer that
logs in with the server's credentials receives the stream and has its own command acked.
"""

from __future__ import annotations

import json
import stat
from pathlib import Path

from server.cli import main
from server.protocol import (
    AckMessage,
    Command,
    CommandType,
    ack_key,
    command_key,
    decode_ack,
    encode_command,
    state_key,
)
from server.transport import ZenohTransport, free_tcp_port, tcp_endpoint, zenoh_config
from server.zenoh_credentials import (
    DEVICE_USER,
    SERVER_USER,
    ZenohCredentials,
    credentials_folder_for,
    ensure_credentials,
)
from tests.support import ServeProcess, wait_until

ROGUE_SEQ = 900_001
OWN_SEQ = 900_002


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def _passwords(folder: Path) -> dict[str, str]:
    lines = (folder / "users.txt").read_text().splitlines()
    return dict(line.split(":", 1) for line in lines)


def test_credentials_are_private_random_and_reused(tmp_path, capsys):
    out = tmp_path / "creds"
    assert main(["zenoh-credentials", "--out", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert _mode(out) == 0o700
    for name in ("users.txt", "server.json5", "device.json5"):
        assert _mode(out / name) == 0o600, name
    assert printed["device_config"] == str(out / "device.json5")
    first = _passwords(out)
    assert set(first) == {SERVER_USER, DEVICE_USER}
    assert first[SERVER_USER] != first[DEVICE_USER] and len(first[DEVICE_USER]) >= 32
    device = json.loads((out / "device.json5").read_text().split("\n", 1)[1])
    assert device["transport"]["auth"]["usrpwd"] == {
        "user": DEVICE_USER, "password": first[DEVICE_USER],
        "dictionary_file": str((out / "users.txt").resolve())}
    assert main(["zenoh-credentials", "--out", str(out)]) == 0  # reused, not replaced
    assert _passwords(out) == first
    assert main(["zenoh-credentials", "--out", str(out), "--renew"]) == 0
    renewed = _passwords(out)
    assert renewed[DEVICE_USER] != first[DEVICE_USER]
    assert renewed[SERVER_USER] != first[SERVER_USER]


def _rogues(endpoint: str, creds: ZenohCredentials, transports) -> dict[str, ZenohTransport]:
    """Peers on this machine without the credentials: none at all, and a wrong password."""
    password = _passwords(creds.folder)[SERVER_USER]
    return {
        "no credentials": transports(zenoh_config(connect=[endpoint])),
        "wrong password": transports(zenoh_config(connect=[endpoint], extra={
            "transport/auth/usrpwd/user": json.dumps(SERVER_USER),
            "transport/auth/usrpwd/password": json.dumps(password + "x")})),
    }


def test_a_listening_device_serves_only_peers_that_log_in(tmp_path, built_fmus, spawn,
                                                           transports):
    creds = ensure_credentials(tmp_path / "creds")
    endpoint = tcp_endpoint(free_tcp_port())
    device_id = "el-auth"
    spawn("-m", "server.cli", "device", "--sim", "elbow", "--id", device_id,
          "--zenoh-listen", endpoint, "--zenoh-config", str(creds.device_config),
          "--stop-on-stdin-eof")
    server = transports(zenoh_config(connect=[endpoint], config_file=creds.server_config))
    rogues = _rogues(endpoint, creds, transports)

    seen = {name: 0 for name in [*rogues, "server"]}
    acks: list[AckMessage] = []

    def counter(name: str):
        def count(_key: str, _payload: bytes) -> None:
            seen[name] += 1
        return count

    for name, rogue in rogues.items():
        rogue.subscribe(state_key(device_id), counter(name))
        rogue.subscribe(ack_key(device_id), counter(name))
    server.subscribe(state_key(device_id), counter("server"))
    server.subscribe(ack_key(device_id), lambda _k, p: acks.append(decode_ack(p)))
    wait_until(lambda: seen["server"] >= 5, 120, "state batches at the logged-in server")

    for rogue in rogues.values():
        rogue.publish(command_key(device_id),
                      encode_command(Command(ROGUE_SEQ, CommandType.EMERGENCY_STOP)))
    server.publish(command_key(device_id), encode_command(Command(OWN_SEQ, CommandType.STOP)))
    wait_until(lambda: any(a.seq == OWN_SEQ for a in acks), 60, "the server's ack")
    before = seen["server"]
    wait_until(lambda: seen["server"] >= before + 20, 60, "more state batches")

    for name, rogue in rogues.items():
        assert list(rogue.session.info.peers_zid()) == [], f"{name}: got a session"
        assert seen[name] == 0, f"{name}: received {seen[name]} state/ack samples"
    assert [a.seq for a in acks] == [OWN_SEQ]  # the rogues' emergency stop never arrived


def test_serve_and_its_demo_device_log_in_and_shut_out_rogues(tmp_path, built_fmus,
                                                             transports):
    endpoint = tcp_endpoint(free_tcp_port())
    serve = ServeProcess(tmp_path, ["elbow"], extra=["--zenoh-listen", endpoint])
    try:
        wait_until(serve.url, 300, "the console's ready line", poll_s=0.1)
        states = wait_until(lambda: serve.device_states() or None, 300,
                            "the demo device's launch", poll_s=0.1)
        # ready: its telemetry reached the server, so it logged in with serve's credentials
        assert list(states.values()) == ["ready"], serve.log.read_text()[-3000:]

        creds = ZenohCredentials(credentials_folder_for(serve.db))
        assert creds.complete() and _mode(creds.folder) == 0o700
        assert all(_mode(p) == 0o600 for p in creds.folder.iterdir())
        member = transports(zenoh_config(connect=[endpoint],
                                         config_file=creds.device_config))
        rogues = _rogues(endpoint, creds, transports)
        wait_until(lambda: list(member.session.info.peers_zid()), 60,
                   "a session for the peer with the device credentials")
        for name, rogue in rogues.items():
            assert list(rogue.session.info.peers_zid()) == [], f"{name}: got a session"
    finally:
        assert serve.stop() == 0
