"""The plant FMUs against Pinocchio, the papers' closed forms and FMI itself."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from fmus import elbow, knee_ankle, sit_to_stand
from fmus.anthropometry import Patient
from fmus.devices import DEVICES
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
