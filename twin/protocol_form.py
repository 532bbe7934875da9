"""The Protocol tab: the protocols that run on the selected device and one control per
parameter, each allowing only the parameter's valid values, with its unit."""

from __future__ import annotations

from typing import Any

import viser

from sessions.protocols import PROTOCOLS, protocols_for
from sessions.protocols.base import ParameterSpec
from twin.labels import is_share, kind_label, parameter_label
from twin.page import Page


class ProtocolForm:
    def __init__(self, page: Page, tabs: viser.GuiTabGroupHandle) -> None:
        self.page = page
        gui = page.gui
        self.tab = tabs.add_tab("Protocol", viser.Icon.LIST_CHECK)
        with self.tab:
            self.dropdown = gui.add_dropdown("Protocol", ("–",))
            self.note = gui.add_markdown("")
        self.dropdown.on_update(self._on_protocol)
        self._folder: Any = None
        self._handles: dict[str, Any] = {}

    def refresh(self) -> None:
        """The selected device's protocols, the first one chosen, with its defaults."""
        page = self.page
        device = page.device()
        names = protocols_for(device.kind) if device else []
        with page.lock:
            options = tuple(PROTOCOLS[n].title for n in names) or ("–",)
            self.dropdown.options = options
            self.dropdown.value = options[0]
            page.sel.protocol = names[0] if names else None
        if device is not None and not names:
            page.set_text(self.note, f"_No protocol runs on the "
                                     f"{kind_label(device.kind)} device yet._")
        else:
            page.set_text(self.note, "")
        self._build_parameters()

    def _on_protocol(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        title = self.dropdown.value
        name = next((n for n, cls in PROTOCOLS.items() if cls.title == title), None)
        if name is not None and name != self.page.sel.protocol:
            self.page.sel.protocol = name
            self._build_parameters()

    def _build_parameters(self) -> None:
        page = self.page
        with page.lock:
            if self._folder is not None:
                self._folder.remove()
            self._handles = {}
            self._folder = None
            if page.sel.protocol is None:
                return
            cls = PROTOCOLS[page.sel.protocol]
            with self.tab:
                self._folder = page.gui.add_folder("Parameters")
                with self._folder:
                    for spec in cls.PARAMETERS:
                        self._handles[spec.name] = self._control(spec)

    def _control(self, spec: ParameterSpec) -> Any:
        gui = self.page.gui
        label, hint = parameter_label(spec), spec.description
        if spec.choices is not None:
            return gui.add_dropdown(label, spec.choices, initial_value=str(spec.default),
                                    hint=hint)
        if is_share(spec):
            return gui.add_slider(label, 0, 100, 1, round(100 * float(spec.default)), hint=hint)
        lo = spec.minimum if spec.minimum is not None else -1e9
        hi = spec.maximum if spec.maximum is not None else 1e9
        if spec.integer:
            return gui.add_number(label, int(spec.default), min=int(lo), max=int(hi), step=1,
                                  hint=hint)
        step = 0.5 if hi - lo > 20 else 0.1
        return gui.add_number(label, float(spec.default), min=float(lo), max=float(hi),
                              step=step, hint=hint)

    def settings(self) -> dict[str, Any]:
        """The protocol parameters as set on the page, in the protocol's units."""
        protocol = self.page.sel.protocol
        if protocol is None:
            return {}
        settings: dict[str, Any] = {}
        for spec in PROTOCOLS[protocol].PARAMETERS:
            handle = self._handles.get(spec.name)
            if handle is None:
                continue
            value = handle.value
            settings[spec.name] = value / 100.0 if is_share(spec) else value
        return settings
