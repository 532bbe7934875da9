"""One configuration path: the store from --db or $EXOTWIN_DB for every command (serve
too), the same Zenoh options on serve and device with --zenoh-config FILE, and the CLI's
exit codes: 2 for what the user asked wrongly, 1 and a traceback for a bug."""

from __future__ import annotations

import json
import re
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

from server import cli, cli_sessions
from server.config import ZenohOptions, db_path
from server.protocol import alive_key, state_key
from server.transport import free_tcp_port, tcp_endpoint, zenoh_config
from sessions import store
from tests.cli_support import exotwin
from tests.support import wait_until

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "zenoh-routers.md"


# --------------------------------------------------------------------------- the store


def test_db_is_the_option_else_the_environment_else_the_default(monkeypatch):
    monkeypatch.delenv("EXOTWIN_DB", raising=False)
    assert db_path(None) == Path("exotwin.sqlite")
    monkeypatch.setenv("EXOTWIN_DB", "/data/clinic.sqlite")
    assert db_path(None) == Path("/data/clinic.sqlite")
    assert db_path("other.sqlite") == Path("other.sqlite")


def test_patients_commands_honour_exotwin_db(tmp_path):
    env_db, flag_db = tmp_path / "env.sqlite", tmp_path / "flag.sqlite"
    env = {"EXOTWIN_DB": str(env_db)}
    added = exotwin("patients", "add", "ENV-1", "--mass", "70", "--height", "1.7", "--sex",
                    "female", env=env)
    assert added.returncode == 0, added.stderr
    flagged = exotwin("patients", "add", "FLAG-1", "--mass", "70", "--height", "1.7",
                      "--sex", "male", "--db", str(flag_db), env=env)
    assert flagged.returncode == 0, flagged.stderr
    with store.open_store(env_db) as conn:
        assert [p.code for p in store.list_patients(conn)] == ["ENV-1"]
    with store.open_store(flag_db) as conn:
        assert [p.code for p in store.list_patients(conn)] == ["FLAG-1"]


def test_serve_honours_exotwin_db(tmp_path, monkeypatch):
    from server.serve import Served, serve

    monkeypatch.setenv("EXOTWIN_DB", str(tmp_path / "served.sqlite"))
    stop = threading.Event()
    served: list[Served] = []
    thread = threading.Thread(target=serve, kwargs=dict(port=0, demo=False, stop=stop,
                                                        on_ready=served.append))
    thread.start()
    try:
        wait_until(lambda: served, 60, "the console")
        assert served[0].manager.db_path == str(tmp_path / "served.sqlite")
    finally:
        stop.set()
        thread.join(60)
    assert (tmp_path / "served.sqlite").exists()


# --------------------------------------------------------------------------- exit codes


def test_a_bug_is_reported_as_one_with_its_traceback(monkeypatch, capsys, tmp_path):
    """A ValueError that is not ours (here numpy's) is not the user's fault: exit 1."""
    def broken(_args):
        np.zeros(3).reshape(2, 2)  # raises numpy's ValueError
        return 0

    monkeypatch.setattr(cli_sessions, "history_command", broken)
    code = cli.main(["history", "P-1", "--db", str(tmp_path / "x.sqlite")])
    err = capsys.readouterr().err
    assert code == 1
    assert "Traceback" in err and "reshape" in err
    assert err.strip().splitlines()[-1].startswith("exotwin: internal error")
    assert "usage" not in err


def test_the_users_own_mistakes_stay_one_line_and_exit_2(capsys, tmp_path):
    for argv, message in [
        (["model", "elbow", "--patient-height", "9"], "height"),
        (["device", "--sim", "elbow", "--id", "el-1", "--patient-mass", "70"], "both"),
        (["device", "--sim", "elbow", "--id", "el-1", "--zenoh-listen", "tcp/0.0.0.0:7447"],
         "--allow-remote"),
        (["serve", "--host", "0.0.0.0", "--db", str(tmp_path / "x.sqlite")], "--allow-remote"),
    ]:
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, (argv, err)
    assert not (tmp_path / "x.sqlite").exists()


# --------------------------------------------------------------------------- Zenoh options


def _write(path: Path, text: str) -> str:
    path.write_text(text)
    return str(path)


def test_zenoh_config_file_is_checked_like_the_options(tmp_path, capsys):
    lan = _write(tmp_path / "lan.json5", '{ listen: { endpoints: ["tcp/10.0.0.5:7447"] },'
                 ' scouting: { multicast: { enabled: false } } }')
    scouting = _write(tmp_path / "scouting.json5",
                      '{ listen: { endpoints: ["tcp/127.0.0.1:7447"] } }')
    broken = _write(tmp_path / "broken.json5", "{ mode: ")
    for path, message in [(lan, "tcp/10.0.0.5:7447"), (scouting, "multicast scouting"),
                          (broken, "broken.json5"), (str(tmp_path / "none.json5"), "none")]:
        assert cli.main(["device", "--sim", "elbow", "--id", "el-1",
                         "--zenoh-config", path]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err
    conf = ZenohOptions(config_file=lan).config(allow_remote=True)  # deliberate: allowed
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/10.0.0.5:7447"]


def test_options_override_the_file(tmp_path):
    path = _write(tmp_path / "peer.json5", """{
      // as docs/zenoh-routers.md writes them: JSON5, comments allowed
      mode: "peer",
      listen: { endpoints: ["tcp/127.0.0.1:7001"] },
      scouting: { multicast: { enabled: false } },
      transport: { link: { tx: { lease: 5000 } } },
    }""")
    conf = ZenohOptions(config_file=path, listen=("tcp/127.0.0.1:7002",)).config()
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7002"]
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 5000  # the file's


def _json5_blocks(text: str) -> list[str]:
    return re.findall(r"```json5\n(.*?)```", text, re.S)


def test_the_documented_router_set_ups_load_as_config_files(tmp_path):
    blocks = _json5_blocks(DOC.read_text())
    assert len(blocks) >= 2
    for i, block in enumerate(blocks):
        path = _write(tmp_path / f"doc{i}.json5", block)
        with pytest.raises(ValueError, match="allow-remote"):  # they leave loopback
            zenoh_config(config_file=path)
        conf = zenoh_config(config_file=path, allow_remote=True)
        assert json.loads(conf.get_json("scouting/multicast/enabled")) is False


def test_a_device_runs_on_a_config_file(tmp_path, spawn, transports):
    """`exotwin device --zenoh-config FILE` really uses the file: it listens where the file
    says, and a server that connects there sees the device's liveliness token."""
    endpoint = tcp_endpoint(free_tcp_port())
    path = _write(tmp_path / "device.json5", json.dumps({
        "mode": "peer", "listen": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}}}))
    device = spawn("-m", "server.cli", "device", "--sim", "elbow", "--id", "el-config",
                   "--zenoh-config", path, "--duration", "60", "--stop-on-stdin-eof")
    device.expect_event("ready", 60)
    alive: list[tuple[str, bool]] = []
    server = transports(zenoh_config(connect=[endpoint]))
    handle = server.subscribe_liveliness(alive_key("el-config"),
                                         lambda key, up: alive.append((key, up)))
    try:
        wait_until(lambda: (alive_key("el-config"), True) in alive, 30, "the device's token")
    finally:
        handle.close()


# --------------------------------------------------------------------------- TLS, as documented


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=60)


def _certificates(folder: Path) -> dict[str, str]:
    """A CA, a router certificate for localhost and a client certificate, by openssl."""
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj",
             "/CN=exotwin test CA", "-keyout", str(folder / "ca-key.pem"),
             "-out", str(folder / "ca.pem"))
    (folder / "san.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    for name in ("router", "client"):
        _openssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", f"/CN={name}",
                 "-keyout", str(folder / f"{name}-key.pem"),
                 "-out", str(folder / f"{name}.csr"))
        _openssl("x509", "-req", "-in", str(folder / f"{name}.csr"), "-days", "1",
                 "-CA", str(folder / "ca.pem"), "-CAkey", str(folder / "ca-key.pem"),
                 "-CAcreateserial", "-extfile", str(folder / "san.cnf"),
                 "-out", str(folder / f"{name}.pem"))
    return {name: str(folder / f"{name}.pem") for name in ("ca", "router", "client")} | {
        f"{name}-key": str(folder / f"{name}-key.pem") for name in ("router", "client")}


def test_a_device_reaches_a_router_over_mutual_tls_from_a_config_file(tmp_path, spawn,
                                                                     transports):
    """docs/zenoh-routers.md's client set-up from the command line: a router that accepts
    only TLS clients with a certificate of its CA, `exotwin device --zenoh-config` with the
    client file, and a server client on the same file sees the device and its telemetry."""
    pem = _certificates(tmp_path)
    endpoint = f"tls/localhost:{free_tcp_port()}"
    transports(zenoh_config(listen=[endpoint], mode="router", extra={  # the router (kept open)
        "transport/link/tls/root_ca_certificate": json.dumps(pem["ca"]),
        "transport/link/tls/listen_certificate": json.dumps(pem["router"]),
        "transport/link/tls/listen_private_key": json.dumps(pem["router-key"]),
        "transport/link/tls/enable_mtls": "true"}))
    client = _write(tmp_path / "client.json5", f"""{{
      mode: "client",
      connect: {{ endpoints: ["{endpoint}"] }},
      scouting: {{ multicast: {{ enabled: false }} }},
      transport: {{ link: {{ tls: {{
        root_ca_certificate: "{pem['ca']}",
        enable_mtls: true,
        connect_certificate: "{pem['client']}",
        connect_private_key: "{pem['client-key']}",
        verify_name_on_connect: true,
      }} }} }},
    }}""")
    device = spawn("-m", "server.cli", "device", "--sim", "elbow", "--id", "el-tls",
                   "--zenoh-config", client, "--duration", "60", "--stop-on-stdin-eof")
    device.expect_event("ready", 60)
    server = transports(zenoh_config(config_file=client))
    alive: list[tuple[str, bool]] = []
    batches: list[bytes] = []
    handles = [server.subscribe_liveliness(alive_key("el-tls"),
                                           lambda key, up: alive.append((key, up))),
               server.subscribe(state_key("el-tls"), lambda _key, p: batches.append(p))]
    try:
        wait_until(lambda: (alive_key("el-tls"), True) in alive, 30, "the device's token")
        wait_until(lambda: batches, 30, "a state batch through the router")
    finally:
        for handle in handles:
            handle.close()
    without_certificate = _write(tmp_path / "no-cert.json5", f"""{{
      mode: "client", connect: {{ endpoints: ["{endpoint}"] }},
      scouting: {{ multicast: {{ enabled: false }} }},
      transport: {{ link: {{ tls: {{ root_ca_certificate: "{pem['ca']}" }} }} }},
    }}""")
    refused = exotwin("device", "--sim", "elbow", "--id", "el-tls2", "--duration", "1",
                      "--zenoh-config", without_certificate)
    assert refused.returncode == 2  # mTLS: no client certificate, no session; no traceback
    assert refused.stderr.startswith("exotwin: error: no Zenoh session: "), refused.stderr
    assert refused.stderr.count("\n") == 1
