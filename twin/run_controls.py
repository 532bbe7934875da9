"""Starting, pausing, resuming and stopping the selected device's session. Only the
buttons that apply now are shown, so the panel stays short."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import viser

from server.backend import DeviceView, SessionError, SessionState, SessionView
from twin.labels import protocol_title
from twin.page import Page, who
from twin.protocol_form import FormError

log = logging.getLogger(__name__)


class RunControls:
    """`settings()` gives the protocol parameters as set on the page (FormError: the
    values the session would refuse, in words)."""

    def __init__(self, page: Page, settings: Callable[[], dict[str, Any]]) -> None:
        self.page = page
        self._settings = settings
        gui = page.gui
        self.folder = gui.add_folder(page.t("run"), order=2)
        with self.folder:
            self.start_button = gui.add_button(page.t("run.start"), color="green",
                                               icon=viser.Icon.PLAYER_PLAY)
            self.pause_button = gui.add_button(page.t("run.pause"),
                                               icon=viser.Icon.PLAYER_PAUSE, visible=False)
            self.resume_button = gui.add_button(page.t("run.resume"),
                                                icon=viser.Icon.PLAYER_PLAY, visible=False)
            self.stop_button = gui.add_button(page.t("run.stop"),
                                              icon=viser.Icon.PLAYER_STOP, visible=False)
        self.start_button.on_click(self._on_start)
        self.pause_button.on_click(lambda e: self._run_action(e, "pause"))
        self.resume_button.on_click(lambda e: self._run_action(e, "resume"))
        self.stop_button.on_click(lambda e: self._run_action(e, "stop"))

    def sync(self, device: DeviceView | None, live: SessionView | None) -> None:
        running = live is not None
        device_held = device is not None and device.state.held
        self.start_button.visible = not running
        self.start_button.disabled = (device is None or self.page.sel.protocol is None
                                      or device_held)
        self.pause_button.visible = running and live.state is SessionState.RUNNING
        self.resume_button.visible = running and live.state in (SessionState.PAUSED,
                                                                SessionState.NO_DATA)
        self.stop_button.visible = running

    def _on_start(self, event: viser.GuiEvent) -> None:
        page = self.page
        device, patient, protocol = page.device(), page.patient(), page.sel.protocol
        t = page.t
        if device is None or patient is None or protocol is None:
            missing = t("run.a_device") if device is None else t("run.a_patient") \
                if patient is None else t("run.a_protocol")
            page.tell(event, t("run.not_started"), t("run.choose_first", what=missing), "red")
            return
        try:
            settings = self._settings()
        except FormError as exc:
            page.tell(event, t("run.not_started"), t("run.correct", problem=exc), "red")
            return
        page.submit(lambda: setattr(self.start_button, "disabled", True))  # no second start
        page.tell(event, t("run.starting"), t("run.starting.body",
                                              title=protocol_title(protocol, page.sel.language),
                                              code=patient.code, device=device.device_id),
                  "blue")
        try:
            view = page.manager.start_session(device.device_id, patient.id, protocol,
                                              settings, started_by=who(event))
        except SessionError as exc:
            page.tell(event, t("run.not_started"), page.server_text(str(exc)), "red")
            page.dirty.set()
            return
        log.info("session %s started on %s", view.session_id, view.device_id)
        page.dirty.set()

    def _run_action(self, event: viser.GuiEvent, action: str) -> None:
        page = self.page
        device = page.device()
        if device is None:
            return
        changed_by, t = who(event), page.t
        named = t(f"run.action.{action}")
        try:
            if action == "stop":
                view = page.manager.stop(device.device_id, changed_by)
                page.tell(event, t("run.stopped"), t("run.stopped.body", id=view.session_id),
                          "green")
            else:
                method = page.manager.pause if action == "pause" else page.manager.resume
                ack = method(device.device_id, changed_by)
                if not ack.accepted:
                    page.tell(event, t("run.refused", action=named),
                              page.server_text(ack.message), "yellow")
        except SessionError as exc:
            page.tell(event, t("run.not_done", action=named), page.server_text(str(exc)),
                      "red")
        page.dirty.set()
