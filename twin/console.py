"""The clinician console: one viser page for patients, devices, protocols, live sessions and
history, each browser with its own (twin/browser_console.py); notifications and the events
go to every browser.

    therapist ─ click/slider ─▶ panel callback (viser thread pool) ─▶ backend ─▶ device ─▶ Ack
        └─ what it changes on the page ─▶ Shared.submit ─▶ view thread (twin/page.py)
    backend ─ notices, state changes ─▶ queue ─▶ view thread ─▶ notifications, controls
    RecentTelemetry ─▶ pose thread (twin/pose_stream.py, 50 Hz) ─▶ each browser's TwinScene
    RecentTelemetry ─▶ view thread (30 Hz) ─▶ each browser's LivePlots (10 Hz) · status (2 Hz)
    /?view=patient ─▶ the patient screen (twin/patient_screen.py, its own feed)
    store (own connection per read, on the view thread) ─▶ History tab: sessions, trends

The view thread is the only writer of the pages' GUI (built, changed and removed there),
the pose stream of the scenes (on viser's loop), each throttled to its rate; the control
path (device → session thread) never waits for them.
"""

from __future__ import annotations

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
# frames a browser gets nothing before its page is built anew: viser's client applies a
# batch's element updates after its removals, so an update on its way to a removed
# element would be an error in the browser
REBUILD_QUIET_FRAMES = 10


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
        self._rebuilds: dict[int, int] = {}  # client id → quiet frames left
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
            self._rebuilds.pop(client.client_id, None)
        if browser is not None:
            browser.close()

    def _each_browser(self) -> list[BrowserConsole]:
        """The browsers to update now (not those about to be built anew)."""
        with self.shared.lock:
            return [b for cid, b in self.browsers.items() if cid not in self._rebuilds]

    def _rebuild_later(self, browser: BrowserConsole) -> None:
        with self.shared.lock:
            self._rebuilds[browser.page.client.client_id] = REBUILD_QUIET_FRAMES

    def _rebuild_due(self) -> None:
        """Build anew the pages that have been quiet long enough (on the view thread)."""
        with self.shared.lock:
            due = [cid for cid, left in self._rebuilds.items() if left <= 0]
            for cid in self._rebuilds:
                self._rebuilds[cid] -= 1
        for cid in due:
            with self.shared.lock:
                old = self.browsers.get(cid)
                del self._rebuilds[cid]
            if old is None:  # gone meanwhile
                continue
            old.tear_down()
            new = BrowserConsole(self.shared, self.notifier, old.page.client,
                                 self._refresh_patient_lists, self._rebuild_later,
                                 sel=old.page.sel).build()
            with self.shared.lock:
                if cid in self.browsers:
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
        self._rebuild_due()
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
