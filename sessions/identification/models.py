"""Fitted models in the store: per patient and device kind, numbered from 1 in the order
they were fitted, each with the sessions it came from (schema 9, sessions/migrations.py).
A new fit never replaces an old one: what changed between two fits is part of the file."""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sessions import store


@dataclass(frozen=True)
class FittedModel:
    patient_id: int
    kind: str
    version: int
    fitted_at: datetime
    sessions: tuple[int, ...]
    model: dict[str, Any]  # the fit as JSON (sessions/identification/identify.py)


def save_model(conn: sqlite3.Connection, patient: int | str, kind: str,
               sessions: tuple[int, ...], model: dict[str, Any],
               fitted_at: datetime | None = None) -> FittedModel:
    """Store a new version of the patient's model on `kind`."""
    if not sessions:
        raise store.StoreError("a fitted model needs the sessions it came from")
    text = json.dumps(model, allow_nan=False)
    stamp = (fitted_at or datetime.now(UTC)).isoformat()
    with store.transaction(conn):
        owner = store.get_patient(conn, patient)
        for sid in sessions:
            if store.get_session(conn, sid).patient_id != owner.id:
                raise store.StoreError(f"session {sid} is not patient {owner.code}'s")
        (latest,) = conn.execute("SELECT coalesce(max(version), 0) FROM fitted_models WHERE "
                                 "patient_id = ? AND kind = ?", (owner.id, kind)).fetchone()
        conn.execute("INSERT INTO fitted_models (patient_id, kind, version, fitted_at, "
                     "sessions, model) VALUES (?, ?, ?, ?, ?, ?)",
                     (owner.id, kind, latest + 1, stamp, json.dumps(list(sessions)), text))
    found = latest_model(conn, owner.id, kind)
    assert found is not None
    return found


def _row(row: tuple[Any, ...]) -> FittedModel:
    return FittedModel(patient_id=row[0], kind=row[1], version=row[2],
                       fitted_at=datetime.fromisoformat(row[3]),
                       sessions=tuple(json.loads(row[4])), model=json.loads(row[5]))


_COLUMNS = "patient_id, kind, version, fitted_at, sessions, model"


def list_models(conn: sqlite3.Connection, patient: int | str, kind: str) -> list[FittedModel]:
    """The patient's models on `kind`, oldest first."""
    owner = store.get_patient(conn, patient)
    rows = conn.execute(f"SELECT {_COLUMNS} FROM fitted_models WHERE patient_id = ? AND "
                        "kind = ? ORDER BY version", (owner.id, kind)).fetchall()
    return [_row(r) for r in rows]


def latest_model(conn: sqlite3.Connection, patient: int | str, kind: str
                 ) -> FittedModel | None:
    models = list_models(conn, patient, kind)
    return models[-1] if models else None
