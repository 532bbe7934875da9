"""The clinician console: one viser page for patients, devices, protocols, live sessions and
history. Every browser sees the same console (server.gui and server.scene are shared), so
a change made in one appears in the others; notifications go to every browser.

    therapist ─ click/slider ─▶ panel callback (viser thread pool) ─▶ backend ─▶ device ─▶ Ack
    backend ─ notices, state changes ─▶ queue ─▶ view thread ─▶ notifications, controls
    RecentTelemetry ─▶ view thread (30 Hz) ─▶ TwinScene (3D) · LivePlots (10 Hz) · status (2 Hz)
    store (own connection per read) ─▶ History tab: sessions table, Plotly trends, CSV exports

This module builds the page from its panels (twin/*_panel.py, protocol_form, live_controls,
run_controls, notifications) and runs the view thread, the only writer of the scene and the
live plots, throttled to its frame rate; the control path (device → session thread) never
waits for it.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections.abc import Callable, Sequence

import numpy as np
import viser

from fmus.anthropometry import Patient as Body
from server.backend import ConsoleBackend, DeviceView, Notice, SessionView
from server.device_launch import DeviceLaunch
from sessions import store
from twin.devices_panel import DevicesPanel
from twin.history_panel import HistoryPanel
from twin.live_controls import LiveControls
from twin.notifications import Notifier
from twin.page import Page
from twin.patients_panel import PatientsPanel
from twin.plots import LivePlots
from twin.protocol_form import ProtocolForm
from twin.run_controls import RunControls
from twin.safety_panel import SafetyPanel
from twin.scene import TwinScene, camera_view, pose_from_row
from twin.status_line import status_text

log = logging.getLogger(__name__)

FRAME_HZ = 30.0  # 3D twin
PLOT_EVERY = 3  # frames per live-plot update (10 Hz)
STATUS_EVERY = 15  # frames per status refresh (2 Hz)
PLOT_SECONDS = 10.0
PLOT_BLOCK = 20  # samples averaged per plotted point (50 points/s at 1 kHz)
DEFAULT_VIEW_KIND = "elbow"  # whose camera a page opens with before there is a device


class Console:
    """The viser app. `start()` builds the page and the view thread; `close()` stops them."""

    def __init__(self, server: viser.ViserServer, manager: ConsoleBackend, *,
                 launches: Callable[[], Sequence[DeviceLaunch]] | None = None) -> None:
        """`launches`: the demo device processes this server started (shown as starting
        or failed until they stream)."""
        self.server = server
        self.manager = manager
        self.page = Page(server, manager, launches or (lambda: ()))
        self._notices: queue.SimpleQueue[Notice] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.scene: TwinScene | None = None
        self.plots: LivePlots | None = None
        self.fps = 0.0

    # ------------------------------------------------------------------ building the page

    def start(self) -> Console:
        page, gui = self.page, self.server.gui
        gui.configure_theme(show_share_button=False, brand_color=(40, 110, 220))
        self.server.scene.set_up_direction("+z")
        self.notifier = Notifier(page, lambda: self.history.refresh())
        self.safety = SafetyPanel(page, self.notifier)
        self.status = gui.add_markdown("Starting…", order=1)
        self.run = RunControls(page, lambda: self.protocol.settings())
        self.safety.add_clear(self.run.folder)
        tabs = gui.add_tab_group(order=3)
        self.patients = PatientsPanel(page, tabs, lambda: self.history.refresh())
        self.devices = DevicesPanel(page, tabs, self._on_device_chosen)
        self.protocol = ProtocolForm(page, tabs)
        self.live = LiveControls(page, tabs)
        # Live plots in a panel of their own, beside the 3D twin, so that the therapist
        # sees them while moving the assist and range controls.
        self.plot_panel = gui.add_panel()
        self.plots_tab = self.plot_panel.add_tab("Live plots", viser.Icon.CHART_LINE)
        self.plot_panel.dock_left()
        self.plot_panel.set_width(440)
        gui.main_panel.dock_right()
        self.notifier.add_events_tab(tabs)
        self.history = HistoryPanel(page, tabs)
        self.manager.on_notice(self._notices.put)
        self.manager.on_state(page.dirty.set)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self.patients.forget)
        self.patients.refresh()
        self._refresh_devices(select_default=True)
        self._thread = threading.Thread(target=self._view_loop, name="console-view",
                                        daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(3.0)
        self.page.work.shutdown(wait=False, cancel_futures=True)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        self.patients.add_browser_own(client)
        device = self.page.device()
        position, look_at = camera_view(device.kind if device else DEFAULT_VIEW_KIND)
        client.camera.position = position
        client.camera.look_at = look_at
        client.camera.up_direction = (0.0, 0.0, 1.0)

    def _refresh_devices(self, select_default: bool = False) -> None:
        self.devices.refresh()
        if select_default or self.page.sel.protocol is None:
            self.protocol.refresh()

    def _on_device_chosen(self) -> None:
        self.protocol.refresh()
        device = self.page.device()
        position, look_at = camera_view(device.kind if device else DEFAULT_VIEW_KIND)
        for client in self.server.get_clients().values():
            client.camera.position, client.camera.look_at = position, look_at
        self.page.dirty.set()

    # ------------------------------------------------------------------ the view thread

    def _view_loop(self) -> None:
        period = 1.0 / FRAME_HZ
        next_frame = time.monotonic()
        frame = 0
        window_start, window_frames = time.monotonic(), 0
        while not self._stop.is_set():
            try:
                self._view_step(frame)
            except Exception:
                log.exception("console view update failed")
            frame += 1
            window_frames += 1
            now = time.monotonic()
            if now - window_start >= 2.0:
                self.fps = window_frames / (now - window_start)
                window_start, window_frames = now, 0
            next_frame += period
            wait = next_frame - time.monotonic()
            if wait > 0:
                self._stop.wait(wait)
            else:
                next_frame = time.monotonic()  # late: skip, never catch up in a burst

    def _view_step(self, frame: int) -> None:
        while True:
            try:
                self.notifier.show_notice(self._notices.get_nowait())
            except queue.Empty:
                break
        if self.page.dirty.is_set() or frame % STATUS_EVERY == 0:
            self.page.dirty.clear()
            self._refresh_state()
        device = self.page.device()
        if device is None or self.scene is None or not self.server.get_clients():
            return  # nobody is looking
        recent = self.manager.recent(device.device_id)
        latest = recent.latest()
        if latest is None:
            return
        pose = pose_from_row(device.kind, device.joints, recent.index, latest)
        self.scene.show(pose)
        self.scene.set_ghost(self.manager.predicted_pose(device.device_id))
        if self.plots is not None and frame % PLOT_EVERY == 0:
            self.plots.update(recent.window(PLOT_SECONDS, PLOT_BLOCK, average=True),
                              recent.index)

    def _refresh_state(self) -> None:
        """Controls, scene and status from the manager's state (the same for every browser)."""
        page = self.page
        self._refresh_devices()
        device = page.device()
        view = page.session()
        live = page.live_session()
        patient_id = live.patient_id if live is not None else page.sel.patient_id
        if device is not None:
            key = (device.device_id, device.kind, patient_id,
                   None if live is None else live.session_id)
            if key != page.sel.scene_key:
                self._rebuild_view(device, patient_id, live)
                page.sel.scene_key = key
            self.live.sync(live or view)
            if self.scene is not None:
                rom = (np.array([live.range_of_motion[j] for j in device.joints])
                       if live is not None else np.array(device.mechanical_range))
                self.scene.set_range(rom)
        self.run.sync(device, live)
        self.safety.sync(device, live)
        pose = self.scene.last_pose if self.scene is not None else None
        also_held = None if device is None else self.safety.also_held(device)
        page.set_text(self.status, status_text(page, device, view, live, also_held, pose,
                                               self.fps))

    def _rebuild_view(self, device: DeviceView, patient_id: int | None,
                      live: SessionView | None) -> None:
        patient = None
        if patient_id is not None:
            with contextlib.suppress(store.StoreError), self.manager.reading() as conn:
                record = store.get_patient(conn, patient_id)
                patient = Body(record.body_mass_kg, record.height_m, record.sex)  # type: ignore[arg-type]
        if self.scene is not None:
            self.scene.remove()
        self.scene = TwinScene(self.server, device.kind, device.joints, patient)
        if self.plots is not None:
            self.plots.remove()
        with self.plots_tab:
            self.plots = LivePlots(self.server.gui, device.joints)
        self.live.build(device, live)


def start_console(server: viser.ViserServer, manager: ConsoleBackend) -> Console:
    return Console(server, manager).start()
