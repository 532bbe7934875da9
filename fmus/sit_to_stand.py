"""Lower-limb sit-to-stand exoskeleton (seed 001): a 3-link sagittal chain.

Shank, thigh and head-arms-trunk (HAT) pivot about the ankle, which is fixed
to the ground with the feet; both legs move together and are lumped into
one chain, as in the thesis. The seed defaults are the thesis' 70 kg patient
(Table VI.1 masses; lengths and CoMs from the same de Leva tables for a
1.75 m man, since the thesis' patient lengths are not printed).

Coordinates (the convention the thesis' trajectories use): q1 the shank's
angle from the ground (forward horizontal = 0, vertical = 90°), q2 the knee
flexion, q3 the hip flexion; seated q = (90°, 90°, 90°), standing
(90°, 0°, 0°). The thigh's absolute angle is q1 + q2 and the trunk's
q1 + q2 − q3: the hip flexes clockwise, which is why the thesis' G3 with
cos(q1 + q2 + q3) must be read with q3 → −q3 (its two sign conventions
meet there). Its printed kinetic energy (4.18) counts m3 twice; the plant
uses the Lagrangian of this geometry instead, checked against Pinocchio.

The seat is a compliant, one-sided contact under the hip: a contact point
`seat_contact_offset` below the hip joint meets the seat plane at
`chair_height` above the floor, with a Hunt–Crossley normal force and
regularised Coulomb friction. The actuators may have backlash: with
`backlash` > 0 each motor (left and right, per joint) is an inertia coupled
to its joint through a dead band, so the link lags the motor at every
reversal as on the prototype.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from fmus.anthropometry import Patient, ankle_height, both, head_arms_trunk, segment
from fmus.urdf import CLOCKWISE, COUNTER_CLOCKWISE, Joint, Link, chain_urdf
from fmus.variables import FmuDefinition, Variable, param, parameter_variables
from fmus.virtual_device import firmware_variables, virtual_device_definition

KIND = "sit_to_stand"
MODEL_NAME = "SitToStand"
DEVICE_MODEL_NAME = "SitToStandDevice"  # the virtual device: plant + firmware + wearer
JOINTS = ("ankle", "knee", "hip")
SIDES = ("left", "right")
DEG = math.pi / 180


@dataclass(frozen=True)
class _Links:
    shank_length: float
    shank_com: float
    shank_mass: float
    shank_inertia: float
    thigh_length: float
    thigh_com: float
    thigh_mass: float
    thigh_inertia: float
    hat_length: float
    hat_com: float
    hat_mass: float
    hat_inertia: float
    ankle_height: float


def _links(patient: Patient) -> _Links:
    shank, thigh = both(segment(patient, "shank")), both(segment(patient, "thigh"))
    hat = head_arms_trunk(patient)
    return _Links(
        shank_length=shank.length,
        shank_com=shank.length - shank.com,  # de Leva: from the knee
        shank_mass=shank.mass,
        shank_inertia=shank.inertia,
        thigh_length=thigh.length,
        thigh_com=thigh.length - thigh.com,  # de Leva: from the hip
        thigh_mass=thigh.mass,
        thigh_inertia=thigh.inertia,
        hat_length=hat.length,
        hat_com=hat.com,
        hat_mass=hat.mass,
        hat_inertia=hat.inertia,
        ankle_height=ankle_height(patient),
    )


_SEED = _links(Patient(body_mass=70.0, height=1.75, sex="male"))


@dataclass(frozen=True)
class SitToStandParameters:
    shank_length: float = param(_SEED.shank_length, "m", "l1, ankle to knee", min=0.1, max=0.8)
    shank_com: float = param(_SEED.shank_com, "m", "l_c1, ankle to shank CoM", min=0.0, max=0.8)
    shank_mass: float = param(_SEED.shank_mass, "kg", "m1, both shanks (Table VI.1: 2 × 3.031)",
                              min=0.0, max=100.0)
    shank_inertia: float = param(_SEED.shank_inertia, "kg.m2", "both shanks, about their CoM",
                                 min=0.0, max=10.0)
    thigh_length: float = param(_SEED.thigh_length, "m", "l2, knee to hip", min=0.1, max=0.8)
    thigh_com: float = param(_SEED.thigh_com, "m", "l_c2, knee to thigh CoM", min=0.0, max=0.8)
    thigh_mass: float = param(_SEED.thigh_mass, "kg", "m2, both thighs (Table VI.1: 2 × 9.919)",
                              min=0.0, max=150.0)
    thigh_inertia: float = param(_SEED.thigh_inertia, "kg.m2", "both thighs, about their CoM",
                                 min=0.0, max=10.0)
    hat_length: float = param(_SEED.hat_length, "m", "l3, hip to vertex", min=0.2, max=1.5)
    hat_com: float = param(_SEED.hat_com, "m", "l_c3, hip to head-arms-trunk CoM",
                           min=0.0, max=1.5)
    hat_mass: float = param(_SEED.hat_mass, "kg", "m3, head, trunk and both arms (Table VI.1)",
                            min=0.0, max=250.0)
    hat_inertia: float = param(_SEED.hat_inertia, "kg.m2", "head-arms-trunk, about its CoM",
                               min=0.0, max=50.0)
    ankle_height: float = param(_SEED.ankle_height, "m", "ankle joint above the floor",
                                min=0.0, max=0.3)
    chair_height: float = param(0.42, "m", "seat surface above the floor (0 removes the chair)",
                                min=0.0, max=1.0, tunable=True)
    seat_contact_offset: float = param(0.10, "m", "hip joint centre above the buttock contact",
                                       min=0.0, max=0.3)
    seat_stiffness: float = param(3e4, "N/m", "seat cushion stiffness", min=1.0, max=1e7)
    seat_damping: float = param(1.5, "s/m", "Hunt–Crossley damping of the seat",
                                min=0.0, max=100.0)
    seat_friction_coefficient: float = param(0.6, "1", "seat friction coefficient",
                                             min=0.0, max=2.0)
    seat_slip_velocity: float = param(0.01, "m/s", "velocity that regularises Coulomb friction",
                                      min=1e-5, max=1.0)
    backlash: float = param(0.0, "rad", "dead band of every actuator coupling (prototype defect)",
                            min=0.0, max=0.5)
    coupling_stiffness: float = param(5e3, "N.m/rad", "coupling stiffness once the slack is taken",
                                      min=1.0, max=1e7)
    coupling_damping: float = param(20.0, "N.m.s/rad", "coupling damping once engaged",
                                    min=0.0, max=1e5)
    motor_inertia: float = param(0.05, "kg.m2", "servo rotor and gear inertia at the joint",
                                 min=1e-6, max=10.0)
    ankle_torque_limit: float = param(60.0, "N.m", "per actuator (thesis spec: 60 N·m ankle)",
                                      min=0.0, max=1e4)
    knee_torque_limit: float = param(120.0, "N.m", "per actuator (thesis spec: 120 N·m knee)",
                                     min=0.0, max=1e4)
    hip_torque_limit: float = param(70.0, "N.m", "per actuator (thesis spec: 70 N·m hip)",
                                    min=0.0, max=1e4)
    # brakes hold twice what the actuators drive (chosen): they must stop the
    # body against a patient who takes a reaction time to stop pushing
    ankle_brake_torque: float = param(240.0, "N.m", "both ankle brakes' holding torque",
                                      min=0.0, max=5000.0)
    knee_brake_torque: float = param(480.0, "N.m", "both knee brakes' holding torque",
                                     min=0.0, max=5000.0)
    hip_brake_torque: float = param(280.0, "N.m", "both hip brakes' holding torque",
                                    min=0.0, max=5000.0)
    brake_slip_velocity: float = param(0.02, "rad/s", "speed over which the brakes' friction "
                                       "builds up", min=1e-4, max=1.0)
    joint_damping: float = param(0.0, "N.m.s/rad", "passive viscous damping at every joint",
                                 min=0.0, max=1e4)
    ankle_min: float = param(50 * DEG, "rad", "stop: shank forward of vertical",
                             min=-10.0, max=10.0)
    ankle_max: float = param(120 * DEG, "rad", "stop: shank behind vertical", min=-10.0, max=10.0)
    knee_min: float = param(0.0, "rad", "stop: knee straight (no hyperextension)",
                            min=-10.0, max=10.0)
    knee_max: float = param(130 * DEG, "rad", "stop: knee flexion", min=-10.0, max=10.0)
    hip_min: float = param(-20 * DEG, "rad", "stop: hip extension", min=-10.0, max=10.0)
    hip_max: float = param(130 * DEG, "rad", "stop: hip flexion", min=-10.0, max=10.0)
    gravity: float = param(9.81, "m/s2", "gravitational acceleration", min=0.0, max=20.0)
    ankle_angle_start: float = param(90 * DEG, "rad", "initial q1 (seated)", min=-10.0, max=10.0)
    knee_angle_start: float = param(90 * DEG, "rad", "initial q2 (seated)", min=-10.0, max=10.0)
    hip_angle_start: float = param(90 * DEG, "rad", "initial q3 (seated)", min=-10.0, max=10.0)
    ankle_velocity_start: float = param(0.0, "rad/s", "initial dq1/dt", min=-100.0, max=100.0)
    knee_velocity_start: float = param(0.0, "rad/s", "initial dq2/dt", min=-100.0, max=100.0)
    hip_velocity_start: float = param(0.0, "rad/s", "initial dq3/dt", min=-100.0, max=100.0)
    internal_step: float = param(1e-3, "s", "longest integration step; the error control "
                                 "shortens it to resolve seat, brakes and couplings",
                                 min=1e-7, max=0.01)

    def torque_limits(self) -> np.ndarray:
        """Per-actuator torque caps (N·m), ankle, knee, hip."""
        return np.array([self.ankle_torque_limit, self.knee_torque_limit, self.hip_torque_limit])

    def joint_limits(self) -> np.ndarray:
        """Mechanical stops, rows ankle/knee/hip, columns lower/upper (rad)."""
        return np.array([[self.ankle_min, self.ankle_max], [self.knee_min, self.knee_max],
                         [self.hip_min, self.hip_max]])


def default_parameters() -> SitToStandParameters:
    return SitToStandParameters()


def for_patient(patient: Patient) -> SitToStandParameters:
    links = _links(patient)
    return replace(SitToStandParameters(), **links.__dict__)


SEATED = np.array([90 * DEG, 90 * DEG, 90 * DEG])
STANDING = np.array([90 * DEG, 0.0, 0.0])
# The seated and standing postures and the way-points of Table VI.2.
REFERENCE_POSTURES: dict[str, tuple[float, ...]] = {
    "seated": tuple(SEATED),
    "prepared": (82 * DEG, 90 * DEG, 90 * DEG),
    "trunk_forward": (72 * DEG, 75 * DEG, 107 * DEG),
    "standing_table_vi2": (84 * DEG, 4 * DEG, 4 * DEG),
    "standing": tuple(STANDING),
}


def armature(p: SitToStandParameters) -> None:
    """Rigid couplings carry no motor inertia into the joint dynamics."""
    return None


def link_angles(angles: np.ndarray) -> np.ndarray:
    """World angle (from +x towards +z) of shank, thigh and trunk: q1 the shank, q2 knee
    flexion, q3 hip flexion (clockwise)."""
    return np.array([angles[0], angles[0] + angles[1], angles[0] + angles[1] - angles[2]])


def stops(p: SitToStandParameters) -> np.ndarray:
    """The FMU's mechanical stops, rows (low, high), rad."""
    return np.asarray(p.joint_limits(), float)


def brake_torques(p: SitToStandParameters) -> np.ndarray:
    """Holding torque of each joint's brakes (both sides), N·m."""
    return np.array([p.ankle_brake_torque, p.knee_brake_torque, p.hip_brake_torque])


def viscous_torque(p: SitToStandParameters, velocity: np.ndarray) -> np.ndarray:
    """Passive viscous torque at the joints (N·m)."""
    return p.joint_damping * velocity


def torque_capacity(p: SitToStandParameters) -> np.ndarray:
    """The most each joint's actuators deliver: both sides at their caps (N·m)."""
    return 2 * p.torque_limits()


def continuous_state(p: SitToStandParameters, q: np.ndarray, v: np.ndarray,
                     sensed: np.ndarray, sensed_rate: np.ndarray) -> np.ndarray:
    """The FMU's continuous state for a measured joint state (rad, rad/s): the joints, then
    every motor (left, right) on its joint, as the rigid couplings hold them."""
    return np.concatenate([q, v, np.repeat(q, len(SIDES)), np.repeat(v, len(SIDES))])


def drive_coupling(p: SitToStandParameters) -> tuple[float, float, float]:
    """(stiffness N·m/rad, damping N·m·s/rad, motor inertia kg·m²) of each joint's
    actuators taken together, beyond their dead band `backlash`: both sides share the
    command equally and move alike, so they act as one motor of twice the inertia
    through twice the coupling (model.c; rigid while backlash is 0)."""
    sides = len(SIDES)
    return sides * p.coupling_stiffness, sides * p.coupling_damping, sides * p.motor_inertia


def without_chair(p: SitToStandParameters) -> SitToStandParameters:
    """The model with no chair (a twin fed the seat's measured reaction instead)."""
    return replace(p, chair_height=0.0)


def gravity_closed_form(p: SitToStandParameters, q: np.ndarray) -> np.ndarray:
    """The thesis' G (eq. 4.38–4.40) for point masses at l_c, evaluated in
    this model's coordinates (its q3 is our −q3, and its hip torque our −τ3)."""
    g = p.gravity
    q1, q2, q3 = float(q[0]), float(q[1]), -float(q[2])
    c1, c12, c123 = math.cos(q1), math.cos(q1 + q2), math.cos(q1 + q2 + q3)
    m1, m2, m3 = p.shank_mass, p.thigh_mass, p.hat_mass
    l1, l2 = p.shank_length, p.thigh_length
    g1 = g * (m1 * p.shank_com * c1 + m2 * (l1 * c1 + p.thigh_com * c12)
              + m3 * (l1 * c1 + l2 * c12 + p.hat_com * c123))
    g2 = g * (m2 * p.thigh_com * c12 + m3 * (l2 * c12 + p.hat_com * c123))
    g3 = g * m3 * p.hat_com * c123
    return np.array([g1, g2, -g3])


def urdf(p: SitToStandParameters) -> str:
    links = [
        Link("shank", p.shank_length, p.shank_mass, p.shank_com, p.shank_inertia),
        Link("thigh", p.thigh_length, p.thigh_mass, p.thigh_com, p.thigh_inertia, radius=0.06),
        Link("hat", p.hat_length, p.hat_mass, p.hat_com, p.hat_inertia, radius=0.12,
             rgba="0.6 0.7 0.8 1"),
    ]
    lim, effort = stops(p), torque_capacity(p)
    joints = [
        Joint("ankle", "base", "shank", 0.0, COUNTER_CLOCKWISE, *lim[0], effort[0]),
        Joint("knee", "shank", "thigh", p.shank_length, COUNTER_CLOCKWISE, *lim[1], effort[1]),
        Joint("hip", "thigh", "hat", p.thigh_length, CLOCKWISE, *lim[2], effort[2]),
    ]
    return chain_urdf("sit_to_stand", links, joints)


def _input(name: str, unit: str, description: str, lim: float) -> Variable:
    return Variable(name, "input", "continuous", unit, description, start=0.0, min=-lim, max=lim)


def _output(name: str, unit: str, description: str) -> Variable:
    return Variable(name, "output", "continuous", unit, description)


_SENSE = {"ankle": "raises q1", "knee": "flexes the knee", "hip": "flexes the hip"}
INPUTS = tuple(
    _input(f"{j}_torque_{s}", "N.m", f"{s} {j} actuator torque command ({_SENSE[j]})", 1e4)
    for j in JOINTS for s in SIDES
) + tuple(
    _input(f"human_{j}_torque", "N.m", f"the patient's {j} torque, both legs ({_SENSE[j]})", 1e4)
    for j in JOINTS
) + (Variable("brake", "input", "continuous", "1",
              "joint brakes engagement, 0 released … 1 full", start=0.0, min=0.0, max=1.0),)
OUTPUTS = (
    tuple(_output(f"{j}_angle", "rad", f"q, {j}") for j in JOINTS)
    + tuple(_output(f"{j}_velocity", "rad/s", f"dq/dt, {j}") for j in JOINTS)
    + tuple(_output(f"{j}_acceleration", "rad/s2", f"d²q/dt², {j}") for j in JOINTS)
    + tuple(_output(f"{j}_device_torque", "N.m", f"torque the actuators put on the {j}, both "
                    "sides, after saturation and backlash") for j in JOINTS)
    + tuple(_output(f"{j}_torque_applied_{s}", "N.m", f"{s} {j} motor torque after saturation")
            for j in JOINTS for s in SIDES)
    + (
        _output("seat_reaction", "N", "vertical force of the seat on the patient"),
        _output("seat_friction", "N", "horizontal (forward) force of the seat on the patient"),
        _output("seated", "1", "1 while the seat carries load, 0 after seat-off"),
        _output("com_x", "m", "centre of mass, forward of the ankle"),
        _output("com_y", "m", "centre of mass, above the ankle"),
        _output("hip_x", "m", "hip joint, forward of the ankle"),
        _output("hip_y", "m", "hip joint, above the ankle"),
        _output("energy", "J", "kinetic + potential energy of the chain and motors"),
    )
)
# states: q (3), qd (3), then per joint and side the motor angle and speed
N_STATES = 6 + 2 * len(JOINTS) * len(SIDES)


def fmu_definition(p: SitToStandParameters | None = None) -> FmuDefinition:
    p = p or default_parameters()
    return FmuDefinition(
        model_name=MODEL_NAME,
        description="Sit-to-stand lower-limb exoskeleton: 3-link sagittal chain (shank, thigh, "
        "head-arms-trunk) with a compliant seat and actuator backlash (CENIDET 2018)",
        source_dir="sit_to_stand",
        variables=tuple(parameter_variables(p)) + INPUTS + OUTPUTS,
        n_states=N_STATES,
        step_size=1e-3,
    )


# The firmware (fmus/c/firmware/sit_to_stand.c). Its gains are designed on the session
# side (sessions/controllers: the thesis' GPI poles, its PID tables, J_e from the
# patient's model) and set as parameters; the defaults (zero gains, unit inertia) make a
# device that only compensates nothing until they are.
SPEED_CAP = (4.0, 7.0, 7.0)  # rad/s: the thesis' rise peaks near 4 rad/s at hip and knee
SENSORS = ("seat_reaction", "seated", "com_x", "com_y")
COMMAND_UNIT = "N.m"


def start_state(p: SitToStandParameters) -> tuple[np.ndarray, np.ndarray]:
    """The plant's start in the device's angles (rad) and their rates (rad/s)."""
    return (np.array([p.ankle_angle_start, p.knee_angle_start, p.hip_angle_start]),
            np.array([p.ankle_velocity_start, p.knee_velocity_start, p.hip_velocity_start]))


def joint_inertia(p: SitToStandParameters) -> np.ndarray:
    """J_e: each joint's own inertia (kg·m²) at the seated posture, where the thesis'
    independent-joint laws are designed."""
    from fmus.rigid_body import load  # Pinocchio only where a model is built

    return np.diag(load(urdf(p), p.gravity, armature(p)).mass_matrix(SEATED)).copy()
GPI_INTEGRATORS = 4  # FW_GPI_INTEGRATORS


def _gain(name: str, unit: str, description: str, shape: tuple[int, ...], start: float = 0.0,
          hi: float = 1e7) -> Variable:
    n = math.prod(shape)
    return Variable(name, "parameter", "fixed", unit, description, start=(start,) * n,
                    min=0.0, max=hi, shape=shape)


def device_definition(p: SitToStandParameters | None = None) -> FmuDefinition:
    """The sit-to-stand's virtual device: this plant, its firmware and a simulated wearer."""
    p = p or default_parameters()
    j = (len(JOINTS),)
    # The device's default law is the PID tracking with J_e = M(q) at the measured posture.
    # With the thesis' independent joints (J_e = diag M(seated)) the standing chain's
    # straight-leg mode (0.155 kg·m² against a seated knee's 12.7) multiplies the sampled
    # loop's gain up to 87 times: its torque flipped between the caps every tick while
    # standing. The GPI with M(q) is inertia-decoupled but reconstructs the speed from its
    # own (saturated) commands, blind to the wearer's and the seat's torques: in sessions
    # with the actuators' caps it still flipped between them while standing. The PID reads
    # the measured speed (tests/test_sit_to_stand_hold.py has the numbers).
    controller = (
        Variable("tracking", "parameter", "fixed", "1", "0: GPI tracking, 1: PID tracking",
                 start=1.0, min=0.0, max=1.0),
        _gain("gpi_gains", "1", "GPI gains k_0 … k_5 per joint (eq. 6.12; s^-6 … s^-1)",
              (len(JOINTS), GPI_INTEGRATORS + 2), hi=1e12),
        _gain("pid_kp", "1", "PID tracking k_p (1/s²)", j),
        _gain("pid_ki", "1", "PID tracking k_i (1/s³)", j),
        _gain("pid_kd", "1", "PID tracking k_d (1/s)", j),
        _gain("pid_inertia", "kg.m2", "J_e of the PID tracking per joint; 1: its gains act "
              "as N·m/rad", j, start=1.0, hi=1e3),
        _gain("hold_kp", "N.m/rad", "holding PD stiffness", j),
        _gain("hold_ki", "1", "holding integral gain, N·m/(rad·s)", j),
        _gain("hold_kd", "N.m.s/rad", "holding PD damping", j),
        _gain("effective_inertia", "kg.m2", "J_e per joint, seated", j, start=1.0, hi=1e3),
        Variable("inertia_coupling", "parameter", "fixed", "1", "J_e of the tracking laws: "
                 "0 each joint's own (effective_inertia, pid_inertia), 1 M(q), the chain's "
                 "mass matrix at the measured posture", start=1.0, min=0.0, max=1.0),
    )
    device = controller + firmware_variables(
        len(JOINTS), len(SENSORS), tuple(map(tuple, p.joint_limits())),
        tuple(start_state(p)[0]), SPEED_CAP)
    return virtual_device_definition(fmu_definition(p), DEVICE_MODEL_NAME, "sit_to_stand",
                                     tuple(v.name for v in INPUTS), device)
