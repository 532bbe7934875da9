"""A patient's plan of a protocol in a console form (the Protocol tab, the Assessments tab):
the settings their next session of it starts from (docs/assessments.md, Plans).

    store plan (`exotwin plan`, or Save) ─▶ fill_from_plan ─▶ the form's controls, once per
        patient, device and protocol (what the therapist types afterwards stays)
    the form's checked settings ─▶ save_plan ─▶ the store, and the therapist told
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

import viser

from server.backend import SessionError
from sessions import store
from twin.labels import protocol_title
from twin.page import Page

if TYPE_CHECKING:  # the forms use this module
    from twin.protocol_form import FormField

log = logging.getLogger(__name__)


def fill_from_plan(page: Page, patient_id: int, kind: str, protocol: str,
                   fields: list[FormField], handles: dict[str, Any]) -> store.Plan | None:
    """The form set to the patient's plan of `protocol` on `kind`, or to the defaults
    without one; the plan. Reads the store (briefly)."""
    with page.manager.reading() as conn:
        plan = store.get_plan(conn, patient_id, kind, protocol)
    with page.lock:
        for f in fields:
            value = f.shown(plan.settings.get(f.spec.name, f.default) if plan else f.default)
            if handles[f.spec.name].value != value:
                handles[f.spec.name].value = value
    return plan


def plan_note(page: Page, plan: store.Plan | None) -> str:
    """What the form's values come from, for the therapist: empty for the defaults."""
    return "" if plan is None else page.t("plan.from", saved=f"{plan.saved_at:%Y-%m-%d %H:%M}")


def save_plan(page: Page, event: viser.GuiEvent, patient: store.Patient, kind: str,
              protocol: str, settings: dict[str, Any]) -> store.Plan | None:
    """`settings` saved as the patient's plan of `protocol` on `kind`, the therapist told
    either way; None if the server refused it."""
    try:
        plan = page.manager.save_plan(patient.id, kind, protocol, settings)
    except SessionError as exc:
        page.tell(event, page.t("plan.not_saved"), page.server_text(str(exc)), "red")
        return None
    log.info("plan of %s for patient %s saved", protocol, patient.id)
    page.tell(event, page.t("plan.saved"), page.t(
        "plan.saved.body", title=protocol_title(protocol, page.sel.language),
        code=patient.code), "green")
    return plan
