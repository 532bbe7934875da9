"""The plant FMUs against Pinocchio, the papers' closed forms and FMI itself."""

from __future__ import annotations

import ctypes
import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import (
    FMU3Slave,
    fmi3Boolean,
    fmi3Byte,
    fmi3Error,
    fmi3Float64,
    fmi3FMUState,
    fmi3IntermediateUpdateCallback,
    fmi3LogMessageCallback,
    fmi3OK,
    fmi3ValueReference,
)
from fmpy.validation import validate_fmu

from fmus import elbow, knee_ankle, sit_to_stand
from fmus.anthropometry import Patient
from fmus.build import fmu_path
from fmus.devices import DEVICES, device
from sessions.plant import Plant, PlantError
from tests.fmu_helpers import NamedFmu

KINDS = list(DEVICES)
N_RANDOM = 120


@pytest.mark.parametrize("kind", KINDS)
def test_validate_fmu_finds_no_problem(built_fmus, kind):
    assert validate_fmu(str(built_fmus[kind])) == []


@pytest.mark.parametrize("kind", KINDS)
def test_runs_alone_under_simulate_fmu(built_fmus, kind):
    result = simulate_fmu(str(built_fmus[kind]), stop_time=0.5, output_interval=0.01)
    assert len(result) == 51
    for name in result.dtype.names:
        assert np.all(np.isfinite(result[name])), name


def test_declared_units_are_si(built_fmus):
    for kind in KINDS:
        fmu = NamedFmu(built_fmus[kind])
        for v in fmu.md.modelVariables:
            dimensionless = ("seated", "brake")
            if v.causality in ("input", "output") and v.name not in dimensionless:
                assert v.unit, f"{kind}.{v.name} has no unit"
        assert {u.name for u in fmu.md.unitDefinitions} >= {"s", "rad"}


# ---------------------------------------------------------------- Pinocchio


def _relative_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1.0)))


def test_knee_ankle_accelerations_equal_aba(built_fmus):
    p = knee_ankle.default_parameters()
    rigid = DEVICES["knee_ankle"].rigid_body(p)
    fmu = NamedFmu(built_fmus["knee_ankle"])
    rng = np.random.default_rng(1)
    worst = 0.0
    for i in range(N_RANDOM):
        th = rng.uniform(0.8, 1.55, 2)
        w = rng.uniform(-1.5, 1.5, 2)
        fm = rng.uniform(-40, 40, 2)
        th_h = rng.uniform(-80, 80, 2)
        fmu.start(
            ankle_angle_start=th[0],
            knee_angle_start=th[1],
            ankle_velocity_start=w[0],
            knee_velocity_start=w[1],
            ankle_motor_force=fm[0],
            knee_motor_force=fm[1],
            human_ankle_torque=th_h[0],
            human_knee_torque=th_h[1],
            sea_quasi_steady=float(i % 2),
        )
        q1, flex, v1, v2, t_ankle, t_knee, a1, a2 = fmu.get(
            "ankle_angle",
            "knee_flexion",
            "ankle_velocity",
            "knee_velocity",
            "ankle_device_torque",
            "knee_device_torque",
            "ankle_acceleration",
            "knee_flexion_acceleration",
        )
        assert q1 == pytest.approx(th[0]) and flex == pytest.approx(math.pi - th[0] - th[1])
        q = np.array([q1, flex])
        v = np.array([v1, -v1 - v2])
        tau = np.array([t_ankle + th_h[0], -(t_knee + th_h[1])])
        worst = max(worst, _relative_error(np.array([a1, a2]), rigid.accelerations(q, v, tau)))
    assert worst < 1e-6


def test_sit_to_stand_accelerations_equal_aba(built_fmus):
    p = sit_to_stand.default_parameters()
    rigid = DEVICES["sit_to_stand"].rigid_body(p)
    fmu = NamedFmu(built_fmus["sit_to_stand"])
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(N_RANDOM):
        q = rng.uniform([1.0, 0.1, 0.1], [1.9, 2.0, 2.0])
        v = rng.uniform(-2, 2, 3)
        cmd = rng.uniform(-50, 50, 6)
        human = rng.uniform(-100, 100, 3)
        values = dict(
            chair_height=0.0,
            ankle_angle_start=q[0],
            knee_angle_start=q[1],
            hip_angle_start=q[2],
            ankle_velocity_start=v[0],
            knee_velocity_start=v[1],
            hip_velocity_start=v[2],
            human_ankle_torque=human[0],
            human_knee_torque=human[1],
            human_hip_torque=human[2],
        )
        names = [f"{j}_torque_{s}" for j in sit_to_stand.JOINTS for s in sit_to_stand.SIDES]
        values.update(zip(names, cmd, strict=True))
        fmu.start(**values)
        out = fmu.get(
            "ankle_acceleration",
            "knee_acceleration",
            "hip_acceleration",
            "ankle_device_torque",
            "knee_device_torque",
            "hip_device_torque",
            "seat_reaction",
        )
        assert out[6] == 0.0
        tau = np.array(out[3:6]) + human
        worst = max(worst, _relative_error(np.array(out[:3]), rigid.accelerations(q, v, tau)))
    assert worst < 1e-6


def test_elbow_accelerations_equal_aba_with_rotor_armature(built_fmus):
    p = elbow.for_patient(Patient(body_mass=80, height=1.8))
    rigid = DEVICES["elbow"].rigid_body(p)
    fmu = NamedFmu(built_fmus["elbow"])
    rng = np.random.default_rng(3)
    params = {k: v for k, v in p.__dict__.items() if k.startswith("forearm_")}
    worst = 0.0
    for _ in range(N_RANDOM):
        theta, omega = rng.uniform(0.1, 2.5), rng.uniform(-2, 2)
        volts, human = rng.uniform(-40, 40), rng.uniform(-5, 5)
        fmu.start(
            angle_start=theta,
            velocity_start=omega,
            armature_voltage=volts,
            human_torque=human,
            **params,
        )
        accel, motor = fmu.get("elbow_acceleration", "motor_torque")
        friction = p.gear_ratio**2 * p.motor_friction * omega
        tau = np.array([motor - friction + human])
        expected = rigid.accelerations(np.array([theta]), np.array([omega]), tau)
        worst = max(worst, _relative_error(np.array([accel]), expected))
    assert worst < 1e-6


# ---------------------------------------------------------------- closed forms


def test_knee_ankle_gravity_equals_paper_eq_19_20():
    """The paper's G has point masses at l/2; with that geometry Pinocchio agrees."""
    p0 = knee_ankle.default_parameters()
    p = knee_ankle.KneeAnkleParameters(
        shank_com=p0.shank_length / 2,
        thigh_com=p0.thigh_length / 2,
        shank_inertia=0.0,
        thigh_inertia=0.0,
    )
    rigid = DEVICES["knee_ankle"].rigid_body(p)
    m1, m2, mm, g, l1, l2 = (
        p.shank_mass,
        p.thigh_mass,
        p.load_mass,
        p.gravity,
        p.shank_length,
        p.thigh_length,
    )
    for th1, th2 in np.random.default_rng(4).uniform(0.785, 1.57, (50, 2)):
        c1, c2 = math.cos(th1), math.cos(th2)
        g1 = (
            0.5 * m1 * g * l1 * c1
            + m2 * g * (l1 * c1 - 0.5 * l2 * c2)
            + mm * g * (l1 * c1 - l2 * c2)
        )
        g2 = 0.5 * m2 * g * l2 * c2 + mm * g * l2 * c2
        pin_g = rigid.gravity_torques(np.array(knee_ankle.to_joint(th1, th2)))
        # the knee's joint coordinate is flexion; the paper's g2 is an extension torque
        assert pin_g == pytest.approx([g1, -g2], rel=1e-12, abs=1e-9)
        assert knee_ankle.gravity_closed_form(p, th1, th2) == pytest.approx([g1, g2], rel=1e-12)


def test_sit_to_stand_gravity_equals_thesis_eq_4_38_to_4_40():
    p = sit_to_stand.SitToStandParameters(shank_inertia=0.0, thigh_inertia=0.0, hat_inertia=0.0)
    rigid = DEVICES["sit_to_stand"].rigid_body(p)
    for q in np.random.default_rng(5).uniform([1.0, 0.0, 0.0], [1.9, 1.6, 1.9], (50, 3)):
        assert rigid.gravity_torques(q) == pytest.approx(
            sit_to_stand.gravity_closed_form(p, q), rel=1e-10, abs=1e-9
        )


def test_elbow_gravity_is_m_l_g_cos_theta():
    p = elbow.default_parameters()
    rigid = DEVICES["elbow"].rigid_body(p)
    for theta in np.linspace(0, 2.6, 14):
        expected = p.load_mass * p.bar_length * p.gravity * math.cos(theta)
        assert rigid.gravity_torques(np.array([theta]))[0] == pytest.approx(expected, abs=1e-12)


# ---------------------------------------------------------------- energy


# Each chain starts off its hanging equilibrium, so it swings for 10 s
# without reaching the (widened) stops, which are plastic and would dissipate.
ENERGY_CASES = {
    "knee_ankle": dict(
        ankle_angle_start=-1.2,
        knee_angle_start=math.pi + 1.2 - 0.5,
        ankle_motor_damping=0.0,
        knee_motor_damping=0.0,
        ankle_min=-10.0,
        ankle_max=10.0,
        knee_flexion_min=-10.0,
        knee_flexion_max=10.0,
    ),
    "sit_to_stand": dict(
        chair_height=0.0,
        ankle_angle_start=-1.0,
        knee_angle_start=0.4,
        hip_angle_start=-0.3,
        ankle_min=-10.0,
        ankle_max=10.0,
        knee_min=-10.0,
        knee_max=10.0,
        hip_min=-10.0,
        hip_max=10.0,
    ),
    "elbow": dict(
        armature_resistance=1e15,
        angle_start=-1.0,
        velocity_start=2.0,
        angle_min=-10.0,
        angle_max=10.0,
    ),
}


@pytest.mark.parametrize("kind", KINDS)
def test_energy_is_conserved_without_damping_or_actuation(built_fmus, kind):
    fmu = NamedFmu(built_fmus[kind])
    fmu.start(**ENERGY_CASES[kind])
    e0 = fmu.get("energy")[0]
    scale = abs(e0)
    worst, moved = 0.0, 0.0
    for _ in range(1000):  # 10 s at 10 ms
        fmu.step(0.01)
        e = fmu.get("energy")[0]
        worst = max(worst, abs(e - e0))
    angle = {"knee_ankle": "ankle_angle", "sit_to_stand": "ankle_angle", "elbow": "elbow_angle"}[
        kind
    ]
    moved = abs(
        fmu.get(angle)[0]
        - ENERGY_CASES[kind][next(k for k in ENERGY_CASES[kind] if k.endswith("angle_start"))]
    )
    assert moved > 0.1, "the test must exercise real motion"
    assert worst / scale < 1e-6


# ---------------------------------------------------------------- elbow identification


def test_elbow_zoh_reproduces_the_papers_identification():
    a, b, big_r = elbow.discretize(elbow.default_parameters())
    assert f"{a:.6g}" == f"{elbow.IDENTIFIED_A:.6g}"
    assert f"{b:.7g}" == f"{elbow.IDENTIFIED_B:.7g}"
    assert f"{big_r:.3g}" == f"{elbow.PAPER_R:.3g}"


def test_elbow_fmu_sampled_at_62_5_ms_is_the_identified_arx_model(built_fmus):
    """Drive the FMU (gravity off) with ZOH voltage steps; the sampled motor
    speed must obey ω(k) = −a ω(k−1) + b u(k−1) with the paper's a, b."""
    fmu = NamedFmu(built_fmus["elbow"])
    fmu.start(gravity=0.0, angle_start=1.0, angle_min=-3.2, angle_max=3.2)
    rng = np.random.default_rng(6)
    u = rng.choice([-3.0, 3.0], size=40)
    w = [fmu.get("motor_speed")[0]]
    for volts in u:
        fmu.set(armature_voltage=volts)
        fmu.step(elbow.IDENTIFICATION_STEP)
        w.append(fmu.get("motor_speed")[0])
    w = np.array(w)
    phi = np.column_stack([-w[:-1], u])
    a, b = np.linalg.lstsq(phi, w[1:], rcond=None)[0]
    assert a == pytest.approx(elbow.IDENTIFIED_A, abs=1e-6)
    assert b == pytest.approx(elbow.IDENTIFIED_B, abs=1e-6)


# ---------------------------------------------------------------- SEA


def test_sea_force_converges_to_quasi_steady_root(built_fmus):
    """With the leg free (no gravity), a constant motor force accelerates it;
    once the fast mode has died out f_a = f_m m_l / (m_l + m_m), m_l being
    the load mass the spring sees (the leg's inertia through the lever)."""
    p = knee_ankle.default_parameters()
    fmu = NamedFmu(built_fmus["knee_ankle"])
    fmu.start(
        gravity=0.0,
        ankle_angle_start=1.2,
        knee_angle_start=1.2,
        ankle_motor_force=30.0,
        ankle_motor_damping=0.5,
    )
    rigid = DEVICES["knee_ankle"].rigid_body(p)
    for _ in range(300):
        fmu.step(0.001)
    q1, flex, fa = fmu.get("ankle_angle", "knee_flexion", "ankle_actuator_force")
    minv = np.linalg.inv(rigid.mass_matrix(np.array([q1, flex])))
    m_load = 1.0 / (p.ankle_lever**2 * minv[0, 0])
    expected = 30.0 * m_load / (m_load + p.ankle_motor_mass)
    assert fa == pytest.approx(expected, rel=2e-3)
    assert abs(fa - 30.0) > 0  # the ratio is < 1, not the motor force itself


def _slow_exercise(fmu: NamedFmu, quasi: float, rigid, period: float = 8.0) -> np.ndarray:
    """The paper's slow flexion-extension (Fig. 8): θ_d(t) swings between
    0.785 and 1.57 rad. The patient holds gravity and tracks θ_d with the
    paper's PD gains as muscle torque, while both SEAs push with a smooth
    force inside their limits, so the comparison is on the actuator
    dynamics, not on which saturated bang-bang sequence each mode falls into."""
    fmu.start(sea_quasi_steady=quasi, ankle_angle_start=1.57, knee_angle_start=1.57)
    h, angles = 0.001, []
    for k in range(int(period / h)):
        t = k * h
        phase = 2 * math.pi * t / period
        target = 1.1775 + 0.3925 * math.cos(phase)
        th1, th2, w1, w2 = fmu.get("ankle_angle", "knee_angle", "ankle_velocity",
                                   "knee_velocity")
        g = rigid.gravity_torques(np.array(knee_ankle.to_joint(th1, th2)))
        fmu.set(ankle_motor_force=40.0 * math.sin(phase), knee_motor_force=50.0 * math.sin(phase),
                human_ankle_torque=g[0] + 502 * (target - th1) - 41 * w1,
                human_knee_torque=-g[1] + 495 * (target - th2) - 38 * w2)
        fmu.step(h)
        angles.append((th1, th2))
    return np.array(angles)


def test_sea_modes_agree_on_the_papers_slow_exercise(built_fmus):
    rigid = DEVICES["knee_ankle"].rigid_body(knee_ankle.default_parameters())
    fmu = NamedFmu(built_fmus["knee_ankle"])
    full = _slow_exercise(fmu, 0.0, rigid)
    quasi = _slow_exercise(fmu, 1.0, rigid)
    span = full.max(axis=0) - full.min(axis=0)
    assert np.all(span > 0.3), "the leg must really move over the range"
    assert np.max(np.abs(full - quasi) / span) < 0.01


# ---------------------------------------------------------------- FMI behaviour


@pytest.mark.parametrize("kind", KINDS)
def test_state_restore_and_serialization_continue_bit_identically(built_fmus, kind):
    fmu = NamedFmu(built_fmus[kind])
    first_input = {
        "knee_ankle": "ankle_motor_force",
        "sit_to_stand": "knee_torque_left",
        "elbow": "armature_voltage",
    }[kind]
    outputs = [v.name for v in fmu.md.modelVariables if v.causality == "output"]
    fmu.start(**{first_input: 5.0})
    for _ in range(200):
        fmu.step(0.001)
    state = fmu.fmu.getFMUState()
    blob = fmu.fmu.serializeFMUState(state)

    def run() -> list[list[float]]:
        rows = []
        for k in range(300):
            fmu.set(**{first_input: 5.0 + 3.0 * math.sin(k / 20)})
            fmu.step(0.001)
            rows.append(fmu.get(*outputs))
        return rows

    steps = fmu.steps
    reference = run()
    fmu.fmu.setFMUState(state)
    fmu.steps = steps
    assert run() == reference
    restored = fmu.fmu.deserializeFMUState(blob)
    fmu.fmu.setFMUState(restored)
    fmu.steps = steps
    assert run() == reference
    fmu.fmu.freeFMUState(state)
    fmu.fmu.freeFMUState(restored)


@pytest.mark.parametrize("kind", KINDS)
def test_reset_starts_over_identically(built_fmus, kind):
    fmu = NamedFmu(built_fmus[kind])
    outputs = [v.name for v in fmu.md.modelVariables if v.causality == "output"]
    runs = []
    for _ in range(2):
        fmu.start()
        for _ in range(100):
            fmu.step(0.001)
        runs.append(fmu.get(*outputs))
    assert runs[0] == runs[1]


@pytest.mark.parametrize("kind", KINDS)
def test_nan_and_out_of_range_inputs_are_refused(built_fmus, kind):
    fmu = NamedFmu(built_fmus[kind])
    fmu.start()
    inputs = [v for v in fmu.md.modelVariables if v.causality == "input"]
    for v in inputs:
        before = fmu.get(v.name)[0]
        for bad in (float("nan"), float("inf"), float(v.max) * 2 + 1, float(v.min) * 2 - 1):
            with pytest.raises(FMICallException):
                fmu.set(**{v.name: bad})
            assert fmu.get(v.name)[0] == before
    assert any("refused" in m and inputs[0].name in m for m in fmu.messages)
    fixed = next(v for v in fmu.md.modelVariables if v.variability == "fixed")
    with pytest.raises(FMICallException):
        fmu.set(**{fixed.name: float(fixed.start)})
    assert any("cannot be set" in m for m in fmu.messages)
    fmu.step(0.001)  # the instance is still usable after refusals


def test_actuator_limits_are_enforced_in_the_plant(built_fmus):
    fmu = NamedFmu(built_fmus["elbow"])
    fmu.start(armature_voltage=200.0)
    assert fmu.get("applied_voltage")[0] == 45.0
    fmu = NamedFmu(built_fmus["knee_ankle"])
    fmu.start(ankle_motor_force=500.0, knee_motor_force=-500.0)
    assert fmu.get("ankle_motor_force_applied", "knee_motor_force_applied") == [45.0, -60.0]
    fmu = NamedFmu(built_fmus["sit_to_stand"])
    fmu.start(knee_torque_left=900.0, hip_torque_right=-900.0)
    assert fmu.get("knee_torque_applied_left", "hip_torque_applied_right") == [120.0, -70.0]


def test_elbow_joint_stops_hold(built_fmus):
    fmu = NamedFmu(built_fmus["elbow"])
    fmu.start(armature_voltage=45.0, angle_start=2.0)
    for _ in range(2000):
        fmu.step(0.001)
    assert fmu.get("elbow_angle")[0] == pytest.approx(150 * math.pi / 180)
    fmu.start(armature_voltage=-45.0, angle_start=0.5)
    for _ in range(2000):
        fmu.step(0.001)
    assert fmu.get("elbow_angle")[0] == 0.0


@pytest.mark.parametrize("kind, moving, start", [
    # the motor's circuit open, so only the brake (not back-EMF) slows the forearm
    ("elbow", "elbow_velocity", dict(angle_start=-0.5, velocity_start=3.0, angle_min=-3.0,
                                     armature_resistance=1e12)),
    ("knee_ankle", "ankle_velocity", dict(ankle_angle_start=1.2, knee_angle_start=1.2,
                                          ankle_velocity_start=1.0)),
    # braking the knee hands its momentum to the whole body about the ankle, which
    # the ankle brakes then take longer to stop: only the knee is checked here
    ("sit_to_stand", "knee_velocity", dict(chair_height=0.0, ankle_angle_start=1.57,
                                           knee_angle_start=0.2, hip_angle_start=0.2,
                                           knee_velocity_start=2.0)),
])
def test_the_brake_stops_a_moving_joint_within_100_ms(built_fmus, kind, moving, start):
    fmu = NamedFmu(built_fmus[kind])
    fmu.start(brake=1.0, **start)
    assert abs(fmu.get(moving)[0]) >= 1.0
    for _ in range(100):
        fmu.step(0.001)
    assert abs(fmu.get(moving)[0]) < 0.05
    fmu.start(brake=0.0, **start)  # released, the same start keeps moving
    for _ in range(100):
        fmu.step(0.001)
    assert abs(fmu.get(moving)[0]) > 0.2


# ---------------------------------------------------------------- continuous-state contract


def _plant(kind: str) -> Plant:
    md = read_model_description(str(fmu_path(device(kind).model_name)))
    names = {c: [v.name for v in md.modelVariables if v.causality == c]
             for c in ("input", "output")}
    return Plant(kind, device(kind).default_parameters(), names["input"], names["output"])


def _drive(plant: Plant, steps: int, phase: float) -> list[np.ndarray]:
    """Step with smooth inputs inside their declared ranges; the outputs of each step."""
    rows = []
    for k in range(steps):
        for i, name in enumerate(plant.input_names):
            v = plant.variables[name]
            lo, hi = float(v.min), float(v.max)
            span = min(hi - lo, 200.0)
            centre = min(max(float(v.start), lo + 0.1 * span), hi - 0.1 * span)
            plant.inputs[i] = centre + 0.05 * span * math.sin(k / 25 + i + phase)
        rows.append(plant.step().copy())
    return rows


@pytest.mark.parametrize("kind", KINDS)
def test_continuous_states_set_equal_a_simulation_that_reaches_them(built_fmus, kind):
    """A state set through the glue continues exactly as the run that reached it."""
    reached, other = _plant(kind), _plant(kind)
    try:
        _drive(reached, 150, phase=0.0)
        _drive(other, 150, phase=2.0)  # same time, another state
        x = reached.continuous_states()
        assert len(x) == reached.n_states == device(kind).fmu_definition(
            device(kind).default_parameters()).n_states
        assert not np.array_equal(other.continuous_states(), x)
        other.set_continuous_states(x)
        assert np.array_equal(other.continuous_states(), x)
        other.inputs[:] = reached.inputs
        other.write()
        assert np.array_equal(other.read(), reached.read())  # outputs follow the state
        assert np.array_equal(np.array(_drive(other, 200, phase=5.0)),
                              np.array(_drive(reached, 200, phase=5.0)))
    finally:
        reached.close()
        other.close()


@pytest.mark.parametrize("kind", KINDS)
def test_continuous_states_of_wrong_size_or_not_finite_are_refused(built_fmus, kind):
    plant = _plant(kind)
    try:
        _drive(plant, 20, phase=0.0)
        before, outputs = plant.continuous_states(), plant.read().copy()
        n, model = plant.n_states, device(kind).model_name
        for bad, reason in [(np.zeros(n - 1), f"{n - 1} states given, {model} has {n}"),
                            (np.zeros(n + 1), f"{n + 1} states given, {model} has {n}"),
                            (np.zeros(0), f"0 states given, {model} has {n}")]:
            with pytest.raises(PlantError, match=reason):
                plant.set_continuous_states(bad)
        for value in (math.nan, math.inf, -math.inf):
            x = before.copy()
            x[n - 1] = value
            with pytest.raises(PlantError, match=f"state {n - 1} = .* refused "
                                                 r"\(not a finite number\)"):
                plant.set_continuous_states(x)
        with pytest.raises(ValueError, match="one-dimensional"):
            plant.set_continuous_states(np.zeros((1, n)))
        assert np.array_equal(plant.continuous_states(), before)  # nothing changed
        assert np.array_equal(plant.read(), outputs)
    finally:
        plant.close()


def test_a_plant_refused_initialization_says_why_and_still_closes(built_fmus):
    good = device("elbow").default_parameters()
    bad = dataclasses.replace(good, angle_min=2.0, angle_max=1.0)
    with pytest.raises(PlantError, match="initialization failed: angle_min must be below"):
        Plant("elbow", bad, ("armature_voltage",), ("elbow_angle",))
    plant = Plant("elbow", good, ("armature_voltage",), ("elbow_angle",))
    with pytest.raises(PlantError, match="angle_min must be below angle_max"):
        plant.reset(bad)
    plant.close()  # not stepping: freed without the terminate the FMU would refuse
    assert not any("fmi3Terminate refused" in m for m in plant.log)


# ---------------------------------------------------------------- FMI call order

MODES = ("Instantiated", "Initialization Mode", "Step Mode", "Terminated")


class RawFmu:
    """Instances of one FMU created and driven only through fmpy's raw ctypes functions
    (and ctypes for the glue's own exports), so that illegal call sequences reach the
    FMU unfiltered."""

    def __init__(self, path) -> None:
        self.md = read_model_description(str(path))
        self.slave = FMU3Slave(guid=self.md.guid, unzipDirectory=extract(str(path)),
                               modelIdentifier=self.md.coSimulation.modelIdentifier)
        self.f = dict(self.slave._functions)
        size_p, states = ctypes.POINTER(ctypes.c_size_t), ctypes.POINTER(fmi3Float64)
        for name, args in [("exotwinGetNumberOfContinuousStates", [size_p]),
                           ("exotwinGetContinuousStates", [states, ctypes.c_size_t]),
                           ("exotwinSetContinuousStates", [states, ctypes.c_size_t])]:
            fn = getattr(self.slave.dll, name)
            fn.argtypes, fn.restype = [ctypes.c_void_p, *args], ctypes.c_int
            self.f[name] = fn
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.messages: list[str] = []
        self._log = fmi3LogMessageCallback(
            lambda _env, _status, _cat, message: self.messages.append(message.decode()))
        self._instances: list[int] = []
        n = ctypes.c_size_t()
        probe = self.instance("Instantiated")
        assert self.f["exotwinGetNumberOfContinuousStates"](probe, ctypes.byref(n)) == fmi3OK
        self.n_states = n.value

    def instance(self, mode: str) -> int:
        """A new instance brought into `mode` by the legal calls."""
        inst = self.f["fmi3InstantiateCoSimulation"](
            b"raw", self.md.guid.encode(), b"", False, True, False, False, None, 0, None,
            self._log, fmi3IntermediateUpdateCallback())
        assert inst
        self._instances.append(inst)
        steps = [lambda: self.f["fmi3EnterInitializationMode"](inst, False, 0.0, 0.0, False,
                                                                0.0),
                 lambda: self.f["fmi3ExitInitializationMode"](inst),
                 lambda: self.f["fmi3Terminate"](inst)]
        for step in steps[:MODES.index(mode)]:
            assert step() == fmi3OK, self.messages[-1:]
        return inst

    def set(self, inst: int | None, name: str, value: float) -> int:
        vr = (fmi3ValueReference * 1)(self.vr[name])
        return self.f["fmi3SetFloat64"](inst, vr, 1, (fmi3Float64 * 1)(value), 1)

    def get(self, inst: int | None, name: str) -> tuple[int, float]:
        out = (fmi3Float64 * 1)()
        status = self.f["fmi3GetFloat64"](inst, (fmi3ValueReference * 1)(self.vr[name]), 1,
                                          out, 1)
        return status, out[0]

    def do_step(self, inst: int | None) -> int:
        flags = [fmi3Boolean() for _ in range(3)]
        return self.f["fmi3DoStep"](inst, 0.0, 1e-3, True, *map(ctypes.byref, flags),
                                    ctypes.byref(fmi3Float64()))

    def close(self) -> None:
        for inst in self._instances:
            self.f["fmi3FreeInstance"](inst)
        self.slave.freeLibrary()


@pytest.fixture(params=KINDS)
def raw(request, built_fmus):
    fmu = RawFmu(built_fmus[request.param])
    yield fmu
    fmu.close()


def _calls(raw: RawFmu) -> dict[str, Callable[[int | None], int]]:
    """One legal-argument call of each checked function (the instance is the argument)."""
    an_input = next(v.name for v in raw.md.modelVariables if v.causality == "input")
    states = (fmi3Float64 * raw.n_states)()

    def fmu_state(inst: int | None, then: str) -> int:
        state = fmi3FMUState()
        status = raw.f["fmi3GetFMUState"](inst, ctypes.byref(state))
        if then == "set" and status == fmi3OK:
            status = raw.f["fmi3SetFMUState"](inst, state)
        if then == "serialize" and status == fmi3OK:
            size = ctypes.c_size_t()
            status = raw.f["fmi3SerializedFMUStateSize"](inst, state, ctypes.byref(size))
            blob = (fmi3Byte * size.value)()
            status = status or raw.f["fmi3SerializeFMUState"](inst, state, blob, size.value)
            status = status or raw.f["fmi3DeserializeFMUState"](inst, blob, size.value,
                                                                 ctypes.byref(state))
        if state:
            assert raw.f["fmi3FreeFMUState"](inst, ctypes.byref(state)) == fmi3OK
        return status

    return {
        "fmi3SetDebugLogging": lambda i: raw.f["fmi3SetDebugLogging"](i, True, 0, None),
        "fmi3EnterInitializationMode": lambda i: raw.f["fmi3EnterInitializationMode"](
            i, False, 0.0, 0.0, False, 0.0),
        "fmi3ExitInitializationMode": lambda i: raw.f["fmi3ExitInitializationMode"](i),
        "fmi3Terminate": lambda i: raw.f["fmi3Terminate"](i),
        "fmi3Reset": lambda i: raw.f["fmi3Reset"](i),
        "fmi3GetFloat64": lambda i: raw.get(i, "time")[0],
        "fmi3SetFloat64": lambda i: raw.set(i, an_input, float(raw.variables[an_input].start)),
        "fmi3DoStep": raw.do_step,
        "fmi3GetFMUState": lambda i: fmu_state(i, "free"),
        "fmi3SetFMUState": lambda i: fmu_state(i, "set"),
        "fmi3SerializeFMUState": lambda i: fmu_state(i, "serialize"),
        "exotwinGetNumberOfContinuousStates": lambda i: raw.f[
            "exotwinGetNumberOfContinuousStates"](i, ctypes.byref(ctypes.c_size_t())),
        "exotwinGetContinuousStates": lambda i: raw.f["exotwinGetContinuousStates"](
            i, states, raw.n_states),
        "exotwinSetContinuousStates": lambda i: raw.f["exotwinSetContinuousStates"](
            i, states, raw.n_states),
    }


# The FMI 3.0 co-simulation state machine (without event mode), written out here
# independently of the glue's table: the modes in which each call is legal.
ALLOWED = {
    "fmi3SetDebugLogging": MODES,
    "fmi3EnterInitializationMode": ("Instantiated",),
    "fmi3ExitInitializationMode": ("Initialization Mode",),
    "fmi3Terminate": ("Step Mode",),
    "fmi3Reset": MODES,
    "fmi3GetFloat64": MODES,
    "fmi3SetFloat64": ("Instantiated", "Initialization Mode", "Step Mode"),
    "fmi3DoStep": ("Step Mode",),
    "fmi3GetFMUState": MODES,
    "fmi3SetFMUState": MODES,
    "fmi3SerializeFMUState": MODES,
    "exotwinGetNumberOfContinuousStates": MODES,
    "exotwinGetContinuousStates": ("Step Mode", "Terminated"),
    "exotwinSetContinuousStates": ("Step Mode",),
}


def test_every_call_is_checked_against_the_mode(raw):
    calls = _calls(raw)
    assert set(calls) == set(ALLOWED)
    for name, call in calls.items():
        for mode in MODES:
            inst = raw.instance(mode)
            raw.messages.clear()
            status = call(inst)
            if mode in ALLOWED[name]:
                assert status == fmi3OK, (name, mode, raw.messages)
            else:
                assert status == fmi3Error, (name, mode)
                allowed = ", ".join(ALLOWED[name])
                assert raw.messages == [f"{name} refused in state {mode} (allowed in: {allowed})"]


def test_every_call_refuses_a_null_instance(raw):
    """No instance (e.g. getFMUState before instantiation): fmi3Error, nothing to log to."""
    for name, call in _calls(raw).items():
        assert call(None) == fmi3Error, name
    raw.f["fmi3FreeInstance"](None)  # a no-op, not a crash
    assert raw.messages == []


def test_do_step_before_exit_initialization_is_refused_and_changes_nothing(raw):
    for mode in ("Instantiated", "Initialization Mode"):
        inst = raw.instance(mode)
        before = raw.get(inst, "time")
        assert raw.do_step(inst) == fmi3Error
        assert raw.messages[-1] == f"fmi3DoStep refused in state {mode} (allowed in: Step Mode)"
        assert raw.get(inst, "time") == before
    assert raw.f["fmi3ExitInitializationMode"](inst) == fmi3OK  # still usable
    assert raw.do_step(inst) == fmi3OK


def test_a_fixed_parameter_cannot_be_set_after_initialization(raw):
    fixed = next(v for v in raw.md.modelVariables
                 if v.causality == "parameter" and v.variability == "fixed")
    tunable = [v for v in raw.md.modelVariables if v.variability == "tunable"]
    for mode in ("Instantiated", "Initialization Mode"):
        assert raw.set(raw.instance(mode), fixed.name, float(fixed.start)) == fmi3OK
    inst = raw.instance("Step Mode")
    before = raw.get(inst, fixed.name)
    assert raw.set(inst, fixed.name, float(fixed.start) * 0.5) == fmi3Error
    assert raw.messages[-1] == f"setFloat64: {fixed.name} cannot be set in Step Mode"
    assert raw.get(inst, fixed.name) == before
    for v in tunable:  # tunable ones can
        assert raw.set(inst, v.name, float(v.start)) == fmi3OK, raw.messages[-1:]


def test_after_terminate_only_reading_and_reset_remain(raw):
    inst = raw.instance("Terminated")
    an_input = next(v.name for v in raw.md.modelVariables if v.causality == "input")
    assert raw.do_step(inst) == fmi3Error
    assert raw.messages[-1] == "fmi3DoStep refused in state Terminated (allowed in: Step Mode)"
    assert raw.set(inst, an_input, 0.0) == fmi3Error
    assert raw.f["fmi3Terminate"](inst) == fmi3Error
    assert raw.messages[-1] == (
        "fmi3Terminate refused in state Terminated (allowed in: Step Mode)")
    status, t = raw.get(inst, "time")
    assert status == fmi3OK and t == 0.0
    assert raw.f["fmi3Reset"](inst) == fmi3OK  # and a reset starts over
    assert raw.f["fmi3EnterInitializationMode"](inst, False, 0.0, 0.0, False, 0.0) == fmi3OK


def test_a_foreign_or_corrupt_fmu_state_is_refused(raw):
    inst = raw.instance("Step Mode")
    state = fmi3FMUState()
    assert raw.f["fmi3GetFMUState"](inst, ctypes.byref(state)) == fmi3OK
    size = ctypes.c_size_t()
    assert raw.f["fmi3SerializedFMUStateSize"](inst, state, ctypes.byref(size)) == fmi3OK
    blob = (fmi3Byte * size.value)()
    assert raw.f["fmi3SerializeFMUState"](inst, state, blob, size.value) == fmi3OK
    blob[0] ^= 0xFF  # another tag: not a state of this FMU
    restored = fmi3FMUState()
    assert raw.f["fmi3DeserializeFMUState"](inst, blob, size.value,
                                            ctypes.byref(restored)) == fmi3Error
    assert "not a serialized" in raw.messages[-1] and not restored
    assert raw.f["fmi3DeserializeFMUState"](inst, blob, size.value - 1,
                                            ctypes.byref(restored)) == fmi3Error
    garbage = (fmi3Byte * size.value)()
    assert raw.f["fmi3SetFMUState"](inst, ctypes.cast(garbage, ctypes.c_void_p)) == fmi3Error
    assert "not a state of" in raw.messages[-1]
    assert raw.f["fmi3FreeFMUState"](inst, ctypes.byref(state)) == fmi3OK
