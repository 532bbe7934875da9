"""The simulated patient the identification and preview tests share: known parameters,
two ordinary elbow sessions of about a minute in a real SQLite store (one per test run)."""

from __future__ import annotations

from pathlib import Path

import pytest

from fmus.build import FmuNotBuilt, build_library, library_path
from sessions import store
from sessions.headless import run_headless

# A weak right-hemiparetic patient: their elbow flexors reach their strength in the
# sweeps of an assisted session, so their maximal torque and fatigue show.
WEARER = {"strength": 0.125, "affected_strength": 0.5, "flexion_strength": 0.8,
          "extension_strength": 0.6, "passive_stiffness": 2.0, "passive_damping": 0.4,
          "spastic_joint": "elbow", "spastic_stretch": "extension",
          "reflex_threshold_dps": 30.0, "reflex_gain": 0.8, "reflex_catch_deg": 150.0,
          "fatigue_per_repetition": 0.01, "reaction_delay": 0.1}
# two ordinary elbow sessions of about a minute: slower with more assistance, faster with less
SESSIONS = (({"reps": 9, "period_s": 6.0, "rest_s": 1.0, "assist_gain": 0.5}, 1),
            ({"reps": 15, "period_s": 3.0, "rest_s": 1.0, "assist_gain": 0.3}, 2))
PATIENT = {"body_mass_kg": 75, "height_m": 1.75, "sex": "male", "affected_side": "right"}
# N·m·s/rad at the motor shaft, unknown to the record (its model parameters say 0): the
# joint feels gear_ratio² times it
MOTOR_FRICTION = 2e-4


@pytest.fixture(scope="session")
def recorded(tmp_path_factory: pytest.TempPathFactory, built_fmus: dict[str, Path]
             ) -> tuple[object, list[int]]:
    try:
        library_path("wearer_replay")
    except FmuNotBuilt:
        build_library("wearer_replay")
    conn = store.open_store(tmp_path_factory.mktemp("identify") / "store.db")
    store.add_patient(conn, "ID-1", **PATIENT)
    ids = [run_headless(conn, "elbow", "elbow_assist", "ID-1", settings, seed=seed,
                        wearer=WEARER, device_options={"motor_friction": MOTOR_FRICTION}
                        ).session_id for settings, seed in SESSIONS]
    return conn, ids




@pytest.fixture(scope="session")
def fitted(recorded: tuple[object, list[int]]) -> tuple[object, list[int]]:
    """`recorded`, with the patient's model identified from its sessions once."""
    from sessions.identification.identify import identify

    conn, ids = recorded
    identify(conn, "ID-1", "elbow")  # type: ignore[arg-type]
    return conn, ids
