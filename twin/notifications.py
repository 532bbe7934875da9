"""What the console tells the therapist: pop-up notifications and the Events tab.

    backend notice ─▶ Notifier.show_notice (view thread) ─▶ Events tab · notifications
    a callback's answer ─▶ tell(event, …) ─▶ the browser that acted
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable

import viser

from server.backend import CONNECTION_EVENTS, ConsoleBackend, Notice
from twin.page import Page

EVENTS_SHOWN = 40
# kind → (title, colour); kinds not listed are logged but do not pop up.
NOTIFY = {
    "estop": ("EMERGENCY STOP", "red"), "safe_stop": ("Safe stop", "red"),
    "aborted": ("Session aborted", "red"), "refused": ("Refused", "yellow"),
    "watchdog": ("Watchdog hold", "yellow"), "rom_clamp": ("Range clamped", "yellow"),
    "cleared": ("Cleared", "green"), "started": ("Session started", "blue"),
    "finished": ("Session ended", "green"), "paused": ("Paused", "blue"),
    "resumed": ("Resumed", "blue"), "device": ("Device", "gray"),
    "stopped": ("Exercise stopped", "orange"), "held": ("Session held", "orange"),
    "incomplete": ("Exercise incomplete", "orange"), "error": ("Session failed", "red"),
    "implausible": ("Value not stored", "yellow"),
}
# notices after which the patient's history has a session more (or a changed one)
SESSION_CHANGES = ("finished", "aborted", "started")


def tell(event: viser.GuiEvent | None, title: str, body: str, colour: str = "blue") -> None:
    """A notification to the browser that acted (its answer)."""
    client = None if event is None else event.client
    if client is not None:
        client.add_notification(title, body, color=colour, auto_close_seconds=6.0)


class Notifier:
    """The notifications every browser gets, and the events every browser's Events tab
    lists (the same events: they are the devices' and sessions', not a browser's)."""

    def __init__(self, server: viser.ViserServer, manager: ConsoleBackend,
                 submit: Callable[[Callable[[], object]], None],
                 on_session_change: Callable[[], None]) -> None:
        """`submit(job)` runs a job off the view thread (the history's store reads)."""
        self.server, self.manager, self.submit = server, manager, submit
        self._on_session_change = on_session_change
        self._events: list[str] = []
        self._tabs: dict[int, tuple[Page, viser.GuiMarkdownHandle]] = {}  # client id →

    def add_events_tab(self, page: Page, tabs: viser.GuiTabGroupHandle) -> None:
        with tabs.add_tab("Events", viser.Icon.BELL):
            events_md = page.gui.add_markdown(self.events_text())
        self._tabs[page.client.client_id] = (page, events_md)

    def forget(self, client_id: int) -> None:
        self._tabs.pop(client_id, None)

    def events_text(self) -> str:
        return "  \n".join(self._events) if self._events else "_No events yet._"

    def tell_all(self, title: str, body: str, colour: str) -> None:
        for client in list(self.server.get_clients().values()):
            with contextlib.suppress(Exception):
                client.add_notification(title, body, color=colour,
                                        auto_close_seconds=None if colour == "red" else 8.0)

    def show_notice(self, notice: Notice) -> None:
        stamp = time.strftime("%H:%M:%S")
        where = notice.device_id or ""
        at = "" if notice.time_s is None else f" (t = {notice.time_s:.2f} s)"
        line = f"`{stamp}` {where}: {notice.message}{at}"
        self._events = ([line] + self._events)[:EVENTS_SHOWN]
        for page, events_md in list(self._tabs.values()):
            page.set_text(events_md, self.events_text())
        in_session = notice.device_id is not None and self.manager.has_session(notice.device_id)
        connection = notice.kind == "connection" or notice.kind in CONNECTION_EVENTS
        if notice.kind in NOTIFY or (connection and in_session):
            title, colour = NOTIFY.get(notice.kind, ("Connection", "yellow"))
            session = "" if notice.session_id is None else f"session {notice.session_id}, "
            self.tell_all(title, f"{session}{where}: {notice.message}{at}", colour)
        if notice.kind in SESSION_CHANGES:
            self.submit(self._on_session_change)
