"""Backlash identified from stored sit-to-stand sessions (sessions/identification/
backlash.py): real headless sessions on the virtual device with a dead band injected in its
plant (unknown to the record, whose parameters say none), into a real SQLite file."""

from __future__ import annotations

import pytest

from sessions import store
from sessions.headless import run_headless
from sessions.identification.backlash import fit_backlash
from sessions.identification.recording import load_recording

# rad: none, a small and a large dead band (seed 001's prototype defect; with the earlier
# default law, the GPI, 0.02 rad tripped the knee's speed cap and stopped the session)
INJECTED = (0.0, 0.005, 0.02)
# |estimate − injected| (measured: 0, 0.03 and 0.06 mrad), and within 3 standard errors
TOLERANCE_RAD = 0.001
SESSION = {"reps": 3}


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory, built_fmus: object
             ) -> tuple[object, dict[float, int]]:
    conn = store.open_store(tmp_path_factory.mktemp("backlash") / "store.db")
    store.add_patient(conn, "BL-1", body_mass_kg=75, height_m=1.75, sex="male",
                      affected_side="right")
    ids = {b: run_headless(conn, "sit_to_stand", "sit_to_stand", "BL-1", SESSION, seed=1,
                           device_options={"backlash": b}).session_id for b in INJECTED}
    return conn, ids


@pytest.mark.parametrize("injected", INJECTED)
def test_injected_backlash_is_recovered(sessions: tuple[object, dict[float, int]],
                                        injected: float) -> None:
    conn, ids = sessions
    recording = load_recording(conn, ids[injected])  # type: ignore[arg-type]
    assert recording.parameters.backlash == 0.0  # the record does not know it
    (estimate,) = fit_backlash([recording])
    assert estimate.name == "backlash" and estimate.unit == "rad" and estimate.identifiable
    assert abs(estimate.value - injected) < TOLERANCE_RAD
    assert abs(estimate.value - injected) < 3 * estimate.standard_error + 1e-4
    if injected == 0.0:
        assert estimate.note.startswith("not detected")
    else:
        assert "reversals" in estimate.note and not estimate.note.startswith("not detected")
