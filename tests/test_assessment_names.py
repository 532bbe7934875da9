"""Every stored result and session metric reads by its human name and unit, in English
(the report, the console) and in Spanish (the console), not by its stored key."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sessions.assessments import result_text
from twin import i18n
from twin.assessments_panel import result_label

REPLAY = Path(__file__).with_name("replay")
# every golden session: the assessments and the training protocols
GOLDENS = sorted(path.stem for path in REPLAY.glob("*.json"))


def _golden_metrics(protocol: str) -> list[str]:
    return sorted(json.loads((REPLAY / f"{protocol}.json").read_text())["metrics"])


@pytest.mark.parametrize("protocol", GOLDENS)
def test_every_result_a_golden_session_stores_has_a_name_in_both_languages(protocol):
    for name in _golden_metrics(protocol):
        parts = result_text.result_name(name, protocol)
        assert parts is not None, name
        english, spanish = (result_label(name, protocol, lang) for lang in ("en", "es"))
        assert english != name and spanish != name and english != spanish, name
        assert "_" not in english + spanish, (english, spanish)


def test_every_quantity_has_its_spanish_name_once():
    assert not set(i18n.RESULT_NAMES_ES) & set(i18n.METRIC_NAMES_ES)
    spanish = i18n.RESULT_NAMES_ES | i18n.METRIC_NAMES_ES
    assert set(result_text.QUANTITIES) <= set(spanish)
    assert all(spanish[q] for q in result_text.QUANTITIES)


@pytest.mark.parametrize(("name", "protocol", "english", "spanish"), [
    ("peak_torque_flexion_90_elbow", "isometric_strength",
     "Peak torque, flexion at 90°, elbow", "Par máximo, flexión a 90°, codo"),
    ("peak_torque_flexion_60_elbow", "isokinetic_test",
     "Peak torque, flexion at 60 °/s, elbow", "Par máximo, flexión a 60 °/s, codo"),
    ("trials_not_held_extension_80_knee", "isometric_strength",
     "Contractions not counted, extension at 80°, knee",
     "Contracciones no contadas, extensión a 80°, rodilla"),
    ("flexion_extension_ratio_60_elbow", "isokinetic_test",
     "Flexion/extension ratio of the peaks (agonist/antagonist), at 60 °/s, elbow",
     "Razón flexión/extensión de los máximos (agonista/antagonista), a 60 °/s, codo"),
    ("catch_angle_fast_elbow", "passive_stiffness", "Catch angle, fast stretch, elbow",
     "Ángulo de enganche, estiramiento rápido, codo"),
    ("catch_angle_elbow", "passive_stiffness", "Catch angle, elbow",
     "Ángulo de enganche, codo"),
    ("passive_rom_knee", "range_of_motion", "Passive range of motion, knee",
     "Rango de movimiento pasivo, rodilla"),
    ("duration", "cpm", "Duration", "Duración"),
])
def test_a_result_s_name_is_made_of_its_parts(name, protocol, english, spanish):
    assert result_text.result_label(name, protocol) == english
    assert result_label(name, protocol, "en") == english
    assert result_label(name, protocol, "es") == spanish


@pytest.mark.parametrize(("name", "value", "unit", "shown"), [
    ("peak_torque_flexion_90_elbow", 2.8, "N.m", "2.8 N·m"),
    ("peak_torque_per_kg_extension_60_knee", 1.875, "N.m/kg", "1.875 N·m/kg"),
    ("cv_peak_torque_flexion_90_elbow", 0.042, "1", "4.2 %"),
    ("effort_share_elbow", 0.5, "1", "50 %"),
    ("angle_of_peak_flexion_60_elbow", 95.0, "deg", "95°"),
    ("reflex_threshold_velocity_elbow", 40.0, "deg/s", "40 °/s"),
    ("passive_damping_elbow", 0.2, "N.m.s/rad", "0.2 N·m·s/rad"),
    ("trials_flexion_90_elbow", 3.0, "1", "3"),
    ("at_least_peak_torque_flexion_90_elbow", 3.86, "N.m", "at least 3.86 N·m (device limit)"),
])
def test_a_result_s_value_reads_in_its_display_unit(name, value, unit, shown):
    assert result_text.result_text(name, value, unit) == shown


def test_a_name_of_no_known_quantity_stays_as_stored():
    assert result_text.result_name("spasms_elbow") is None
    assert result_text.result_label("spasms_elbow") == "spasms_elbow"
    assert result_label("spasms_elbow", "cpm", "es") == "spasms_elbow"
    assert result_text.result_text("spasms_elbow", 2.0, "1") == "2"
