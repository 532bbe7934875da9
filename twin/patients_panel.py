"""The Patient tab: choosing a patient, creating one, and the names only one browser sees.

Patients appear under their pseudonymous code. Names and notes belong to one browser:
"Show names", the names shown and the name and notes typed for a new patient are that
browser's own GUI elements (viser's client scope), so no other browser ever receives them.
"""

from __future__ import annotations

import secrets
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import viser

from server.backend import SessionError
from sessions import store
from sessions.demo_patient import DEMO_PATIENT
from twin.notifications import tell
from twin.page import Page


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


def new_code() -> str:
    """A fresh pseudonym to offer for a new patient."""
    return f"P-{secrets.token_hex(3).upper()}"


class PatientsPanel:
    """`on_selected` is called (on the page's worker) whenever another patient is shown."""

    def __init__(self, page: Page, tabs: viser.GuiTabGroupHandle,
                 on_selected: Callable[[], None]) -> None:
        self.page = page
        self._on_selected = on_selected
        self._patients: dict[str, int] = {}  # dropdown label → patient id
        self._own: dict[int, _BrowserOwn] = {}  # viser client id → its own elements
        gui = page.server.gui
        # The shared part; each browser's own elements are added at its connection, at
        # the orders left free here (`add_browser_own`).
        self.tab = tabs.add_tab("Patient", viser.Icon.USER)
        with self.tab:
            self.dropdown = gui.add_dropdown("Patient", ("–",), order=0)
            self.info = gui.add_markdown("", order=3)
            self.new_patient = gui.add_folder("New patient", expand_by_default=False, order=4)
            with self.new_patient:
                self.new_code = gui.add_text("Code (pseudonym)", new_code(), order=0)
                lo, hi = store.MASS_RANGE_KG
                self.new_mass = gui.add_number("Body mass (kg)", 70.0, min=lo, max=hi, step=0.5,
                                               order=2)
                lo, hi = store.HEIGHT_RANGE_M
                self.new_height = gui.add_number("Height (m)", 1.70, min=lo, max=hi, step=0.01,
                                                 order=3)
                self.new_sex = gui.add_dropdown("Sex", store.SEXES, order=4)
                self.new_side = gui.add_dropdown("Affected side", store.SIDES,
                                                 initial_value="none", order=5)
                self.create = gui.add_button("Create patient", icon=viser.Icon.USER_PLUS,
                                             order=7)
        self.dropdown.on_update(self._on_patient)
        self.create.on_click(self._on_create)

    def add_browser_own(self, client: viser.ClientHandle) -> None:
        """This browser's own elements, nested in the shared Patient tab (viser lets a
        client's element sit in a server container; only that client receives it)."""
        gui = client.gui
        with self.page.lock:
            with self.tab:
                show = gui.add_checkbox("Show names", False, order=1,
                                        hint="Names are shown only while ticked, and only "
                                             "in this browser")
                names = gui.add_markdown("", order=2)
            with self.new_patient:
                own = _BrowserOwn(show, names, gui.add_text("Display name (optional)", "",
                                                            order=1),
                                  gui.add_text("Notes", "", order=6))
            self._own[client.client_id] = own
            if client.client_id not in self.page.server.get_clients():  # already gone again
                self._own.pop(client.client_id, None)
                return
        show.on_update(lambda _e, cid=client.client_id: self._show_names(cid))

    def forget(self, client: viser.ClientHandle) -> None:
        self._own.pop(client.client_id, None)

    def refresh(self, select_id: int | None = None) -> None:
        page = self.page
        patients = page.manager.patients()
        with page.lock:
            labels = {p.code: p.id for p in patients}
            self._patients = labels
            if select_id is not None:
                page.sel.patient_id = select_id
            if page.sel.patient_id is None and patients:
                demo = next((p for p in patients if p.code == DEMO_PATIENT.code), patients[0])
                page.sel.patient_id = demo.id
            options = tuple(labels) or ("–",)
            current = next((label for label, pid in labels.items()
                            if pid == page.sel.patient_id), options[0])
            self.dropdown.options = options
            self.dropdown.value = current
        self._show_patient(patients)

    def _show_patient(self, patients: list[store.Patient] | None = None) -> None:
        patient = self.page.patient(patients)
        if patient is None:
            self.page.set_text(self.info, "_No patient yet: create one below._")
            return
        self.page.set_text(self.info,
                           f"**{patient.code}**: {patient.body_mass_kg:g} kg, "
                           f"{patient.height_m:.2f} m, {patient.sex}, affected side "
                           f"{patient.affected_side}")
        self._show_names()
        self.page.work.submit(self._on_selected)

    def _on_patient(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        page = self.page
        with page.lock:
            pid = self._patients.get(self.dropdown.value)
            if pid is None or pid == page.sel.patient_id:
                return
            page.sel.patient_id = pid
        self._show_patient()
        page.dirty.set()

    def _show_names(self, client_id: int | None = None) -> None:
        """Names to the browsers that ticked "Show names" (all, or just `client_id`)."""
        with self.page.lock:
            owners = list(self._own.items()) if client_id is None else \
                [(client_id, self._own[client_id])] if client_id in self._own else []
        if not owners:
            return
        text = names_text(self.page.manager.patients(), self.page.sel.patient_id)
        for _cid, own in owners:
            content = text if own.show_names.value else ""
            if own.names.content != content:
                own.names.content = content

    def _on_create(self, event: viser.GuiEvent) -> None:
        own = None if event.client_id is None else self._own.get(event.client_id)
        try:
            patient = self.page.manager.add_patient(
                self.new_code.value.strip(), body_mass_kg=float(self.new_mass.value),
                height_m=float(self.new_height.value), sex=self.new_sex.value,
                affected_side=self.new_side.value,
                display_name=(own.new_name.value.strip() or None) if own else None,
                notes=own.new_notes.value.strip() if own else "")
        except (SessionError, ValueError) as exc:
            tell(event, "Patient not created", str(exc), "red")
            return
        tell(event, "Patient created", f"{patient.code} is now the selected patient", "green")
        self.new_code.value = new_code()
        if own is not None:
            own.new_name.value = ""
            own.new_notes.value = ""
        self.refresh(select_id=patient.id)
        self.page.dirty.set()
