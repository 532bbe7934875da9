"""The normative data file and the comparison with it."""

from __future__ import annotations

import pytest

from sessions.assessments import norms
from sessions.protocols import PROTOCOLS


def test_every_norm_cites_its_source_and_is_well_formed():
    table = norms._table()
    assert table["norms"]
    for norm in table["norms"]:
        source = table["sources"][norm["source"]]
        assert source["citation"] and source["doi"] and source["population"]
        assert norm["protocol"] in PROTOCOLS
        assert norm["sex"] in ("male", "female")
        assert norm["mean"] > 0 and norm["sd"] > 0 and norm["age_min"] < norm["age_max"]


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
