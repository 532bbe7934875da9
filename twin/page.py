"""What the panels of one browser's console share: that browser (its viser client, its own
selection and language) and what every browser shares (the viser server, the backend, the
lock, the state-changed flag, the queue of GUI changes).

Every change of a page's GUI (building it, updating, hiding or removing an element) is
made on one thread, the console's view thread: a change made from another thread could
pass a removal made meanwhile on this one (a language switch removes the whole page) and
reach the browser after it, as an update of an element it no longer has ("Tried to update
non-existent component"). viser's callbacks, the session and Zenoh threads' news therefore
queue their changes (`submit`, `on_gui`); only what must not wait for a frame stays on its
own thread (the e-stop's command, a slider's value on its way to the device), and its
answer to the page is queued like the rest. A store read (the history) and a long
computation (a preview) run on the worker thread and queue what they show
(`read_then_show`, `submit_work`). `lock` guards the selections."""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, TypeVar

import viser

from server.backend import ConsoleBackend, DeviceView, SessionView
from server.device_launch import DeviceLaunch
from sessions import store
from twin import i18n
from twin.client_state import Selection
from twin.pose_stream import PoseStream

log = logging.getLogger(__name__)
E = TypeVar("E")
R = TypeVar("R")


@dataclass
class Shared:
    """What every browser's console uses."""

    server: viser.ViserServer
    manager: ConsoleBackend
    launches: Callable[[], Sequence[DeviceLaunch]]
    lock: threading.RLock = field(default_factory=threading.RLock)
    # set when the manager's state changed: the view thread refreshes every browser
    dirty: threading.Event = field(default_factory=threading.Event)
    # (the page it changes, or None for every page's; the change), run by the view thread
    gui_jobs: queue.SimpleQueue[tuple[Page | None, Callable[[], object]]] = field(
        default_factory=queue.SimpleQueue)
    # long computations (a preview's simulation), one at a time, off the view thread
    work: ThreadPoolExecutor = field(
        default_factory=lambda: ThreadPoolExecutor(1, thread_name_prefix="console-work"))
    closed: threading.Event = field(default_factory=threading.Event)
    # every browser's 3D twin, moved on its own thread (started by the console)
    poses: PoseStream = field(init=False)

    def __post_init__(self) -> None:
        self.poses = PoseStream(self.server, self.manager)
    # a message to one browser (client id, title, body, colour): the console's Notifier
    tell: Callable[[int | None, str, str, str], None] = lambda *_: None

    def submit(self, job: Callable[[], object], page: Page | None = None) -> None:
        """`job` (a change of the GUI) on the view thread, at its next frame; nothing
        once the console closes, or once `page` is gone."""
        if not self.closed.is_set():
            self.gui_jobs.put((page, job))

    def submit_work(self, job: Callable[[], object]) -> None:
        """`job` on the worker thread: a computation too long to hold every page's
        refresh for (seconds); what it shows on a page it queues with `submit`."""
        if not self.closed.is_set():
            with contextlib.suppress(RuntimeError):  # shut down meanwhile: the server stops
                self.work.submit(self._logged, job)

    @staticmethod
    def _logged(job: Callable[[], object]) -> None:
        try:
            job()
        except Exception:
            log.exception("console work failed")

    def run_jobs(self) -> None:
        """The queued GUI changes, in the order they were asked for (view thread)."""
        while True:
            try:
                page, job = self.gui_jobs.get_nowait()
            except queue.Empty:
                return
            if page is not None and page.gone:
                continue
            try:
                job()
            except Exception:
                log.exception("console GUI change failed")

    def close(self) -> None:
        self.poses.close()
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
        self.gone = False  # its browser left, or its page is built anew: no more changes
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
        """`job` on the view thread (Shared.submit), unless this page is gone by then."""
        self.shared.submit(job, self)

    def submit_work(self, job: Callable[[], object]) -> None:
        """`job` on the worker thread (Shared.submit_work)."""
        self.shared.submit_work(job)

    def read_then_show(self, read: Callable[[], R], show: Callable[[R], object]) -> None:
        """`read()` (a store read) on the worker thread, then `show(what it read)` on the
        view thread: a read must not hold the other pages' refresh for its time."""
        def work() -> None:
            result = read()
            self.submit(lambda: show(result))
        self.submit_work(work)

    def on_gui(self, callback: Callable[[E], object]) -> Callable[[E], None]:
        """A viser callback that changes the page, run on the view thread."""
        return lambda event: self.submit(lambda: callback(event))

    def tell(self, event: viser.GuiEvent | None, title: str, body: str,
             colour: str = "blue") -> None:
        """A message to the browser that acted (its answer)."""
        self.shared.tell(None if event is None else event.client_id, title, body, colour)

    def t(self, key: str, **fields: object) -> str:
        """The message `key` in this browser's language."""
        return i18n.text(self.sel.language, key, **fields)

    def server_text(self, message: str) -> str:
        """A message of the server's (its records are in English) in this browser's
        language, as far as the catalogue knows its phrases."""
        return i18n.server_text(self.sel.language, message)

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
