"""The console's listening socket and the access gate in front of viser, on one port.

viser 1.1.1 has no access check and no hook for one: its page, its client bundle and its
websocket are all answered by one `websockets` server that it opens itself. So we open the
listening socket ourselves (a bad or taken port is our one-line error, before anything is
written; viser never gets to move to the next port) and, while viser starts, hand it to
viser's websockets server with our gate placed in front of viser's own request handler.
Every HTTP request and every websocket upgrade passes the gate (server/console_access.py) before
viser sees it; a refused one gets a 403 and the connection is closed, so it never receives
a single GUI message. On an admitted connection the gate also reads the type of every
message the browser sends and drops viser's share-tunnel messages: viser answers
`ShareUrlRequest` by opening a tunnel from the console to its public relay
(share.viser.studio), which would put the console on the internet. The console hides the
button, but any client may send the message; viser never sees it.

Whose API is whose:
- viser (upstream, pinned in pyproject.toml): `viser.ViserServer(host, port, label,
  verbose)`, `.get_port()`, `.stop()`. Internally viser calls
  `websockets.asyncio.server.serve(handler, host, port, process_request=..., ...)`.
- viser's wire format (upstream): a browser's message is a msgpack map whose "type" is
  the name of a class in viser's `_messages` module (`ShareUrlRequest`,
  `ShareUrlDisconnect`); msgspec (viser's own decoder, pinned) reads that one field.
- websockets (upstream, pinned): `websockets.asyncio.server.serve(..., sock=...,
  process_request=...)`, `ServerConnection.respond()`, `ServerConnection.recv()`,
  `http11.Request` — documented API.
- ours: `bind_listener`, `start_gated_viser`, `gate_request`, `drop_refused_messages`
  (which wraps viser's per-connection handler and reads each connection through a `recv`
  of ours), `Routes` (the console's own pages and websocket feeds beside viser's, the
  patient screen: they pass the same gate, then are answered by us), and the policy in
  server/console_access.py. The one coupling to viser's
  internals is that it opens its server through `websockets.asyncio.server.serve`; we
  substitute that documented function for the duration of `viser.ViserServer(...)` only,
  and check afterwards that viser really listened through it on our socket. If a viser
  upgrade changes that, the console refuses to start (fail closed) instead of serving
  ungated.
"""

from __future__ import annotations

import errno
import http
import logging
import socket
import threading
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import parse_qsl, urlsplit

import msgspec
import viser
import websockets.asyncio.server
from websockets.asyncio.server import ServerConnection
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from server.console_access import AccessPolicy

log = logging.getLogger(__name__)

ProcessRequest = Callable[[ServerConnection, Request],
                          Awaitable[Response | None] | Response | None]
Handler = Callable[[ServerConnection], Awaitable[None]]
_SUBSTITUTION = threading.Lock()  # one viser start at a time may borrow `serve`

# viser's messages that open or close its share tunnel to the public relay
REFUSED_MESSAGES = frozenset({"ShareUrlRequest", "ShareUrlDisconnect"})


class _MessageType(msgspec.Struct):
    type: str = ""


_message_type = msgspec.msgpack.Decoder(_MessageType)  # reads "type", skips the rest


class ConsoleStartError(ValueError):
    """The console cannot listen where asked (one line for the CLI)."""


def check_port(port: int) -> int:
    if not 0 <= port <= 65535:
        raise ConsoleStartError(f"--port {port}: not a TCP port (0–65535; 0 picks a free one)")
    return port


def bind_listener(host: str, port: int) -> socket.socket:
    """A listening TCP socket on host:port (port 0: any free port). A taken port is an
    error, never silently another one."""
    check_port(port)
    try:
        family, _, _, _, address = socket.getaddrinfo(
            host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)[0]
    except socket.gaierror as exc:
        raise ConsoleStartError(f"--host {host}: {exc.strerror}") from exc
    try:
        return socket.create_server(address, family=family, backlog=128)
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise ConsoleStartError(
                f"port {port} on {host} is already in use: choose another with --port, or "
                "--port 0 for any free port") from exc
        raise ConsoleStartError(f"cannot listen on {host} port {port}: "
                                f"{exc.strerror or exc}") from exc


Feed = Callable[[ServerConnection], Awaitable[None]]


@dataclass
class Routes:
    """The console's own answers beside viser's, after the gate: a page for a path with a
    query `view=<name>` (`pages[name]`: HTML), and websocket feeds by path. Filled in after
    viser started (the console registers them); read on viser's event loop."""

    pages: dict[str, bytes] = field(default_factory=dict)
    feeds: dict[str, Feed] = field(default_factory=dict)

    def page(self, connection: ServerConnection, request: Request) -> Response | None:
        split = urlsplit(request.path)
        view = dict(parse_qsl(split.query)).get("view")
        body = self.pages.get(view or "") if split.path in ("", "/") else None
        if body is None or request.headers.get("Upgrade"):
            return None
        return Response(http.HTTPStatus.OK, "OK", Headers([
            ("Content-Type", "text/html; charset=utf-8"), ("Content-Length", str(len(body))),
            ("Cache-Control", "no-store"), ("Connection", "close")]), body)

    def handler(self, inner: Callable[[ServerConnection], Awaitable[None]]) -> Feed:
        """A websockets connection handler: our feed for its path, else viser's `inner`."""

        async def route(connection: ServerConnection) -> None:
            path = urlsplit(connection.request.path).path if connection.request else ""
            feed = self.feeds.get(path)
            await (feed(connection) if feed is not None else inner(connection))

        return route


def gate_request(policy: AccessPolicy, inner: ProcessRequest | None,
                 routes: Routes | None = None) -> ProcessRequest:
    """A websockets `process_request` that applies `policy` and then hands what passes to
    our `routes` and then to `inner` (viser's own: its page and client bundle; None lets an
    upgrade through)."""

    def process_request(connection: ServerConnection, request: Request) -> Any:
        try:
            decision = policy.decide(request.path, request.headers)
        except Exception as exc:  # a malformed request must not reach viser either
            log.debug("unreadable request refused: %r", exc)
            return connection.respond(http.HTTPStatus.BAD_REQUEST, "bad request\n")
        if decision.refusal is not None:
            log.warning("console: refused a connection from %s: %s",
                        connection.remote_address, decision.refusal)
            return connection.respond(http.HTTPStatus.FORBIDDEN,
                                      f"exotwin console: {decision.refusal}\n")
        if decision.redirect is not None:
            response = connection.respond(http.HTTPStatus.SEE_OTHER, "")
            response.headers["Location"] = decision.redirect
            response.headers["Set-Cookie"] = policy.set_cookie_header()
            return response
        if routes is not None:
            ours = routes.page(connection, request)
            if ours is not None:
                return ours
        return None if inner is None else inner(connection, request)

    return process_request


def refused_message(frame: str | bytes) -> str | None:
    """The type of `frame` if it is a message the console refuses, else None. A frame
    that is not a viser message is left for viser, which rejects it itself."""
    if not isinstance(frame, bytes):
        return None
    try:
        kind = _message_type.decode(frame).type
    except msgspec.DecodeError:
        return None
    return kind if kind in REFUSED_MESSAGES else None


def drop_refused_messages(handler: Handler) -> Handler:
    """viser's per-connection `handler`, reading its connection through a `recv` that
    drops (and logs) the refused messages; every other message passes unchanged."""

    async def handle(connection: ServerConnection) -> None:
        receive = connection.recv

        async def recv_allowed(*args: Any, **kwargs: Any) -> Any:
            while True:
                frame = await receive(*args, **kwargs)
                refused = refused_message(frame)
                if refused is None:
                    return frame
                log.warning("console: dropped viser's %s from %s: the console opens no "
                            "share tunnel", refused, connection.remote_address)

        connection.recv = recv_allowed  # type: ignore[method-assign]
        await handler(connection)

    return handle


def start_gated_viser(listener: socket.socket, policy: AccessPolicy, label: str,
                      routes: Routes | None = None) -> viser.ViserServer:
    """viser's server, listening on `listener` behind `policy`'s gate, with our `routes`
    beside it. Raises ConsoleStartError (and leaves nothing running) if viser did not open
    its server through the gate."""
    original = websockets.asyncio.server.serve
    host, port = listener.getsockname()[:2]
    calls: list[int] = []

    def serve_through_gate(handler: Any, *_where: Any, process_request: Any = None,
                           **options: Any) -> Any:
        calls.append(port)
        options.pop("sock", None)
        handler = drop_refused_messages(handler)
        if routes is not None:
            handler = routes.handler(handler)
        return original(handler, sock=listener,
                        process_request=gate_request(policy, process_request, routes),
                        **options)

    with _SUBSTITUTION:
        websockets.asyncio.server.serve = serve_through_gate  # type: ignore[misc,assignment]
        try:
            server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
        finally:
            websockets.asyncio.server.serve = original  # type: ignore[misc]
    if calls != [port] or server.get_port() != port:
        server.stop()
        listener.close()
        raise ConsoleStartError(
            f"viser {viser.__version__} did not open its server through exotwin's access "
            "gate; refusing to serve the console without it (see server/console_gate.py)")
    return server
