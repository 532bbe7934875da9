"""Identify a patient's model on a kind of device from their stored sessions and store it
as the next version (sessions/identification/models.py)."""

from __future__ import annotations

import sqlite3
from typing import Any

from fmus.devices import KINDS
from fmus.devices import device as device_spec
from sessions import store
from sessions.identification.device_fit import fit_friction, fit_motor_arx
from sessions.identification.models import FittedModel, save_model
from sessions.identification.recording import load_recording
from sessions.identification.wearer_fit import Estimate, WearerFit, fit_wearer

MAX_SESSIONS = 5  # the latest ones: a patient changes over weeks of therapy


def patient_sessions(conn: sqlite3.Connection, patient: int | str, kind: str) -> list[int]:
    """The patient's latest completed training sessions on `kind` (ids, oldest first)."""
    devices = {d.device_id: d.kind for d in store.list_devices(conn)}
    chosen = [s.id for s in store.list_sessions(conn, patient=patient, statuses=("completed",),
                                                category="training")
              if devices.get(s.device_id) == kind]
    return chosen[-MAX_SESSIONS:]


def fit_json(fit: WearerFit, device: list[Estimate]) -> dict[str, Any]:
    return {"wearer": [e.as_dict() for e in fit.estimates],
            "device": [e.as_dict() for e in device],
            "residual_std_nm": fit.residual_std, "explained": fit.explained,
            "samples": fit.samples}


def identify(conn: sqlite3.Connection, patient: int | str, kind: str) -> FittedModel:
    """Fit and store the patient's model on `kind`; a one-line ValueError when they have
    no session to fit it from."""
    if kind not in KINDS:
        raise ValueError(f"unknown device kind {kind!r}; one of {', '.join(KINDS)}")
    device_spec(kind)
    record = store.get_patient(conn, patient)
    sessions = patient_sessions(conn, record.id, kind)
    if not sessions:
        raise ValueError(f"patient {record.code} has no completed training session on "
                         f"{kind} to identify from")
    recordings = [load_recording(conn, sid) for sid in sessions]
    fit = fit_wearer(recordings)
    device = fit_friction(recordings) + fit_motor_arx(recordings)
    return save_model(conn, record.id, kind, tuple(sessions), fit_json(fit, device))
