"""The Protocol tab: the protocols that run on the selected device and one field per
parameter, with the defaults, bounds and labels of that device kind.

    protocol class + device ─▶ form_fields ─▶ one field each (label with its unit,
        the kind's default, the bounds the device and the protocol accept)
    typed values ─▶ checked_settings ─▶ the settings a session starts with, or FormError
        with every problem in the therapist's words (nothing is changed silently)

The fields are locked while the device runs a session: they cannot change it then. They
start from the patient's plan of the protocol where there is one (twin/plans.py), and the
therapist may save them as the plan.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import viser

from server.backend import DeviceView
from sessions.protocols import PROTOCOLS, protocols_for
from sessions.protocols.base import (
    JOINT_ANGLE_PARAMETERS,
    RANGE_PARAMETERS,
    ParameterSpec,
    TherapyProtocol,
)
from twin import i18n, plans
from twin.labels import (
    choice_label,
    description,
    is_share,
    kind_label,
    parameter_label,
    protocol_title,
    unit_text,
)
from twin.page import Page


class FormError(ValueError):
    """Values a session cannot start with; the message says each problem."""


@dataclass(frozen=True)
class FormField:
    """One parameter as the form shows it (bounds in the parameter's own unit), in the
    language `lang`."""

    spec: ParameterSpec
    label: str
    default: float | str
    minimum: float | None
    maximum: float | None
    choices: tuple[str, ...] | None
    lang: str = i18n.DEFAULT_LANGUAGE

    @property
    def share(self) -> bool:
        """Shown as a percentage (0–100) for a 0–1 parameter."""
        return is_share(self.spec)

    @property
    def choice_labels(self) -> dict[str, str]:
        """A choice as the field shows it → the protocol's value."""
        return {choice_label(c, self.lang): c for c in self.choices or ()}

    def shown(self, value: float | str) -> float | str:
        """A parameter value as the field shows it."""
        if self.choices is not None:
            return choice_label(str(value), self.lang)
        number = float(value)
        return round(100 * number) if self.share else \
            int(number) if self.spec.integer else number

    def hint(self) -> str:
        """The description, and the values this device accepts."""
        hint = description(self.spec, self.lang)
        if self.choices is None and self.minimum is not None and self.maximum is not None:
            scale = 100.0 if self.share else 1.0
            hint += i18n.text(self.lang, "form.accepts", low=f"{scale * self.minimum:g}",
                              high=f"{scale * self.maximum:g}", unit=unit_text(self.spec))
        return hint


def form_fields(cls: type[TherapyProtocol], device: DeviceView,
                lang: str = i18n.DEFAULT_LANGUAGE) -> list[FormField]:
    """The fields of protocol `cls` on `device`, labelled in `lang`: its kind's defaults,
    its joints as the choices of a joint, angles inside the device's mechanical range."""
    defaults = cls.defaults_for(device.kind)
    bounds = cls.bounds_for(device.kind, defaults)  # e.g. the speeds its drive can test at
    labels = [parameter_label(spec, lang=lang) for spec in cls.PARAMETERS]
    fields = []
    for spec, label in zip(cls.PARAMETERS, labels, strict=True):
        if labels.count(label) > 1:  # two "range of motion (deg)": say which end
            label = parameter_label(spec, detailed=True, lang=lang)
        lo, hi = spec.minimum, spec.maximum
        choices = spec.choices
        if spec.name == "joint" and choices is not None:
            choices = tuple(c for c in choices if c in device.joints)
        if spec.name in JOINT_ANGLE_PARAMETERS:
            # every joint the angle applies to must reach it (cyclic: all; else the one)
            joint = defaults.get("joint")
            ranges = [r for j, r in zip(device.joints, device.mechanical_range, strict=True)
                      if joint is None or j == joint]
            lo = max([math.ceil(math.degrees(r[0])) for r in ranges]
                     + ([lo] if lo is not None else []))
            hi = min([math.floor(math.degrees(r[1])) for r in ranges]
                     + ([hi] if hi is not None else []))
        if spec.name in bounds:
            lo, hi = (max(v for v in (lo, bounds[spec.name][0]) if v is not None),
                      min(v for v in (hi, bounds[spec.name][1]) if v is not None))
        fields.append(FormField(spec, label, defaults[spec.name], lo, hi, choices, lang))
    return fields


def checked_settings(fields: list[FormField], shown: dict[str, Any]) -> dict[str, Any]:
    """The settings from the values the fields show, in the protocol's units; FormError
    listing every value the session would refuse (in the fields' language)."""
    settings: dict[str, Any] = {}
    problems = []
    for f in fields:
        t = functools.partial(i18n.text, f.lang)
        value = shown[f.spec.name]
        if f.choices is not None:
            chosen = f.choice_labels.get(str(value))
            if chosen is None:
                problems.append(t("form.choose", label=f.label,
                                  choices=", ".join(f.choice_labels)))
            settings[f.spec.name] = chosen if chosen is not None else str(value)
            continue
        number = float(value)
        if f.share:
            number /= 100.0
        if f.spec.integer and number != int(number):
            problems.append(t("form.whole", label=f.label, value=f"{value:g}"))
        low = f.minimum if f.minimum is not None else -math.inf
        high = f.maximum if f.maximum is not None else math.inf
        if not low <= number <= high:
            scale = 100.0 if f.share else 1.0
            problems.append(t("form.outside", label=f.label, value=f"{scale * number:g}",
                              low=f"{scale * low:g}", high=f"{scale * high:g}",
                              unit=unit_text(f.spec)))
        settings[f.spec.name] = int(number) if f.spec.integer else number
    low_name, high_name = RANGE_PARAMETERS
    if low_name in settings and high_name in settings \
            and settings[low_name] >= settings[high_name]:
        labels = {f.spec.name: f.label for f in fields}
        problems.append(i18n.text(fields[0].lang, "form.order", low=labels[low_name],
                                  high=labels[high_name]))
    if problems:
        raise FormError("; ".join(problems))
    return settings


def field_control(gui: viser.GuiApi, f: FormField) -> Any:
    """A field without viser's own bounds: the browser would clamp a typed value to
    them silently; the bounds are in the hint and checked when the session starts."""
    shown = f.shown(f.default)
    if f.choices is not None:
        return gui.add_dropdown(f.label, tuple(f.choice_labels), initial_value=str(shown),
                                hint=f.hint())
    if f.share:
        return gui.add_slider(f.label, 0, 100, 1, int(shown), hint=f.hint())
    if f.spec.integer:
        return gui.add_number(f.label, int(shown), step=1, hint=f.hint())
    span = (f.maximum or 0.0) - (f.minimum or 0.0)
    return gui.add_number(f.label, float(shown), step=0.5 if span > 20 else 0.1,
                          hint=f.hint())


class ProtocolForm:
    def __init__(self, page: Page, tabs: viser.GuiTabGroupHandle) -> None:
        self.page = page
        gui = page.gui
        self.tab = tabs.add_tab(page.t("tab.protocol"), viser.Icon.LIST_CHECK)
        with self.tab:
            self.dropdown = gui.add_dropdown(page.t("protocol"), ("–",))
            self.note = gui.add_markdown("")
            self.plan_md = gui.add_markdown("")
            self.save_plan_button = gui.add_button(page.t("plan.save"),
                                                   icon=viser.Icon.DEVICE_FLOPPY)
        self.dropdown.on_update(page.on_gui(self._on_protocol))
        self.save_plan_button.on_click(self._on_save_plan)
        # (device id, protocol) → its folder, fields and their controls
        self._forms: dict[tuple[str, str], tuple[Any, list[FormField], dict[str, Any]]] = {}
        self._fields: list[FormField] = []
        self._handles: dict[str, Any] = {}
        self._titles: dict[str, str] = {}  # a protocol's title as shown → its name
        self._locked = False
        # (patient id, device id, protocol) whose plan (or defaults) the form was given:
        # given once, so what the therapist types afterwards stays
        self._planned: tuple[int, str, str] | None = None

    def refresh(self) -> None:
        """The selected device's protocols, the first one chosen, with its defaults."""
        page = self.page
        device = page.device()
        names = protocols_for(device.kind) if device else []
        with page.lock:
            self._titles = {protocol_title(n, page.sel.language): n for n in names}
            options = tuple(self._titles) or ("–",)
            self.dropdown.options = options
            self.dropdown.value = options[0]
            page.sel.protocol = names[0] if names else None
        if device is not None and not names:
            page.set_text(self.note, page.t("protocol.none_runs",
                                            kind=kind_label(device.kind, page.sel.language)))
        else:
            page.set_text(self.note, "")
        self._build_fields(device)

    def lock(self, running: bool) -> None:
        """Locked while a session runs: the session has its settings; say so."""
        if running == self._locked:
            return
        self._locked = running
        self.dropdown.disabled = running
        for handle in self._handles.values():
            handle.disabled = running
        self.page.set_text(self.note, self.page.t("protocol.locked") if running else "")

    def _on_protocol(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        name = self._titles.get(self.dropdown.value)
        if name is not None and name != self.page.sel.protocol:
            self.page.sel.protocol = name
            self._build_fields(self.page.device())

    def _build_fields(self, device: DeviceView | None) -> None:
        """The fields of the chosen protocol on `device`, built the first time; the
        others are hidden, never removed (see twin.plots.LivePlots.show)."""
        page = self.page
        with page.lock:
            key = None if page.sel.protocol is None or device is None else \
                (device.device_id, page.sel.protocol)
            if key is not None and key not in self._forms:
                assert device is not None and page.sel.protocol is not None
                fields = form_fields(PROTOCOLS[page.sel.protocol], device, page.sel.language)
                with self.tab:
                    folder = page.gui.add_folder(page.t("protocol.parameters"),
                                                 order=self.plan_md.order - 0.01)
                    with folder:
                        handles = {f.spec.name: field_control(page.gui, f) for f in fields}
                self._forms[key] = (folder, fields, handles)
            for other, (folder, _fields, _handles) in self._forms.items():
                if folder.visible != (other == key):
                    folder.visible = other == key
            _folder, self._fields, self._handles = self._forms[key] if key is not None \
                else (None, [], {})
            for handle in self._handles.values():
                if handle.disabled != self._locked:
                    handle.disabled = self._locked
        self.apply_plan()

    def apply_plan(self) -> None:
        """The fields from the selected patient's plan of the chosen protocol on this
        device's kind, or the defaults without one: once per patient, device and protocol
        chosen, never while a session runs. Reads the store (briefly)."""
        page = self.page
        device, protocol, patient_id = page.device(), page.sel.protocol, page.sel.patient_id
        if device is None or protocol is None or patient_id is None or self._locked:
            return
        key = (patient_id, device.device_id, protocol)
        if key == self._planned or key[1:] not in self._forms:
            return
        self._planned = key
        plan = plans.fill_from_plan(page, patient_id, device.kind, protocol, self._fields,
                                    self._handles)
        page.set_text(self.plan_md, plans.plan_note(page, plan))

    def _on_save_plan(self, event: viser.GuiEvent) -> None:
        """The fields as the patient's plan of this protocol on this device's kind."""
        page = self.page
        device, patient, protocol = page.device(), page.patient(), page.sel.protocol
        if device is None or patient is None or protocol is None:
            missing = page.t("run.a_patient" if device is not None and protocol is not None
                             else "run.a_device")
            page.tell(event, page.t("plan.not_saved"),
                      page.t("run.choose_first", what=missing), "red")
            return
        try:
            settings = self.settings()
        except FormError as exc:
            page.tell(event, page.t("plan.not_saved"), page.t("run.correct", problem=exc),
                      "red")
            return
        plan = plans.save_plan(page, event, patient, device.kind, protocol, settings)
        if plan is not None:
            self._planned = (patient.id, device.device_id, protocol)
            page.submit(lambda: page.set_text(self.plan_md, plans.plan_note(page, plan)))

    def settings(self) -> dict[str, Any]:
        """The protocol parameters as set on the page, in the protocol's units; FormError
        if the device or the protocol would refuse one."""
        return checked_settings(self._fields, {name: handle.value
                                               for name, handle in self._handles.items()})
