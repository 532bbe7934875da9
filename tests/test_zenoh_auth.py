"""Zenoh logins and access rules on loopback: the credentials `exotwin zenoh-credentials`
writes, real device processes, real Zenoh sessions, and the real `exotwin serve`.

Where the devices log in (the server's listener in peer mode, or a router) Zenoh enforces
the access rules of server/zenoh_acl.py. The attacks are made with the credentials an
attacker could hold: device A's own files (A is a device the server knows), none at all,
and a wrong password. Each test asserts what the victim device B and the server actually
received (B's acks, the emergency-stop bit in B's state, the server's samples, liveliness
tokens and query replies), beside a positive control that shows the attacker's session is
alive and its own keys do pass, so that the refusals are the rules', not a dead link.
"""

from __future__ import annotations

import json
import stat
from collections.abc import Callable
from pathlib import Path

import zenoh

from server.cli import main
from server.protocol import (
    AckMessage,
    Command,
    CommandType,
    ack_key,
    alive_key,
    command_key,
    decode_ack,
    decode_info,
    decode_state_batch,
    encode_command,
    info_key,
    session_events_key,
    state_key,
)
from server.transport import ZenohTransport, free_tcp_port, tcp_endpoint, zenoh_config
from server.zenoh_credentials import (
    DEMO_USER_PREFIX,
    DEVICE_USER_PREFIX,
    SERVER_USER,
    ZenohCredentials,
    credentials_folder_for,
    ensure_credentials,
)
from sessions.safety import SafetyFlag
from tests.cli_support import store_state
from tests.support import ServeProcess, wait_until

DEVICE_A = "el-acl-a"  # the attacker holds A's files
DEVICE_B = "el-acl-b"  # the victim, a real device process
GHOST = "el-acl-ghost"  # a device nobody registered
ROGUE_SEQ = 900_001
OWN_SEQ = 900_002
A_SEQ = 900_003

Transports = Callable[[zenoh.Config], ZenohTransport]


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def _config(path: Path) -> dict:
    return json.loads(path.read_text().split("\n", 1)[1])


def test_credentials_are_private_random_per_device_and_reused(tmp_path, capsys):
    out = tmp_path / "creds"
    assert main(["zenoh-credentials", "--out", str(out), "--device", DEVICE_A]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert _mode(out) == 0o700 and _mode(out / "devices") == 0o700
    for path in [*out.iterdir(), *(out / "devices").iterdir()]:
        if path.is_file():
            assert _mode(path) == 0o600, path
    assert printed["devices"] == {DEVICE_A: str(out / "devices" / f"{DEVICE_A}.json5")}
    creds = ZenohCredentials(out)
    first = creds.logins()
    assert set(first) == {SERVER_USER, DEVICE_USER_PREFIX + DEVICE_A}
    assert len(set(first.values())) == 2 and min(map(len, first.values())) >= 32
    # a device's file holds its own login and nothing that names another's password
    device = _config(creds.device_config(DEVICE_A))
    assert device["transport"]["auth"]["usrpwd"] == {
        "user": DEVICE_USER_PREFIX + DEVICE_A, "password": first[DEVICE_USER_PREFIX + DEVICE_A]}
    assert first[SERVER_USER] not in creds.device_config(DEVICE_A).read_text()
    server = _config(creds.server_config)
    assert server["access_control"]["default_permission"] == "deny"
    assert [s["usernames"] for s in server["access_control"]["subjects"]] == [
        [SERVER_USER], [DEVICE_USER_PREFIX + DEVICE_A]]
    assert _config(creds.router_config)["access_control"] == server["access_control"]

    # another device: A keeps its password, B gets its own, and a rule set of its own
    assert main(["zenoh-credentials", "--out", str(out), "--device", DEVICE_B]) == 0
    second = creds.logins()
    assert {u: second[u] for u in first} == first
    assert DEVICE_USER_PREFIX + DEVICE_B in second
    rules = {r["id"]: r["key_exprs"] for r in _config(creds.server_config)
             ["access_control"]["rules"]}
    assert rules[f"device-{DEVICE_B}-telemetry"] == [state_key(DEVICE_B), ack_key(DEVICE_B)]
    assert rules[f"device-{DEVICE_B}-commands"] == [command_key(DEVICE_B)]
    assert main(["zenoh-credentials", "--out", str(out), "--renew"]) == 0
    renewed = creds.logins()
    assert set(renewed) == {SERVER_USER}  # renew: fresh passwords, devices are given again
    assert renewed[SERVER_USER] != first[SERVER_USER]
    assert not list((out / "devices").iterdir())


def test_a_device_id_that_is_no_key_chunk_is_refused(tmp_path, capsys):
    assert main(["zenoh-credentials", "--out", str(tmp_path / "c"), "--device", "el/*"]) == 2
    assert "invalid device id 'el/*'" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_demo_devices_are_replaced_and_given_devices_kept(tmp_path):
    folder = tmp_path / "creds"
    ensure_credentials(folder, [DEVICE_A], demo=["el-demo-1"])
    kept = ZenohCredentials(folder).logins()[DEVICE_USER_PREFIX + DEVICE_A]
    creds = ensure_credentials(folder, demo=["el-demo-2"])
    assert set(creds.logins()) == {SERVER_USER, DEVICE_USER_PREFIX + DEVICE_A,
                                   DEMO_USER_PREFIX + "el-demo-2"}
    assert creds.logins()[DEVICE_USER_PREFIX + DEVICE_A] == kept
    assert not creds.device_config("el-demo-1").exists()
    assert creds.device_config("el-demo-2").is_file()


class _Watch:
    """What one Zenoh session received, by what it subscribed to."""

    def __init__(self, transport: ZenohTransport) -> None:
        self.transport = transport
        self.samples: dict[str, list[bytes]] = {}

    def on(self, key_expr: str) -> _Watch:
        got = self.samples.setdefault(key_expr, [])
        self.transport.subscribe(key_expr, lambda _k, payload: got.append(payload))
        return self


def _attack_b(victim_id: str, server: ZenohTransport, attacker: ZenohTransport,
              spawn_victim: Callable[[], None]) -> None:
    """Device A's login attacks device B through the node that enforces the rules: it
    listens to B's state, acks and commands and to session events, impersonates B (a
    replayed state batch, a fake info queryable) and a ghost device (a liveliness token),
    and sends B an emergency stop. Asserts that none of it arrived anywhere."""
    b_states: list[bytes] = []
    b_acks: list[AckMessage] = []
    alive: list[str] = []
    server.subscribe(state_key(victim_id), lambda _k, p: b_states.append(p))
    server.subscribe(ack_key(victim_id), lambda _k, p: b_acks.append(decode_ack(p)))
    server.subscribe_liveliness("exotwin/alive/*", lambda k, up: up and alive.append(k))
    a_states = _Watch(server).on(state_key(DEVICE_A)).samples[state_key(DEVICE_A)]
    spawn_victim()
    wait_until(lambda: len(b_states) >= 5, 120, "B's state batches at the server")

    snoop = _Watch(attacker)
    for key in (state_key(victim_id), ack_key(victim_id), command_key(victim_id),
                "exotwin/session/**", "exotwin/device/*/shadow"):
        snoop.on(key)
    ghost = attacker.declare_token(alive_key(GHOST))  # noqa: F841 (held: the token lives)
    fake_info = attacker.declare_queryable(  # noqa: F841
        info_key(victim_id), lambda _s: b'{"device_id": "forged"}')
    own_commands = _Watch(attacker).on(command_key(DEVICE_A)).samples[command_key(DEVICE_A)]
    replayed = b_states[0]
    rogue_stop = encode_command(Command(ROGUE_SEQ, CommandType.EMERGENCY_STOP))
    attacker.publish(state_key(victim_id), replayed)
    attacker.publish(command_key(victim_id), rogue_stop)
    attacker.publish(state_key(DEVICE_A), b"A's own marker")  # after the forgeries, in order

    # positive controls: the attacker's own keys pass both ways, B still obeys the server
    wait_until(lambda: a_states, 60, "the attacker's put on A's own state key")
    wait_until(lambda: alive.count(alive_key(victim_id)) == 1, 60, "B's liveliness token")
    server.publish(command_key(DEVICE_A), encode_command(Command(A_SEQ, CommandType.STOP)))
    wait_until(lambda: own_commands, 60, "the server's command for A at A's login")
    server.publish(session_events_key("acl-test"), b'{"event": "test"}')
    server.publish(command_key(victim_id), encode_command(Command(OWN_SEQ, CommandType.STOP)))
    wait_until(lambda: any(a.seq == OWN_SEQ for a in b_acks), 60, "B's ack to the server")
    seen = len(b_states)
    wait_until(lambda: len(b_states) >= seen + 20, 60, "more of B's state batches")

    # the victim: never acked the emergency stop, never latched it
    assert [a.seq for a in b_acks] == [OWN_SEQ]
    estop = [int(s["safety"]) & SafetyFlag.ESTOP for p in b_states
             for s in decode_state_batch(p).samples]
    assert not any(estop), "B latched an emergency stop"
    # the server: no forged state, no ghost, only B's own info
    assert b_states.count(replayed) == 1, "the replayed batch reached the server"
    assert alive_key(GHOST) not in alive
    replies = server.query(info_key(victim_id), timeout_s=5.0)
    assert [decode_info(p).device_id for _k, p in replies] == [victim_id]
    # the attacker: nothing of B's and no session events; its own session delivers its
    # own two forgeries back to it, and that is all it has
    own = {state_key(victim_id): [replayed], command_key(victim_id): [rogue_stop]}
    assert snoop.samples == {k: own.get(k, []) for k in snoop.samples}
    assert [len(own_commands)] == [1]


def test_device_a_login_cannot_command_read_or_impersonate_b(tmp_path, built_fmus, spawn,
                                                             transports: Transports):
    """Peer mode, as `exotwin serve` runs: the devices connect to the server's listener."""
    creds = ensure_credentials(tmp_path / "creds", [DEVICE_A, DEVICE_B])
    endpoint = tcp_endpoint(free_tcp_port())
    server = transports(zenoh_config(listen=[endpoint], config_file=creds.server_config))
    attacker = transports(zenoh_config(connect=[endpoint],
                                       config_file=creds.device_config(DEVICE_A)))
    wait_until(lambda: list(attacker.session.info.peers_zid()), 60, "A's login")

    def victim() -> None:
        spawn("-m", "server.cli", "device", "--sim", "elbow", "--id", DEVICE_B,
              "--connect", endpoint, "--zenoh-config", str(creds.device_config(DEVICE_B)),
              "--stop-on-stdin-eof")

    _attack_b(DEVICE_B, server, attacker, victim)


def test_through_a_router_device_a_login_cannot_reach_b(tmp_path, built_fmus, spawn,
                                                        transports: Transports):
    """Router mode, between sites: the router relays (a peer does not), so here the rules
    alone keep A's login from B. The router is a Python session in router mode with
    router.json5 (there is no zenohd here); the server is its client."""
    creds = ensure_credentials(tmp_path / "creds", [DEVICE_A, DEVICE_B])
    endpoint = tcp_endpoint(free_tcp_port())
    transports(zenoh_config(listen=[endpoint], mode="router", config_file=creds.router_config))
    server = transports(zenoh_config(connect=[endpoint], mode="client",
                                     config_file=creds.server_client_config))
    attacker = transports(zenoh_config(connect=[endpoint], mode="client",
                                       config_file=creds.device_config(DEVICE_A)))

    def victim() -> None:
        spawn("-m", "server.cli", "device", "--sim", "elbow", "--id", DEVICE_B,
              "--zenoh-mode", "client", "--connect", endpoint,
              "--zenoh-config", str(creds.device_config(DEVICE_B)), "--stop-on-stdin-eof")

    _attack_b(DEVICE_B, server, attacker, victim)


def _rogues(endpoint: str, creds: ZenohCredentials,
            transports: Transports) -> dict[str, ZenohTransport]:
    """Peers on this machine without the credentials: none at all, and a wrong password."""
    password = creds.logins()[SERVER_USER]
    return {
        "no credentials": transports(zenoh_config(connect=[endpoint])),
        "wrong password": transports(zenoh_config(connect=[endpoint], extra={
            "transport/auth/usrpwd/user": json.dumps(SERVER_USER),
            "transport/auth/usrpwd/password": json.dumps(password + "x")})),
    }


def test_serve_and_its_demo_device_log_in_and_shut_out_rogues(tmp_path, built_fmus,
                                                             transports: Transports):
    endpoint = tcp_endpoint(free_tcp_port())
    serve = ServeProcess(tmp_path, ["elbow"], extra=["--zenoh-listen", endpoint])
    try:
        wait_until(serve.url, 300, "the console's ready line", poll_s=0.1)
        states = wait_until(lambda: serve.device_states() or None, 300,
                            "the demo device's launch", poll_s=0.1)
        # ready: its telemetry reached the server, so it logged in with its own login
        assert list(states.values()) == ["ready"], serve.log.read_text()[-3000:]
        (device_id,) = states
        creds = ZenohCredentials(credentials_folder_for(serve.db))
        assert creds.device_ids() == {DEMO_USER_PREFIX + device_id: device_id}
        assert _mode(creds.folder) == 0o700
        assert all(_mode(p) == 0o600 for p in creds.folder.iterdir() if p.is_file())

        before = store_state(serve.db)
        seen: dict[str, int] = {}
        for name, rogue in _rogues(endpoint, creds, transports).items():
            seen[name] = 0
            rogue.publish(command_key(device_id),
                          encode_command(Command(ROGUE_SEQ, CommandType.START)))
            # after its own put, which its own session would hand back to it
            rogue.subscribe("exotwin/**", lambda _k, _p, n=name: seen.__setitem__(n, seen[n] + 1))
            assert list(rogue.session.info.peers_zid()) == [], f"{name}: got a session"
        member = transports(zenoh_config(connect=[endpoint],
                                         config_file=creds.device_config(device_id)))
        wait_until(lambda: list(member.session.info.peers_zid()), 60,
                   "a session for the device's own login")
        assert seen == dict.fromkeys(seen, 0)
        assert store_state(serve.db) == before and before.integrity == "ok"
    finally:
        assert serve.stop() == 0


def test_a_listening_device_without_a_login_check_is_named(tmp_path: Path) -> None:
    # A device's own file carries no dictionary, so a device that listens checks nobody:
    # `exotwin device` warns about exactly that case and not about the protected ones.
    from server.config import ZenohOptions
    from server.device_host import unchecked_listener

    creds = ensure_credentials(tmp_path / "zenoh", devices=["el-1"])
    endpoint = tcp_endpoint(free_tcp_port())
    device_file = str(creds.device_config("el-1"))
    assert unchecked_listener(ZenohOptions(listen=(endpoint,)).config(), [endpoint]) \
        == [endpoint]
    assert unchecked_listener(ZenohOptions(config_file=device_file, listen=(endpoint,))
                              .config(), [endpoint]) == [endpoint]
    assert unchecked_listener(ZenohOptions(config_file=device_file, connect=(endpoint,))
                              .config(), []) == []
    assert unchecked_listener(ZenohOptions(config_file=str(creds.server_config),
                                           listen=(endpoint,)).config(), [endpoint]) == []
