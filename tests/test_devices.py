"""The device-kind registry (fmus/devices.py) is the one source of each kind's facts."""

from __future__ import annotations

import ast
import math
import re
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from fmus.build import C_DIR
from fmus.devices import DEVICES, KINDS, device
from server.protocol import (
    DeviceKind,
    StateBatch,
    decode_state_batch,
    empty_samples,
    encode_state_batch,
    new_opaque_id,
)

REPO = Path(__file__).resolve().parents[1]


def test_names_codes_prefixes_and_models_are_unique() -> None:
    for attribute in ("kind", "wire_code", "id_prefix", "model_name", "label"):
        values = [getattr(d, attribute) for d in DEVICES.values()]
        assert len(set(values)) == len(values), attribute
    assert all(name == d.kind for name, d in DEVICES.items())
    assert KINDS == tuple(DEVICES)
    # a code is one byte on the wire and 0 means "not a state batch"
    assert all(0 < d.wire_code < 256 for d in DEVICES.values())


@pytest.mark.parametrize("kind", KINDS)
def test_wire_code_round_trips_through_the_protocol(kind: str) -> None:
    spec = device(kind)
    code = DeviceKind.parse(kind)
    assert int(code) == spec.wire_code and code.label == kind and code.joints == spec.joints
    assert DeviceKind.parse(spec.wire_code) is code
    samples = empty_samples(kind, 3)
    samples["seq"] = [7, 8, 9]
    batch = decode_state_batch(encode_state_batch(StateBatch(code, samples)))
    assert batch.kind is code and list(batch.samples["seq"]) == [7, 8, 9]
    assert new_opaque_id(spec.id_prefix).startswith(f"{spec.id_prefix}-")


def test_protocol_document_lists_the_registry_codes_and_joints() -> None:
    text = (REPO / "docs" / "device-protocol.md").read_text()
    row = next(line for line in text.splitlines() if "| device kind |" in line)
    listed = {name: int(code) for code, name in re.findall(r"`(\d+)` (\w+)", row)}
    assert listed == {d.kind: d.wire_code for d in DEVICES.values()}
    row = next(line for line in text.splitlines() if "| J, number of joints |" in line)
    counts = {name: int(n) for name, n in re.findall(r"(\w+) (\d+)", row.split("|")[5])}
    assert counts == {d.kind: len(d.joints) for d in DEVICES.values()}
    order = " ".join(text.split("Joints are in the kind's fixed order")[1].split("\n\n")[0].split())
    assert {name: tuple(j.strip() for j in joints.split(","))
            for name, joints in re.findall(r"(\w+) `([^`]+)`", order)} == {
        d.kind: d.joints for d in DEVICES.values()}


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_has_its_model_fmu_and_urdf(kind: str, built_fmus: dict[str, Path]) -> None:
    spec = device(kind)
    p = spec.default_parameters()
    definition = spec.fmu_definition(p)
    assert definition.model_name == spec.model_name
    assert (C_DIR / definition.source_dir / "model.c").is_file()
    md = read_model_description(str(built_fmus[kind]))
    assert md.coSimulation.modelIdentifier == spec.model_name
    names = {v.name for v in md.modelVariables}
    assert {f"{j}_angle" for j in spec.joints} <= names
    rigid = spec.rigid_body(p)  # the URDF, loaded by Pinocchio
    assert [rigid.model.names[i] for i in range(1, rigid.model.njoints)] == list(spec.joints)


@pytest.mark.parametrize("kind", KINDS)
def test_per_joint_facts_have_one_value_per_joint(kind: str) -> None:
    spec = device(kind)
    p, n = spec.default_parameters(), len(spec.joints)
    stops = spec.stops(p)
    assert stops.shape == (n, 2) and np.all(stops[:, 0] < stops[:, 1])
    assert spec.brake_torques(p).shape == (n,) and np.all(spec.brake_torques(p) > 0)
    assert spec.torque_capacity(p).shape == (n,) and np.all(spec.torque_capacity(p) > 0)
    assert spec.viscous_torque(p, np.ones(n)).shape == (n,)
    assert all(len(posture) == n for posture in spec.reference_postures.values())
    assert set(spec.joint_labels) <= set(spec.joints)
    assert spec.exercise_joint is None or spec.exercise_joint in spec.joints
    assert spec.seat_joint is None or spec.seat_joint in spec.joints
    assert spec.flexion_sign in (-1.0, 1.0)
    q = np.array(spec.reference_postures[next(iter(spec.reference_postures))])
    assert len(spec.link_angles(q)) == n
    assert spec.joint_inertia(p).shape == (n,) and np.all(spec.joint_inertia(p) > 0)
    assert len(spec.wearer_sides("left")) == n


@pytest.mark.parametrize("kind", KINDS)
def test_drive_inputs_fill_the_plant_fmus_inputs(kind: str, built_fmus: dict[str, Path]) -> None:
    """The plant's drive (what the shadow twin feeds its plant FMU) names the FMU's inputs,
    and spreads each joint's command over its actuators without changing the total."""
    spec = device(kind)
    inputs = {v.name for v in read_model_description(str(built_fmus[kind])).modelVariables
              if v.causality == "input"}
    assert set(spec.plant_inputs) == inputs
    n = len(spec.joints)
    out = np.full(len(spec.plant_inputs), np.nan)
    command, human = np.arange(1.0, n + 1), -np.arange(1.0, n + 1)
    spec.drive_inputs(command, human, 0.5, out)
    names = list(spec.plant_inputs)
    assert out[names.index("brake")] == 0.5 and np.isfinite(out).all()
    assert out.sum() == pytest.approx(command.sum() + human.sum() + 0.5)




def _kind_comparisons(source: str, name: str) -> list[str]:
    """`x == "elbow"`, `x in ("elbow", …)`, `x != "elbow"` where a side names a kind, and
    literal collections that name two kinds or more (a restated list of the kinds)."""
    found = []
    for node in ast.walk(ast.parse(source, name)):
        items = (node.keys if isinstance(node, ast.Dict)
                 else node.elts if isinstance(node, ast.Tuple | ast.List | ast.Set) else [])
        if sum(isinstance(v, ast.Constant) and v.value in KINDS for v in items) >= 2:
            found.append(f"{name}:{node.lineno}: {ast.unparse(node)[:80]}")
        if not isinstance(node, ast.Compare):
            continue
        for side in (node.left, *node.comparators):
            values = side.elts if isinstance(side, ast.Tuple | ast.List | ast.Set) else [side]
            if any(isinstance(v, ast.Constant) and v.value in KINDS for v in values):
                found.append(f"{name}:{node.lineno}: {ast.unparse(node)}")
                break
    return found


def test_no_code_compares_kind_names() -> None:
    """Per-kind behaviour is data on the registry entry, not a comparison with a kind name."""
    sources = [p for folder in ("fmus", "server", "sessions", "twin")
               for p in sorted((REPO / folder).rglob("*.py"))]
    assert len(sources) > 30  # the walk found the code
    found = []
    for path in sources:
        name = str(path.relative_to(REPO))
        found += _kind_comparisons(path.read_text(), name)
    assert found == []


def test_the_check_sees_a_comparison() -> None:
    probe = 'def f(kind):\n    return kind == "elbow" or kind in ("x", "knee_ankle")\n'
    assert len(_kind_comparisons(probe, "probe.py")) == 2
    assert _kind_comparisons('kind == "hip" or name == "elbow_assist"', "probe.py") == []
    assert len(_kind_comparisons('LABELS = {"elbow": 1, "knee_ankle": 2}', "probe.py")) == 1
    assert _kind_comparisons('GAIN = {"elbow": 1.0, "knee": 2.0}', "probe.py") == []


@pytest.mark.parametrize("kind", KINDS)
def test_link_angles_and_joint_convention_agree_with_the_urdf(kind: str) -> None:
    """The drawing's link angles (from telemetry angles) are the URDF's forward kinematics
    at the joint values the convention gives: the console and the model see one pose."""
    import pinocchio as pin

    spec = device(kind)
    rigid = spec.rigid_body(spec.default_parameters())
    rng = np.random.default_rng(3)
    for _ in range(5):
        angles = rng.uniform(0.2, 1.4, len(spec.joints))
        q = spec.to_rigid(angles, np.zeros_like(angles), np.zeros_like(angles))[0]
        pin.forwardKinematics(rigid.model, rigid.data, q)
        world = [math.atan2(rigid.data.oMi[i].rotation[2, 0], rigid.data.oMi[i].rotation[0, 0])
                 for i in range(1, rigid.model.njoints)]
        drawn = spec.link_angles(angles)
        np.testing.assert_allclose(np.angle(np.exp(1j * (drawn - world))), 0.0, atol=1e-12)
