"""What the panels of one browser's console share: that browser (its viser client, its own
selection and language) and what every browser shares (the viser server, the backend, the
lock, the state-changed flag, the store-reading worker).

Panels are built and called from viser's callback threads, the view thread and the
console's one worker thread; `lock` guards the selections and the element handles."""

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
from twin import i18n
from twin.client_state import Selection
from twin.pose_stream import PoseStream


@dataclass
class Shared:
    """What every browser's console uses."""

    server: viser.ViserServer
    manager: ConsoleBackend
    launches: Callable[[], Sequence[DeviceLaunch]]
    lock: threading.RLock = field(default_factory=threading.RLock)
    # set when the manager's state changed: the view thread refreshes every browser
    dirty: threading.Event = field(default_factory=threading.Event)
    # store reads off the callback threads (history), one at a time
    work: ThreadPoolExecutor = field(
        default_factory=lambda: ThreadPoolExecutor(1, thread_name_prefix="console-work"))
    closed: threading.Event = field(default_factory=threading.Event)
    # every browser's 3D twin, moved on its own thread (started by the console)
    poses: PoseStream = field(init=False)

    def __post_init__(self) -> None:
        self.poses = PoseStream(self.server, self.manager)
    # a message to one browser (client id, title, body, colour): the console's Notifier
    tell: Callable[[int | None, str, str, str], None] = lambda *_: None

    def submit(self, job: Callable[[], object]) -> None:
        """`job` on the worker; nothing once the console closes (a browser that connects
        or acts while the server stops gets no more reads)."""
        with self.lock:
            if not self.closed.is_set():
                self.work.submit(job)

    def close(self) -> None:
        self.poses.close()
        with self.lock:
            self.closed.set()
            self.work.shutdown(wait=False, cancel_futures=True)


class Page:
    """One browser: its client (whose GUI only it receives), its selection, its language."""

    def __init__(self, shared: Shared, client: viser.ClientHandle,
                 sel: Selection | None = None) -> None:
        self.shared = shared
        self.client = client
        self.gui: viser.GuiApi = client.gui
        self.sel = sel if sel is not None else Selection()
        self._last_text: dict[int, str] = {}

    @property
    def manager(self) -> ConsoleBackend:
        return self.shared.manager

    @property
    def launches(self) -> Callable[[], Sequence[DeviceLaunch]]:
        return self.shared.launches

    @property
    def lock(self) -> threading.RLock:
        return self.shared.lock

    @property
    def dirty(self) -> threading.Event:
        return self.shared.dirty

    def submit(self, job: Callable[[], object]) -> None:
        self.shared.submit(job)

    def tell(self, event: viser.GuiEvent | None, title: str, body: str,
             colour: str = "blue") -> None:
        """A message to the browser that acted (its answer)."""
        self.shared.tell(None if event is None else event.client_id, title, body, colour)

    def t(self, key: str, **fields: object) -> str:
        """The message `key` in this browser's language."""
        return i18n.text(self.sel.language, key, **fields)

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


def who(event: viser.GuiEvent | viser.CommandEvent) -> str:
    """Who made a change, for the parameter log. viser has no login: the browser's
    connection is what is known (an authenticating proxy can be put in front)."""
    return f"console browser {event.client_id}" if event.client_id is not None \
        else "console"
