"""Who may open the console, tested against the real `exotwin serve` with real websocket and
HTTP clients: a foreign Origin, a DNS-rebinding Host, no token and a wrong token are each
refused before viser sends anything (no patient code, no page); the token in the URL or in
the cookie it leaves, from a loopback Origin and Host, opens the console. And per-browser
privacy: a second browser never receives a name the first one asked for or typed.

The access rules themselves are unit-tested first (server/console_access.py).
"""

from __future__ import annotations

import contextlib
import http.client
import socket
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from websockets.exceptions import InvalidStatus

from server.console_access import (
    AccessError,
    AccessPolicy,
    checked_token,
    host_name,
    read_token_file,
)
from sessions import store
from tests.cli_support import store_state
from tests.support import ServeProcess, wait_until
from tests.viser_wire import WireClient, open_socket

TOKEN = "test-token-0123456789abcdef"
CODE = "P-PRIV"
NAME = "Hidden Person"
NOTES = "lives at the old mill"


class _Headers(dict):
    """Header lookup as websockets' Headers offers it (one value per name here)."""

    def get_all(self, key: str) -> list[str]:
        return [v for k, v in self.items() if k.lower() == key.lower()]


# --------------------------------------------------------------------------- the rules


def policy(**kwargs) -> AccessPolicy:
    return AccessPolicy.create(TOKEN, 8080, **kwargs)


@pytest.mark.parametrize("host", ["127.0.0.1:8080", "localhost:8080", "[::1]:8080",
                                  "127.0.0.2", "LOCALHOST:8080"])
def test_loopback_hosts_are_allowed(host):
    assert policy().host_allowed(host)


@pytest.mark.parametrize("host", ["evil.example:8080", "127.0.0.1.evil.example",
                                  "localhost.evil.example:8080", "10.0.0.5:8080", "",
                                  "console.clinic.example"])
def test_other_hosts_are_refused_by_default(host):
    assert not policy().host_allowed(host)


def test_allow_remote_adds_ip_literals_and_given_names_only():
    remote = policy(allow_remote=True, extra_hosts=["console.clinic.example"])
    assert remote.host_allowed("10.0.0.5:8080")  # an address cannot be rebound
    assert remote.host_allowed("console.clinic.example")
    assert not remote.host_allowed("evil.example:8080")  # a name still has to be allowed
    assert policy(extra_hosts=["Console.Clinic.Example"]).host_allowed(
        "console.clinic.example:443")


def test_host_name_parsing():
    assert host_name("[::1]:8080") == "::1"
    assert host_name("::1") == "::1"
    assert host_name("Example.ORG:80") == "example.org"


def test_decisions_for_tokens_origins_and_hosts():
    p = policy()
    host = {"Host": "127.0.0.1:8080"}
    upgrade = {**host, "Upgrade": "websocket"}
    assert p.decide("/", _Headers(host)).refusal.startswith("no access token")
    assert p.decide("/?token=wrong-token-wrong-token", _Headers(host)).refusal == \
        "wrong access token"
    assert p.decide(f"/?token={TOKEN}", _Headers(upgrade)).refusal is None
    # a browser's first visit: on to the same page without the token, which it keeps
    first = p.decide(f"/?a=1&token={TOKEN}", _Headers(host))
    assert (first.refusal, first.redirect, first.set_cookie) == (None, "/?a=1", True)
    cookie = {**upgrade, "Cookie": f"other=1; {p.cookie_name}={TOKEN}"}
    assert p.decide("/", _Headers(cookie)).refusal is None
    assert p.decide("/", _Headers({**upgrade, "Cookie": f"exotwin-token-9999={TOKEN}"})) \
        .refusal is not None  # another console's cookie
    assert p.decide("/", _Headers({**upgrade, "Authorization": f"token {TOKEN}"})) \
        .refusal is None
    for origin in ("http://evil.example", "null", "http://localhost:8080",
                   "file://", "http://127.0.0.1:8081"):
        refusal = p.decide(f"/?token={TOKEN}", _Headers({**upgrade, "Origin": origin})).refusal
        assert refusal is not None and "Origin" in refusal, origin
    assert p.decide(f"/?token={TOKEN}", _Headers({**upgrade, "Origin":
                                                  "http://127.0.0.1:8080"})).refusal is None
    assert "Host" in p.decide(f"/?token={TOKEN}", _Headers(
        {"Host": "evil.example:8080"})).refusal
    assert "Host" in p.decide(f"/?token={TOKEN}", _Headers({})).refusal


def test_tokens_must_be_long_and_url_safe(tmp_path):
    with pytest.raises(AccessError, match="at least 16"):
        checked_token("short")
    with pytest.raises(AccessError, match="letters, digits"):
        checked_token("x" * 16 + "&admin=1")
    path = tmp_path / "token"
    path.write_text(f"  {TOKEN}\nsecond line\n")
    assert read_token_file(path) == TOKEN
    with pytest.raises(AccessError, match="cannot read it"):
        read_token_file(tmp_path / "missing")
    path.write_text("\n")
    with pytest.raises(AccessError, match="at least 16"):
        read_token_file(path)


# --------------------------------------------------------------------------- the real server


@dataclass
class Server:
    port: int
    url: str
    db: Path
    log: Path

    @property
    def origin(self) -> str:
        return f"http://127.0.0.1:{self.port}"


@pytest.fixture(scope="module")
def server() -> Iterator[Server]:
    tmp = Path(tempfile.mkdtemp(prefix="exotwin-access-"))
    db = tmp / "exotwin.sqlite"
    conn = store.open_store(db)
    store.add_patient(conn, CODE, body_mass_kg=70.0, height_m=1.7, sex="female",
                      display_name=NAME, notes=NOTES)
    conn.close()
    token_file = tmp / "token"
    token_file.write_text(TOKEN + "\n")
    serve = ServeProcess(tmp, [], extra=["--no-demo", "--token-file", str(token_file)])
    try:
        wait_until(serve.url, 60, "the console")
        event = serve.events("ready")[0]
        yield Server(event["port"], event["url"], db, serve.log)
    finally:
        code = serve.stop()
    assert code == 0, serve.log.read_text()[-3000:]
    assert "Traceback" not in serve.log.read_text(), serve.log.read_text()[-3000:]


def http_get(server: Server, path: str, headers: dict[str, str] | None = None,
             host: str | None = None) -> http.client.HTTPResponse:
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    conn.putrequest("GET", path, skip_host=True, skip_accept_encoding=True)
    conn.putheader("Host", host or f"127.0.0.1:{server.port}")
    for key, value in (headers or {}).items():
        conn.putheader(key, value)
    conn.endheaders()
    response = conn.getresponse()
    response.body = response.read()  # type: ignore[attr-defined]
    conn.close()
    return response


def test_the_printed_url_carries_the_token(server):
    assert server.url == f"http://127.0.0.1:{server.port}/?token={TOKEN}"
    assert server.url in server.log.read_text()


REFUSED = {
    "no token": dict(path="/", headers={}),
    "wrong token": dict(path="/?token=wrong-token-0123456789", headers={}),
    "foreign Origin": dict(path=f"/?token={TOKEN}", headers={"Origin": "http://evil.example"}),
    "rebinding Host": dict(path=f"/?token={TOKEN}", headers={}, host="evil.example:{port}"),
    "Origin null": dict(path=f"/?token={TOKEN}", headers={"Origin": "null"}),
    "wrong cookie": dict(path="/", headers={"Cookie": "exotwin-token-{port}=wrong-wrong-wrong"}),
}


@pytest.mark.parametrize("case", REFUSED)
def test_a_refused_websocket_gets_nothing(server, case):
    spec = REFUSED[case]
    headers = {k: v.format(port=server.port) for k, v in spec["headers"].items()}
    host = spec.get("host")
    with pytest.raises(InvalidStatus) as refused:
        open_socket(server.port, path=spec["path"], headers=headers,
                    host_header=None if host is None else host.format(port=server.port))
    response = refused.value.response
    assert response.status_code == 403
    body = response.body.decode()
    assert body.startswith("exotwin console: ") and len(body) < 200
    assert CODE not in body and NAME not in body


@pytest.mark.parametrize("case", REFUSED)
def test_a_refused_page_request_gets_no_page(server, case):
    spec = REFUSED[case]
    headers = {k: v.format(port=server.port) for k, v in spec["headers"].items()}
    host = spec.get("host")
    response = http_get(server, spec["path"], headers,
                        None if host is None else host.format(port=server.port))
    assert response.status == 403
    assert b"<html" not in response.body.lower() and len(response.body) < 200
    assert response.getheader("Set-Cookie") is None


def test_refused_connections_leave_the_store_unchanged(server):
    """The issue's attack started a session from a foreign page: every refused case, by
    websocket and by page request, and the store's rows and integrity are as before."""
    before = store_state(server.db)
    for case in REFUSED:
        test_a_refused_websocket_gets_nothing(server, case)
        test_a_refused_page_request_gets_no_page(server, case)
    assert store_state(server.db) == before and before.integrity == "ok"


def test_the_token_in_the_url_opens_the_console(server):
    client = WireClient(open_socket(server.port, path=f"/?token={TOKEN}",
                                    headers={"Origin": server.origin}))
    try:
        client.report_camera()
        client.receive_until(lambda: CODE in client.text(), 30, "the patient list")
        client.receive_until(client.replay_done, 30, "the end of the backlog")
        assert NAME not in client.text() and NOTES not in client.text()
    finally:
        client.close()


def test_the_first_visit_leaves_a_cookie_that_then_opens_page_and_socket(server):
    first = http_get(server, f"/?token={TOKEN}", host=f"localhost:{server.port}")
    assert first.status == 303 and first.getheader("Location") == "/"
    cookie = first.getheader("Set-Cookie")
    name = f"exotwin-token-{server.port}"
    assert cookie.startswith(f"{name}={TOKEN};")
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    page = http_get(server, "/", {"Cookie": f"{name}={TOKEN}"}, host=f"localhost:{server.port}")
    assert page.status == 200 and b"<html" in page.body.lower()
    client = WireClient(open_socket(server.port, host="localhost",
                                    headers={"Cookie": f"{name}={TOKEN}",
                                             "Origin": f"http://localhost:{server.port}"}))
    try:
        client.report_camera()
        client.receive_until(lambda: CODE in client.text(), 30, "the patient list")
    finally:
        client.close()


def test_one_request_per_connection_so_a_refusal_cannot_be_followed_by_a_pass(server):
    """The gate looks at the first request of a connection; websockets answers one request
    and closes the connection, so nothing can follow a refused request on it."""
    host = f"Host: 127.0.0.1:{server.port}\r\n"
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as sock:
        sock.sendall(f"GET / HTTP/1.1\r\n{host}\r\n".encode())
        received = b""
        while chunk := sock.recv(65536):  # until the server closes the connection
            received += chunk
        assert received.startswith(b"HTTP/1.1 403")
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            sock.sendall(f"GET /?token={TOKEN} HTTP/1.1\r\n{host}\r\n".encode())
            assert sock.recv(65536) == b""


# --------------------------------------------------------------------------- privacy


def wire_client(server: Server) -> WireClient:
    client = WireClient(open_socket(server.port, path=f"/?token={TOKEN}",
                                    headers={"Origin": server.origin}))
    client.report_camera()
    return client


def options_sent(client: WireClient) -> list[str]:
    """Every dropdown option the server sent this client."""
    return [o for m in client.messages for o in
            (m.get("updates", {}).get("options") or m.get("props", {}).get("options") or ())
            if isinstance(o, str)]


def test_a_second_browser_never_receives_a_name(server):
    a, b = wire_client(server), wire_client(server)
    try:
        show = a.receive_until(lambda: a.element("GuiCheckboxMessage", "Show names"), 30,
                               "the first browser's Show names")
        b.receive_until(lambda: b.element("GuiCheckboxMessage", "Show names"), 30,
                        "the second browser's own Show names")
        assert b.element("GuiCheckboxMessage", "Show names") != show  # each has its own
        a.set_value(show, True)
        a.receive_until(lambda: NAME in a.text() and NOTES in a.text(), 15,
                        "the names, once asked for")

        # The first browser creates a patient with a name it types: the name goes to
        # the server only; every browser sees the new patient's code. (The New patient
        # form's fields come after the selected patient's edit form's, alike labelled.)
        create = a.receive_until(lambda: a.element("GuiButtonMessage", "Create patient"), 10,
                                 "the create button")
        typed_name = a.element("GuiTextMessage", "Display name (optional)", -1)
        code = a.element("GuiTextMessage", "Code (pseudonym)", -1)
        assert typed_name != a.element("GuiTextMessage", "Display name (optional)", 0)
        a.set_value(typed_name, "Typed Secret")
        a.set_value(code, "P-MARK")
        # one connection's messages are handled in order: the click comes after both
        # values; the form is the first browser's own, so the second never sees them
        a.set_value(create, True)
        a.receive_until(lambda: "Typed Secret" in a.text(), 15,
                        "the new patient's name among the first browser's names")
        b.receive_until(lambda: "P-MARK" in options_sent(b), 15,
                        "the new patient in the second browser's list")
        with store.open_store(server.db) as conn:
            assert store.get_patient(conn, "P-MARK").display_name == "Typed Secret"

        c = wire_client(server)  # a late browser gets its own page, with every patient
        try:
            c.receive_until(lambda: "P-MARK" in options_sent(c), 30,
                            "the new patient in the late browser's list")
            c.receive_until(lambda: c.element("GuiButtonMessage", "Create patient"), 30,
                            "the late browser's whole patient tab")
            for other in (b, c):
                assert NAME not in other.text() and NOTES not in other.text()
                assert "Typed Secret" not in other.text()
        finally:
            c.close()
    finally:
        a.close()
        b.close()
