"""The Patient tab: choosing a patient, creating one, and names for a browser that asks.

Patients appear under their pseudonymous code. Names and notes belong to one browser:
the whole tab is that browser's own (viser's client scope), and names are put into it
only while its "Show names" is ticked, so no other browser ever receives them.
"""

from __future__ import annotations

import secrets
from collections.abc import Callable

import viser

from server.backend import SessionError
from sessions import store
from sessions.demo_patient import DEMO_PATIENT
from twin.page import Page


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


def body_problems(mass_kg: float, height_m: float) -> list[str]:
    """What is wrong with typed body measures, in the clinic's words (the store's ranges);
    a height typed in centimetres is recognised as such, never converted silently."""
    problems = []
    lo, hi = store.MASS_RANGE_KG
    if not lo <= mass_kg <= hi:
        problems.append(f"Body mass (kg): {mass_kg:g} kg is not possible; enter the body "
                        f"mass in kilograms, between {lo:g} and {hi:g}")
    lo, hi = store.HEIGHT_RANGE_M
    if not lo <= height_m <= hi:
        hint = f" (for {height_m:g} cm type {height_m / 100:.2f})" \
            if lo <= height_m / 100 <= hi else ""
        problems.append(f"Height (m): {height_m:g} m is not possible; enter the height in "
                        f"metres, between {lo:.2f} and {hi:.2f}{hint}")
    return problems


def name_taken(patients: list[store.Patient], name: str | None) -> store.Patient | None:
    """The patient who already has this display name (ignoring case and spaces)."""
    if not name:
        return None
    wanted = " ".join(name.split()).casefold()
    return next((p for p in patients if p.display_name
                 and " ".join(p.display_name.split()).casefold() == wanted), None)


def new_code() -> str:
    """A fresh pseudonym to offer for a new patient."""
    return f"P-{secrets.token_hex(3).upper()}"


class PatientsPanel:
    """`on_selected` is called (on the page's worker) whenever another patient is shown;
    `on_created` after this browser created one (every browser's list then changes)."""

    def __init__(self, page: Page, tabs: viser.GuiTabGroupHandle,
                 on_selected: Callable[[], None], on_created: Callable[[], None]) -> None:
        self.page = page
        self._on_selected = on_selected
        self._on_created = on_created
        self._patients: dict[str, int] = {}  # dropdown label → patient id
        gui = page.gui
        self.tab = tabs.add_tab(page.t("tab.patient"), viser.Icon.USER)
        with self.tab:
            self.dropdown = gui.add_dropdown(page.t("patient"), ("–",))
            self.show_names = gui.add_checkbox(page.t("patient.show_names"),
                                               page.sel.show_names,
                                               hint=page.t("patient.show_names.hint"))
            self.names = gui.add_markdown("")
            self.info = gui.add_markdown("")
            with gui.add_folder(page.t("patient.new"), expand_by_default=False):
                self.new_code = gui.add_text(page.t("patient.code"), new_code())
                self.new_name = gui.add_text(page.t("patient.name"), "")
                # no viser bounds: the browser would clamp 168 to 2.5 without a word;
                # the measures are checked on Create, with a message
                lo, hi = store.MASS_RANGE_KG
                self.new_mass = gui.add_number(page.t("patient.mass"), 70.0, step=0.5,
                                               hint=f"kilograms, {lo:g}–{hi:g}")
                lo, hi = store.HEIGHT_RANGE_M
                self.new_height = gui.add_number(page.t("patient.height"), 1.70, step=0.01,
                                                 hint=f"metres, {lo:.2f}–{hi:.2f}")
                self.new_sex = gui.add_dropdown(page.t("patient.sex"), store.SEXES)
                self.new_side = gui.add_dropdown(page.t("patient.side"), store.SIDES,
                                                 initial_value="none")
                self.new_notes = gui.add_text(page.t("patient.notes"), "")
                self.create = gui.add_button(page.t("patient.create"),
                                             icon=viser.Icon.USER_PLUS)
        self.dropdown.on_update(self._on_patient)
        self.show_names.on_update(self._on_show_names)
        self.create.on_click(self._on_create)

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
            if tuple(self.dropdown.options) != options:
                self.dropdown.options = options
            if self.dropdown.value != current:
                self.dropdown.value = current
        self._show_patient(patients)

    def _show_patient(self, patients: list[store.Patient] | None = None) -> None:
        patients = patients if patients is not None else self.page.manager.patients()
        patient = self.page.patient(patients)
        self._show_names(patients)
        if patient is None:
            self.page.set_text(self.info, self.page.t("patient.none"))
            return
        self.page.set_text(self.info,
                           f"**{patient.code}**: {patient.body_mass_kg:g} kg, "
                           f"{patient.height_m:.2f} m, {patient.sex}, affected side "
                           f"{patient.affected_side}")
        self.page.submit(self._on_selected)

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

    def _on_show_names(self, _event: viser.GuiEvent) -> None:
        self.page.sel.show_names = bool(self.show_names.value)
        self._show_names(self.page.manager.patients())

    def _show_names(self, patients: list[store.Patient]) -> None:
        """The names, only while this browser asks for them (nothing is sent otherwise)."""
        text = names_text(patients, self.page.sel.patient_id) if self.page.sel.show_names \
            else ""
        self.page.set_text(self.names, text)

    def _on_create(self, event: viser.GuiEvent) -> None:
        mass, height = float(self.new_mass.value), float(self.new_height.value)
        name = self.new_name.value.strip() or None
        problems = body_problems(mass, height)
        twin = name_taken(self.page.manager.patients(), name)
        if twin is not None:
            problems.append(f"Display name: patient {twin.code} already has this name; "
                            "add something that tells them apart")
        if problems:
            self.page.tell(event, "Patient not created", "; ".join(problems), "red")
            return
        try:
            patient = self.page.manager.add_patient(
                self.new_code.value.strip(), body_mass_kg=mass, height_m=height,
                sex=self.new_sex.value, affected_side=self.new_side.value,
                display_name=name, notes=self.new_notes.value.strip())
        except (SessionError, ValueError) as exc:
            self.page.tell(event, "Patient not created", str(exc), "red")
            return
        self.page.tell(event, "Patient created", f"{patient.code} is now the selected patient",
                       "green")
        self.new_code.value = new_code()
        self.new_name.value = ""
        self.new_notes.value = ""
        self.refresh(select_id=patient.id)
        self.page.dirty.set()
        self._on_created()
