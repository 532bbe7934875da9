"""The Device tab: the devices on the network (and the demo devices still starting or
failed), and the choice of the device the console drives."""

from __future__ import annotations

from collections.abc import Callable

import viser

from server.device_launch import DeviceLaunch, LaunchState
from twin.labels import kind_label, state_label
from twin.page import Page


def failure_text(page: Page, launch: DeviceLaunch) -> str:
    """A failed demo device on the page: why, and the end of what it wrote to stderr."""
    stderr = launch.stderr or page.t("devices.no_stderr")
    return (page.t("devices.failed", id=launch.device_id,
                   reason=page.server_text(launch.reason))
            + f"\n\n```\n{stderr}\n```")


class DevicesPanel:
    """`on_chosen` is called after the therapist chose another device."""

    def __init__(self, page: Page, tabs: viser.GuiTabGroupHandle,
                 on_chosen: Callable[[], None]) -> None:
        self.page = page
        self._on_chosen = on_chosen
        gui = page.gui
        with tabs.add_tab(page.t("tab.device"), viser.Icon.DEVICE_DESKTOP):
            self.dropdown = gui.add_dropdown(page.t("device"), ("–",))
            self.table = gui.add_markdown("")
        self.dropdown.on_update(page.on_gui(self._on_device))

    def refresh(self) -> None:
        """The list and the table from the backend; selects the first device if none is."""
        page = self.page
        devices = sorted(page.manager.devices(), key=lambda d: (d.kind, d.device_id))
        with page.lock:
            lang = page.sel.language
            options = tuple(f"{d.device_id} ({kind_label(d.kind, lang)})"
                            for d in devices) or ("–",)
            if page.sel.device_id is None and devices:
                page.sel.device_id = devices[0].device_id
            current = next((o for o, d in zip(options, devices, strict=False)
                            if d.device_id == page.sel.device_id), options[0])
            if tuple(self.dropdown.options) != options:
                self.dropdown.options = options
            if self.dropdown.value != current:
                self.dropdown.value = current
        rows = [page.t("devices.header"), "|---|---|---|---|---|"]
        for d in devices:
            session = "–" if d.session_id is None else str(d.session_id)
            rows.append(f"| {d.device_id} | {kind_label(d.kind, lang)} | "
                        f"{state_label(page, d.state.label)} | "
                        f"{page.server_text(d.connection)} | {session} |")
        known = {d.device_id for d in devices}
        pending = [launch for launch in page.launches() if launch.device_id not in known
                   or launch.state is LaunchState.FAILED]
        for launch in pending:
            if launch.device_id not in known:
                rows.append(f"| {launch.device_id} | {kind_label(launch.kind, lang)} | "
                            f"{page.t('launch.' + launch.state.value)} | – | – |")
        failures = [failure_text(page, launch) for launch in pending
                    if launch.state is LaunchState.FAILED]
        table = "\n".join(rows) if devices or pending else page.t("devices.none")
        page.set_text(self.table, "\n\n".join([table, *failures]))

    def _on_device(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        chosen = str(self.dropdown.value).split(" ")[0]
        with self.page.lock:
            if chosen == self.page.sel.device_id:
                return
            self.page.sel.device_id = chosen
        self._on_chosen()
