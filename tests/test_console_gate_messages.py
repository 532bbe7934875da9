"""The console gate drops viser's share-tunnel messages: viser would answer a browser's
`ShareUrlRequest` by tunnelling the console out to its public relay. A real viser server
behind our gate, a real websocket client that is let in (token, loopback Origin and
Host) and sends the message; the gate drops it with a log line, viser goes on handling
the client's next message, and no socket of this process connects or resolves a name
off loopback (an audit hook refuses any that would).
"""

from __future__ import annotations

import ipaddress
import logging
import sys
from collections.abc import Iterator

import msgspec
import pytest
from viser import _messages

from server.console_access import AccessPolicy
from server.console_gate import (
    REFUSED_MESSAGES,
    bind_listener,
    refused_message,
    start_gated_viser,
)
from tests.support import wait_until
from tests.viser_wire import WireClient, open_socket

TOKEN = "gate-test-token-0123456789abcdef"
_network: list[tuple[str, object]] = []
_recording = [False]


_SPAWNS = ("os.fork", "os.posix_spawn", "subprocess.Popen", "os.exec")


def _audit(event: str, args: tuple) -> None:
    # Audit hooks cannot be removed: this one acts only while a test asks it to. It also
    # refuses (raises in) any connection or name lookup off loopback, and any new process
    # (viser runs its tunnel in a multiprocessing child, beyond this hook), so that even
    # a gate that failed lets nothing leave this machine.
    if not _recording[0]:
        return
    if event in ("socket.connect", "socket.getaddrinfo"):
        target = args[1] if event == "socket.connect" else args[0]
        _network.append((event, target))
        if _off_loopback(target):
            raise RuntimeError(f"test: {event} {target!r} off loopback refused")
    elif event in _SPAWNS:
        _network.append((event, None))
        raise RuntimeError(f"test: {event} refused")


def _off_loopback(target: object) -> bool:
    """True unless `target` is an IP loopback address (a unix socket may hand the work to
    another process, a name to resolve may be anywhere)."""
    if target is None:
        return True
    host = target[0] if isinstance(target, tuple) else target
    try:
        return not ipaddress.ip_address(str(host).split("%")[0]).is_loopback
    except ValueError:
        return True


sys.addaudithook(_audit)


def _frame(message: _messages.Message) -> bytes:
    return msgspec.msgpack.encode(message.as_serializable_dict())


def test_the_refused_messages_are_viser_messages_and_nothing_else_is_refused():
    # a rename upstream must fail here rather than let the message through unseen
    for name in REFUSED_MESSAGES:
        assert issubclass(getattr(_messages, name), _messages.Message), name
    assert refused_message(_frame(_messages.ShareUrlRequest())) == "ShareUrlRequest"
    assert refused_message(_frame(_messages.ShareUrlDisconnect())) == "ShareUrlDisconnect"
    assert refused_message(_frame(_messages.GuiUpdateMessage("u", {"value": 1}))) is None
    # not a viser message: left to viser, which rejects it on its own
    for frame in (b"", b"\xc1", msgspec.msgpack.encode([1, 2]), "text frame"):
        assert refused_message(frame) is None


@pytest.fixture
def gated() -> Iterator[tuple[object, int]]:
    listener = bind_listener("127.0.0.1", 0)
    port = listener.getsockname()[1]
    server = start_gated_viser(listener, AccessPolicy.create(TOKEN, port), "gate test")
    try:
        yield server, port
    finally:
        server.stop()


def test_a_share_tunnel_request_is_dropped_and_nothing_leaves_loopback(gated, caplog,
                                                                       capfd):
    server, port = gated
    caplog.set_level(logging.WARNING, logger="server.console_gate")
    client = WireClient(open_socket(port, path=f"/?token={TOKEN}",
                                    headers={"Origin": f"http://127.0.0.1:{port}"}))
    try:
        client.report_camera()
        wait_until(lambda: len(server.get_clients()) == 1, 30, "the client at viser")
        (handle,) = server.get_clients().values()
        _network.clear()
        _recording[0] = True
        client.send(_messages.ShareUrlRequest())
        client.report_camera(position=(2.0, 3.0, 4.0))
        # the message after it reached viser: the connection lives, the gate moved on
        wait_until(lambda: tuple(handle.camera.position) == (2.0, 3.0, 4.0), 30,
                   "viser handling the message sent after the share request")
        client.send(_messages.ShareUrlDisconnect())
        wait_until(lambda: len(caplog.records) >= 2, 30, "the gate's log lines")
        _recording[0] = False
    finally:
        _recording[0] = False
        client.close()
    assert [r.getMessage().split(" from ")[0] for r in caplog.records] == [
        "console: dropped viser's ShareUrlRequest",
        "console: dropped viser's ShareUrlDisconnect"]
    assert "Share URL requested" not in capfd.readouterr().out  # viser's own print
    assert not any(m.get("type") == "ShareUrlUpdated" for m in client.messages)
    assert [t for t in _network if t[0] in _SPAWNS or _off_loopback(t[1])] == []
