"""One browser's console: its own panels, selection, 3D twin and live plots.

Each browser gets the whole page as its own GUI (viser's client scope): what it selects
(patient, device, protocol, tab), whether it shows names and its language are its own and
never reach another browser. Shared by all is what the backend holds: the live sessions,
their controls' values as the device confirmed them, and the safety state.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

import numpy as np
import viser

from fmus.anthropometry import Patient as Body
from server.backend import DeviceView, SessionView
from server.recent_telemetry import RecentTelemetry
from sessions import store
from twin.assessments_panel import AssessmentsPanel
from twin.client_state import Selection
from twin.devices_panel import DevicesPanel
from twin.history_panel import HistoryPanel
from twin.i18n import DEFAULT_LANGUAGE, LANGUAGES
from twin.live_controls import LiveControls
from twin.notifications import MessageArea, Notifier
from twin.page import Page, Shared
from twin.patients_panel import PatientsPanel
from twin.plots import LivePlots
from twin.pose_stream import Shown
from twin.preview_panel import PreviewPanel
from twin.protocol_form import ProtocolForm
from twin.run_controls import RunControls
from twin.safety_panel import SafetyPanel
from twin.scene import camera_presets, camera_view
from twin.status_line import status_text

PLOT_EVERY = 3  # frames per live-plot update (10 Hz at 30 frames/s)
PLOT_SECONDS = 10.0
PLOT_BLOCK = 20  # samples averaged per plotted point (50 points/s at 1 kHz)
DEFAULT_VIEW_KIND = "elbow"  # whose camera a page opens with before there is a device


class BrowserConsole:
    """`on_patients_changed`: this browser created a patient (every browser's list changes);
    `on_language`: this browser chose another language (its page is built anew in it)."""

    def __init__(self, shared: Shared, notifier: Notifier, client: viser.ClientHandle,
                 on_patients_changed: Callable[[], None],
                 on_language: Callable[[BrowserConsole], None],
                 sel: Selection | None = None) -> None:
        self.page = Page(shared, client, sel)
        self.notifier = notifier
        self._on_patients_changed = on_patients_changed
        self.poses = shared.poses
        self._on_language_chosen = on_language
        self.plots: LivePlots | None = None  # the selected device's
        self._plots: dict[str, LivePlots] = {}  # device id → (hidden, never removed)
        self._shown: DeviceView | None = None

    def build(self) -> BrowserConsole:
        page, gui = self.page, self.page.gui
        self.safety = SafetyPanel(page, self.notifier)
        self.language = gui.add_dropdown(page.t("language"), tuple(LANGUAGES.values()),
                                         initial_value=LANGUAGES[page.sel.language],
                                         order=0.5)
        self.language.on_update(page.on_gui(self._on_language))
        self.status = gui.add_markdown(page.t("starting"), order=1)
        self.messages = MessageArea(page, order=1.3)
        gui.add_markdown(page.t("twin.legend"), order=1.4)  # what the twin's colours are
        presets = {page.t(f"camera.{p}"): p for p in camera_presets(DEFAULT_VIEW_KIND)}
        self.camera_buttons = gui.add_button_group(page.t("camera"), tuple(presets), order=1.5)
        self.camera_buttons.on_click(
            lambda _e: self._point_camera(presets[self.camera_buttons.value]))
        self.run = RunControls(page, lambda: self.protocol.settings())
        tabs = gui.add_tab_group(order=3)
        self.patients = PatientsPanel(page, tabs, self.refresh_history,
                                      self._on_patients_changed)
        self.devices = DevicesPanel(page, tabs, self._on_device_chosen)
        self.protocol = ProtocolForm(page, tabs)
        self.live = LiveControls(page, tabs)
        self.preview = PreviewPanel(page, tabs)
        # Live plots in a panel of their own, beside the 3D twin, so that the therapist
        # sees them while moving the assist and range controls.
        self.plot_panel = gui.add_panel()
        self.plots_tab = self.plot_panel.add_tab(page.t("tab.plots"), viser.Icon.CHART_LINE)
        self.plot_panel.dock_left()
        self.plot_panel.set_width(440)
        self.notifier.add_browser(page, tabs, self.messages)
        self.history = HistoryPanel(page, tabs)
        self.assessments = AssessmentsPanel(page, tabs)
        self.patients.refresh()
        self.refresh_devices(select_default=True)
        self._point_camera()
        return self

    def close(self) -> None:
        self.page.gone = True  # the changes still queued for it are dropped
        self.notifier.forget(self.page.client.client_id)
        self.poses.forget(self.page.client.client_id)

    def tear_down(self) -> None:
        """Everything this browser was sent goes, to be built anew (its selection stays).
        Only once its browser has applied all it was sent (Console._rebuild_later)."""
        self.close()
        self.page.gui.reset()
        self.page.sel.scene_key = None

    def _on_language(self, _event: viser.GuiEvent) -> None:
        code = next((c for c, name in LANGUAGES.items() if name == self.language.value),
                    DEFAULT_LANGUAGE)
        if code != self.page.sel.language:
            self.page.sel.language = code
            self._on_language_chosen(self)

    def refresh_history(self) -> None:
        self.history.refresh()
        self.assessments.refresh()
        self.page.submit(self.protocol.apply_plan)  # another patient: their plan

    def refresh_patients(self) -> None:
        self.patients.refresh()

    def refresh_devices(self, select_default: bool = False) -> None:
        self.devices.refresh()
        if select_default or self.page.sel.protocol is None:
            self.protocol.refresh()
            self.assessments.refresh_device()

    def _point_camera(self, preset: str | None = None) -> None:
        """The device's own camera (the side), or one of its presets."""
        device = self.page.device()
        kind = device.kind if device else DEFAULT_VIEW_KIND
        position, look_at = camera_view(kind) if preset is None else camera_presets(kind)[preset]
        camera = self.page.client.camera
        camera.position, camera.look_at = position, look_at
        camera.up_direction = (0.0, 0.0, 1.0)

    def _on_device_chosen(self) -> None:
        self.protocol.refresh()
        self.assessments.refresh_device()
        self._point_camera()
        self.page.dirty.set()

    def refresh_state(self) -> None:
        """Controls, scene and status from the backend's state for this browser's device."""
        page = self.page
        self.refresh_devices()
        device = page.device()
        view = page.session()
        live = page.live_session()
        patient_id = live.patient_id if live is not None else page.sel.patient_id
        if device is not None:
            key = (device.device_id, device.kind, patient_id,
                   None if live is None else live.session_id)
            if key != page.sel.scene_key:
                page.sel.scene_key = key
                self._rebuild_view(device, patient_id, live)
            self.live.sync(live or view)
            rom = (np.array([live.range_of_motion[j] for j in device.joints])
                   if live is not None else np.array(device.mechanical_range))
            self.poses.set_range(page.client.client_id, rom)
        self.protocol.lock(live is not None)
        self.run.sync(device, live)
        self.preview.sync(device, live)
        self.assessments.sync(device, live)
        self.safety.sync(device, live)
        pose = self.poses.last_pose(page.client.client_id)
        also_held = None if device is None else self.safety.also_held(device)
        page.set_text(self.status, status_text(page, device, view, live, also_held, pose,
                                               self.poses.rate(page.client.client_id)))

    def show_frame(self, frame: int, recent_of: Callable[[str], RecentTelemetry]) -> None:
        """Every PLOT_EVERY frames the plots at the latest telemetry (the twin moves on the
        pose stream's thread)."""
        device = self._shown  # the device the plots were built for, until the next
        if device is None or self.plots is None or frame % PLOT_EVERY != 0:  # refresh
            return
        recent = recent_of(device.device_id)
        self.plots.update(recent.window(PLOT_SECONDS, PLOT_BLOCK, average=True), recent.index)

    def _rebuild_view(self, device: DeviceView, patient_id: int | None,
                      live: SessionView | None) -> None:
        """The twin scaled to the patient; the device's plots and controls shown."""
        patient = None
        if patient_id is not None:
            with contextlib.suppress(store.StoreError), self.page.manager.reading() as conn:
                record = store.get_patient(conn, patient_id)
                patient = Body(record.body_mass_kg, record.height_m, record.sex)  # type: ignore[arg-type]
        client = self.page.client
        self.poses.show(client.client_id, client, Shown(
            device.device_id, device.kind, device.joints, patient, self.page.sel.scene_key or ()))
        if device.device_id not in self._plots:
            with self.plots_tab:
                self._plots[device.device_id] = LivePlots(self.page.gui, device.joints,
                                                          self.page.t)
        for device_id, plots in self._plots.items():
            plots.show(device_id == device.device_id)
        self.plots = self._plots[device.device_id]
        self.live.show(device, live)
        self._shown = device
