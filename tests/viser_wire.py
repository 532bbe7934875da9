"""A real viser client without a browser, for the console's access and privacy tests: a
`websockets` connection that speaks viser 1.1.1's wire format (the subprotocol
`viser-v<version>`; frames of zstd-compressed msgpack, see viser/infra/_infra.py).

It reports itself the way the browser does (one camera message), collects every message the
server sends, and can set the value of a GUI element as a therapist would.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from typing import Any

import msgspec
import viser
import zstandard
from viser import _messages
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOL = f"viser-v{viser.__version__}"


def decode_frame(frame: bytes) -> list[dict[str, Any]]:
    """The messages in one server frame."""
    size = int.from_bytes(frame[0:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + compressed],
                                                    max_output_size=size)
    return list(msgspec.msgpack.decode(inner)["messages"])


def open_socket(port: int, host: str = "127.0.0.1", path: str = "/",
                headers: dict[str, str] | None = None,
                host_header: str | None = None) -> ClientConnection:
    """A viser websocket to 127.0.0.1:`port`. `host_header` (e.g. "evil.example:8080")
    is sent as the one Host header, as a page of a rebinding domain would."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    uri = f"ws://{host_header or f'{host}:{port}'}{path}"
    return connect(uri, sock=sock, subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
                   additional_headers=headers or {}, open_timeout=10, max_size=2**26)


class WireClient:
    """One connected viser client and everything it has received."""

    def __init__(self, ws: ClientConnection) -> None:
        self.ws = ws
        self.messages: list[dict[str, Any]] = []
        self.raw = bytearray()

    def report_camera(self, position: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> None:
        """What the browser sends first (viser counts a client as connected after it), and
        whenever its camera moves."""
        self.send(_messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=position, fov=1.0, near=0.01,
            far=100.0, image_height=600, image_width=800, look_at=(0.0, 0.0, 0.0),
            up_direction=(0.0, 0.0, 1.0)))

    def send(self, message: Any) -> None:
        self.ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def set_value(self, uuid: str, value: Any) -> None:
        self.send(_messages.GuiUpdateMessage(uuid, {"value": value}))

    def receive(self, timeout_s: float = 0.2) -> bool:
        """Take one frame if one comes within timeout_s; False if none did."""
        try:
            frame = self.ws.recv(timeout=timeout_s)
        except TimeoutError:
            return False
        assert isinstance(frame, bytes)
        self.raw += frame
        self.messages += decode_frame(frame)
        return True

    def receive_until(self, condition: Callable[[], object], timeout_s: float,
                      what: str) -> Any:
        """Receive until `condition()` holds (its value is returned)."""
        deadline = time.monotonic() + timeout_s
        while True:
            value = condition()
            if value:
                return value
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
            try:
                self.receive()
            except ConnectionClosed as exc:
                raise AssertionError(f"connection closed while waiting for {what}") from exc

    def text(self) -> str:
        """Every received message, as text, to search for what must (not) be there."""
        return repr(self.messages)

    def contents(self) -> list[str]:
        """Every markdown content received, first to last (as built or as updated)."""
        found = []
        for m in self.messages:
            for part in (m.get("props") or {}, m.get("updates") or {}):
                content = part.get("_markdown") if isinstance(part, dict) else None
                if isinstance(content, str):
                    found.append(content)
        return found

    def element(self, type_name: str, label: str, nth: int = 0) -> str | None:
        """The uuid of a received GUI element of this message type and label (the `nth`
        of them in the order they came, -1 the last: two forms may have alike labels)."""
        found = [str(m["uuid"]) for m in self.messages
                 if m.get("type") == type_name and m.get("props", {}).get("label") == label]
        try:
            return found[nth]
        except IndexError:
            return None

    def replay_done(self) -> bool:
        """viser's end-of-backlog marker: everything persistent has been sent."""
        return any(m.get("type") == "ReplayDoneMessage" for m in self.messages)

    def close(self) -> None:
        self.ws.close()
