"""The normative data file and the comparison with it."""

from __future__ import annotations

import pytest

from sessions import store
from sessions.assessments import norms
from sessions.protocols import PROTOCOLS


def test_every_norm_cites_its_source_and_is_well_formed():
    table = norms._table()
    assert table["norms"]
    for norm in table["norms"]:
        source = table["sources"][norm["source"]]
        assert source["citation"] and (source.get("doi") or source.get("url"))
        assert source["population"] and source["test"]
        assert norm["protocol"] in PROTOCOLS
        assert norm["sex"] in ("male", "female")
        assert norm["mean"] > 0 and norm["age_min"] < norm["age_max"]
        assert norm["sd"] is None or norm["sd"] > 0
        assert sum(k in norm for k in ("angle_deg", "speed_dps")) == 1
        names = {s.name: s for s in PROTOCOLS[norm["protocol"]].PARAMETERS}
        for name, value in norm.get("settings", {}).items():
            assert names[name].parse(value) == value  # a setting the protocol takes


def test_a_result_is_compared_with_the_norm_of_its_sex_joint_direction_and_angle():
    results = {"peak_torque_per_kg_extension_80_knee": 1.10,  # half the women's 2.20
               "peak_torque_per_kg_extension_80_ankle": 1.0,  # no norm for the ankle
               "peak_torque_per_kg_extension_40_knee": 1.0,  # nor at 40°
               "peak_torque_extension_80_knee": 77.0}  # nor for the torque in N·m
    (female,) = norms.compare_to_norms("isometric_strength", results, "female")
    assert female.name == "peak_torque_per_kg_extension_80_knee"
    assert female.percent_of_norm == pytest.approx(50.0)
    assert female.z_score == pytest.approx((1.10 - 2.20) / 0.51)
    assert "doi:10.1016/j.asmr.2023.100861" in female.citation
    assert female.band == "female, 18–41 years"
    (male,) = norms.compare_to_norms("isometric_strength", results, "male")
    assert male.percent_of_norm == pytest.approx(100 * 1.10 / 2.74)
    assert norms.compare_to_norms("range_of_motion", results, "female") == []


def test_an_isokinetic_result_is_compared_at_its_speed_and_contraction_only():
    """The knee's concentric peak torque per kg at 60°/s (Kang 1986, which gives no SD):
    not at 90°/s, not for an eccentric test."""
    results = {"peak_torque_per_kg_extension_60_knee": 1.254,  # half the men's 2.508
               "peak_torque_per_kg_extension_90_knee": 1.0}
    (male,) = norms.compare_to_norms("isokinetic_test", results, "male",
                                     {"contraction": "concentric"})
    assert male.name == "peak_torque_per_kg_extension_60_knee"
    assert male.percent_of_norm == pytest.approx(50.0)
    assert male.sd is None and male.z_score is None
    assert "e-arm.org" in male.citation and male.band == "male, 21–28 years"
    assert norms.compare_to_norms("isokinetic_test", results, "male",
                                  {"contraction": "eccentric"}) == []


def _knee_test(conn, code: str, results: dict) -> store.Session:
    """A stored concentric isokinetic knee test of a man with these results."""
    store.add_patient(conn, code, body_mass_kg=80.0, height_m=1.80, sex="male")
    store.register_device(conn, "sim-knee", "knee_ankle", simulated=True)
    session = store.start_session(conn, code, "sim-knee", "isokinetic_test", seed=1,
                                  control_rate_hz=1000.0, category="assessment",
                                  parameters={"contraction": "concentric"})
    store.record_metrics(conn, session.id, results)
    return store.end_session(conn, session.id, reason="all repetitions done")


def test_the_console_shows_a_stored_result_as_percent_of_its_norm(tmp_path):
    from twin.assessments_panel import results_markdown

    conn = store.open_store(tmp_path / "clinic.sqlite")
    ended = _knee_test(conn, "N-1", {"peak_torque_per_kg_extension_60_knee": (1.875, "N.m/kg"),
                                     "peak_torque_per_kg_extension_90_knee": (1.5, "N.m/kg")})
    text = results_markdown(conn, ended, "male")
    assert ("| Peak torque per kg of body mass, extension at 60 °/s, knee | 1.875 N·m/kg | "
            "75 % (male, 21–28 years) |") in text
    assert ("| Peak torque per kg of body mass, extension at 90 °/s, knee | 1.5 N·m/kg |  |"
            in text)  # no norm
    # in Spanish: the result's name, and who the norm is for
    text = results_markdown(conn, ended, "male", "es")
    assert ("| Par máximo por kg de masa corporal, extensión a 60 °/s, rodilla | 1.875 N·m/kg "
            "| 75 % (masculino, 21–28 años) |") in text
    assert "peak_torque" not in text and "years" not in text


def test_exotwin_history_shows_each_assessment_s_percent_of_norm(tmp_path):
    """A stored concentric knee test at 60°/s of a man: `exotwin history` gives its peak
    torque per kg as % of Kang 1986's norm, by name in the text and in full in --json."""
    import json

    from tests.cli_support import exotwin

    db = tmp_path / "clinic.sqlite"
    conn = store.open_store(db)
    _knee_test(conn, "N-2", {"peak_torque_per_kg_extension_60_knee": (1.254, "N.m/kg")})
    conn.close()
    text = exotwin("history", "N-2", db=db).stdout
    assert ("Peak torque per kg of body mass, extension at 60 °/s, knee: 50 % of the norm "
            "(male, 21–28 years)") in text
    doc = json.loads(exotwin("history", "N-2", "--json", db=db).stdout)
    (norm,) = doc["assessments"]["sessions"][0]["norms"]
    assert norm["result"] == "peak_torque_per_kg_extension_60_knee"
    assert norm["percent_of_norm"] == pytest.approx(50.0, abs=0.01)
    assert norm["sd"] is None and "Kang SY" in norm["citation"]
