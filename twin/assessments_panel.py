"""The Assessments tab: run one of the assessments (docs/assessments.md) on the selected
device for the selected patient, see its results against the norms, and download the
session's or the patient's progress report as PDF (sessions/report.py).

    assessment + device ─▶ its fields (the protocol's own definitions: side, angles,
        speeds, with the kind's defaults and the device's bounds) ─▶ Start
    the patient's assessments (store) ─▶ one chosen ─▶ its results, % of norm ─▶ PDF

The fields are the Protocol tab's (twin/protocol_form.py), and the session starts the
same way; the results are the session's stored metrics, nothing computed here.
"""

from __future__ import annotations

import functools
import logging
from typing import Any

import viser

from server.backend import DeviceView, SessionError, SessionView
from sessions import report, store
from sessions.assessments import result_text
from sessions.assessments.norms import NormComparison, compare_to_norms
from sessions.protocols import PROTOCOLS, protocols_for
from twin import i18n, plans
from twin.labels import protocol_title
from twin.page import Page, who
from twin.protocol_form import FormError, FormField, checked_settings, field_control, form_fields

log = logging.getLogger(__name__)

NONE = "–"


def _shown(value: Any) -> str:
    return f"{value:g}" if isinstance(value, int | float) else str(value)


def assessments_for(kind: str) -> list[str]:
    """Names of the assessments that run on a device kind."""
    return [n for n in protocols_for(kind) if PROTOCOLS[n].category == "assessment"]


def result_label(name: str, protocol: str, lang: str = i18n.DEFAULT_LANGUAGE) -> str:
    """A stored result's human name in `lang` ('Peak torque, flexion at 90°, elbow'), made
    of the same parts in Spanish; the stored name for one of no known quantity."""
    if lang == i18n.DEFAULT_LANGUAGE:
        return result_text.result_label(name, protocol)
    parts = result_text.result_name(name, protocol)
    if parts is None:
        return name
    words = i18n.RESULT_WORDS_ES
    label = i18n.RESULT_NAMES_ES.get(parts.quantity) or i18n.METRIC_NAMES_ES[parts.quantity]
    if parts.direction is not None:
        label += ", " + words["direction_at"].format(
            direction=i18n.text(lang, f"choice.{parts.direction}"),
            at=result_text.at_text(parts))
    elif parts.at is not None:
        label += ", " + words["at"].format(at=result_text.at_text(parts))
    if parts.level is not None:
        label += ", " + words["level"].format(level=words[parts.level])
    return label + (", " + i18n.text(lang, f"joint.{parts.joint}") if parts.joint else "")


def norm_band(norm: NormComparison, lang: str = i18n.DEFAULT_LANGUAGE) -> str:
    """Who a norm is for ('female, 18–41 years'), in `lang`."""
    if lang == i18n.DEFAULT_LANGUAGE:
        return norm.band
    return i18n.RESULT_WORDS_ES["band"].format(sex=i18n.text(lang, f"sex.{norm.sex}"),
                                               low=norm.age_min, high=norm.age_max)


def results_markdown(conn: Any, session: store.Session, sex: str,
                     lang: str = i18n.DEFAULT_LANGUAGE) -> str:
    """The session's stored results as a table, each by its human name with its value
    in its unit and the % of norm where a norm covers one
    (sessions/assessments/norms.json), in `lang`; then the measures every session has."""
    t = functools.partial(i18n.text, lang)
    metrics = sorted(store.list_metrics(conn, session.id, whole_session_only=True),
                     key=lambda m: result_text.shown_order(m.name))
    settings = {p.name: p.value for p in store.get_protocol_parameters(conn, session.id).values()}
    compared = {c.name: c for c in compare_to_norms(
        session.protocol, {m.name: m.value for m in metrics}, sex, settings)}
    head = (f"**{protocol_title(session.protocol, lang)}**, "
            f"{t('review.session', id=session.id)}, "
            f"{session.started_at:%Y-%m-%d %H:%M}: {t(f'state.{session.status}')}"
            + (f" ({i18n.server_text(lang, session.outcome_reason)})"
               if session.outcome_reason else ""))
    if not metrics:
        return head + "\n\n" + t("assessment.no_results")

    def table(shown: list[store.Metric]) -> str:
        rows = [t("assessment.results_header"), "|---|---|---|"]
        for m in shown:
            norm = compared.get(m.name)
            against = "" if norm is None else \
                f"{norm.percent_of_norm:.0f} % ({norm_band(norm, lang)})"
            value = i18n.server_text(lang, result_text.result_text(m.name, m.value, m.unit))
            rows.append(f"| {result_label(m.name, session.protocol, lang)} | {value} | "
                        f"{against} |")
        return "\n".join(rows)

    own = [m for m in metrics if not result_text.is_session_metric(m.name)]
    common = [m for m in metrics if result_text.is_session_metric(m.name)]
    measures = result_text.SESSION_MEASURES if lang == i18n.DEFAULT_LANGUAGE else \
        i18n.RESULT_WORDS_ES["session_measures"]
    parts = [head] + ([table(own)] if own else []) \
        + ([f"**{measures}**", table(common)] if common else [])
    return "\n\n".join(parts)


class AssessmentsPanel:
    def __init__(self, page: Page, tabs: viser.GuiTabGroupHandle) -> None:
        self.page = page
        gui = page.gui
        self.tab = tabs.add_tab(page.t("tab.assessments"), viser.Icon.CLIPBOARD_CHECK)
        with self.tab:
            self.dropdown = gui.add_dropdown(page.t("assessment"), (NONE,))
        # (device id, assessment) → its folder, fields and their controls, built once
        self._forms: dict[tuple[str, str], tuple[Any, list[FormField], dict[str, Any]]] = {}
        with self.tab:
            self.next_md = gui.add_markdown("")
            self.start_button = gui.add_button(page.t("assessment.start"), color="green",
                                               icon=viser.Icon.PLAYER_PLAY)
            self.plan_md = gui.add_markdown("")
            self.save_plan_button = gui.add_button(page.t("plan.save"),
                                                   icon=viser.Icon.DEVICE_FLOPPY)
            self.session_dropdown = gui.add_dropdown(page.t("assessment.session"), (NONE,))
            self.results_md = gui.add_markdown(page.t("assessment.none"))
            self.session_report = gui.add_button(page.t("assessment.report"),
                                                 icon=viser.Icon.DOWNLOAD)
            self.progress_report = gui.add_button(page.t("assessment.progress"),
                                                  icon=viser.Icon.DOWNLOAD)
        self._sessions: dict[str, int] = {}  # option → session id
        self._titles: dict[str, str] = {}  # an assessment's title as shown → its name
        self._key: tuple[str, str] | None = None
        # (patient id, device id, assessment) whose plan (or defaults) the form was given:
        # given once, so what the therapist types afterwards stays
        self._planned: tuple[int, str, str] | None = None
        self.dropdown.on_update(page.on_gui(lambda _e: self._show_form(self.page.device())))
        self.start_button.on_click(self._on_start)
        self.save_plan_button.on_click(self._on_save_plan)
        self.session_dropdown.on_update(lambda _e: self.page.submit(self._show_results))
        # a report is a file for the browser, not a change of the page: made on viser's
        # callback thread, not the view thread (the other pages need not wait for it)
        self.session_report.on_click(lambda e: self._download(e))
        self.progress_report.on_click(lambda e: self._download(e, progress=True))

    # ------------------------------------------------------------------ the form

    def refresh_device(self) -> None:
        """The selected device's assessments, and the chosen one's fields."""
        device = self.page.device()
        names = assessments_for(device.kind) if device else []
        self._titles = {protocol_title(n, self.page.sel.language): n for n in names}
        options = tuple(self._titles) or (NONE,)
        with self.page.lock:
            if tuple(self.dropdown.options) != options:
                self.dropdown.options = options
                self.dropdown.value = options[0]
        self._show_form(device)

    def _chosen(self) -> str | None:
        return self._titles.get(self.dropdown.value)

    def _show_form(self, device: DeviceView | None) -> None:
        """The fields of the chosen assessment on `device`; the others are hidden, never
        removed (an update on its way to a removed element is an error in the browser)."""
        page = self.page
        name = self._chosen()
        with page.lock:
            key = None if name is None or device is None else (device.device_id, name)
            if key is not None and key not in self._forms:
                assert device is not None and name is not None
                fields = form_fields(PROTOCOLS[name], device, page.sel.language)
                with self.tab:
                    folder = page.gui.add_folder(page.t("protocol.parameters"),
                                                 order=self.next_md.order - 0.01)
                    with folder:
                        handles = {f.spec.name: field_control(page.gui, f) for f in fields}
                for handle in handles.values():
                    handle.on_update(page.on_gui(lambda _e: self._show_next()))
                self._forms[key] = (folder, fields, handles)
            for other, (folder, _fields, _handles) in self._forms.items():
                if folder.visible != (other == key):
                    folder.visible = other == key
            self._key = key
        self._apply_plan()
        self._show_next()

    def _apply_plan(self) -> None:
        """The form from the patient's plan of the chosen assessment on this device's kind
        (`exotwin plan`, or Save below), or from the defaults without one: once per
        patient, device and assessment chosen. Reads the store (briefly)."""
        page = self.page
        device, key, patient_id = page.device(), self._key, page.sel.patient_id
        if device is None or key is None or patient_id is None \
                or (patient_id, *key) == self._planned:
            return
        self._planned = (patient_id, *key)
        _folder, fields, handles = self._forms[key]
        plan = plans.fill_from_plan(page, patient_id, device.kind, key[1], fields, handles)
        page.set_text(self.plan_md, plans.plan_note(page, plan))

    def _show_next(self) -> None:
        """What Start would run, as this server holds it: the therapist (and a test) sees
        that every value typed has arrived before starting."""
        page = self.page
        with page.lock:
            if self._key is None:
                page.set_text(self.next_md, "")
                return
            _folder, fields, handles = self._forms[self._key]
            values = ", ".join(f"{f.label} = {_shown(handles[f.spec.name].value)}"
                               for f in fields)
        patient = page.patient()
        who_for = patient.code if patient is not None else page.t("assessment.no_patient")
        page.set_text(self.next_md, page.t("assessment.next",
                                           title=protocol_title(self._key[1], page.sel.language),
                                           patient=who_for, values=values))

    def sync(self, device: DeviceView | None, live: SessionView | None) -> None:
        """Start only while the device is free (the Run panel stops a running one)."""
        disabled = device is None or live is not None or device.state.held \
            or self._key is None
        if self.start_button.disabled != disabled:
            self.start_button.disabled = disabled

    def _chosen_settings(self, event: viser.GuiEvent, failed: str
                         ) -> tuple[DeviceView, store.Patient, str, dict[str, Any]] | None:
        """The device, patient, assessment and the form's checked settings; None (the
        therapist told why, under the title `failed`) if one is missing or wrong."""
        page = self.page
        device, patient, key = page.device(), page.patient(), self._key
        t = page.t
        if device is None or patient is None or key is None:
            missing = t("run.a_device") if device is None else t("run.a_patient") \
                if patient is None else t("assessment.an_assessment")
            page.tell(event, t(failed), t("run.choose_first", what=missing), "red")
            return None
        _folder, fields, handles = self._forms[key]
        try:
            settings = checked_settings(fields, {n: h.value for n, h in handles.items()})
        except FormError as exc:
            page.tell(event, t(failed), t("run.correct", problem=exc), "red")
            return None
        return device, patient, key[1], settings

    def _on_save_plan(self, event: viser.GuiEvent) -> None:
        """The form's settings as the patient's plan of this assessment on this kind."""
        page = self.page
        chosen = self._chosen_settings(event, "plan.not_saved")
        if chosen is None:
            return
        device, patient, protocol, settings = chosen
        plan = plans.save_plan(page, event, patient, device.kind, protocol, settings)
        if plan is not None:
            self._planned = (patient.id, device.device_id, protocol)
            page.submit(lambda: page.set_text(self.plan_md, plans.plan_note(page, plan)))

    def _on_start(self, event: viser.GuiEvent) -> None:
        page = self.page
        t = page.t
        chosen = self._chosen_settings(event, "assessment.not_started")
        if chosen is None:
            return
        device, patient, protocol, settings = chosen
        page.tell(event, t("run.starting"), t("run.starting.body",
                                              title=protocol_title(protocol, page.sel.language),
                                              code=patient.code, device=device.device_id),
                  "blue")
        try:
            view = page.manager.start_session(device.device_id, patient.id, protocol,
                                              settings, started_by=who(event))
        except SessionError as exc:
            page.tell(event, t("assessment.not_started"), page.server_text(str(exc)), "red")
        else:
            log.info("assessment %s started on %s", view.session_id, view.device_id)
        page.dirty.set()

    # ------------------------------------------------------------------ results, reports

    def refresh(self) -> None:
        """The patient's assessments, newest first and chosen when one is new. Reads the
        store: call it on the page's worker."""
        page = self.page
        page.submit(self._apply_plan)  # another patient: their plan (a GUI change)
        self._show_next()
        if page.sel.patient_id is None:
            return
        with page.manager.reading() as conn:
            sessions = store.list_sessions(conn, patient=page.sel.patient_id,
                                           category="assessment")
        listed = {f"{s.id} · {s.started_at:%Y-%m-%d %H:%M} · "
                  f"{protocol_title(s.protocol, page.sel.language)} · "
                  f"{page.t(f'state.{s.status}')}": s.id for s in reversed(sessions)}
        with page.lock:
            self._sessions = listed
            options = tuple(listed) or (NONE,)
            if tuple(self.session_dropdown.options) != options:
                self.session_dropdown.options = options
                self.session_dropdown.value = options[0]
        self._show_results()

    def _show_results(self) -> None:
        page = self.page
        session_id = self._sessions.get(self.session_dropdown.value)
        patient = page.patient()
        if session_id is None or patient is None:
            page.set_text(self.results_md, page.t("assessment.none"))
            return
        with page.manager.reading() as conn:
            text = results_markdown(conn, store.get_session(conn, session_id), patient.sex,
                                    page.sel.language)
        page.set_text(self.results_md, text)

    def _download(self, event: viser.GuiEvent, progress: bool = False) -> None:
        """The PDF to the browser that asked."""
        page, client = self.page, event.client
        patient = page.patient()
        session_id = self._sessions.get(self.session_dropdown.value)
        if client is None or patient is None:
            return
        if session_id is None and not progress:
            page.tell(event, page.t("assessment.no_report"), page.t("assessment.none_yet"),
                      "yellow")
            return
        try:
            with page.manager.reading() as conn:
                if progress:
                    pdf = report.patient_report_pdf(conn, patient.id)
                    name = f"{patient.code}_progress.pdf"
                else:
                    assert session_id is not None
                    pdf = report.session_report_pdf(conn, session_id)
                    name = f"{patient.code}_session{session_id}_report.pdf"
        except store.StoreError as exc:
            page.tell(event, page.t("assessment.report_failed"), page.server_text(str(exc)),
                      "red")
            return
        client.send_file_download(name, pdf, save_immediately=True)
