"""Bilateral comparison: the same assessment on both sides of a patient with an affected
side, and per result the deficit = (unaffected − affected) / unaffected."""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass

from sessions import store

# results compared between the sides: the strength of the muscles, not counts or times
COMPARED = ("peak_torque_", "peak_torque_per_kg_")


@dataclass(frozen=True)
class Deficit:
    name: str  # the result, e.g. peak_torque_flexion_90_elbow
    unit: str
    affected: float
    unaffected: float
    affected_session: int
    unaffected_session: int

    @property
    def deficit(self) -> float:
        """(unaffected − affected) / unaffected, as a fraction."""
        return (self.unaffected - self.affected) / self.unaffected


def _latest_by_side(conn: sqlite3.Connection, patient: int | str, protocol: str
                    ) -> dict[str, store.Session]:
    latest: dict[str, store.Session] = {}
    for session in store.list_sessions(conn, patient=patient, statuses=("completed",)):
        if session.protocol != protocol:
            continue
        side = store.get_protocol_parameters(conn, session.id).get("side")
        if side is not None:
            latest[str(side.value)] = session  # start-time order: the last one stays
    return latest


def bilateral_deficits(conn: sqlite3.Connection, patient: int | str, protocol: str
                       ) -> list[Deficit]:
    """The deficits of the patient's latest completed `protocol` assessment of each side
    (the patient's record says which side is affected); none without an affected side
    or without both sides tested."""
    record = store.get_patient(conn, patient)
    if record.affected_side not in ("left", "right"):
        return []
    other = "right" if record.affected_side == "left" else "left"
    sessions = _latest_by_side(conn, patient, protocol)
    if record.affected_side not in sessions or other not in sessions:
        return []
    affected, unaffected = sessions[record.affected_side], sessions[other]

    def results(session: store.Session) -> dict[str, store.Metric]:
        return {m.name: m for m in store.list_metrics(conn, session.id)
                if m.repetition is None and m.name.startswith(COMPARED)}

    a, u = results(affected), results(unaffected)
    return [Deficit(name, u[name].unit, a[name].value, u[name].value, affected.id,
                    unaffected.id)
            for name in sorted(set(a) & set(u)) if u[name].value > 0]
