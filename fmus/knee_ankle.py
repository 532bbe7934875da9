"""Knee–ankle rehabilitation exoskeleton with series elastic actuators (seed 000).

One parameter set (seed defaults from the paper's Table 1, SI) feeds the FMU
start values, the URDF and the controllers.

Coordinates. The paper uses absolute angles from the horizontal: θ1 the
shank (from +x), θ2 the thigh (from −x); standing θ1 = θ2 = π/2. The plant
integrates joint coordinates instead, as Pinocchio does: q1 = θ1 at the
ankle and q2 = π − θ1 − θ2, the knee flexion (0 standing, positive bent).
Joint torques: the ankle torque acts on q1; the knee torque is an
*extension* torque (it raises θ2), so it enters q2 with a minus sign. With
these torques the paper's gravity vector (eq. 19, 20) is exactly the static
ankle and knee-extension torque of this geometry (see `gravity_closed_form`).

Modelling choices the paper leaves open, stated once here:
- index 1 = ankle and 2 = knee throughout (eq. 10–13 define them so), hence
  k_s1 = 173.8745 N/m is the ankle spring and k_s2 = 181.0046 N/m the knee's,
  although the text once names them the other way round;
- l5, the ankle actuator's lever, is not given; Table 1's d1 = 0.0384 m is
  used;
- the knee actuator acts at the thigh's mid-point, lever l2/2 (eq. 13);
- Table 1's I1 = 0.25, I2 = 0.69 "kg·mm²" cannot be right (far too small in
  kg·mm², six times a uniform rod in kg·m²); the segments' inertias about
  their centres are the rod values m l²/12;
- the motor-side slider mass m_m = ε k_s, with ε = 7.4·10⁻⁶ s² (eq. 25);
- the paper's controller factor "(m_m + 1)/m" (eq. 42, 43) is read as
  (m_m + m_l)/m_l, the inverse of the quasi-steady ratio of eq. 30.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from fmus.anthropometry import Patient, segment
from fmus.urdf import COUNTER_CLOCKWISE, Joint, Link, chain_urdf, point_mass
from fmus.variables import FmuDefinition, Variable, param, parameter_variables
from fmus.virtual_device import firmware_variables, virtual_device_definition

KIND = "knee_ankle"
MODEL_NAME = "KneeAnkleSEA"
DEVICE_MODEL_NAME = "KneeAnkleSEADevice"  # the virtual device: plant + firmware + wearer
JOINTS = ("ankle", "knee")  # telemetry order: θ1 the shank, θ2 the thigh (paper angles)
SEA_EPSILON = 7.4e-6  # s², m_m / k_s (eq. 25)
_L1, _L2, _M1, _M2 = 0.3683, 0.3887, 3.4875, 7.5
_KS1, _KS2 = 173.8745, 181.0046


@dataclass(frozen=True)
class KneeAnkleParameters:
    shank_length: float = param(_L1, "m", "l1, ankle to knee (Table 1)", min=0.1, max=0.8)
    thigh_length: float = param(_L2, "m", "l2, knee to hip (Table 1)", min=0.1, max=0.8)
    shank_com: float = param(0.1958, "m", "l_c1, ankle to shank centre of mass (Table 1)",
                             min=0.0, max=0.8)
    thigh_com: float = param(0.2072, "m", "l_c2, knee to thigh centre of mass (Table 1)",
                             min=0.0, max=0.8)
    shank_mass: float = param(_M1, "kg", "m1, shank with its exoskeleton part (Table 1)",
                              min=0.0, max=50.0)
    thigh_mass: float = param(_M2, "kg", "m2, thigh with its exoskeleton part (Table 1)",
                              min=0.0, max=80.0)
    load_mass: float = param(25.425, "kg", "M, the body carried at the hip (Table 1, m3)",
                             min=0.0, max=200.0)
    shank_inertia: float = param(_M1 * _L1**2 / 12, "kg.m2",
                                 "shank inertia about its centre of mass (rod m1 l1²/12)",
                                 min=0.0, max=10.0)
    thigh_inertia: float = param(_M2 * _L2**2 / 12, "kg.m2",
                                 "thigh inertia about its centre of mass (rod m2 l2²/12)",
                                 min=0.0, max=10.0)
    ankle_lever: float = param(0.0384, "m", "l5, ankle actuator lever (Table 1 d1; not given)",
                               min=0.001, max=0.5)
    knee_lever: float = param(_L2 / 2, "m", "knee actuator lever, l2/2 (eq. 13)",
                              min=0.001, max=0.5)
    ankle_spring_stiffness: float = param(_KS1, "N/m", "k_s1, ankle SEA spring (Table 1)",
                                          min=1.0, max=1e7)
    knee_spring_stiffness: float = param(_KS2, "N/m", "k_s2, knee SEA spring (Table 1)",
                                         min=1.0, max=1e7)
    ankle_motor_mass: float = param(SEA_EPSILON * _KS1, "kg",
                                    "m_m1, ankle SEA motor-side mass (ε k_s1, eq. 25)",
                                    min=1e-7, max=10.0)
    knee_motor_mass: float = param(SEA_EPSILON * _KS2, "kg",
                                   "m_m2, knee SEA motor-side mass (ε k_s2, eq. 25)",
                                   min=1e-7, max=10.0)
    ankle_motor_damping: float = param(0.5, "N.s/m", "b_m1, ball-screw friction (b_m < 1; ζ ≈ 0.5)",
                                       min=0.0, max=1e4)
    knee_motor_damping: float = param(0.5, "N.s/m", "b_m2, ball-screw friction (b_m < 1; ζ ≈ 0.5)",
                                      min=0.0, max=1e4)
    ankle_load_mass: float = param(_M1, "kg", "m_l1, load mass of the quasi-steady SEA (eq. 30)",
                                   min=1e-6, max=500.0)
    knee_load_mass: float = param(_M2, "kg", "m_l2, load mass of the quasi-steady SEA (eq. 30)",
                                  min=1e-6, max=500.0)
    ankle_force_limit: float = param(45.0, "N", "ankle actuator saturation (Fig. 9: ≈ 45 N)",
                                     min=0.0, max=1e4)
    knee_force_limit: float = param(60.0, "N", "knee actuator saturation (Fig. 9: ≈ 60 N)",
                                    min=0.0, max=1e4)
    ankle_brake_torque: float = param(150.0, "N.m", "the worm gear's holding torque at the "
                                      "ankle when braked (chosen; worm drives self-lock)",
                                      min=0.0, max=2000.0)
    knee_brake_torque: float = param(150.0, "N.m", "the worm gear's holding torque at the knee "
                                     "when braked (chosen)", min=0.0, max=2000.0)
    brake_slip_velocity: float = param(0.02, "rad/s", "speed over which the brake's friction "
                                       "builds up", min=1e-4, max=1.0)
    sea_quasi_steady: float = param(0.0, "1",
                                    "1: quasi-steady SEA (eq. 30) instead of its fast dynamics",
                                    min=0.0, max=1.0)
    joint_damping: float = param(0.0, "N.m.s/rad", "passive viscous damping at both joints",
                                 min=0.0, max=1e3)
    ankle_min: float = param(0.6, "rad", "mechanical stop, shank angle θ1", min=-10.0, max=10.0)
    ankle_max: float = param(1.75, "rad", "mechanical stop, shank angle θ1", min=-10.0, max=10.0)
    knee_flexion_min: float = param(0.0, "rad", "mechanical stop, knee straight",
                                    min=-10.0, max=10.0)
    knee_flexion_max: float = param(2.0, "rad", "mechanical stop, knee flexion",
                                    min=-10.0, max=10.0)
    gravity: float = param(9.81, "m/s2", "gravitational acceleration", min=0.0, max=20.0)
    ankle_angle_start: float = param(math.pi / 2, "rad", "initial θ1", min=-10.0, max=10.0)
    knee_angle_start: float = param(math.pi / 2, "rad", "initial θ2 (paper's thigh angle)",
                                    min=-10.0, max=10.0)
    ankle_velocity_start: float = param(0.0, "rad/s", "initial dθ1/dt", min=-100.0, max=100.0)
    knee_velocity_start: float = param(0.0, "rad/s", "initial dθ2/dt", min=-100.0, max=100.0)
    internal_step: float = param(1e-3, "s", "longest integration step; the error control "
                                 "shortens it to resolve the SEA mode (≈ 370 rad/s)",
                                 min=1e-7, max=0.01)

    @property
    def rest_range(self) -> tuple[float, float]:
        """The paper's exercise range for θ1 and θ2 (rad)."""
        return (0.785, 1.57)


def default_parameters() -> KneeAnkleParameters:
    return KneeAnkleParameters()


def for_patient(patient: Patient) -> KneeAnkleParameters:
    """The patient's shank and thigh (de Leva), the rest of the body at the hip.

    The leg carries the load of one standing leg: half of the body above the
    hips (the paper's M is the body weight share above the hip)."""
    shank, thigh = segment(patient, "shank"), segment(patient, "thigh")
    foot = segment(patient, "foot")
    above_hips = patient.body_mass - 2 * (shank.mass + thigh.mass + foot.mass)
    return replace(
        KneeAnkleParameters(),
        shank_length=shank.length,
        thigh_length=thigh.length,
        shank_com=shank.length - shank.com,  # de Leva's shank CoM is measured from the knee
        thigh_com=thigh.length - thigh.com,  # and the thigh's from the hip
        shank_mass=shank.mass,
        thigh_mass=thigh.mass,
        shank_inertia=shank.inertia,
        thigh_inertia=thigh.inertia,
        load_mass=above_hips / 2,
        knee_lever=thigh.length / 2,
        ankle_load_mass=shank.mass,
        knee_load_mass=thigh.mass,
    )


# Joint coordinates (ankle, knee flexion) of the paper's postures.
REFERENCE_POSTURES: dict[str, tuple[float, ...]] = {
    "standing": (math.pi / 2, 0.0),
    "range_low": (0.785, math.pi - 2 * 0.785),
    "range_mid": (1.1775, math.pi - 2 * 1.1775),
}


def armature(p: KneeAnkleParameters) -> None:
    """No rotor inertia on the joints: the SEA sliders are separate states."""
    return None


def to_joint(theta1: float, theta2: float) -> tuple[float, float]:
    """Paper angles (θ1, θ2) to joint coordinates (ankle, knee flexion)."""
    return theta1, math.pi - theta1 - theta2


def to_paper(ankle: float, knee_flexion: float) -> tuple[float, float]:
    return ankle, math.pi - ankle - knee_flexion


def to_rigid(angle: np.ndarray, velocity: np.ndarray, accel: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Paper angles (θ1, θ2), their rates and accelerations in joint coordinates
    (ankle, knee flexion = π − θ1 − θ2)."""
    return (np.array([angle[0], math.pi - angle[0] - angle[1]]),
            np.array([velocity[0], -velocity[0] - velocity[1]]),
            np.array([accel[0], -accel[0] - accel[1]]))


def from_rigid(tau: np.ndarray) -> np.ndarray:
    """Joint-coordinate torques as the device's: ankle torque, knee *extension* torque."""
    return np.array([tau[0], -tau[1]])


def link_angles(angles: np.ndarray) -> np.ndarray:
    """World angle (from +x towards +z) of shank and thigh: θ1 from +x, θ2 from −x."""
    return np.array([angles[0], math.pi - angles[1]])


def stops(p: KneeAnkleParameters) -> np.ndarray:
    """The FMU's mechanical stops in joint coordinates, rows (low, high), rad."""
    return np.array([[p.ankle_min, p.ankle_max], [p.knee_flexion_min, p.knee_flexion_max]])


def brake_torques(p: KneeAnkleParameters) -> np.ndarray:
    """Holding torque of each joint's brake (the worm gears), N·m."""
    return np.array([p.ankle_brake_torque, p.knee_brake_torque])


def viscous_torque(p: KneeAnkleParameters, velocity: np.ndarray) -> np.ndarray:
    """Passive viscous torque at the joints (joint coordinates, N·m)."""
    return p.joint_damping * velocity


def continuous_state(p: KneeAnkleParameters, q: np.ndarray, v: np.ndarray, sensed: np.ndarray,
                     sensed_rate: np.ndarray) -> np.ndarray:
    """The FMU's continuous state for a measured state: joint coordinates q, v (rad, rad/s),
    and the springs' deflections and their rates (m, m/s; `sensed`, `sensed_rate`). The
    sliders sit at deflection = x_m − r s, with s = q1 (ankle), −q2 (knee)."""
    return np.array([q[0], q[1], v[0], v[1],
                     p.ankle_lever * q[0] + sensed[0], -p.knee_lever * q[1] + sensed[1],
                     p.ankle_lever * v[0] + sensed_rate[0], -p.knee_lever * v[1] + sensed_rate[1]])


def torque_capacity(p: KneeAnkleParameters) -> np.ndarray:
    """The most each joint's actuator delivers: saturation force × lever (N·m)."""
    return np.array([p.ankle_force_limit * p.ankle_lever, p.knee_force_limit * p.knee_lever])


def gravity_closed_form(p: KneeAnkleParameters, theta1: float, theta2: float) -> np.ndarray:
    """Eq. 19–20 generalised to CoMs at l_c1, l_c2: the static ankle torque and
    knee-extension torque (N·m). With l_c = l/2 it is the paper's formula."""
    g = p.gravity
    c1, c2 = math.cos(theta1), math.cos(theta2)
    g1 = (
        p.shank_mass * g * p.shank_com * c1
        + p.thigh_mass * g * (p.shank_length * c1 - p.thigh_com * c2)
        + p.load_mass * g * (p.shank_length * c1 - p.thigh_length * c2)
    )
    g2 = p.thigh_mass * g * p.thigh_com * c2 + p.load_mass * g * p.thigh_length * c2
    return np.array([g1, g2])


def urdf(p: KneeAnkleParameters) -> str:
    links = [
        Link("shank", p.shank_length, p.shank_mass, p.shank_com, p.shank_inertia),
        Link("thigh", p.thigh_length, p.thigh_mass, p.thigh_com, p.thigh_inertia, radius=0.05),
        point_mass("load", p.load_mass),
    ]
    lim, effort = stops(p), torque_capacity(p)
    joints = [
        Joint("ankle", "base", "shank", 0.0, COUNTER_CLOCKWISE, *lim[0], effort[0]),
        Joint("knee", "shank", "thigh", p.shank_length, COUNTER_CLOCKWISE, *lim[1], effort[1]),
    ]
    return chain_urdf("knee_ankle_sea", links, joints, fixed=[("load", "thigh", p.thigh_length)])


def _io(name: str, causality: str, unit: str, description: str, lim: float | None = None
        ) -> Variable:
    if causality == "input":
        return Variable(name, "input", "continuous", unit, description, start=0.0, min=-lim,
                        max=lim)
    return Variable(name, "output", "continuous", unit, description)


INPUTS = (
    _io("ankle_motor_force", "input", "N", "f_m1, ankle motor force through the transmission",
        1e4),
    _io("knee_motor_force", "input", "N", "f_m2, knee motor force through the transmission", 1e4),
    _io("human_ankle_torque", "input", "N.m", "τ_h1, the patient's ankle torque (raises θ1)",
        1e3),
    _io("human_knee_torque", "input", "N.m", "τ_h2, the patient's knee extension torque", 1e3),
    Variable("brake", "input", "continuous", "1",
             "joint brakes engagement, 0 released … 1 full", start=0.0, min=0.0, max=1.0),
)
OUTPUTS = (
    _io("ankle_angle", "output", "rad", "θ1, shank angle from the horizontal"),
    _io("knee_angle", "output", "rad", "θ2, thigh angle from the horizontal (backwards)"),
    _io("knee_flexion", "output", "rad", "π − θ1 − θ2, knee flexion"),
    _io("ankle_velocity", "output", "rad/s", "dθ1/dt"),
    _io("knee_velocity", "output", "rad/s", "dθ2/dt"),
    _io("ankle_acceleration", "output", "rad/s2", "d²θ1/dt²"),
    _io("knee_flexion_acceleration", "output", "rad/s2", "second derivative of knee flexion"),
    _io("ankle_motor_force_applied", "output", "N", "f_m1 after the actuator saturation"),
    _io("knee_motor_force_applied", "output", "N", "f_m2 after the actuator saturation"),
    _io("ankle_actuator_force", "output", "N", "f_a1, spring force on the load"),
    _io("knee_actuator_force", "output", "N", "f_a2, spring force on the load"),
    _io("ankle_spring_deflection", "output", "m", "ankle SEA spring deflection (force sensor)"),
    _io("knee_spring_deflection", "output", "m", "knee SEA spring deflection (force sensor)"),
    _io("ankle_device_torque", "output", "N.m", "l5 f_a1, exoskeleton torque at the ankle"),
    _io("knee_device_torque", "output", "N.m", "(l2/2) f_a2, exoskeleton knee extension torque"),
    _io("hip_x", "output", "m", "hip position, forward of the ankle"),
    _io("hip_y", "output", "m", "hip position, above the ankle"),
    _io("energy", "output", "J", "kinetic + potential + spring energy of leg and actuators"),
)


def fmu_definition(p: KneeAnkleParameters | None = None) -> FmuDefinition:
    p = p or default_parameters()
    return FmuDefinition(
        model_name=MODEL_NAME,
        description="Knee-ankle rehabilitation exoskeleton: 2-DOF leg with load at the hip, "
        "driven by two series elastic actuators (CINVESTAV 2014)",
        source_dir="knee_ankle_sea",
        variables=tuple(parameter_variables(p)) + INPUTS + OUTPUTS,
        n_states=8,
        step_size=1e-3,
    )


# The firmware (fmus/c/firmware/knee_ankle.c): the paper's PD gains, and the limits the
# device enforces.
PD_GAINS = ((502.0, 495.0), (41.0, 38.0))  # kp (N·m/rad), kd (N·m·s/rad), ankle and knee
# θ2's range: the paper's exercises use 0.785–1.57 rad; the stops allow a little more
KNEE_ANGLE_RANGE = (0.6, 1.75)  # rad
SPEED_CAP = (2.0, 2.0)  # rad/s
SENSORS = ("ankle_spring_deflection", "knee_spring_deflection", "ankle_actuator_force",
           "knee_actuator_force")
COMMAND_UNIT = "N"


def start_state(p: KneeAnkleParameters) -> tuple[np.ndarray, np.ndarray]:
    """The plant's start in the device's angles (rad) and their rates (rad/s)."""
    return (np.array([p.ankle_angle_start, p.knee_angle_start]),
            np.array([p.ankle_velocity_start, p.knee_velocity_start]))


def joint_inertia(p: KneeAnkleParameters) -> np.ndarray:
    """Each joint's own inertia (kg·m²), the mass matrix's diagonal at the start posture."""
    from fmus.rigid_body import load  # Pinocchio only where a model is built

    q = np.array(to_joint(p.ankle_angle_start, p.knee_angle_start))
    return np.diag(load(urdf(p), p.gravity, armature(p)).mass_matrix(q)).copy()


def device_definition(p: KneeAnkleParameters | None = None) -> FmuDefinition:
    """The knee–ankle's virtual device: this plant, its firmware and a simulated wearer."""
    p = p or default_parameters()
    (kp, kd) = PD_GAINS
    controller = (
        Variable("kp", "parameter", "fixed", "N.m/rad", "PD stiffness, ankle and knee",
                 start=kp, min=0.0, max=1e5, shape=(2,)),
        Variable("kd", "parameter", "fixed", "N.m.s/rad", "PD damping, ankle and knee",
                 start=kd, min=0.0, max=1e4, shape=(2,)),
        Variable("knee_angle_range", "parameter", "fixed", "rad",
                 "θ2's mechanical range the supervisor enforces", start=KNEE_ANGLE_RANGE,
                 min=-10.0, max=10.0, shape=(2,)),
    )
    device = controller + firmware_variables(
        2, len(SENSORS), ((p.ankle_min, p.ankle_max), KNEE_ANGLE_RANGE),
        tuple(start_state(p)[0]), SPEED_CAP)
    return virtual_device_definition(fmu_definition(p), DEVICE_MODEL_NAME, "knee_ankle",
                                     tuple(v.name for v in INPUTS), device)
