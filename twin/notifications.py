"""What the console tells the therapist, beside the twin and never over it.

    backend notice ─▶ Notifier.show_notice (view thread) ─▶ Events tab · each browser's
        messages (grouped: a repeated message counts up, it does not pile up)
    a callback's answer ─▶ Page.tell(event, …) ─▶ the messages of the browser that acted
    view thread ─▶ Notifier.expire ─▶ a message closes by itself after its time

A safety state is not a message: it stays as one banner, with its resolve action, until
it is resolved (twin/safety_panel.py).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime

import viser

from server.backend import CONNECTION_EVENTS, ConsoleBackend, Notice
from sessions.assist_as_needed import CHANGE_EVENT, SWITCH_EVENT
from twin.local_time import local_time
from twin.page import Page

EVENTS_SHOWN = 40
# kind → (title, colour); kinds not listed are logged but not shown as a message. The
# e-stop and the safe stop are the safety banner's.
NOTIFY = {
    "aborted": "red", "refused": "yellow", "watchdog": "yellow", "rom_clamp": "yellow",
    "cleared": "green", "started": "blue", "finished": "green", "paused": "blue",
    "resumed": "blue", "device": "gray", "stopped": "orange", "held": "orange",
    "incomplete": "orange", "error": "red", "implausible": "yellow",
    CHANGE_EVENT: "blue", SWITCH_EVENT: "blue",  # assist-as-needed's
}  # kind → colour; its title is the message "notice.<kind>" (twin/i18n.py)
# how long a message stays (s): long enough to read; a warning longer
SHOWN_S = {"red": 20.0, "orange": 12.0, "yellow": 12.0}
SHOWN_DEFAULT_S = 6.0
MARK = {"red": "⛔", "orange": "⚠️", "yellow": "⚠️", "green": "✅"}
# notices after which the patient's history has a session more (or a changed one)
SESSION_CHANGES = ("finished", "aborted", "started")


@dataclass
class _Message:
    title: str
    body: str
    colour: str
    until: float  # time.monotonic() it closes at
    count: int = 1


class MessageArea:
    """One browser's messages, in its panel under the status line."""

    def __init__(self, page: Page, order: float) -> None:
        self.page = page
        self.markdown = page.gui.add_markdown("", order=order)
        self._messages: dict[str, _Message] = {}  # title → the group's latest

    def add(self, title: str, body: str, colour: str) -> None:
        now = time.monotonic()
        until = now + SHOWN_S.get(colour, SHOWN_DEFAULT_S)
        grouped = self._messages.get(title)
        if grouped is not None:
            grouped.body, grouped.colour, grouped.until = body, colour, until
            grouped.count += 1
        else:
            self._messages[title] = _Message(title, body, colour, until)
        self._show()

    def expire(self, now: float) -> None:
        gone = [title for title, m in self._messages.items() if m.until <= now]
        for title in gone:
            del self._messages[title]
        if gone:
            self._show()

    def _show(self) -> None:
        lines = [f"{MARK.get(m.colour, 'ℹ️')} **{m.title}**"
                 + (f" (×{m.count})" if m.count > 1 else "") + f": {m.body}"
                 for m in reversed(list(self._messages.values()))]
        self.page.set_text(self.markdown, "  \n".join(lines))


class Notifier:
    """The messages every browser gets, and the events every browser's Events tab lists
    (the same events: they are the devices' and sessions', not a browser's)."""

    def __init__(self, manager: ConsoleBackend,
                 submit: Callable[[Callable[[], object], Page | None], None],
                 on_session_change: Callable[[], None]) -> None:
        """`submit(job, page)` runs a job on the view thread, where the pages change
        (Shared.submit): a message from another thread waits for it."""
        self.manager, self.submit = manager, submit
        self._on_session_change = on_session_change
        self._events: list[tuple[str, str, str, str]] = []  # (time, device, message, at)
        self._tabs: dict[int, tuple[Page, viser.GuiMarkdownHandle]] = {}  # client id →
        self._areas: dict[int, MessageArea] = {}  # client id →

    def add_browser(self, page: Page, tabs: viser.GuiTabGroupHandle, area: MessageArea
                    ) -> None:
        with tabs.add_tab(page.t("tab.events"), viser.Icon.BELL):
            events_md = page.gui.add_markdown(self.events_text(page))
        self._tabs[page.client.client_id] = (page, events_md)
        self._areas[page.client.client_id] = area

    def forget(self, client_id: int) -> None:
        self._tabs.pop(client_id, None)
        self._areas.pop(client_id, None)

    def events_text(self, page: Page) -> str:
        """The events, newest first, in the page's language."""
        lines = [f"{stamp} {where}: {page.server_text(message)}{at}"
                 for stamp, where, message, at in self._events]
        return "  \n".join(lines) if lines else page.t("events.none")

    def tell(self, client_id: int | None, title: str, body: str, colour: str = "blue"
             ) -> None:
        """A message to one browser (the answer to what it did)."""
        area = None if client_id is None else self._areas.get(client_id)
        if area is not None:
            self.submit(lambda: area.add(title, body, colour), area.page)

    def tell_all(self, message: Callable[[Page], tuple[str, str]], colour: str) -> None:
        """`message(page)`: the (title, body) for each browser, in its language."""
        for area in list(self._areas.values()):
            self.submit(lambda a=area: a.add(*message(a.page), colour), area.page)

    def expire(self) -> None:
        now = time.monotonic()
        for area in list(self._areas.values()):
            area.expire(now)

    def show_notice(self, notice: Notice) -> None:
        stamp = local_time(datetime.now(UTC), "time")
        where = notice.device_id or ""
        at = "" if notice.time_s is None else f" (t = {notice.time_s:.2f} s)"
        self._events = ([(stamp, where, notice.message, at)] + self._events)[:EVENTS_SHOWN]
        for page, events_md in list(self._tabs.values()):
            page.set_text(events_md, self.events_text(page))
        in_session = notice.device_id is not None and self.manager.has_session(notice.device_id)
        connection = notice.kind == "connection" or notice.kind in CONNECTION_EVENTS
        if notice.kind in NOTIFY or (connection and in_session):
            kind = notice.kind if notice.kind in NOTIFY else "connection"
            colour = NOTIFY.get(kind, "yellow")
            for area in list(self._areas.values()):
                session = "" if notice.session_id is None else \
                    area.page.t("notice.session", id=notice.session_id)
                area.add(area.page.t(f"notice.{kind}"),
                         f"{session}{where}: {area.page.server_text(notice.message)}{at}",
                         colour)
        if notice.kind in SESSION_CHANGES:
            self.submit(self._on_session_change, None)
