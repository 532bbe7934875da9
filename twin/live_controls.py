"""The Assist & range tab: k_g and the allowed range of each joint of the selected
device, changed live during a session and shown as the device confirmed them.

A slider drag sends each value it passes through (the therapist feels the change) and is
logged as one change, first value to last (server/session_manager.py, `dragging`). A typed
k_g is sent once, when the therapist commits it with its button: viser sends a number box's
every keystroke, so "70" would reach the device as 7 % first. For that reason the k_g
slider's own box (which viser draws beside every slider) is hidden.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import viser

from server.backend import DeviceView, SessionView
from twin.labels import joint_label
from twin.page import Page, who

# a control the therapist moved less than this ago keeps their value, not the device's
TYPING_GRACE_S = 1.0
# viser's slider element carries the handle's uuid as its DOM id; the box viser puts
# beside it is the next element (an attribute selector: a uuid may start with a digit)
HIDE_SLIDER_BOX = '<style>[id="{uuid}"] + * {{ display: none !important; }}</style>'


class _Group:
    """One device's controls: per joint its k_g slider, typed-k_g box and range."""

    def __init__(self) -> None:
        self.assist: dict[str, Any] = {}
        self.typed: dict[str, Any] = {}
        self.ranges: dict[str, Any] = {}
        self.uncommitted: set[str] = set()  # joints whose typed k_g is not sent yet
        self.commit: Any = None

    def handles(self) -> list[Any]:
        return [*self.assist.values(), *self.typed.values(), *self.ranges.values(),
                self.commit]


class LiveControls:
    """One group of controls per device this browser looked at; the selected device's is
    shown. Groups are hidden, never removed (see LivePlots.show)."""

    def __init__(self, page: Page, tabs: viser.GuiTabGroupHandle) -> None:
        self.page = page
        self.tab = tabs.add_tab(page.t("tab.assist"), viser.Icon.ADJUSTMENTS)
        with self.tab:
            self.note = page.gui.add_markdown(page.t("assist.idle"), order=0)
        self._groups: dict[str, _Group] = {}  # device id →
        self._shown = _Group()

    def show(self, device: DeviceView, view: SessionView | None) -> None:
        """The k_g and range controls of `device`, built the first time."""
        with self.page.lock:
            if device.device_id not in self._groups:
                self._groups[device.device_id] = self._build(device, view)
            for device_id, group in self._groups.items():
                for handle in group.handles():
                    visible = device_id == device.device_id
                    if handle.visible != visible:
                        handle.visible = visible
            self._shown = self._groups[device.device_id]

    def _build(self, device: DeviceView, view: SessionView | None) -> _Group:
        page, gui = self.page, self.page.gui
        group = _Group()
        with self.tab:
            for j, joint in enumerate(device.joints):
                label = joint_label(device.kind, joint, page.sel.language)
                gain = 0.0 if view is None else view.assist.get(joint, 0.0)
                slider = gui.add_slider(f"k_g {label} (%)", 0, 100, 1, round(100 * gain),
                                        disabled=view is None, order=10 + 3 * j,
                                        hint=page.t("assist.kg.hint"))
                gui.add_html(HIDE_SLIDER_BOX.format(uuid=slider._impl.uuid),
                             order=10 + 3 * j)
                # no viser bounds: the browser would clamp a typed 170 without a word;
                # the value is checked when it is committed
                typed = gui.add_number(page.t("assist.kg.typed", joint=label),
                                       round(100 * gain), step=1, disabled=view is None,
                                       order=11 + 3 * j, hint=page.t("assist.kg.typed.hint"))
                lo, hi = (math.degrees(v) for v in device.mechanical_range[j])
                lo, hi = math.ceil(lo), math.floor(hi)
                rom = (lo, hi) if view is None else tuple(
                    min(max(round(math.degrees(v)), lo), hi)
                    for v in view.range_of_motion[joint])
                ranger = gui.add_multi_slider(
                    page.t("assist.range", joint=label), lo, hi, 1, rom, min_range=5,
                    disabled=view is None, order=12 + 3 * j,
                    hint=page.t("assist.range.hint", low=lo, high=hi))
                slider.on_update(lambda e, jt=joint: self._on_assist(e, jt))
                typed.on_update(lambda e, g=group, jt=joint: self._on_typed(e, g, jt))
                ranger.on_update(lambda e, jt=joint: self._on_range(e, jt))
                group.assist[joint], group.typed[joint], group.ranges[joint] = \
                    slider, typed, ranger
            group.commit = gui.add_button(page.t("assist.kg.commit"), disabled=view is None,
                                          order=9.5, icon=viser.Icon.CHECK)
            group.commit.on_click(lambda e, g=group: self._on_commit(e, g))
        return group

    def sync(self, view: SessionView | None) -> None:
        """Show the device-confirmed values; enable the controls only while a session runs."""
        live = view is not None and not view.state.ended
        group = self._shown
        for handle in group.handles():
            if handle is not None and handle.disabled != (not live):
                handle.disabled = not live
        if view is not None and live:
            for joint, slider in group.assist.items():
                confirmed = round(100 * view.assist.get(joint, 0.0))
                _follow(slider, confirmed)
                if joint not in group.uncommitted:
                    _follow(group.typed[joint], confirmed)
            for joint, ranger in group.ranges.items():
                _follow(ranger, tuple(round(math.degrees(v))
                                      for v in view.range_of_motion[joint]))
        if view is None or not live:
            self.page.set_text(self.note, self.page.t("assist.idle"))
        else:
            parts = [self.page.t("assist.confirmed.joint", joint=joint_label(view.kind, j,
                                                                  self.page.sel.language),
                                 gain=f"{100 * g:.0f}",
                                 low=f"{math.degrees(view.range_of_motion[j][0]):.0f}",
                                 high=f"{math.degrees(view.range_of_motion[j][1]):.0f}")
                     for j, g in view.assist.items()]
            self.page.set_text(self.note, self.page.t("assist.confirmed") + " "
                               + "; ".join(parts))

    def _on_assist(self, event: viser.GuiEvent, joint: str) -> None:
        """A slider value: sent at once, logged with the rest of its drag."""
        if event.client is None:
            return
        self._send_gain(event, joint, float(self._shown.assist[joint].value), dragging=True)

    def _on_typed(self, event: viser.GuiEvent, group: _Group, joint: str) -> None:
        """A keystroke in a typed-k_g box: nothing is sent until it is committed."""
        if event.client is not None:
            group.uncommitted.add(joint)

    def _on_commit(self, event: viser.GuiEvent, group: _Group) -> None:
        """Every typed k_g of the shown device, each sent once."""
        if event.client is None:
            return
        for joint in sorted(group.uncommitted):
            value = float(group.typed[joint].value)
            if not 0 <= value <= 100:
                self.page.tell(event, self.page.t("assist.not_changed"),
                               self.page.t("assist.kg.bounds", value=f"{value:g}"), "yellow")
                continue
            group.uncommitted.discard(joint)
            self._send_gain(event, joint, value, dragging=False)

    def _send_gain(self, event: viser.GuiEvent, joint: str, percent: float,
                   dragging: bool) -> None:
        page = self.page
        if page.sel.device_id is None:
            return
        ack = page.manager.set_assist_gain(page.sel.device_id, joint, percent / 100.0,
                                           who(event), dragging=dragging)
        if not ack.accepted:
            page.tell(event, page.t("assist.not_changed"), page.server_text(ack.message),
                      "yellow")
            page.dirty.set()

    def _on_range(self, event: viser.GuiEvent, joint: str) -> None:
        page = self.page
        if event.client is None or page.sel.device_id is None:
            return
        low, high = (math.radians(v) for v in self._shown.ranges[joint].value)
        ack = page.manager.set_range_of_motion(page.sel.device_id, joint, low, high,
                                               who(event), dragging=True)
        if not ack.accepted:
            page.tell(event, page.t("range.not_changed"), page.server_text(ack.message),
                      "yellow")
            page.dirty.set()
        elif ack.message:
            page.tell(event, page.t("range.changed"), page.server_text(ack.message), "yellow")


def _follow(handle: Any, confirmed: Any) -> None:
    """The device-confirmed value, unless the therapist moved the control just now."""
    if tuple(np.atleast_1d(handle.value)) != tuple(np.atleast_1d(confirmed)) and \
            time.time() - handle.update_timestamp > TYPING_GRACE_S:
        handle.value = confirmed
