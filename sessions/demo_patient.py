"""The demo patient: who `exotwin serve` and `exotwin run --demo-patient` treat when nobody
was entered. One definition, so the console and the command line record the same body."""

from __future__ import annotations

import dataclasses
import sqlite3
from dataclasses import dataclass
from typing import Any

from sessions import store


@dataclass(frozen=True)
class DemoPatient:
    """A pseudonymous code and the body measures the models scale with (SI units)."""

    code: str = "DEMO-01"
    body_mass_kg: float = 70.0
    height_m: float = 1.75
    sex: str = "male"
    affected_side: str = "left"
    notes: str = "demo patient (simulated)"

    def fields(self) -> dict[str, Any]:
        """Everything but the code, as `store.add_patient` takes it."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k != "code"}


DEMO_PATIENT = DemoPatient()


def ensure_demo_patient(conn: sqlite3.Connection) -> str:
    """Add the demo patient unless it is there; returns its code."""
    try:
        store.get_patient(conn, DEMO_PATIENT.code)
    except store.StoreError:
        store.add_patient(conn, DEMO_PATIENT.code, **DEMO_PATIENT.fields())
    return DEMO_PATIENT.code
