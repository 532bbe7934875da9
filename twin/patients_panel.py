"""The Patient tab: choosing a patient, creating one, editing and archiving the selected
one, and names for a browser that asks.

Patients appear under their pseudonymous code. Names and notes belong to one browser:
the whole tab is that browser's own (viser's client scope), and names are put into it
only while its "Show names" is ticked, so no other browser ever receives them.

Every typed field is checked before anything is saved, with a message in the clinic's
words (never a silent change: a height typed in centimetres is refused, with the value it
meant). Edits and archiving are audited in the store (who, when, before and after); an
archived patient is listed only when asked for, and their sessions stay reachable.
"""

from __future__ import annotations

import html
import secrets
from collections.abc import Callable
from typing import Any

import viser

from server.backend import SessionError
from sessions import store
from sessions.demo_patient import DEMO_PATIENT
from twin.local_time import local_time
from twin.page import Page, who

CHANGES_SHOWN = 12  # the latest audited changes shown under the patient


def escaped(text: str) -> str:
    """Typed text shown inside markdown: viser renders raw HTML in markdown, so a name must
    never be taken for markup."""
    return html.escape(text).replace("|", "&#124;").replace("*", "&#42;").replace(
        "_", "&#95;")


def names_text(page: Page, patients: list[store.Patient], selected: int | None) -> str:
    """Display names (and the selected patient's notes), for a browser that asked."""
    named = [p for p in patients if p.display_name]
    if not named:
        return page.t("patient.names.none")
    rows = [f"| {page.t('patient.names.code')} | {page.t('patient.names.name')} |",
            "|---|---|"]
    rows += [f"| **{p.code}** | **{escaped(p.display_name or '')}** |" if p.id == selected
             else f"| {p.code} | {escaped(p.display_name or '')} |" for p in named]
    notes = next((p.notes for p in patients if p.id == selected and p.notes), None)
    return "\n".join(rows) + (f"\n\n{page.t('patient.notes')}: {escaped(notes)}"
                              if notes else "")


def body_problems(page: Page, mass_kg: float, height_m: float) -> list[str]:
    """What is wrong with typed body measures, in the clinic's words (the store's ranges);
    a height typed in centimetres is recognised as such, never converted silently."""
    problems = []
    lo, hi = store.MASS_RANGE_KG
    if not lo <= mass_kg <= hi:
        problems.append(page.t("patient.bad.mass", value=f"{mass_kg:g}", low=f"{lo:g}",
                               high=f"{hi:g}"))
    lo, hi = store.HEIGHT_RANGE_M
    if not lo <= height_m <= hi:
        hint = page.t("patient.bad.height.cm", cm=f"{height_m:g}", m=f"{height_m / 100:.2f}") \
            if lo <= height_m / 100 <= hi else ""
        problems.append(page.t("patient.bad.height", value=f"{height_m:g}", low=f"{lo:.2f}",
                               high=f"{hi:.2f}") + hint)
    return problems


def name_taken(patients: list[store.Patient], name: str | None,
               other_than: int | None = None) -> store.Patient | None:
    """The patient (not `other_than`) who already has this display name (ignoring case and
    spaces)."""
    if not name:
        return None
    wanted = " ".join(name.split()).casefold()
    return next((p for p in patients if p.display_name and p.id != other_than
                 and " ".join(p.display_name.split()).casefold() == wanted), None)


def new_code() -> str:
    """A fresh pseudonym to offer for a new patient."""
    return f"P-{secrets.token_hex(3).upper()}"


class PatientFields:
    """The typed fields of a patient's file (for a new patient, or to edit the selected
    one), and their check."""

    def __init__(self, page: Page, code: str) -> None:
        self.page = page
        gui, t = page.gui, page.t
        self.code = gui.add_text(t("patient.code"), code)
        self.name = gui.add_text(t("patient.name"), "")
        # no viser bounds: the browser would clamp 168 to 2.5 without a word; the measures
        # are checked on Save, with a message
        lo, hi = store.MASS_RANGE_KG
        self.mass = gui.add_number(t("patient.mass"), 70.0, step=0.5,
                                   hint=t("patient.mass.hint", low=f"{lo:g}", high=f"{hi:g}"))
        lo, hi = store.HEIGHT_RANGE_M
        self.height = gui.add_number(t("patient.height"), 1.70, step=0.01,
                                     hint=t("patient.height.hint", low=f"{lo:.2f}",
                                            high=f"{hi:.2f}"))
        self._sexes = {t(f"sex.{s}"): s for s in store.SEXES}
        self._sides = {t(f"side.{s}"): s for s in store.SIDES}
        self.sex = gui.add_dropdown(t("patient.sex"), tuple(self._sexes))
        self.side = gui.add_dropdown(t("patient.side"), tuple(self._sides),
                                     initial_value=t("side.none"))
        self.notes = gui.add_text(t("patient.notes"), "", multiline=True)

    def fill(self, patient: store.Patient, names: bool) -> None:
        """The stored file; the name and notes only for a browser that shows names (else
        they are not sent, cannot be edited, and stay as stored)."""
        t = self.page.t
        self.code.value = patient.code
        self.mass.value = patient.body_mass_kg
        self.height.value = patient.height_m
        self.sex.value = t(f"sex.{patient.sex}")
        self.side.value = t(f"side.{patient.affected_side}")
        self.name.value = (patient.display_name or "") if names else ""
        self.notes.value = patient.notes if names else ""
        for handle in (self.name, self.notes):
            if handle.disabled != (not names):
                handle.disabled = not names
        self.with_names = names

    with_names = True  # the name and notes fields hold values to save

    def values(self) -> dict[str, Any]:
        values = {"code": self.code.value.strip(),
                  "body_mass_kg": float(self.mass.value), "height_m": float(self.height.value),
                  "sex": self._sexes[self.sex.value],
                  "affected_side": self._sides[self.side.value]}
        if self.with_names:
            values["display_name"] = self.name.value.strip() or None
            values["notes"] = self.notes.value.strip()
        return values

    def problems(self, values: dict[str, Any], patients: list[store.Patient],
                 editing: int | None = None) -> list[str]:
        """Every field that cannot be saved, each in the clinic's words."""
        t = self.page.t
        problems = body_problems(self.page, values["body_mass_kg"], values["height_m"])
        for field in ("code", "display_name", "notes"):
            if field not in values:
                continue
            try:
                store.check_patient_field(field, values[field])
            except store.StoreError:
                problems.append(t(f"patient.bad.{field}", max_code=store.CODE_MAX_LENGTH,
                                  max_name=store.DISPLAY_NAME_MAX_LENGTH,
                                  max_notes=store.NOTES_MAX_LENGTH))
        code = values["code"].casefold()
        other = next((p for p in patients if p.code.casefold() == code and p.id != editing),
                     None)
        if other is not None:
            problems.append(t("patient.bad.code_taken", code=other.code))
        twin = name_taken(patients, values.get("display_name"), editing)
        if twin is not None:
            problems.append(t("patient.bad.name_taken", code=twin.code))
        return problems


class PatientsPanel:
    """`on_selected` is called (on the page's worker) whenever another patient is shown;
    `on_changed` after this browser created, edited or archived one (every browser's list
    then changes)."""

    def __init__(self, page: Page, tabs: viser.GuiTabGroupHandle,
                 on_selected: Callable[[], None], on_changed: Callable[[], None]) -> None:
        self.page = page
        self._on_selected = on_selected
        self._on_changed = on_changed
        self._patients: dict[str, int] = {}  # dropdown label → patient id
        self._filled: tuple[store.Patient, bool] | None = None  # what the edit form shows
        gui, t = page.gui, page.t
        self.tab = tabs.add_tab(t("tab.patient"), viser.Icon.USER)
        with self.tab:
            self.dropdown = gui.add_dropdown(t("patient"), ("–",))
            self.show_archived = gui.add_checkbox(t("patient.show_archived"), False,
                                                  hint=t("patient.show_archived.hint"))
            self.show_names = gui.add_checkbox(t("patient.show_names"), page.sel.show_names,
                                               hint=t("patient.show_names.hint"))
            self.names = gui.add_markdown("")
            self.info = gui.add_markdown("")
            with gui.add_folder(t("patient.edit"), expand_by_default=False):
                self.edit = PatientFields(page, "")
                self.save = gui.add_button(t("patient.save"), icon=viser.Icon.DEVICE_FLOPPY)
                self.archive = gui.add_button(t("patient.archive"), color="gray",
                                              icon=viser.Icon.ARCHIVE)
                self.changes = gui.add_markdown("")
            with gui.add_folder(t("patient.new"), expand_by_default=False):
                self.new = PatientFields(page, new_code())
                self.create = gui.add_button(t("patient.create"), icon=viser.Icon.USER_PLUS)
        self.dropdown.on_update(page.on_gui(self._on_patient))
        self.show_archived.on_update(page.on_gui(lambda _e: self.refresh()))
        self.show_names.on_update(page.on_gui(self._on_show_names))
        self.create.on_click(page.on_gui(self._on_create))
        self.save.on_click(page.on_gui(self._on_save))
        self.archive.on_click(page.on_gui(self._on_archive))

    def refresh(self, select_id: int | None = None) -> None:
        page, t = self.page, self.page.t
        patients = page.manager.patients()
        with page.lock:
            if select_id is not None:
                page.sel.patient_id = select_id
            listed = [p for p in patients if not p.archived or self.show_archived.value
                      or p.id == page.sel.patient_id]
            labels = {(t("patient.archived_label", code=p.code) if p.archived else p.code): p.id
                      for p in listed}
            self._patients = labels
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
        page, t = self.page, self.page.t
        patients = patients if patients is not None else page.manager.patients()
        patient = page.patient(patients)
        self._show_names(patients)
        if patient is None:
            page.set_text(self.info, t("patient.none"))
            return
        text = t("patient.info", code=patient.code, mass=f"{patient.body_mass_kg:g}",
                 height=f"{patient.height_m:.2f}", sex=t(f"sex.{patient.sex}"),
                 side=t(f"side.{patient.affected_side}"))
        if patient.archived_at is not None:
            text += "  \n" + t("patient.archived_since", when=local_time(patient.archived_at))
        page.set_text(self.info, text)
        self._fill_edit(patient)
        page.submit(self._on_selected)

    def _fill_edit(self, patient: store.Patient) -> None:
        """The edit form shows the selected patient's file as stored (again after a save);
        their audited changes under it."""
        page, t = self.page, self.page.t
        filled = (patient, page.sel.show_names)
        if self._filled != filled:
            self._filled = filled
            self.edit.fill(patient, page.sel.show_names)
        label = t("patient.restore" if patient.archived else "patient.archive")
        if self.archive.label != label:
            self.archive.label = label
        changes = page.manager.patient_changes(patient.id)[-CHANGES_SHOWN:]
        rows = [f"| {t('audit.when')} | {t('audit.who')} | {t('audit.what')} |",
                "|---|---|---|"]
        rows += [f"| {local_time(c.changed_at)} | {escaped(c.changed_by)} | "
                 f"{self._change_text(c)} |" for c in reversed(changes)]
        page.set_text(self.changes, f"**{t('audit.title')}**\n\n" + "\n".join(rows)
                      if changes else t("audit.none"))

    def _change_text(self, change: store.PatientChange) -> str:
        t = self.page.t
        if change.field == "archived":
            return t("audit.archived" if change.new_value == "yes" else "audit.restored")
        hidden = change.field in ("display_name", "notes") and not self.page.sel.show_names
        before, after = ("…", "…") if hidden else (
            escaped(change.old_value or "–"), escaped(change.new_value or "–"))
        return t("audit.changed", field=t(f"field.{change.field}"), old=before, new=after)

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
        self._show_patient()

    def _show_names(self, patients: list[store.Patient]) -> None:
        """The names, only while this browser asks for them (nothing is sent otherwise)."""
        text = names_text(self.page, patients, self.page.sel.patient_id) \
            if self.page.sel.show_names else ""
        self.page.set_text(self.names, text)

    def _on_create(self, event: viser.GuiEvent) -> None:
        page, t = self.page, self.page.t
        values = self.new.values()
        problems = self.new.problems(values, page.manager.patients())
        if problems:
            page.tell(event, t("patient.not_created"), "; ".join(problems), "red")
            return
        try:
            patient = page.manager.add_patient(values.pop("code"), **values)
        except (SessionError, ValueError) as exc:
            page.tell(event, t("patient.not_created"), page.server_text(str(exc)), "red")
            return
        page.tell(event, t("patient.created"), t("patient.created.body", code=patient.code),
                  "green")
        self.new.code.value = new_code()
        self.new.name.value = ""
        self.new.notes.value = ""
        self.refresh(select_id=patient.id)
        page.dirty.set()
        self._on_changed()

    def _on_save(self, event: viser.GuiEvent) -> None:
        page, t = self.page, self.page.t
        patient = page.patient()
        if patient is None:
            return
        values = self.edit.values()
        problems = self.edit.problems(values, page.manager.patients(), editing=patient.id)
        if problems:
            page.tell(event, t("patient.not_saved"), "; ".join(problems), "red")
            return
        try:
            saved = page.manager.update_patient(patient.id, who(event), **values)
        except (SessionError, ValueError) as exc:
            page.tell(event, t("patient.not_saved"), page.server_text(str(exc)), "red")
            return
        page.tell(event, t("patient.saved"), t("patient.saved.body", code=saved.code),
                  "green")
        self.refresh()
        page.dirty.set()
        self._on_changed()

    def _on_archive(self, event: viser.GuiEvent) -> None:
        page, t = self.page, self.page.t
        patient = page.patient()
        if patient is None:
            return
        try:
            done = page.manager.archive_patient(patient.id, who(event),
                                                archived=not patient.archived)
        except (SessionError, ValueError) as exc:
            page.tell(event, t("patient.not_saved"), page.server_text(str(exc)), "red")
            return
        page.tell(event, t("patient.archived" if done.archived else "patient.restored"),
                  t("patient.archived.body" if done.archived else "patient.restored.body",
                    code=done.code), "green")
        self.refresh()
        page.dirty.set()
        self._on_changed()
