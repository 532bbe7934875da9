"""The clinician console: one viser page for patients, devices, protocols, live sessions and
history, each browser with its own (twin/browser_console.py); notifications and the events
go to every browser.

    therapist ─ click/slider ─▶ panel callback (viser thread pool) ─▶ backend ─▶ device ─▶ Ack
        └─ what it changes on the page ─▶ Shared.submit ─▶ view thread (twin/page.py)
    backend ─ notices, state changes ─▶ queue ─▶ view thread ─▶ notifications, controls
    RecentTelemetry ─▶ pose thread (twin/pose_stream.py, 50 Hz) ─▶ each browser's TwinScene
    RecentTelemetry ─▶ view thread (30 Hz) ─▶ each browser's LivePlots (10 Hz) · status (2 Hz)
    /?view=patient ─▶ the patient screen (twin/patient_screen.py, its own feed)
    store (own connection per read, on the worker) ─▶ view thread ─▶ History: sessions, trends

The view thread is the only writer of the pages' GUI (built, changed and removed there),
the pose stream of the scenes (on viser's loop), each throttled to its rate; the control
path (device → session thread) never waits for them. A page's elements are removed only
when its language changes, and then only after its browser confirmed it applied all it
was sent (Console._rebuild_later); elsewhere elements are hidden, never removed.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections.abc import Callable, Sequence
from functools import cache

import viser

from server.backend import ConsoleBackend, Notice
from server.console_gate import Routes
from server.device_launch import DeviceLaunch
from twin import patient_screen
from twin.browser_console import BrowserConsole
from twin.local_time import console_page
from twin.notifications import Notifier
from twin.page import Shared

log = logging.getLogger(__name__)

FRAME_HZ = 30.0  # controls and live plots (the 3D twin has its own: twin/pose_stream.py)
STATUS_EVERY = 15  # frames per status refresh (2 Hz)
# the key of the browser's local storage the fence reads (its value is not used)
FENCE_KEY = "exotwin-fence"


class Console:
    """The viser app. `start()` builds the page and the view thread; `close()` stops them."""

    def __init__(self, server: viser.ViserServer, manager: ConsoleBackend, *,
                 launches: Callable[[], Sequence[DeviceLaunch]] | None = None,
                 routes: Routes | None = None) -> None:
        """`launches`: the demo device processes this server started (shown as starting
        or failed until they stream); `routes`: where the patient screen is served."""
        self.server = server
        self.manager = manager
        self.shared = Shared(server, manager, launches or (lambda: ()))
        self.notifier = Notifier(manager, self.shared.submit, self._refresh_histories)
        self.shared.tell = self.notifier.tell
        self.browsers: dict[int, BrowserConsole] = {}  # viser client id →
        self._rebuilding: set[int] = set()  # client ids whose page waits to be built anew
        self._notices: queue.SimpleQueue[Notice] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.patient_feed: patient_screen.PatientFeed | None = None
        if routes is not None:
            routes.pages[patient_screen.VIEW] = patient_screen.page_html()
            routes.pages[""] = console_page()  # viser's page, with our script
            self.patient_feed = patient_screen.PatientFeed(manager, server.get_event_loop())
            routes.feeds[patient_screen.FEED_PATH] = self.patient_feed.serve

    def start(self) -> Console:
        gui = self.server.gui
        gui.configure_theme(show_share_button=False, brand_color=(40, 110, 220))
        gui.main_panel.dock_right()
        self.server.scene.set_up_direction("+z")
        self.manager.on_notice(self._notices.put)
        self.manager.on_state(self.shared.dirty.set)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        self._thread = threading.Thread(target=self._view_loop, name="console-view",
                                        daemon=True)
        self._thread.start()
        self.shared.poses.start()
        if self.patient_feed is not None:
            self.patient_feed.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self.patient_feed is not None:
            self.patient_feed.close()
        if self._thread is not None:
            self._thread.join(3.0)
        self.shared.close()

    def _on_connect(self, client: viser.ClientHandle) -> None:
        """The page is built on the view thread, with every other change of a page."""
        self.shared.submit(lambda: self._build(client))

    def _build(self, client: viser.ClientHandle) -> None:
        if self.shared.closed.is_set():
            return
        browser = BrowserConsole(self.shared, self.notifier, client,
                                 self._refresh_patient_lists, self._rebuild_later).build()
        with self.shared.lock:
            if client.client_id not in self.server.get_clients():  # already gone again
                browser.close()
                return
            self.browsers[client.client_id] = browser

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self.shared.lock:
            browser = self.browsers.pop(client.client_id, None)
            self._rebuilding.discard(client.client_id)
        if browser is not None:
            browser.close()

    def _each_browser(self) -> list[BrowserConsole]:
        """The browsers to update now (not those about to be built anew)."""
        with self.shared.lock:
            return [b for cid, b in self.browsers.items() if cid not in self._rebuilding]

    def _rebuild_later(self, browser: BrowserConsole) -> None:
        """`browser`'s page built anew (its new language), once its browser has applied
        everything it was sent (on the view thread).

        Why a fence and not a pause: viser's client applies all the messages it has
        queued in one go, element updates after removals, so an update sent at any time
        before a removal may still reach the browser with it ("Tried to update
        non-existent component"); no wait long enough exists on a loaded machine. So
        the page is closed first (from here on nothing changes it: its queued jobs are
        dropped, no refresh, notice or pose reaches it), then one request goes to the
        browser behind everything sent before (a read of its local storage, answered in
        the order the browser applies messages); its answer means every update already
        sent has been applied, and only then are the elements removed."""
        cid = browser.page.client.client_id
        with self.shared.lock:
            if self.browsers.get(cid) is not browser or cid in self._rebuilding:
                return
            self._rebuilding.add(cid)
        browser.close()
        threading.Thread(target=self._fence, args=(browser,), name="console-fence",
                         daemon=True).start()

    def _fence(self, browser: BrowserConsole) -> None:
        """(its own thread) Until the browser answers; then the rebuild, on the view thread."""
        with contextlib.suppress(RuntimeError):  # it left meanwhile: nothing to rebuild
            browser.page.client.local_storage.get_item(FENCE_KEY)
        self.shared.submit(lambda: self._rebuild(browser))

    def _rebuild(self, old: BrowserConsole) -> None:
        """(view thread) The page removed and built anew, its selection kept."""
        cid = old.page.client.client_id
        with self.shared.lock:
            self._rebuilding.discard(cid)
            if self.browsers.get(cid) is not old:  # gone meanwhile
                return
        old.tear_down()
        new = BrowserConsole(self.shared, self.notifier, old.page.client,
                             self._refresh_patient_lists, self._rebuild_later,
                             sel=old.page.sel).build()
        with self.shared.lock:
            if self.browsers.get(cid) is old:
                self.browsers[cid] = new

    def _refresh_patient_lists(self) -> None:
        for browser in self._each_browser():
            browser.refresh_patients()

    def _refresh_histories(self) -> None:
        for browser in self._each_browser():
            browser.refresh_history()

    # ------------------------------------------------------------------ the view thread

    def _view_loop(self) -> None:
        period = 1.0 / FRAME_HZ
        next_frame = time.monotonic()
        frame = 0
        while not self._stop.is_set():
            try:
                self._view_step(frame)
            except Exception:
                log.exception("console view update failed")
            frame += 1
            next_frame += period
            wait = next_frame - time.monotonic()
            if wait > 0:
                self._stop.wait(wait)
            else:
                next_frame = time.monotonic()  # late: skip, never catch up in a burst

    def _view_step(self, frame: int) -> None:
        self.shared.run_jobs()
        while True:
            try:
                self.notifier.show_notice(self._notices.get_nowait())
            except queue.Empty:
                break
        browsers = self._each_browser()
        if self.shared.dirty.is_set() or frame % STATUS_EVERY == 0:
            self.shared.dirty.clear()
            self.notifier.expire()
            for browser in browsers:
                browser.refresh_state()
        recent_of = cache(self.manager.recent)  # one read per device and frame
        for browser in browsers:
            browser.show_frame(frame, recent_of)


def start_console(server: viser.ViserServer, manager: ConsoleBackend) -> Console:
    return Console(server, manager).start()
