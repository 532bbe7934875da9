"""What the console tells the therapist: pop-up notifications and the Events tab.

    backend notice ─▶ Notifier.show_notice (view thread) ─▶ Events tab · notifications
    a callback's answer ─▶ tell(event, …) ─▶ the browser that acted
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable

import viser

from server.backend import CONNECTION_EVENTS, Notice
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
    """The Events tab and the notifications every browser gets."""

    def __init__(self, page: Page, on_session_change: Callable[[], None]) -> None:
        self.page = page
        self._on_session_change = on_session_change
        self._events: list[str] = []
        self.events_md: viser.GuiMarkdownHandle | None = None

    def add_events_tab(self, tabs: viser.GuiTabGroupHandle) -> None:
        with tabs.add_tab("Events", viser.Icon.BELL):
            self.events_md = self.page.server.gui.add_markdown("_No events yet._")

    def tell_all(self, title: str, body: str, colour: str) -> None:
        for client in list(self.page.server.get_clients().values()):
            with contextlib.suppress(Exception):
                client.add_notification(title, body, color=colour,
                                        auto_close_seconds=None if colour == "red" else 8.0)

    def show_notice(self, notice: Notice) -> None:
        stamp = time.strftime("%H:%M:%S")
        where = notice.device_id or ""
        at = "" if notice.time_s is None else f" (t = {notice.time_s:.2f} s)"
        line = f"`{stamp}` {where}: {notice.message}{at}"
        self._events = ([line] + self._events)[:EVENTS_SHOWN]
        if self.events_md is not None:
            self.page.set_text(self.events_md, "  \n".join(self._events))
        manager = self.page.manager
        in_session = notice.device_id is not None and manager.has_session(notice.device_id)
        connection = notice.kind == "connection" or notice.kind in CONNECTION_EVENTS
        if notice.kind in NOTIFY or (connection and in_session):
            title, colour = NOTIFY.get(notice.kind, ("Connection", "yellow"))
            session = "" if notice.session_id is None else f"session {notice.session_id}, "
            self.tell_all(title, f"{session}{where}: {notice.message}{at}", colour)
        if notice.kind in SESSION_CHANGES:
            self.page.work.submit(self._on_session_change)
