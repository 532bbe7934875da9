"""What every panel of the console shares: the viser server, the backend, the selection
and the few helpers that read the backend for it.

Panels are built and called from viser's callback threads, the view thread and the
console's one worker thread; `lock` guards the selection and the element handles."""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import viser

from server.backend import ConsoleBackend, DeviceView, SessionView
from server.device_launch import DeviceLaunch
from sessions import store
from twin.client_state import Selection


@dataclass
class Page:
    server: viser.ViserServer
    manager: ConsoleBackend
    launches: Callable[[], Sequence[DeviceLaunch]]
    sel: Selection = field(default_factory=Selection)
    lock: threading.RLock = field(default_factory=threading.RLock)
    # set when the manager's state changed: the view thread refreshes the controls
    dirty: threading.Event = field(default_factory=threading.Event)
    # store reads off the callback threads (history), one at a time
    work: ThreadPoolExecutor = field(
        default_factory=lambda: ThreadPoolExecutor(1, thread_name_prefix="console-work"))
    _last_text: dict[int, str] = field(default_factory=dict)

    def set_text(self, handle: Any, text: str) -> None:
        """Markdown content, sent only when it changed."""
        if self._last_text.get(id(handle)) != text:
            self._last_text[id(handle)] = text
            handle.content = text

    def device(self) -> DeviceView | None:
        device_id = self.sel.device_id
        if device_id is None:
            return None
        return next((d for d in self.manager.devices() if d.device_id == device_id), None)

    def session(self) -> SessionView | None:
        return None if self.sel.device_id is None else self.manager.session(self.sel.device_id)

    def live_session(self) -> SessionView | None:
        view = self.session()
        if view is None or view.state.ended:
            return None
        return view

    def patient(self, patients: list[store.Patient] | None = None) -> store.Patient | None:
        if self.sel.patient_id is None:
            return None
        for p in patients if patients is not None else self.manager.patients():
            if p.id == self.sel.patient_id:
                return p
        return None


def who(event: viser.GuiEvent) -> str:
    """Who made a change, for the parameter log. viser has no login: the browser's
    connection is what is known (an authenticating proxy can be put in front)."""
    return f"console browser {event.client_id}" if event.client_id is not None \
        else "console"
