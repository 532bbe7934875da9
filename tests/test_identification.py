"""Identification of the patient's model from stored sessions (sessions/identification/):
real headless sessions of a simulated patient with known parameters into a real SQLite
file, fitted back by the wearer's own C law."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sessions import store
from sessions.headless import run_headless
from sessions.identification.models import latest_model, list_models, save_model
from sessions.identification.recording import load_recording
from sessions.identification.wearer_model import wearer_torque
from sessions.simulated_patient import PatientProfile
from tests.identified_patient import MOTOR_FRICTION, recorded, true_model

__all__ = ["recorded"]  # the fixture


def test_the_replayed_wearer_leaves_only_the_motor_noise(recorded: tuple[object, list[int]]
                                                         ) -> None:
    """Driven by what the session recorded, the wearer's law with the patient's true
    parameters gives the recorded torque but for the motor noise (0.3 N·m standard
    deviation, low-pass): the recording's inputs are rebuilt right."""
    conn, ids = recorded
    for sid in ids:
        rec = load_recording(conn, sid)  # type: ignore[arg-type]
        truth = true_model(conn, sid)
        residual = wearer_torque(truth, rec) - rec.human_torque
        noise = PatientProfile().noise_torque
        assert 0.5 * noise < residual.std() < 1.1 * noise
        assert abs(residual.mean()) < 0.1 * noise
        # and a wrong strength leaves much more
        weaker = dataclasses.replace(truth, capacity_positive=0.8 * truth.capacity_positive)
        wrong = wearer_torque(weaker, rec) - rec.human_torque
        assert np.sqrt(np.mean(wrong**2)) > 1.5 * np.sqrt(np.mean(residual**2))


def test_fitted_models_are_versioned_per_patient_and_kind(recorded: tuple[object, list[int]]
                                                          ) -> None:
    conn, ids = recorded
    first = save_model(conn, "ID-1", "elbow", tuple(ids[:1]), {"a": 1})  # type: ignore[arg-type]
    second = save_model(conn, "ID-1", "elbow", tuple(ids), {"a": 2})  # type: ignore[arg-type]
    assert (first.version, second.version) == (1, 2)
    assert latest_model(conn, "ID-1", "elbow") == second  # type: ignore[arg-type]
    assert [m.model for m in list_models(conn, "ID-1", "elbow")] == [{"a": 1}, {"a": 2}]  # type: ignore[arg-type]
    assert latest_model(conn, "ID-1", "knee_ankle") is None  # type: ignore[arg-type]
    store.add_patient(conn, "ID-2", body_mass_kg=60, height_m=1.6, sex="female")  # type: ignore[arg-type]
    with pytest.raises(store.StoreError, match="not patient ID-2's"):
        save_model(conn, "ID-2", "elbow", tuple(ids), {})  # type: ignore[arg-type]
    assert latest_model(conn, "ID-2", "elbow") is None  # type: ignore[arg-type]


def _estimate(name: str, value: float, se: float | None, joint: str | None = "elbow",
              identifiable: bool = True) -> dict[str, object]:
    return {"name": name, "joint": joint, "value": value, "standard_error": se,
            "unit": "N·m", "identifiable": identifiable, "note": ""}


def test_what_changed_since_the_last_fit(recorded: tuple[object, list[int]]) -> None:
    """Per parameter the old and new values with both errors; a change is marked only
    beyond twice the difference's standard error, and a parameter either fit did not
    determine has no difference."""
    from sessions.identification.changes import changes_since_last_fit

    conn, _ = recorded
    store.add_patient(conn, "CH-1", body_mass_kg=70, height_m=1.7, sex="male")  # type: ignore[arg-type]
    assert changes_since_last_fit(conn, "CH-1", "elbow") is None  # type: ignore[arg-type]
    # a model names the patient's own sessions: one short one
    own = [run_headless(conn, "elbow", "elbow_assist", "CH-1",  # type: ignore[arg-type]
                        {"reps": 1}, seed=3).session_id]
    first = {"wearer": [_estimate("max_torque_positive", 4.0, 0.1),
                        _estimate("passive_stiffness", 2.0, 0.1),
                        _estimate("passive_damping", 0.3, 0.1),
                        _estimate("max_torque_negative", 1.0, None, identifiable=False)],
             "device": [_estimate("friction", 0.5, 0.01)]}
    save_model(conn, "CH-1", "elbow", tuple(own), first)  # type: ignore[arg-type]
    only = changes_since_last_fit(conn, "CH-1", "elbow")  # type: ignore[arg-type]
    assert only is not None and only.old_version is None and only.new_version == 1
    assert all(c.old is None and not c.significant for c in only.changes)
    second = {"wearer": [_estimate("max_torque_positive", 4.5, 0.1),  # 3.5 SE: changed
                         _estimate("passive_stiffness", 2.2, 0.1),  # 1.4 SE: noise
                         _estimate("passive_damping", 0.3, None, identifiable=False),
                         _estimate("max_torque_negative", 2.0, 0.2)],
              "device": [_estimate("friction", 0.5, 0.01), _estimate("backlash", 0.0, 0.001,
                                                                     joint=None)]}
    save_model(conn, "CH-1", "elbow", tuple(own), second)  # type: ignore[arg-type]
    diff = changes_since_last_fit(conn, "CH-1", "elbow")  # type: ignore[arg-type]
    assert diff is not None and (diff.old_version, diff.new_version) == (1, 2)
    by = {c.name: c for c in diff.changes}
    assert [c.name for c in diff.changes] == ["max_torque_positive", "passive_stiffness",
                                              "passive_damping", "max_torque_negative",
                                              "friction", "backlash"]
    strength = by["max_torque_positive"]
    assert strength.old is not None and strength.new is not None
    assert (strength.old.value, strength.old.standard_error) == (4.0, 0.1)
    assert (strength.new.value, strength.new.standard_error) == (4.5, 0.1)
    assert strength.difference == pytest.approx(0.5) and strength.significant
    assert by["passive_stiffness"].difference == pytest.approx(0.2)
    assert not by["passive_stiffness"].significant
    assert by["passive_damping"].difference is None  # no longer determined
    assert by["max_torque_negative"].difference is None  # not determined before
    assert by["friction"].difference == 0 and not by["friction"].significant
    assert by["backlash"].old is None and by["backlash"].side == "device"
    doc = diff.as_dict()
    assert doc["changes"][0]["old"] == {"value": 4.0, "standard_error": 0.1,
                                        "identifiable": True}
    assert doc["changes"][0]["significant"] is True


def test_identify_recovers_the_patient_within_tolerance(recorded: tuple[object, list[int]],
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    """`exotwin identify` on two ordinary minute-long sessions: the elbow flexors'
    maximal torque within 5 %, the passive stiffness within 5 %, the delay within 5 ms,
    the fatigue rate within 30 %, the damping within 25 % (with its caution); the
    extensors' strength, never needed against gravity, and the reflex, not told apart
    from damping at these speeds, are flagged instead of given."""
    import json

    from server.cli import main

    conn, ids = recorded
    before = latest_model(conn, "ID-1", "elbow")  # type: ignore[arg-type]
    db = conn.execute("PRAGMA database_list").fetchone()[2]  # type: ignore[attr-defined]
    assert main(["identify", "ID-1", "--device", "elbow", "--db", db, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    stored = latest_model(conn, "ID-1", "elbow")  # type: ignore[arg-type]
    assert stored is not None and stored.version == (before.version if before else 0) + 1
    assert list(stored.sessions) == ids and doc["version"] == stored.version
    since = doc["changes_since_last_fit"]
    assert since["new_version"] == stored.version
    assert since["old_version"] == (before.version if before else None)
    assert {(c["name"], c["joint"]) for c in since["changes"]} == {
        (x["name"], x["joint"]) for x in doc["wearer"] + doc["device"]}
    e = {(x["name"]): x for x in doc["wearer"]}
    flexion = 70 * 0.125 * 0.5 * 0.8  # N·m: healthy × strength × affected side × flexion
    assert e["max_torque_positive"]["identifiable"]
    assert abs(e["max_torque_positive"]["value"] / flexion - 1) < 0.05
    assert e["passive_stiffness"]["identifiable"]
    assert abs(e["passive_stiffness"]["value"] / 2.0 - 1) < 0.05
    assert e["reaction_delay"]["identifiable"]
    assert abs(e["reaction_delay"]["value"] - 0.1) <= 0.005
    assert e["strength_loss_per_repetition"]["identifiable"]
    assert abs(e["strength_loss_per_repetition"]["value"] / 0.01 - 1) < 0.3
    # the damping within 25 % and within twice its stated error (measured: 0.347 ± 0.067;
    # before the noise's AR(1) coefficient was fitted with the rest, 0.22 ± 0.05)
    damping = e["passive_damping"]
    assert abs(damping["value"] / 0.4 - 1) < 0.25
    assert abs(damping["value"] - 0.4) < 2 * damping["standard_error"]
    assert "15 % low" in damping["note"]
    assert not e["max_torque_negative"]["identifiable"]
    assert "not reached" in e["max_torque_negative"]["note"]
    assert not e["reflex_threshold"]["identifiable"]
    # the device: the injected friction within 2 %
    friction = next(x for x in doc["device"] if x["name"] == "friction")
    gear = load_recording(conn, ids[0]).parameters.gear_ratio  # type: ignore[arg-type]
    assert friction["identifiable"]
    assert abs(friction["value"] / (gear**2 * MOTOR_FRICTION) - 1) < 0.02
    arx = {x["name"]: x for x in doc["device"] if x["name"].startswith("motor_arx")}
    assert set(arx) == {"motor_arx_a", "motor_arx_b"}
    # as the patient loads the drive: said so when determined, flagged with why when not
    assert all(("loaded by the patient" in x["note"]) == x["identifiable"] and x["note"]
               for x in arx.values())
    assert arx["motor_arx_a"]["identifiable"] and -1 < arx["motor_arx_a"]["value"] < 0
    for x in doc["wearer"]:
        if x["identifiable"]:
            assert x["standard_error"] < 0.25 * abs(x["value"]) + 0.2


def test_identify_without_sessions_is_a_one_line_error(
        recorded: tuple[object, list[int]], capsys: pytest.CaptureFixture[str]) -> None:
    from server.cli import main

    conn, _ = recorded
    db = conn.execute("PRAGMA database_list").fetchone()[2]  # type: ignore[attr-defined]
    store.add_patient(conn, "ID-3", body_mass_kg=70, height_m=1.7, sex="male")  # type: ignore[arg-type]
    assert main(["identify", "ID-3", "--device", "elbow", "--db", db]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no completed training session on elbow" in err


def test_a_patient_who_grows_stronger_is_fitted_with_a_negative_strength_loss(
        recorded: tuple[object, list[int]]) -> None:
    """The same patient growing 2 % stronger per repetition (the simulated patient's signed
    fatigue_per_repetition, -0.02), the same two sessions: the fitted strength lost per
    repetition is negative, determined and said so, within 35 % of -0.02 (measured -0.0259
    ± 0.0003: the growth trades against the starting strength, 3.276 for 3.5 N·m, within
    10 %). A fit bounded at >= 0, as before, could only give 0."""
    from sessions.identification.wearer_fit import GROWING, fit_wearer
    from tests.identified_patient import SESSIONS, WEARER

    conn, _ = recorded
    store.add_patient(conn, "GROW-1", body_mass_kg=75, height_m=1.75, sex="male",  # type: ignore[arg-type]
                      affected_side="right")
    growing = WEARER | {"fatigue_per_repetition": -0.02}
    ids = [run_headless(conn, "elbow", "elbow_assist", "GROW-1", settings, seed=seed,  # type: ignore[arg-type]
                        wearer=growing, device_options={"motor_friction": MOTOR_FRICTION}
                        ).session_id for settings, seed in SESSIONS]
    fit = fit_wearer([load_recording(conn, sid) for sid in ids])  # type: ignore[arg-type]
    loss = fit.estimate("strength_loss_per_repetition")
    assert loss.identifiable and loss.value < 0 and loss.note == GROWING
    assert abs(loss.value / -0.02 - 1) < 0.35
    strength = fit.estimate("max_torque_positive", "elbow")
    assert strength.identifiable
    assert abs(strength.value / (70 * 0.125 * 0.5 * 0.8) - 1) < 0.10
