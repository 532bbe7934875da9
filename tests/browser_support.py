"""Real browsers against the real console: headless Debian Chromium (Playwright, the
system's /usr/bin/chromium) on `python -m server.cli serve` on a loopback port.

`served_console(kinds, watch)` runs the server with those demo devices and a browser;
each `open_page()` is a browser context of its own (its own cookies, its own viser client,
as another computer would be). `BrowserWatch` collects every page's console messages and
every server's log for the suite's check at its end (tests/conftest.py, browser_watch).
"""

from __future__ import annotations

import contextlib
import functools
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import msgspec

from sessions import store
from tests import support
from tests.viser_wire import decode_frame

CHROMIUM = "/usr/bin/chromium"
LAUNCH_FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update",
                "--disable-sync"]
VIEWPORT = {"width": 1600, "height": 1000}
# Only bounds a page that never comes: on a loaded 2-core machine the software-GL page
# takes 10–40 s to show.
PAGE_LOAD_MS = 120_000
# what viser's client logs when the server updates an element it does not have
MISSING_COMPONENT = "non-existent component"

# Page and store reads are heavy: poll them at 20 Hz.
wait_until = functools.partial(support.wait_until, poll_s=0.05)


class BrowserWatch:
    """What every browser test's pages logged and every console server wrote, for the
    suite's one check at its end (the `browser_watch` fixture): no "non-existent
    component" error in any browser, no traceback from any server."""

    def __init__(self) -> None:
        self.console_messages: list[str] = []  # "type: text"
        self.server_logs: list[Path] = []

    def watch_context(self, context: Any) -> None:
        """Collect the console messages of every page of this browser context."""
        context.on("console", lambda m: self.console_messages.append(f"{m.type}: {m.text}"))

    def watch_server(self, log: Path) -> None:
        self.server_logs.append(log)

    def problems(self) -> list[str]:
        found = [m for m in self.console_messages if MISSING_COMPONENT in m]
        for log in self.server_logs:
            text = log.read_text() if log.exists() else ""
            if "Traceback" in text:
                at = text.index("Traceback")
                found.append(f"{log}: {text[max(0, at - 500):at + 2500]}")
        return found


class SentValues:
    """The GUI values a page has sent its console, in order, as they left its websocket.

    viser's page sends a field's value a little after it changed (it throttles updates),
    a click at once: a click right after typing may reach the server before the value.
    Waiting until the value has been sent orders them (one websocket, read in order by
    the server), with no guess at how long that takes."""

    def __init__(self, page: Any) -> None:
        self.page = page
        self.values: list[Any] = []
        page.on("websocket", lambda ws: ws.on("framesent", self._on_frame))

    def _on_frame(self, payload: Any) -> None:
        if not isinstance(payload, bytes | bytearray):
            return
        try:
            decoded = msgspec.msgpack.decode(payload)
        except msgspec.DecodeError:
            return
        for message in decoded if isinstance(decoded, list) else [decoded]:
            if isinstance(message, dict) and message.get("type") == "GuiUpdateMessage":
                self.values.append((message.get("updates") or {}).get("value"))

    def mark(self) -> int:
        """Where the values sent from now on begin (for `wait_for`'s `since`)."""
        self.page.evaluate("1")  # Playwright delivers events during its calls
        return len(self.values)

    def wait_for(self, value: Any, what: str = "", since: int = 0) -> None:
        """Until the page has sent `value` (a number or text), after the first `since`."""
        def sent() -> bool:
            self.page.evaluate("1")
            return any(_same(v, value) for v in self.values[since:])
        wait_until(sent, 60, f"the page to send {what or repr(value)}")


def _same(sent: Any, value: Any) -> bool:
    if isinstance(value, int | float) and isinstance(sent, int | float):
        return abs(float(sent) - float(value)) < 1e-9
    return sent == value


class Served:
    """The server, its store, the browser and every page opened on it."""

    def __init__(self, serve: support.ServeProcess, url: str, browser: Any,
                 watch: BrowserWatch) -> None:
        self.serve, self.url, self.browser, self.watch = serve, url, browser, watch
        self.db = serve.db
        self.frames: dict[int, list[bytes]] = {}  # id(page) → websocket frames received
        # id(page) → every frame of its websocket in the order they passed: ("in", what
        # the server sent) or ("out", what the page sent)
        self.wire: dict[int, list[tuple[str, bytes]]] = {}
        self.sent: dict[int, SentValues] = {}  # id(page) → the values it sent

    def open_page(self, record_frames: bool = False, timezone_id: str | None = None) -> Any:
        """A page in a new browser context (in the time zone `timezone_id`, if given),
        loaded up to its e-stop button."""
        context = self.browser.new_context(viewport=VIEWPORT, timezone_id=timezone_id)
        context.set_default_timeout(PAGE_LOAD_MS)
        self.watch.watch_context(context)
        page = context.new_page()
        self.sent[id(page)] = SentValues(page)
        if record_frames:
            frames = self.frames.setdefault(id(page), [])
            wire = self.wire.setdefault(id(page), [])

            def received(payload: Any) -> None:
                if isinstance(payload, bytes):
                    frames.append(payload)
                    wire.append(("in", payload))

            def sent(payload: Any) -> None:
                if isinstance(payload, bytes | bytearray):
                    wire.append(("out", bytes(payload)))

            page.on("websocket", lambda ws: (ws.on("framereceived", received),
                                             ws.on("framesent", sent)))
        page.goto(self.url)
        page.get_by_role("button", name="EMERGENCY STOP", exact=True).wait_for(
            timeout=PAGE_LOAD_MS)
        return page

    def wait_sent(self, page: Any, value: Any, what: str = "", since: int = 0) -> None:
        """Until `page` has sent `value` to the server (SentValues)."""
        self.sent[id(page)].wait_for(value, what, since)

    def wire_messages(self, page: Any) -> list[tuple[str, dict[str, Any]]]:
        """Every message of `page`'s websocket (recorded with record_frames), in order:
        ("in", a message from the server) or ("out", one from the page)."""
        page.evaluate("1")  # Playwright delivers events during its calls
        out: list[tuple[str, dict[str, Any]]] = []
        for direction, frame in list(self.wire[id(page)]):
            if direction == "in":
                out += [("in", m) for m in decode_frame(frame)]
                continue
            with contextlib.suppress(msgspec.DecodeError):
                decoded = msgspec.msgpack.decode(frame)
                out += [("out", m) for m in (decoded if isinstance(decoded, list)
                                             else [decoded]) if isinstance(m, dict)]
        return out

    def received_text(self, page: Any) -> str:
        """Everything the server sent this page (recorded with record_frames), as text."""
        return repr([m for frame in self.frames[id(page)] for m in decode_frame(frame)])

    def read(self, fn: Callable[[Any], Any]) -> Any:
        conn = store.open_store(self.db, recover=False)
        try:
            return fn(conn)
        finally:
            conn.close()

    def device_id(self, kind: str) -> str:
        ids = [d for d, k in self.serve.events("ready")[0]["devices"].items() if k == kind]
        assert len(ids) == 1, ids
        return ids[0]


@contextlib.contextmanager
def served_console(kinds: Sequence[str], watch: BrowserWatch,
                   prepare: Callable[[Any], None] | None = None) -> Iterator[Served]:
    """The server with these demo devices (all streaming) and a headless Chromium, both
    watched by `watch`. `prepare(conn)` writes to the store before the server opens it."""
    from playwright import sync_api

    tmp = Path(tempfile.mkdtemp(prefix="exotwin-panels-"))
    if prepare is not None:
        conn = store.open_store(tmp / "exotwin.sqlite")
        try:
            prepare(conn)
        finally:
            conn.close()
    serve = support.ServeProcess(tmp, list(kinds))
    watch.watch_server(serve.log)
    try:
        url = serve.wait_ready()
        with sync_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True,
                                         args=LAUNCH_FLAGS)
            try:
                yield Served(serve, url, browser, watch)
            finally:
                browser.close()
    finally:
        code = serve.stop()
    log = serve.log.read_text()
    assert code == 0, log[-3000:]  # a clean shutdown ...
    assert "Traceback" not in log, log[-3000:]  # ... without errors


def row(page: Any, label: str) -> Any:
    """The control next to a label (viser puts the label and its input side by side)."""
    return page.locator(f'label:text("{label}")').locator(
        "xpath=../../following-sibling::div[1]")


def folder(page: Any, title: str) -> Any:
    """The inside of a viser folder, by its title (two folders may hold alike labels:
    the new patient's and the edited one's). Opens it if closed."""
    box = page.locator(".mantine-Paper-root", has=page.get_by_text(title, exact=True)) \
        .filter(has=page.locator("input")).last
    if not box.locator("input").first.is_visible():
        page.get_by_text(title, exact=True).click()
    return box


def choose(page: Any, combobox: str, option: str) -> None:
    """Pick `option` (its visible text, or the start of it) in a viser dropdown."""
    page.get_by_role("combobox", name=combobox, exact=True).click()
    page.get_by_role("option", name=option).click()


def status_text(page: Any) -> str:
    return page.locator("text=/view \\d+ fps/").first.inner_text()


class ResumeWhenHeld:
    """What a therapist does when a stall of this loaded machine beyond the device's
    watchdog time holds the session ('held: no data'): press Resume, at most once a second
    (it is refused until the data flow again). Call it in a wait's condition. The record
    keeps the hold, and the results leave its samples out."""

    def __init__(self, page: Any) -> None:
        self.page = page
        self.pressed_at = -1.0  # monotonic s

    def __call__(self) -> None:
        if "held: no data" in status_text(self.page) \
                and time.monotonic() - self.pressed_at > 1.0:
            self.pressed_at = time.monotonic()
            self.page.get_by_role("button", name="Resume").click()
