"""Identify a patient's model on a kind of device from their stored sessions and store it
as the next version (sessions/identification/models.py)."""

from __future__ import annotations

import sqlite3
from typing import Any

from fmus.devices import KINDS
from fmus.devices import device as device_spec
from sessions import store
from sessions.identification.backlash import fit_backlash
from sessions.identification.device_fit import fit_friction, fit_motor_arx
from sessions.identification.models import FittedModel, save_model
from sessions.identification.recording import WearerRecording, load_recording
from sessions.identification.wearer_fit import Estimate, WearerFit, fit_wearer

MAX_SESSIONS = 5  # the latest ones: a patient changes over weeks of therapy


def patient_sessions(conn: sqlite3.Connection, patient: int | str, kind: str,
                     statuses: tuple[str, ...] = ("completed",)) -> list[int]:
    """The patient's latest training sessions on `kind` that ended in `statuses` (ids,
    oldest first)."""
    devices = {d.device_id: d.kind for d in store.list_devices(conn)}
    chosen = [s.id for s in store.list_sessions(conn, patient=patient, statuses=statuses,
                                                category="training")
              if devices.get(s.device_id) == kind]
    return chosen[-MAX_SESSIONS:]


def _replayable(conn: sqlite3.Connection, session_id: int,
                recordings: dict[int, WearerRecording]) -> bool:
    """Load a session's recording into `recordings` if its telemetry can be replayed (an
    aborted session may have none, or gaps)."""
    try:
        recordings[session_id] = load_recording(conn, session_id)
    except ValueError:
        return False
    return True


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
    recordings = {sid: load_recording(conn, sid) for sid in sessions}
    fit = fit_wearer(list(recordings.values()))
    # A drive's dead band shows at every reversal whatever became of the session, and
    # often stops it (seed 001's GPI with backlash trips the speed cap): every ended one.
    ended = [sid for sid in patient_sessions(conn, record.id, kind, store.END_STATUSES)
             if sid in recordings or _replayable(conn, sid, recordings)]
    device = (fit_friction([recordings[s] for s in sessions])
              + fit_motor_arx([recordings[s] for s in sessions])
              + fit_backlash([recordings[s] for s in ended]))
    return save_model(conn, record.id, kind, tuple(sorted(recordings)), fit_json(fit, device))
