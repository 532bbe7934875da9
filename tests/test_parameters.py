"""One parameter set per device: patient scaling, URDFs, the CLI's views."""

from __future__ import annotations

import json

import pytest

from fmus import anthropometry, elbow, knee_ankle, sit_to_stand
from fmus.anthropometry import Patient
from fmus.devices import DEVICES
from fmus.variables import check_parameters
from tests.cli_support import exotwin

# Table VI.1 of the sit-to-stand thesis: segment masses of a 70 kg patient (kg).
TABLE_VI_1 = {"head": 4.858, "trunk": 30.422, "upper_arm": 1.897, "forearm": 1.134,
              "hand": 0.427, "thigh": 9.919, "shank": 3.031, "foot": 0.959}


def test_a_70_kg_patient_has_the_theses_segment_masses():
    patient = Patient(body_mass=70.0, height=1.75, sex="male")
    for name, mass in TABLE_VI_1.items():
        assert round(anthropometry.segment(patient, name).mass, 3) == mass, name


def test_sit_to_stand_seed_defaults_are_the_theses_patient():
    p = sit_to_stand.default_parameters()
    assert p.shank_mass == pytest.approx(2 * 3.031, abs=5e-4)
    assert p.thigh_mass == pytest.approx(2 * 9.919, abs=5e-4)
    assert p.hat_mass == pytest.approx(4.858 + 30.422 + 2 * (1.897 + 1.134 + 0.427), abs=2e-3)
    assert sit_to_stand.for_patient(Patient(70.0, 1.75)) == p


def test_patient_scaling_changes_segments_in_proportion():
    small, tall = Patient(50.0, 1.55), Patient(95.0, 1.95)
    for kind, d in DEVICES.items():
        ps, pt = d.for_patient(small), d.for_patient(tall)
        check_parameters(ps)
        check_parameters(pt)
        assert d.urdf(ps) != d.urdf(pt), kind
    a, b = knee_ankle.for_patient(small), knee_ankle.for_patient(tall)
    assert b.shank_length / a.shank_length == pytest.approx(1.95 / 1.55)
    assert b.thigh_mass / a.thigh_mass == pytest.approx(95 / 50)


@pytest.mark.parametrize("bad", [dict(body_mass=10.0), dict(height=3.0), dict(sex="x")])
def test_impossible_patients_are_refused(bad):
    with pytest.raises(ValueError):
        Patient(**bad)


def test_pinocchio_loads_every_urdf_with_the_right_joints():
    for kind, d in DEVICES.items():
        rigid = d.rigid_body(d.default_parameters())
        assert rigid.model.nq == len(d.joints), kind
        assert [rigid.model.names[i] for i in range(1, rigid.model.njoints)] == list(d.joints)


def test_fmu_start_values_are_the_parameter_set():
    for d in DEVICES.values():
        p = d.default_parameters()
        definition = d.fmu_definition(p)
        starts = {v.name: v.start for v in definition.variables if v.causality == "parameter"}
        for name, value in starts.items():
            assert getattr(p, name) == value


def test_cli_model_prints_parameters_urdf_and_gravity(tmp_path):
    out = exotwin("model", "sit_to_stand", "--patient-mass", "70", "--patient-height", "1.75",
                   "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["parameters"]["thigh_mass"] == pytest.approx(19.838, abs=1e-3)
    assert report["urdf"].endswith(".urdf")
    with open(report["urdf"]) as f:
        assert "<robot" in f.read()
    assert set(report["gravity_torques"]) == set(sit_to_stand.REFERENCE_POSTURES)
    standing = report["gravity_torques"]["standing"]
    assert max(abs(t) for t in standing) < 1e-9  # upright: gravity has no lever


def test_cli_fmus_list_json(built_fmus):
    out = exotwin("fmus", "list", "--json")
    assert out.returncode == 0, out.stderr
    listing = {item["name"]: item for item in json.loads(out.stdout)}
    assert set(listing) == {"KneeAnkleSEA", "SitToStand", "ElbowAssist"}
    assert all(item["fmi_version"] == "3.0" for item in listing.values())
    names = {v["name"] for v in listing["ElbowAssist"]["variables"]}
    assert {"armature_voltage", "elbow_angle", "load_mass"} <= names


@pytest.mark.parametrize("args", [["model", "hovercraft"], ["model", "elbow", "--patient-mass",
                                                            "5"]])
def test_cli_errors_are_one_line_with_exit_code_2(args):
    out = exotwin(*args)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "error" in out.stderr


def test_elbow_parameters_name_where_they_come_from():
    # the chosen M and L must give the paper's R = 0.0563 to its three digits
    assert round(elbow.discretize(elbow.default_parameters())[2], 4) == 0.0563
