"""The simulated patient the identification and preview tests share: known parameters,
two ordinary elbow sessions of about a minute in a real SQLite store (one per test run)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fmus.build import FmuNotBuilt, build_library, library_path
from fmus.devices import device as device_spec
from sessions import store
from sessions.headless import run_headless
from sessions.identification.recording import load_recording
from sessions.identification.wearer_model import WearerModel
from sessions.simulated.virtual import wearer_parameters
from sessions.simulated_patient import PatientProfile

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


def true_model(conn: object, session_id: int) -> WearerModel:
    """The simulated wearer of a stored session, as its virtual device got it (worn on
    the right, as headless sessions are)."""
    session = store.get_session(conn, session_id)  # type: ignore[arg-type]
    profile = PatientProfile(**session.model["patient_profile"])
    rec = load_recording(conn, session_id)  # type: ignore[arg-type]
    spec = device_spec(rec.kind)
    p = wearer_parameters(profile, rec.joints, spec.wearer_sides("right"), rec.inertia,
                          spec.flexion_sign)
    return WearerModel(
        capacity_positive=np.asarray(p["wearer_capacity_positive"]),
        capacity_negative=np.asarray(p["wearer_capacity_negative"]),
        passive_stiffness=np.asarray(p["wearer_passive_stiffness"]),
        passive_neutral=np.asarray(p["wearer_passive_neutral"]),
        passive_damping=np.asarray(p["wearer_passive_damping"]),
        stretch_sign=np.asarray(p["wearer_stretch_sign"]),
        reflex_threshold_velocity=np.asarray(p["wearer_reflex_threshold_velocity"]),
        reflex_gain=np.asarray(p["wearer_reflex_gain"]),
        reflex_catch_angle=np.asarray(p["wearer_reflex_catch_angle"]),
        reaction_delay=profile.reaction_delay,
        fatigue_per_repetition=profile.fatigue_per_repetition)


@pytest.fixture(scope="session")
def fitted(recorded: tuple[object, list[int]]) -> tuple[object, list[int]]:
    """`recorded`, with the patient's model identified from its sessions once."""
    from sessions.identification.identify import identify

    conn, ids = recorded
    identify(conn, "ID-1", "elbow")  # type: ignore[arg-type]
    return conn, ids
