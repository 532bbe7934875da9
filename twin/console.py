"""The clinician console: one viser page for patients, devices, protocols, live sessions and
history. Every browser sees the same console (server.gui and server.scene are shared), so
a change made in one appears in the others; notifications go to every browser.

    therapist ─ click/slider ─▶ callback (viser thread pool) ─▶ backend ─▶ device ─▶ Ack
    backend ─ notices, state changes ─▶ queue ─▶ view thread ─▶ notifications, controls
    RecentTelemetry ─▶ view thread (30 Hz) ─▶ TwinScene (3D) · LivePlots (10 Hz) · status (2 Hz)
    store (own connection per read) ─▶ History tab: sessions table, Plotly trends, CSV exports

The view thread is the only writer of the scene and the live plots, throttled to its frame
rate; the control path (device → session thread) never waits for it. Patients appear under
their pseudonymous code. Names and notes belong to one browser: "Show names", the names
shown and the name and notes typed for a new patient are that browser's own GUI elements
(viser's client scope), so no other browser ever receives them.
"""

from __future__ import annotations

import contextlib
import logging
import math
import queue
import secrets
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser

from fmus.anthropometry import Patient as Body
from fmus.devices import DEVICES
from server.backend import (
    CONNECTION_EVENTS,
    ConsoleBackend,
    DeviceView,
    Notice,
    SessionError,
    SessionState,
    SessionView,
)
from server.device_launch import DeviceLaunch, LaunchState
from sessions import export, store
from sessions.demo_patient import DEMO_PATIENT
from sessions.history import patient_history
from sessions.protocols import PROTOCOLS, protocols_for
from sessions.protocols.base import ParameterSpec
from twin.plots import LivePlots, empty_figure, sessions_table, trend_figure, trend_summary
from twin.scene import TwinScene, camera_view, pose_from_row

log = logging.getLogger(__name__)

FRAME_HZ = 30.0  # 3D twin
PLOT_EVERY = 3  # frames per live-plot update (10 Hz)
STATUS_EVERY = 15  # frames per status refresh (2 Hz)
PLOT_SECONDS = 10.0
PLOT_BLOCK = 20  # samples averaged per plotted point (50 points/s at 1 kHz)
EVENTS_SHOWN = 40
DEFAULT_VIEW_KIND = "elbow"  # whose camera a page opens with before there is a device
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


@dataclass
class _Selection:
    """What every browser is looking at (shared, like the rest of the console)."""

    device_id: str | None = None
    patient_id: int | None = None
    protocol: str | None = None
    scene_key: tuple[Any, ...] | None = None  # (device, kind, patient) the 3D twin was built for
    events: list[str] = field(default_factory=list)


def kind_label(kind: str) -> str:
    return DEVICES[kind].label if kind in DEVICES else kind


def joint_label(kind: str, joint: str) -> str:
    """What a telemetry angle is, where it is not the plain joint angle."""
    return DEVICES[kind].joint_label(joint) if kind in DEVICES else joint


def parameter_label(spec: ParameterSpec) -> str:
    """A short label with the unit; the description becomes the hint."""
    words = spec.description.split(",")[0]
    name = spec.name
    for suffix in ("_deg", "_dps", "_nm", "_m", "_s"):  # the unit is shown after the label
        name = name.removesuffix(suffix)
    text = words if len(words) <= 32 else name.replace("_", " ")
    if _is_share(spec):
        return f"{text} (%)"
    return text if spec.unit in ("", "1") else f"{text} ({spec.unit})"


def _is_share(spec: ParameterSpec) -> bool:
    """A 0–1 parameter shown to the therapist as a percentage (assist gains)."""
    return spec.unit == "1" and spec.minimum == 0.0 and spec.maximum == 1.0


@dataclass
class _BrowserOwn:
    """The elements only one browser receives: whether it shows names, the names shown,
    and the name and notes it types for a new patient."""

    show_names: Any
    names: Any
    new_name: Any
    new_notes: Any


def names_text(patients: list[store.Patient], selected: int | None) -> str:
    """Display names (and the selected patient's notes), for a browser that asked."""
    named = [p for p in patients if p.display_name]
    if not named:
        return "_No patient has a display name._"
    rows = ["| code | name |", "|---|---|"]
    rows += [f"| **{p.code}** | **{p.display_name}** |" if p.id == selected
             else f"| {p.code} | {p.display_name} |" for p in named]
    notes = next((p.notes for p in patients if p.id == selected and p.notes), None)
    return "\n".join(rows) + (f"\n\nNotes: {notes}" if notes else "")


class Console:
    """The viser app. `start()` builds the page and the view thread; `close()` stops them."""

    def __init__(self, server: viser.ViserServer, manager: ConsoleBackend, *,
                 launches: Callable[[], Sequence[DeviceLaunch]] | None = None) -> None:
        """`launches`: the demo device processes this server started (shown as starting
        or failed until they stream)."""
        self.server = server
        self.manager = manager
        self.launches = launches or (lambda: ())
        self.sel = _Selection()
        self.lock = threading.RLock()
        self._notices: queue.SimpleQueue[Notice] = queue.SimpleQueue()
        self._dirty = threading.Event()
        self._stop = threading.Event()
        self._work = ThreadPoolExecutor(1, thread_name_prefix="console-work")
        self._thread: threading.Thread | None = None
        self.scene: TwinScene | None = None
        self.plots: LivePlots | None = None
        self.fps = 0.0
        self._patients: dict[str, int] = {}  # dropdown label → patient id
        self._own: dict[int, _BrowserOwn] = {}  # viser client id → its own elements
        self._param_handles: dict[str, Any] = {}
        self._assist_handles: dict[str, Any] = {}
        self._range_handles: dict[str, Any] = {}
        self._last_text: dict[int, str] = {}
        self._history_sessions: dict[str, int] = {}
        self._history_trends: dict[str, Any] = {}

    # ------------------------------------------------------------------ building the page

    def start(self) -> Console:
        gui = self.server.gui
        gui.configure_theme(show_share_button=False, brand_color=(40, 110, 220))
        self.server.scene.set_up_direction("+z")
        self.estop = gui.add_button("EMERGENCY STOP", color="red", icon=viser.Icon.HAND_STOP,
                                    hint="Holds every device at once", order=0)
        self.estop.on_click(self._on_estop)
        self.status = gui.add_markdown("Starting…", order=1)
        with gui.add_folder("Run", order=2):
            self.start_button = gui.add_button("Start session", color="green",
                                               icon=viser.Icon.PLAYER_PLAY)
            # only the buttons that apply now are shown, so the panel stays short
            self.pause_button = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE,
                                               visible=False)
            self.resume_button = gui.add_button("Resume", icon=viser.Icon.PLAYER_PLAY,
                                                visible=False)
            self.stop_button = gui.add_button("Stop session", icon=viser.Icon.PLAYER_STOP,
                                              visible=False)
            self.clear_button = gui.add_button("Clear emergency stop", color="orange",
                                               visible=False)
        self.start_button.on_click(self._on_start)
        self.pause_button.on_click(lambda e: self._run_action(e, "pause"))
        self.resume_button.on_click(lambda e: self._run_action(e, "resume"))
        self.stop_button.on_click(lambda e: self._run_action(e, "stop"))
        self.clear_button.on_click(lambda e: self._run_action(e, "clear"))
        self.tabs = gui.add_tab_group(order=3)
        self._build_patient_tab()
        self._build_device_tab()
        self._build_protocol_tab()
        self.assist_tab = self.tabs.add_tab("Assist & range", viser.Icon.ADJUSTMENTS)
        with self.assist_tab:
            self.assist_note = gui.add_markdown("_Start a session to adjust assist and range._",
                                                order=0)
        # Live plots in a panel of their own, beside the 3D twin, so that the therapist
        # sees them while moving the assist and range controls.
        self.plot_panel = gui.add_panel()
        self.plots_tab = self.plot_panel.add_tab("Live plots", viser.Icon.CHART_LINE)
        self.plot_panel.dock_left()
        self.plot_panel.set_width(440)
        gui.main_panel.dock_right()
        self._build_events_tab()
        self._build_history_tab()
        self.manager.on_notice(self._notices.put)
        self.manager.on_state(self._dirty.set)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(lambda c: self._own.pop(c.client_id, None))
        self._refresh_patients()
        self._refresh_devices(select_default=True)
        self._thread = threading.Thread(target=self._view_loop, name="console-view",
                                        daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(3.0)
        self._work.shutdown(wait=False, cancel_futures=True)

    def _build_patient_tab(self) -> None:
        """The shared part; each browser's own elements are added at its connection, at
        the orders left free here (`_add_browser_own`)."""
        gui = self.server.gui
        self.patient_tab = self.tabs.add_tab("Patient", viser.Icon.USER)
        with self.patient_tab:
            self.patient_dropdown = gui.add_dropdown("Patient", ("–",), order=0)
            self.patient_info = gui.add_markdown("", order=3)
            self.new_patient = gui.add_folder("New patient", expand_by_default=False, order=4)
            with self.new_patient:
                self.new_code = gui.add_text("Code (pseudonym)", self._new_code(), order=0)
                lo, hi = store.MASS_RANGE_KG
                self.new_mass = gui.add_number("Body mass (kg)", 70.0, min=lo, max=hi, step=0.5,
                                               order=2)
                lo, hi = store.HEIGHT_RANGE_M
                self.new_height = gui.add_number("Height (m)", 1.70, min=lo, max=hi, step=0.01,
                                                 order=3)
                self.new_sex = gui.add_dropdown("Sex", store.SEXES, order=4)
                self.new_side = gui.add_dropdown("Affected side", store.SIDES,
                                                 initial_value="none", order=5)
                self.create_patient = gui.add_button("Create patient", icon=viser.Icon.USER_PLUS,
                                                     order=7)
        self.patient_dropdown.on_update(self._on_patient)
        self.create_patient.on_click(self._on_create_patient)

    def _add_browser_own(self, client: viser.ClientHandle) -> None:
        """This browser's own elements, nested in the shared Patient tab (viser lets a
        client's element sit in a server container; only that client receives it)."""
        gui = client.gui
        with self.lock:
            with self.patient_tab:
                show = gui.add_checkbox("Show names", False, order=1,
                                        hint="Names are shown only while ticked, and only "
                                             "in this browser")
                names = gui.add_markdown("", order=2)
            with self.new_patient:
                own = _BrowserOwn(show, names, gui.add_text("Display name (optional)", "",
                                                            order=1),
                                  gui.add_text("Notes", "", order=6))
            self._own[client.client_id] = own
            if client.client_id not in self.server.get_clients():  # already gone again
                self._own.pop(client.client_id, None)
                return
        show.on_update(lambda _e, cid=client.client_id: self._show_names(cid))

    def _build_device_tab(self) -> None:
        gui = self.server.gui
        with self.tabs.add_tab("Device", viser.Icon.DEVICE_DESKTOP):
            self.device_dropdown = gui.add_dropdown("Device", ("–",))
            self.device_table = gui.add_markdown("")
        self.device_dropdown.on_update(self._on_device)

    def _build_protocol_tab(self) -> None:
        gui = self.server.gui
        self.protocol_tab = self.tabs.add_tab("Protocol", viser.Icon.LIST_CHECK)
        with self.protocol_tab:
            self.protocol_dropdown = gui.add_dropdown("Protocol", ("–",))
            self.protocol_note = gui.add_markdown("")
        self.protocol_dropdown.on_update(self._on_protocol)
        self._param_folder: Any = None

    def _build_events_tab(self) -> None:
        with self.tabs.add_tab("Events", viser.Icon.BELL):
            self.events_md = self.server.gui.add_markdown("_No events yet._")

    def _build_history_tab(self) -> None:
        gui = self.server.gui
        with self.tabs.add_tab("History", viser.Icon.HISTORY):
            self.history_md = gui.add_markdown("_Pick a patient._")
            self.metric_dropdown = gui.add_dropdown("Metric", ("–",))
            self.trend_md = gui.add_markdown("")
            self.trend_plot = gui.add_plotly(empty_figure("No sessions yet"), aspect=1.6)
            self.export_session = gui.add_dropdown("Session to export", ("–",))
            self.export_telemetry = gui.add_button("Telemetry CSV", icon=viser.Icon.DOWNLOAD)
            self.export_metrics = gui.add_button("Metrics CSV", icon=viser.Icon.DOWNLOAD)
            self.export_history = gui.add_button("Patient history CSV", icon=viser.Icon.DOWNLOAD)
        self.metric_dropdown.on_update(lambda e: self._show_trend())
        self.export_telemetry.on_click(lambda e: self._export(e, "telemetry"))
        self.export_metrics.on_click(lambda e: self._export(e, "metrics"))
        self.export_history.on_click(lambda e: self._export(e, "history"))

    @staticmethod
    def _new_code() -> str:
        return f"P-{secrets.token_hex(3).upper()}"

    def _on_connect(self, client: viser.ClientHandle) -> None:
        self._add_browser_own(client)
        kind = self._device().kind if self._device() else DEFAULT_VIEW_KIND
        position, look_at = camera_view(kind)
        client.camera.position = position
        client.camera.look_at = look_at
        client.camera.up_direction = (0.0, 0.0, 1.0)

    # ------------------------------------------------------------------ helpers

    def _device(self) -> DeviceView | None:
        device_id = self.sel.device_id
        if device_id is None:
            return None
        return next((d for d in self.manager.devices() if d.device_id == device_id), None)

    def _session(self) -> SessionView | None:
        return None if self.sel.device_id is None else self.manager.session(self.sel.device_id)

    def _live_session(self) -> SessionView | None:
        view = self._session()
        if view is None or view.state.ended:
            return None
        return view

    def _who(self, event: viser.GuiEvent) -> str:
        """Who made a change, for the parameter log. viser has no login: the browser's
        connection is what is known (an authenticating proxy can be put in front)."""
        return f"console browser {event.client_id}" if event.client_id is not None \
            else "console"

    def _tell(self, event: viser.GuiEvent | None, title: str, body: str,
              colour: str = "blue") -> None:
        """A notification to the browser that acted (its answer)."""
        client = None if event is None else event.client
        if client is not None:
            client.add_notification(title, body, color=colour, auto_close_seconds=6.0)

    def _tell_all(self, title: str, body: str, colour: str) -> None:
        for client in list(self.server.get_clients().values()):
            with contextlib.suppress(Exception):
                client.add_notification(title, body, color=colour,
                                        auto_close_seconds=None if colour == "red" else 8.0)

    def _set_text(self, handle: Any, text: str) -> None:
        """Markdown content, sent only when it changed."""
        if self._last_text.get(id(handle)) != text:
            self._last_text[id(handle)] = text
            handle.content = text

    # ------------------------------------------------------------------ patients

    def _refresh_patients(self, select_id: int | None = None) -> None:
        patients = self.manager.patients()
        with self.lock:
            labels = {p.code: p.id for p in patients}
            self._patients = labels
            if select_id is not None:
                self.sel.patient_id = select_id
            if self.sel.patient_id is None and patients:
                demo = next((p for p in patients if p.code == DEMO_PATIENT.code), patients[0])
                self.sel.patient_id = demo.id
            options = tuple(labels) or ("–",)
            current = next((label for label, pid in labels.items()
                            if pid == self.sel.patient_id), options[0])
            self.patient_dropdown.options = options
            self.patient_dropdown.value = current
        self._show_patient(patients)

    def _show_patient(self, patients: list[store.Patient] | None = None) -> None:
        patient = self._patient(patients)
        if patient is None:
            self._set_text(self.patient_info, "_No patient yet: create one below._")
            return
        self._set_text(self.patient_info,
                       f"**{patient.code}**: {patient.body_mass_kg:g} kg, "
                       f"{patient.height_m:.2f} m, {patient.sex}, affected side "
                       f"{patient.affected_side}")
        self._show_names()
        self._work.submit(self._refresh_history)

    def _patient(self, patients: list[store.Patient] | None = None) -> store.Patient | None:
        if self.sel.patient_id is None:
            return None
        for p in patients if patients is not None else self.manager.patients():
            if p.id == self.sel.patient_id:
                return p
        return None

    def _on_patient(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        with self.lock:
            pid = self._patients.get(self.patient_dropdown.value)
            if pid is None or pid == self.sel.patient_id:
                return
            self.sel.patient_id = pid
        self._show_patient()
        self._dirty.set()

    def _show_names(self, client_id: int | None = None) -> None:
        """Names to the browsers that ticked "Show names" (all, or just `client_id`)."""
        with self.lock:
            owners = list(self._own.items()) if client_id is None else \
                [(client_id, self._own[client_id])] if client_id in self._own else []
        if not owners:
            return
        text = names_text(self.manager.patients(), self.sel.patient_id)
        for _cid, own in owners:
            content = text if own.show_names.value else ""
            if own.names.content != content:
                own.names.content = content

    def _on_create_patient(self, event: viser.GuiEvent) -> None:
        own = None if event.client_id is None else self._own.get(event.client_id)
        try:
            patient = self.manager.add_patient(
                self.new_code.value.strip(), body_mass_kg=float(self.new_mass.value),
                height_m=float(self.new_height.value), sex=self.new_sex.value,
                affected_side=self.new_side.value,
                display_name=(own.new_name.value.strip() or None) if own else None,
                notes=own.new_notes.value.strip() if own else "")
        except (SessionError, ValueError) as exc:
            self._tell(event, "Patient not created", str(exc), "red")
            return
        self._tell(event, "Patient created", f"{patient.code} is now the selected patient",
                   "green")
        self.new_code.value = self._new_code()
        if own is not None:
            own.new_name.value = ""
            own.new_notes.value = ""
        self._refresh_patients(select_id=patient.id)
        self._dirty.set()

    # ------------------------------------------------------------------ devices and protocols

    def _refresh_devices(self, select_default: bool = False) -> None:
        devices = sorted(self.manager.devices(), key=lambda d: (d.kind, d.device_id))
        with self.lock:
            options = tuple(f"{d.device_id} ({kind_label(d.kind)})"
                            for d in devices) or ("–",)
            if self.sel.device_id is None and devices:
                self.sel.device_id = devices[0].device_id
            current = next((o for o, d in zip(options, devices, strict=False)
                            if d.device_id == self.sel.device_id), options[0])
            if tuple(self.device_dropdown.options) != options:
                self.device_dropdown.options = options
            if self.device_dropdown.value != current:
                self.device_dropdown.value = current
        rows = ["| device | kind | state | connection | session |", "|---|---|---|---|---|"]
        for d in devices:
            session = "–" if d.session_id is None else str(d.session_id)
            rows.append(f"| {d.device_id} | {kind_label(d.kind)} | {d.state.label} | "
                        f"{d.connection} | {session} |")
        known = {d.device_id for d in devices}
        pending = [launch for launch in self.launches() if launch.device_id not in known
                   or launch.state is LaunchState.FAILED]
        for launch in pending:
            if launch.device_id not in known:
                rows.append(f"| {launch.device_id} | {kind_label(launch.kind)} | "
                            f"{launch.state.value} | – | – |")
        failures = [_failure_text(launch) for launch in pending
                    if launch.state is LaunchState.FAILED]
        table = "\n".join(rows) if devices or pending else "_No device found yet._"
        self._set_text(self.device_table, "\n\n".join([table, *failures]))
        if select_default or self.sel.protocol is None:
            self._refresh_protocols()

    def _on_device(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        chosen = str(self.device_dropdown.value).split(" ")[0]
        with self.lock:
            if chosen == self.sel.device_id:
                return
            self.sel.device_id = chosen
        self._refresh_protocols()
        kind = self._device().kind if self._device() else DEFAULT_VIEW_KIND
        position, look_at = camera_view(kind)
        for client in self.server.get_clients().values():
            client.camera.position, client.camera.look_at = position, look_at
        self._dirty.set()

    def _refresh_protocols(self) -> None:
        device = self._device()
        names = protocols_for(device.kind) if device else []
        with self.lock:
            options = tuple(PROTOCOLS[n].title for n in names) or ("–",)
            self.protocol_dropdown.options = options
            self.protocol_dropdown.value = options[0]
            self.sel.protocol = names[0] if names else None
        if device is not None and not names:
            self._set_text(self.protocol_note, f"_No protocol runs on the "
                                               f"{kind_label(device.kind)} device yet._")
        else:
            self._set_text(self.protocol_note, "")
        self._build_parameters()

    def _on_protocol(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        title = self.protocol_dropdown.value
        name = next((n for n, cls in PROTOCOLS.items() if cls.title == title), None)
        if name is not None and name != self.sel.protocol:
            self.sel.protocol = name
            self._build_parameters()

    def _build_parameters(self) -> None:
        """One control per protocol parameter; each allows only valid values, with units."""
        gui = self.server.gui
        with self.lock:
            if self._param_folder is not None:
                self._param_folder.remove()
            self._param_handles = {}
            self._param_folder = None
            if self.sel.protocol is None:
                return
            cls = PROTOCOLS[self.sel.protocol]
            with self.protocol_tab:
                self._param_folder = gui.add_folder("Parameters")
                with self._param_folder:
                    for spec in cls.PARAMETERS:
                        self._param_handles[spec.name] = self._parameter_control(spec)

    def _parameter_control(self, spec: ParameterSpec) -> Any:
        gui = self.server.gui
        label, hint = parameter_label(spec), spec.description
        if spec.choices is not None:
            return gui.add_dropdown(label, spec.choices, initial_value=str(spec.default),
                                    hint=hint)
        if _is_share(spec):
            return gui.add_slider(label, 0, 100, 1, round(100 * float(spec.default)), hint=hint)
        lo = spec.minimum if spec.minimum is not None else -1e9
        hi = spec.maximum if spec.maximum is not None else 1e9
        if spec.integer:
            return gui.add_number(label, int(spec.default), min=int(lo), max=int(hi), step=1,
                                  hint=hint)
        step = 0.5 if hi - lo > 20 else 0.1
        return gui.add_number(label, float(spec.default), min=float(lo), max=float(hi),
                              step=step, hint=hint)

    def protocol_settings(self) -> dict[str, Any]:
        """The protocol parameters as set on the page, in the protocol's units."""
        if self.sel.protocol is None:
            return {}
        settings: dict[str, Any] = {}
        for spec in PROTOCOLS[self.sel.protocol].PARAMETERS:
            handle = self._param_handles.get(spec.name)
            if handle is None:
                continue
            value = handle.value
            settings[spec.name] = value / 100.0 if _is_share(spec) else value
        return settings

    # ------------------------------------------------------------------ running

    def _on_start(self, event: viser.GuiEvent) -> None:
        device, patient = self._device(), self._patient()
        if device is None or patient is None or self.sel.protocol is None:
            missing = "a device" if device is None else "a patient" if patient is None \
                else "a protocol"
            self._tell(event, "Session not started", f"Choose {missing} first.", "red")
            return
        self.start_button.disabled = True
        self._tell(event, "Starting…", f"{PROTOCOLS[self.sel.protocol].title} for "
                                       f"{patient.code} on {device.device_id}", "blue")
        try:
            view = self.manager.start_session(device.device_id, patient.id, self.sel.protocol,
                                              self.protocol_settings(),
                                              started_by=self._who(event))
        except SessionError as exc:
            self._tell(event, "Session not started", str(exc), "red")
            self._dirty.set()
            return
        log.info("session %s started on %s", view.session_id, view.device_id)
        self._dirty.set()

    def _run_action(self, event: viser.GuiEvent, action: str) -> None:
        device = self._device()
        if device is None:
            return
        who = self._who(event)
        try:
            if action == "stop":
                view = self.manager.stop(device.device_id, who)
                self._tell(event, "Session stopped", f"session {view.session_id} is saved "
                                                     "with its metrics", "green")
            else:
                method: Callable[[str, str], Any] = {
                    "pause": self.manager.pause, "resume": self.manager.resume,
                    "clear": self.manager.clear_emergency_stop}[action]
                ack = method(device.device_id, who)
                if not ack.accepted:
                    self._tell(event, f"{action.capitalize()} refused", ack.message, "yellow")
                elif action == "clear":
                    self._after_clear(event, device.device_id)
        except SessionError as exc:
            self._tell(event, f"{action.capitalize()} not done", str(exc), "red")
        self._dirty.set()

    def _after_clear(self, event: viser.GuiEvent, device_id: str) -> None:
        """Say which devices the clear left held: each is released by its own action."""
        others = latched_elsewhere(self.manager.devices(), device_id)
        if others:
            self._tell(event, f"{device_id} cleared", "still held: " + ", ".join(others)
                       + "; select each device to clear it", "orange")

    def _on_estop(self, event: viser.GuiEvent) -> None:
        pressed = time.perf_counter()
        acks = self.manager.emergency_stop(f"the console ({self._who(event)})")
        took_ms = 1e3 * (time.perf_counter() - pressed)
        lines = [f"{i}: {'holding' if a.accepted else 'NOT CONFIRMED — ' + a.message}"
                 for i, a in sorted(acks.items())]
        bad = any(not a.accepted for a in acks.values())
        self._tell_all("EMERGENCY STOP pressed",
                       "; ".join(lines) + f" (confirmed in {took_ms:.0f} ms)" if acks
                       else "no device is connected", "red" if bad or not acks else "orange")
        self._dirty.set()

    # ------------------------------------------------------------------ assist and range

    def _build_assist(self, device: DeviceView, view: SessionView | None) -> None:
        """k_g and range controls for the device's joints, set to the session's values."""
        gui = self.server.gui
        with self.lock:
            for handle in (*self._assist_handles.values(), *self._range_handles.values()):
                handle.remove()
            self._assist_handles, self._range_handles = {}, {}
            with self.assist_tab:
                for j, joint in enumerate(device.joints):
                    label = joint_label(device.kind, joint)
                    gain = 0.0 if view is None else view.assist.get(joint, 0.0)
                    slider = gui.add_slider(f"k_g {label} (%)", 0, 100, 1, round(100 * gain),
                                            disabled=view is None, order=10 + 2 * j,
                                            hint="share of the static torque the device "
                                                 "carries")
                    lo, hi = (math.degrees(v) for v in device.mechanical_range[j])
                    lo, hi = math.ceil(lo), math.floor(hi)
                    rom = (lo, hi) if view is None else tuple(
                        min(max(round(math.degrees(v)), lo), hi)
                        for v in view.range_of_motion[joint])
                    ranger = gui.add_multi_slider(
                        f"Range {label} (°)", lo, hi, 1, rom, min_range=5,
                        disabled=view is None, order=11 + 2 * j,
                        hint=f"allowed range; the device's mechanical range is {lo}°–{hi}°")
                    slider.on_update(lambda e, jt=joint: self._on_assist(e, jt))
                    ranger.on_update(lambda e, jt=joint: self._on_range(e, jt))
                    self._assist_handles[joint], self._range_handles[joint] = slider, ranger

    def _sync_assist(self, device: DeviceView, view: SessionView | None) -> None:
        """Show the device-confirmed values; enable the controls only while a session runs."""
        live = view is not None and not view.state.ended
        for joint, slider in self._assist_handles.items():
            slider.disabled = not live
            if view is not None and live:
                confirmed = round(100 * view.assist.get(joint, 0.0))
                if slider.value != confirmed and time.time() - slider.update_timestamp > 1.0:
                    slider.value = confirmed
        for joint, ranger in self._range_handles.items():
            ranger.disabled = not live
            if view is not None and live:
                confirmed = tuple(round(math.degrees(v)) for v in view.range_of_motion[joint])
                if tuple(ranger.value) != confirmed and \
                        time.time() - ranger.update_timestamp > 1.0:
                    ranger.value = confirmed
        if view is None or not live:
            self._set_text(self.assist_note, "_Start a session to adjust assist and range._")
        else:
            parts = [f"{joint_label(view.kind, j)}: k_g {100 * g:.0f} %, range "
                     f"{math.degrees(view.range_of_motion[j][0]):.0f}°–"
                     f"{math.degrees(view.range_of_motion[j][1]):.0f}°"
                     for j, g in view.assist.items()]
            self._set_text(self.assist_note, "Confirmed by the device: " + "; ".join(parts))

    def _on_assist(self, event: viser.GuiEvent, joint: str) -> None:
        if event.client is None or self.sel.device_id is None:
            return
        value = float(self._assist_handles[joint].value)
        ack = self.manager.set_assist_gain(self.sel.device_id, joint, value / 100.0,
                                           self._who(event))
        if not ack.accepted:
            self._tell(event, "Assist not changed", ack.message, "yellow")
            self._dirty.set()

    def _on_range(self, event: viser.GuiEvent, joint: str) -> None:
        if event.client is None or self.sel.device_id is None:
            return
        low, high = (math.radians(v) for v in self._range_handles[joint].value)
        ack = self.manager.set_range_of_motion(self.sel.device_id, joint, low, high,
                                               self._who(event))
        if not ack.accepted:
            self._tell(event, "Range not changed", ack.message, "yellow")
            self._dirty.set()
        elif ack.message:
            self._tell(event, "Range changed", ack.message, "yellow")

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
                self._show_notice(self._notices.get_nowait())
            except queue.Empty:
                break
        if self._dirty.is_set() or frame % STATUS_EVERY == 0:
            self._dirty.clear()
            self._refresh_state()
        device = self._device()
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
        self._refresh_devices()
        device = self._device()
        view = self._session()
        live = self._live_session()
        patient_id = live.patient_id if live is not None else self.sel.patient_id
        if device is not None:
            key = (device.device_id, device.kind, patient_id,
                   None if live is None else live.session_id)
            if key != self.sel.scene_key:
                self._rebuild_view(device, patient_id, live)
                self.sel.scene_key = key
            self._sync_assist(device, live or view)
            if self.scene is not None:
                rom = (np.array([live.range_of_motion[j] for j in device.joints])
                       if live is not None else np.array(device.mechanical_range))
                self.scene.set_range(rom)
        self._sync_buttons(device, live)
        self._set_text(self.status, self._status_text(device, view, live))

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
        self._build_assist(device, live)

    def _sync_buttons(self, device: DeviceView | None, live: SessionView | None) -> None:
        running = live is not None
        held = running and live.state.held
        device_held = device is not None and device.state.held
        self.start_button.visible = not running
        self.start_button.disabled = device is None or self.sel.protocol is None or device_held
        self.pause_button.visible = running and live.state is SessionState.RUNNING
        self.resume_button.visible = running and live.state in (SessionState.PAUSED,
                                                                SessionState.NO_DATA)
        self.stop_button.visible = running
        self.clear_button.visible = held or device_held

    def _status_text(self, device: DeviceView | None, view: SessionView | None,
                     live: SessionView | None) -> str:
        if device is None:
            starting = [f"{launch.device_id} ({kind_label(launch.kind)}): "
                        f"{launch.state.value}" for launch in self.launches()]
            return "  \n".join(["**No device yet.** Waiting for devices on the network…",
                                *starting])
        parts = [f"**{device.device_id}** · {kind_label(device.kind)} · "
                 f"**{device.state.label}**"]
        patient = self._patient()
        if live is not None:
            reps = live.parameters.get("reps")
            of = f"/{reps}" if reps is not None else ""
            parts.append(f"session **{live.session_id}** ({live.patient_code}) · {live.title} · "
                         f"{live.state.label} · repetition {live.repetition}{of} · phase "
                         f"**{live.phase}** · {live.time_s:.1f} s")
        else:
            if patient is not None:
                parts.append(f"patient **{patient.code}**")
            if view is not None:
                reason = f" — {view.outcome_reason}" if view.outcome_reason else ""
                parts.append(f"last session {view.session_id}: **{view.state.label}**{reason}")
        others = latched_elsewhere(self.manager.devices(), device.device_id)
        if others:
            # one press holds every device: none stays held without a word
            parts.append("**also held:** " + ", ".join(others)
                         + " — select each device to clear it")
        pose = self.scene.last_pose if self.scene is not None else None
        if pose is not None and pose.com is not None:  # a device that reports its CoM
            x, y = pose.com
            parts.append(f"CoM {100 * x:+.0f} cm forward of the ankle, {100 * y:.0f} cm up")
        parts.append(f"view {self.fps:.0f} fps · green arc: allowed range · arrows: "
                     "patient's torque (orange), device's (blue)")
        return "  \n".join(parts)

    def _show_notice(self, notice: Notice) -> None:
        stamp = time.strftime("%H:%M:%S")
        where = notice.device_id or ""
        at = "" if notice.time_s is None else f" (t = {notice.time_s:.2f} s)"
        line = f"`{stamp}` {where}: {notice.message}{at}"
        self.sel.events = ([line] + self.sel.events)[:EVENTS_SHOWN]
        self._set_text(self.events_md, "  \n".join(self.sel.events))
        in_session = notice.device_id is not None and self.manager.has_session(notice.device_id)
        connection = notice.kind == "connection" or notice.kind in CONNECTION_EVENTS
        if notice.kind in NOTIFY or (connection and in_session):
            title, colour = NOTIFY.get(notice.kind, ("Connection", "yellow"))
            session = "" if notice.session_id is None else f"session {notice.session_id}, "
            self._tell_all(title, f"{session}{where}: {notice.message}{at}", colour)
        if notice.kind in ("finished", "aborted", "started"):
            self._work.submit(self._refresh_history)

    # ------------------------------------------------------------------ history

    def _refresh_history(self) -> None:
        patient_id = self.sel.patient_id
        if patient_id is None:
            return
        with self.manager.reading() as conn:
            history = patient_history(conn, patient_id)
        with self.lock:
            self._set_text(self.history_md, f"**Sessions of {history.patient.code}**\n\n"
                                            + sessions_table(history))
            self._history_trends = dict(history.trends)
            metrics = tuple(history.trends) or ("–",)
            if tuple(self.metric_dropdown.options) != metrics:
                keep = self.metric_dropdown.value
                self.metric_dropdown.options = metrics
                preferred = next((m for m in metrics if m.startswith("effort_share")),
                                 metrics[0])
                self.metric_dropdown.value = keep if keep in metrics else preferred
            sessions = {f"{s.session.id} · {s.session.started_at:%Y-%m-%d %H:%M} · "
                        f"{s.session.protocol} · {s.session.status}": s.session.id
                        for s in reversed(history.sessions)}
            self._history_sessions = sessions
            options = tuple(sessions) or ("–",)
            if tuple(self.export_session.options) != options:
                self.export_session.options = options
                self.export_session.value = options[0]
        self._show_trend()

    def _show_trend(self) -> None:
        trend = self._history_trends.get(self.metric_dropdown.value)
        self._set_text(self.trend_md, "" if trend is None else trend_summary(trend))
        self.trend_plot.figure = trend_figure(trend) if trend is not None else \
            empty_figure("No sessions with metrics yet")

    def _export(self, event: viser.GuiEvent, what: str) -> None:
        client = event.client
        patient = self._patient()
        if client is None or patient is None:
            return
        session_id = self._history_sessions.get(self.export_session.value)
        try:
            with self.manager.reading() as conn:
                if what == "history":
                    text = export.patient_history_csv(conn, patient.id)
                    name = f"{patient.code}_history.csv"
                elif session_id is None:
                    self._tell(event, "Nothing to export", "this patient has no session yet",
                               "yellow")
                    return
                elif what == "telemetry":
                    text = export.telemetry_csv(conn, session_id)
                    name = f"{patient.code}_session{session_id}_telemetry.csv"
                else:
                    text = export.metrics_csv(conn, session_id)
                    name = f"{patient.code}_session{session_id}_metrics.csv"
        except store.StoreError as exc:
            self._tell(event, "Export failed", str(exc), "red")
            return
        client.send_file_download(name, (text or "").encode("utf-8"), save_immediately=True)


def _failure_text(launch: DeviceLaunch) -> str:
    """A failed demo device on the page: why, and the end of what it wrote to stderr."""
    stderr = launch.stderr or "(nothing on stderr)"
    return (f"**{launch.device_id} failed**: {launch.reason}.\n\n"
            f"```\n{stderr}\n```")


def start_console(server: viser.ViserServer, manager: ConsoleBackend) -> Console:
    return Console(server, manager).start()


def latched_elsewhere(devices: list[DeviceView], selected: str) -> list[str]:
    """'id (state)' of every device but the selected one that holds until cleared."""
    return [f"{d.device_id} ({d.state.label})" for d in devices
            if d.device_id != selected and d.state.held]
