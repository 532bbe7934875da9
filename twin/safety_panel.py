"""The emergency stop and its clearing.

One press holds every device at once; each held device is then cleared by its own action
(the Clear button of the selected device), and the console says which ones stay held.
"""

from __future__ import annotations

import time

import viser

from server.backend import DeviceView, SessionError, SessionView
from twin.notifications import Notifier, tell
from twin.page import Page, who


def latched_elsewhere(devices: list[DeviceView], selected: str) -> list[str]:
    """'id (state)' of every device but the selected one that holds until cleared."""
    return [f"{d.device_id} ({d.state.label})" for d in devices
            if d.device_id != selected and d.state.held]


class SafetyPanel:
    """The e-stop button at the top of the panel; the Clear button goes in `run_folder`."""

    def __init__(self, page: Page, notifier: Notifier) -> None:
        self.page = page
        self.notifier = notifier
        self.estop = page.gui.add_button(
            "EMERGENCY STOP", color="red", icon=viser.Icon.HAND_STOP,
            hint="Holds every device at once", order=0)
        self.estop.on_click(self._on_estop)
        self.clear_button: viser.GuiButtonHandle | None = None

    def add_clear(self, run_folder: viser.GuiFolderHandle) -> None:
        with run_folder:
            self.clear_button = self.page.gui.add_button(
                "Clear emergency stop", color="orange", visible=False)
        self.clear_button.on_click(self._on_clear)

    def sync(self, device: DeviceView | None, live: SessionView | None) -> None:
        """Clear is offered while the selected device or its session is held."""
        held = live is not None and live.state.held
        device_held = device is not None and device.state.held
        if self.clear_button is not None:
            self.clear_button.visible = held or device_held

    def also_held(self, device: DeviceView) -> str | None:
        """The status line naming the other held devices (none stays held without a word)."""
        others = latched_elsewhere(self.page.manager.devices(), device.device_id)
        if not others:
            return None
        return "**also held:** " + ", ".join(others) + " — select each device to clear it"

    def _on_estop(self, event: viser.GuiEvent) -> None:
        pressed = time.perf_counter()
        acks = self.page.manager.emergency_stop(f"the console ({who(event)})")
        took_ms = 1e3 * (time.perf_counter() - pressed)
        lines = [f"{i}: {'holding' if a.accepted else 'NOT CONFIRMED — ' + a.message}"
                 for i, a in sorted(acks.items())]
        bad = any(not a.accepted for a in acks.values())
        self.notifier.tell_all("EMERGENCY STOP pressed",
                               "; ".join(lines) + f" (confirmed in {took_ms:.0f} ms)" if acks
                               else "no device is connected",
                               "red" if bad or not acks else "orange")
        self.page.dirty.set()

    def _on_clear(self, event: viser.GuiEvent) -> None:
        device = self.page.device()
        if device is None:
            return
        try:
            ack = self.page.manager.clear_emergency_stop(device.device_id, who(event))
            if not ack.accepted:
                tell(event, "Clear refused", ack.message, "yellow")
            else:
                self._after_clear(event, device.device_id)
        except SessionError as exc:
            tell(event, "Clear not done", str(exc), "red")
        self.page.dirty.set()

    def _after_clear(self, event: viser.GuiEvent, device_id: str) -> None:
        """Say which devices the clear left held: each is released by its own action."""
        others = latched_elsewhere(self.page.manager.devices(), device_id)
        if others:
            tell(event, f"{device_id} cleared", "still held: " + ", ".join(others)
                 + "; select each device to clear it", "orange")
