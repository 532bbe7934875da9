"""Identification on the knee–ankle (sessions/identification/): real headless sessions of a
simulated patient with known parameters on the knee–ankle's virtual-device FMU, into a real
SQLite file, replayed and fitted back by the wearer's own C law."""

from __future__ import annotations

import dataclasses
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from fmus.build import FmuNotBuilt, build_library, library_path
from sessions import store
from sessions.headless import run_headless
from sessions.identification.recording import load_recording
from sessions.identification.wearer_model import misfit
from sessions.simulated_patient import PatientProfile
from tests.identified_patient import true_model

# A patient whose ankle is weak: 150 N·m × 0.5 × 0.34 = 25.5 N·m in each direction, which
# the top of the sweeps asks of it, so it shows; the knee's 100 N·m is above the 75 N·m
# the flexed end asks (a knee that gives way drops the leg out of the range and the
# device's safe stop ends the session, so no session shows a knee's strength).
PATIENT = {"strength": 0.5, "affected_side": "none", "joint_strength": "ankle=0.34",
           "passive_stiffness": 2.0, "passive_damping": 0.8, "reaction_delay": 0.1,
           "fatigue_per_repetition": 0.01}
# two ordinary sessions, about a minute each: slow at k_g 0.5, faster at k_g 0.3
SESSIONS = (({"reps": 8}, 1),
            ({"reps": 10, "period_s": 6.0, "assist_gain_ankle": 0.3, "assist_gain_knee": 0.3},
             2))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory, built_fmus: dict[str, Path]
             ) -> tuple[sqlite3.Connection, list[int]]:
    try:
        library_path("wearer_replay")
    except FmuNotBuilt:
        build_library("wearer_replay")
    conn = store.open_store(tmp_path_factory.mktemp("identify_knee") / "store.db")
    store.add_patient(conn, "KA-1", body_mass_kg=75, height_m=1.75, sex="male")
    ids = [run_headless(conn, "knee_ankle", "knee_ankle_assist", "KA-1", settings, seed=seed,
                        wearer=PATIENT).session_id for settings, seed in SESSIONS]
    assert [store.get_session(conn, i).status for i in ids] == ["completed"] * 2
    return conn, ids


def test_the_replayed_knee_ankle_wearer_leaves_only_the_motor_noise(
        recorded: tuple[sqlite3.Connection, list[int]]) -> None:
    """With the patient's true parameters, the wearer's law replayed on a knee–ankle
    recording gives the recorded torque but for the motor noise (0.3 N·m, low-pass), at
    each joint. It left a 20 N·m mean at the ankle while the recording did not clamp the
    patient's cue into the range of motion, as the firmware does (the knee–ankle's cue
    starts upright at 90°, above the 88° range), nor brake the wearer after a safe stop,
    and 3 N·m for the first reaction delay while tick 0 sensed the first sample instead
    of the plant's start (that one lasts, through the integral: 0.05 N·m after it).
    Measured: means -0.015 and -0.010 N·m (ankle, knee) in the first session, 0.014 and
    0.005 in the second, standard deviations 0.29-0.30 N·m; with a 10 % weaker ankle its
    misfit is 2.3 N·m RMS."""
    conn, ids = recorded
    noise = PatientProfile().noise_torque
    for sid in ids:
        rec = load_recording(conn, sid)
        truth = true_model(conn, sid)
        residual = misfit(truth, rec)
        assert np.all((0.5 * noise < residual.std(axis=0))
                      & (residual.std(axis=0) < 1.1 * noise)), residual.std(axis=0)
        assert np.all(np.abs(residual.mean(axis=0)) < 0.1 * noise), residual.mean(axis=0)
        # and a weaker ankle leaves much more there: the sessions reach its strength
        weaker = dataclasses.replace(truth, capacity_positive=truth.capacity_positive
                                     * np.array([0.9, 1.0]))
        wrong = misfit(weaker, rec)[:, 0]
        assert np.sqrt(np.mean(wrong**2)) > 1.5 * np.sqrt(np.mean(residual[:, 0]**2))
