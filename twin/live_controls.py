"""The Assist & range tab: k_g and the allowed range of each joint of the selected
device, changed live during a session and shown as the device confirmed them."""

from __future__ import annotations

import math
import time
from typing import Any

import viser

from server.backend import DeviceView, SessionView
from twin.labels import joint_label
from twin.page import Page, who

# a control the therapist moved less than this ago keeps their value, not the device's
TYPING_GRACE_S = 1.0


class LiveControls:
    """One group of controls per device this browser looked at; the selected device's is
    shown. Groups are hidden, never removed (see LivePlots.show)."""

    def __init__(self, page: Page, tabs: viser.GuiTabGroupHandle) -> None:
        self.page = page
        self.tab = tabs.add_tab(page.t("tab.assist"), viser.Icon.ADJUSTMENTS)
        with self.tab:
            self.note = page.gui.add_markdown(page.t("assist.idle"), order=0)
        self._groups: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {}  # device id →
        self._assist: dict[str, Any] = {}  # the shown group's: joint → slider
        self._range: dict[str, Any] = {}

    def show(self, device: DeviceView, view: SessionView | None) -> None:
        """The k_g and range controls of `device`, built the first time."""
        with self.page.lock:
            if device.device_id not in self._groups:
                self._groups[device.device_id] = self._build(device, view)
            for device_id, (assist, ranges) in self._groups.items():
                for handle in (*assist.values(), *ranges.values()):
                    visible = device_id == device.device_id
                    if handle.visible != visible:
                        handle.visible = visible
            self._assist, self._range = self._groups[device.device_id]

    def _build(self, device: DeviceView, view: SessionView | None
               ) -> tuple[dict[str, Any], dict[str, Any]]:
        gui = self.page.gui
        assist: dict[str, Any] = {}
        ranges: dict[str, Any] = {}
        with self.tab:
            for j, joint in enumerate(device.joints):
                label = joint_label(device.kind, joint)
                gain = 0.0 if view is None else view.assist.get(joint, 0.0)
                slider = gui.add_slider(f"k_g {label} (%)", 0, 100, 1, round(100 * gain),
                                        disabled=view is None, order=10 + 2 * j,
                                        hint="share of the static torque the device carries")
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
                assist[joint], ranges[joint] = slider, ranger
        return assist, ranges

    def sync(self, view: SessionView | None) -> None:
        """Show the device-confirmed values; enable the controls only while a session runs."""
        live = view is not None and not view.state.ended
        for joint, slider in self._assist.items():
            if slider.disabled != (not live):
                slider.disabled = not live
            if view is not None and live:
                confirmed = round(100 * view.assist.get(joint, 0.0))
                if slider.value != confirmed and \
                        time.time() - slider.update_timestamp > TYPING_GRACE_S:
                    slider.value = confirmed
        for joint, ranger in self._range.items():
            if ranger.disabled != (not live):
                ranger.disabled = not live
            if view is not None and live:
                confirmed = tuple(round(math.degrees(v)) for v in view.range_of_motion[joint])
                if tuple(ranger.value) != confirmed and \
                        time.time() - ranger.update_timestamp > TYPING_GRACE_S:
                    ranger.value = confirmed
        if view is None or not live:
            self.page.set_text(self.note, self.page.t("assist.idle"))
        else:
            parts = [f"{joint_label(view.kind, j)}: k_g {100 * g:.0f} %, range "
                     f"{math.degrees(view.range_of_motion[j][0]):.0f}°–"
                     f"{math.degrees(view.range_of_motion[j][1]):.0f}°"
                     for j, g in view.assist.items()]
            self.page.set_text(self.note, "Confirmed by the device: " + "; ".join(parts))

    def _on_assist(self, event: viser.GuiEvent, joint: str) -> None:
        page = self.page
        if event.client is None or page.sel.device_id is None:
            return
        value = float(self._assist[joint].value)
        ack = page.manager.set_assist_gain(page.sel.device_id, joint, value / 100.0,
                                           who(event))
        if not ack.accepted:
            self.page.tell(event, "Assist not changed", ack.message, "yellow")
            page.dirty.set()

    def _on_range(self, event: viser.GuiEvent, joint: str) -> None:
        page = self.page
        if event.client is None or page.sel.device_id is None:
            return
        low, high = (math.radians(v) for v in self._range[joint].value)
        ack = page.manager.set_range_of_motion(page.sel.device_id, joint, low, high,
                                               who(event))
        if not ack.accepted:
            self.page.tell(event, "Range not changed", ack.message, "yellow")
            page.dirty.set()
        elif ack.message:
            self.page.tell(event, "Range changed", ack.message, "yellow")
