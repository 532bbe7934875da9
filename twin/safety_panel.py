"""The emergency stop, the safety banner and clearing.

The e-stop is the largest control on the page, in a panel of its own above the main
panel (never scrolled away), and has a keyboard shortcut (Escape, outside text fields).
One press holds every device at once. While any device is held, one banner says which,
with the resolve action below it: each held device is cleared by its own action (the
Clear button of the selected device), and the console says which ones stay held.
"""

from __future__ import annotations

import time

import viser

from server.backend import DeviceView, SessionError, SessionView
from twin.labels import state_label
from twin.notifications import Notifier
from twin.page import Page, who

ESTOP_HOTKEY = "escape"
# viser draws every button alike; its button element carries the handle's uuid as its
# DOM id, which a style rule can make the largest control on the page (an attribute
# selector: a uuid may start with a digit, which an #id selector does not allow)
ESTOP_STYLE = ('<style>[id="{uuid}"] {{ height: 96px !important; font-size: 28px '
               "!important; font-weight: 800; }} "
               # its words wrap onto a second line rather than run out of the button
               # ("PARO DE EMERGENCIA" is wider than the panel in one line)
               '[id="{uuid}"] .mantine-Button-label {{ white-space: normal; '
               "line-height: 1.1; text-align: center; }}</style>")


def latched_elsewhere(page: Page, devices: list[DeviceView], selected: str) -> list[str]:
    """'id (state)' of every device but the selected one that holds until cleared."""
    return [f"{d.device_id} ({state_label(page, d.state.label)})" for d in devices
            if d.device_id != selected and d.state.held]


def banner_text(page: Page, devices: list[DeviceView]) -> str:
    """The one safety banner: every held device, and how to release it ('' if none)."""
    held = [f"**{d.device_id}** ({state_label(page, d.state.label)})" for d in devices
            if d.state.held]
    if not held:
        return ""
    return f"### ⛔ {page.t('banner.title')}\n" + ", ".join(held) + ".  \n" \
        + page.t("banner.how")


class SafetyPanel:
    def __init__(self, page: Page, notifier: Notifier) -> None:
        self.page = page
        self.notifier = notifier
        gui = page.gui
        self.panel = gui.add_panel()
        with self.panel.add_tab(page.t("tab.safety"), viser.Icon.HAND_STOP):
            self.estop = gui.add_button(page.t("estop"), color="red",
                                        icon=viser.Icon.HAND_STOP, hint=page.t("estop.hint"))
            gui.add_html(ESTOP_STYLE.format(uuid=self.estop._impl.uuid))
            self.banner = gui.add_markdown("")
            self.clear_button = gui.add_button(page.t("clear"), color="orange", visible=False)
        self.panel.dock_above(page.shared.server.gui.main_panel)
        self.panel.set_height(300)
        self.estop.on_click(self._on_estop)
        self.clear_button.on_click(self._on_clear)
        self.hotkey = gui.add_command(page.t("estop.command"), hotkey=ESTOP_HOTKEY,
                                      description=page.t("estop.hint"),
                                      icon=viser.Icon.HAND_STOP)
        self.hotkey.on_trigger(self._on_estop)

    def sync(self, device: DeviceView | None, live: SessionView | None) -> None:
        """The banner from every device's state; Clear while the selected one is held."""
        self.page.set_text(self.banner, banner_text(self.page, self.page.manager.devices()))
        held = live is not None and live.state.held
        device_held = device is not None and device.state.held
        if self.clear_button.visible != (held or device_held):
            self.clear_button.visible = held or device_held

    def also_held(self, device: DeviceView) -> str | None:
        """The status line naming the other held devices (none stays held without a word)."""
        others = latched_elsewhere(self.page, self.page.manager.devices(), device.device_id)
        if not others:
            return None
        return self.page.t("estop.also_held", devices=", ".join(others))

    def _on_estop(self, event: viser.GuiEvent | viser.CommandEvent) -> None:
        """The button and the shortcut alike."""
        pressed = time.perf_counter()
        acks = self.page.manager.emergency_stop(f"the console ({who(event)})")
        took_ms = 1e3 * (time.perf_counter() - pressed)
        bad = any(not a.accepted for a in acks.values())

        def told(page: Page) -> tuple[str, str]:
            """The press and each device's answer, in that browser's language."""
            lines = [f"{i}: " + (page.t("estop.holding") if a.accepted else page.t(
                "estop.not_confirmed", why=page.server_text(a.message)))
                for i, a in sorted(acks.items())]
            body = "; ".join(lines) + page.t("estop.confirmed", ms=f"{took_ms:.0f}") \
                if acks else page.t("estop.no_device")
            return page.t("estop.pressed"), body

        self.notifier.tell_all(told, "red" if bad or not acks else "orange")
        self.page.dirty.set()

    def _on_clear(self, event: viser.GuiEvent) -> None:
        device = self.page.device()
        if device is None:
            return
        try:
            ack = self.page.manager.clear_emergency_stop(device.device_id, who(event))
            if not ack.accepted:
                self.page.tell(event, self.page.t("clear.refused"),
                               self.page.server_text(ack.message), "yellow")
            else:
                self._after_clear(event, device.device_id)
        except SessionError as exc:
            self.page.tell(event, self.page.t("clear.not_done"),
                           self.page.server_text(str(exc)), "red")
        self.page.dirty.set()

    def _after_clear(self, event: viser.GuiEvent, device_id: str) -> None:
        """Say which devices the clear left held: each is released by its own action."""
        others = latched_elsewhere(self.page, self.page.manager.devices(), device_id)
        if others:
            self.page.tell(event, self.page.t("clear.done", id=device_id),
                           self.page.t("clear.still_held", devices=", ".join(others)),
                           "orange")
