"""Elbow assist exoskeleton (seed 002): DC motor, gear, forearm with a load.

The paper identifies the motor from armature voltage to shaft speed as a
first-order ARX model at h = 62.5 ms (a = −0.684190, b = 2.639179) and gives
the torque model's gain R = J b (N1/N2) / h = 0.0563, but neither the motor's
constants nor M, L, N1/N2. The continuous parameters here are chosen so that
the zero-order-hold discretization of the plant reproduces exactly those
numbers (see `discretize`): a 50:1 gear and a 0.30 m bar whose load makes
J·N1/N2 = 1/750 kg·m² exactly — the value the paper's printed feedback gain
L = [−26.3269, 2.1665] needs (R = b/(750 h) = 0.05630; the rounded R = 0.0563
would give −26.3281) — a 1e-5 kg·m² rotor, and the electrical constants that
follow from a and b.

Angle: θ is the forearm's elevation above the horizontal, so that the static
torque is the paper's M L g cos θ (eq. 7); the joint stops are 0 and 150°.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from fmus.anthropometry import Patient, lump, segment
from fmus.urdf import COUNTER_CLOCKWISE, Joint, Link, chain_urdf, point_mass
from fmus.variables import FmuDefinition, Variable, param, parameter_variables
from fmus.virtual_device import firmware_variables, virtual_device_definition

KIND = "elbow"
MODEL_NAME = "ElbowAssist"
JOINTS = ("elbow",)
DEVICE_MODEL_NAME = "ElbowAssistDevice"  # the virtual device: plant + firmware + wearer
DEG = math.pi / 180

# The paper's identification (eq. 5, Table 1).
IDENTIFIED_A = -0.684190
IDENTIFIED_B = 2.639179  # (rad/s)/V
IDENTIFICATION_STEP = 0.0625  # s
PAPER_R = 0.0563

_GEAR, _ROTOR, _L = 50.0, 1e-5, 0.30
_M = _GEAR / (750.0 * _L**2)  # kg: J N1/N2 = M L² / n = 1/750 kg·m²
_K2 = -math.log(-IDENTIFIED_A) / IDENTIFICATION_STEP  # 1/s, pole of k1/(s + k2)
_K1 = IDENTIFIED_B * _K2 / (1 + IDENTIFIED_A)  # (rad/s²)/V
_KE = _K2 / _K1  # V·s/rad; with no friction k2/k1 = K_e
_JEQ = _ROTOR + _M * _L**2 / _GEAR**2  # kg·m² at the motor shaft
_RA = _KE / (_K1 * _JEQ)  # Ohm, from k1 = K_t / (R_a J_eq), K_t = K_e in SI


@dataclass(frozen=True)
class ElbowParameters:
    load_mass: float = param(_M, "kg", "M, point load at the end of the bar (chosen: gives R)",
                             min=0.0, max=50.0)
    bar_length: float = param(_L, "m", "L, elbow to the load (chosen: gives R)",
                              min=0.05, max=1.0)
    gear_ratio: float = param(_GEAR, "1", "N2/N1, motor turns per joint turn (chosen)",
                              min=1.0, max=1000.0)
    rotor_inertia: float = param(_ROTOR, "kg.m2", "motor rotor inertia (chosen)",
                                 min=0.0, max=1.0)
    torque_constant: float = param(_KE, "N.m/A", "K_t, from the identified a, b", min=1e-6,
                                   max=100.0)
    back_emf_constant: float = param(_KE, "V.s/rad", "K_e, from the identified a, b",
                                     min=0.0, max=100.0)
    armature_resistance: float = param(_RA, "Ohm", "R_a, from the identified a, b", min=1e-6,
                                       max=1e15)
    motor_friction: float = param(0.0, "N.m.s/rad", "viscous friction at the motor shaft",
                                  min=0.0, max=10.0)
    forearm_mass: float = param(0.0, "kg", "the patient's forearm and hand (0: the paper's bar)",
                                min=0.0, max=20.0)
    forearm_com: float = param(0.0, "m", "elbow to the forearm-and-hand CoM", min=0.0, max=1.0)
    forearm_inertia: float = param(0.0, "kg.m2", "forearm and hand about their CoM",
                                   min=0.0, max=5.0)
    voltage_limit: float = param(45.0, "V", "armature voltage saturation (paper: 45 V)",
                                 min=0.0, max=1000.0)
    brake_holding_torque: float = param(15.0, "N.m", "joint brake at full engagement (chosen: "
                                        "about 3× the motor's stall torque)", min=0.0, max=500.0)
    brake_slip_velocity: float = param(0.02, "rad/s", "speed over which the brake's friction "
                                       "builds up", min=1e-4, max=1.0)
    angle_min: float = param(0.0, "rad", "joint stop", min=-10.0, max=10.0)
    angle_max: float = param(150 * DEG, "rad", "joint stop (150°)", min=-10.0, max=10.0)
    gravity: float = param(9.81, "m/s2", "gravitational acceleration", min=0.0, max=20.0)
    angle_start: float = param(30 * DEG, "rad", "initial θ", min=-10.0, max=10.0)
    velocity_start: float = param(0.0, "rad/s", "initial dθ/dt", min=-100.0, max=100.0)
    internal_step: float = param(1e-3, "s", "longest integration step (error-controlled "
                                 "Dormand–Prince 5(4) shortens it where needed)",
                                 min=1e-7, max=0.01)

    @property
    def load_inertia(self) -> float:
        """Inertia of bar load and forearm about the elbow (kg·m²)."""
        return (self.load_mass * self.bar_length**2 + self.forearm_inertia
                + self.forearm_mass * self.forearm_com**2)

    @property
    def static_moment(self) -> float:
        """Static torque with the forearm horizontal, Σ m d g (N·m)."""
        return (self.load_mass * self.bar_length + self.forearm_mass * self.forearm_com) \
            * self.gravity

    @property
    def reflected_rotor_inertia(self) -> float:
        return self.rotor_inertia * self.gear_ratio**2


def default_parameters() -> ElbowParameters:
    return ElbowParameters()


def for_patient(patient: Patient) -> ElbowParameters:
    fore, hand = segment(patient, "forearm"), segment(patient, "hand")
    arm = lump([(fore, fore.com), (hand, fore.length + hand.com)], fore.length + hand.length)
    return replace(ElbowParameters(), forearm_mass=arm.mass, forearm_com=arm.com,
                   forearm_inertia=arm.inertia)


REFERENCE_POSTURES: dict[str, tuple[float, ...]] = {
    "horizontal": (0.0,),
    "45_degrees": (45 * DEG,),
    "90_degrees": (90 * DEG,),
}


def armature(p: ElbowParameters) -> list[float]:
    """The rotor's inertia as the joint sees it, J_r n² (kg·m²)."""
    return [p.reflected_rotor_inertia]


def stops(p: ElbowParameters) -> np.ndarray:
    """The FMU's mechanical stops, rows (low, high), rad."""
    return np.array([[p.angle_min, p.angle_max]])


def brake_torques(p: ElbowParameters) -> np.ndarray:
    """Holding torque of the joint brake, N·m."""
    return np.array([p.brake_holding_torque])


def viscous_torque(p: ElbowParameters, velocity: np.ndarray) -> np.ndarray:
    """The motor's viscous friction as the joint feels it, through the gear (N·m)."""
    return p.gear_ratio**2 * p.motor_friction * velocity


def torque_capacity(p: ElbowParameters) -> np.ndarray:
    """The most the motor delivers at the joint: stall torque at the voltage limit (N·m)."""
    return np.array([p.voltage_limit * (p.gear_ratio * p.torque_constant
                                        / p.armature_resistance)])


def continuous_state(p: ElbowParameters, q: np.ndarray, v: np.ndarray, sensed: np.ndarray,
                     sensed_rate: np.ndarray) -> np.ndarray:
    """The FMU's continuous state (θ, dθ/dt) for a measured joint state (rad, rad/s)."""
    return np.array([q[0], v[0]])


def motor_speed_model(p: ElbowParameters) -> tuple[float, float]:
    """(k1, k2) of the linear speed model ω' = −k2 ω + k1 u (gravity aside)."""
    j_eq = p.rotor_inertia + p.load_inertia / p.gear_ratio**2
    k1 = p.torque_constant / (p.armature_resistance * j_eq)
    k2 = (p.torque_constant * p.back_emf_constant / p.armature_resistance
          + p.motor_friction) / j_eq
    return k1, k2


def discretize(p: ElbowParameters, h: float = IDENTIFICATION_STEP) -> tuple[float, float, float]:
    """Zero-order-hold discretization: (a, b) of H(z) = b / (z + a) for the
    motor speed, and the gain R = J b (N1/N2) / h of G(z) (eq. 9)."""
    k1, k2 = motor_speed_model(p)
    pole = math.exp(-k2 * h)
    b = k1 / k2 * (1 - pole)
    big_r = p.load_mass * p.bar_length**2 * b / (p.gear_ratio * h)
    return -pole, b, big_r


def gravity_torque(p: ElbowParameters, theta: float) -> float:
    """M L g cos θ (plus the forearm), N·m."""
    return p.static_moment * math.cos(theta)


def urdf(p: ElbowParameters) -> str:
    links = [
        Link("forearm", p.bar_length, p.forearm_mass, p.forearm_com, p.forearm_inertia,
             radius=0.035),
        point_mass("load", p.load_mass),
    ]
    joints = [Joint("elbow", "base", "forearm", 0.0, COUNTER_CLOCKWISE, *stops(p)[0],
                    torque_capacity(p)[0])]
    return chain_urdf("elbow_assist", links, joints, fixed=[("load", "forearm", p.bar_length)])


def _out(name: str, unit: str, description: str) -> Variable:
    return Variable(name, "output", "continuous", unit, description)


INPUTS = (
    Variable("armature_voltage", "input", "continuous", "V",
             "commanded armature voltage (saturated at ±voltage_limit)", start=0.0, min=-1000.0,
             max=1000.0),
    Variable("human_torque", "input", "continuous", "N.m",
             "the patient's elbow torque (raises θ)", start=0.0, min=-500.0, max=500.0),
    Variable("brake", "input", "continuous", "1",
             "joint brake engagement, 0 released … 1 full", start=0.0, min=0.0, max=1.0),
)
OUTPUTS = (
    _out("elbow_angle", "rad", "θ, forearm elevation above the horizontal"),
    _out("elbow_velocity", "rad/s", "dθ/dt"),
    _out("elbow_acceleration", "rad/s2", "d²θ/dt²"),
    _out("motor_speed", "rad/s", "ω, motor shaft speed (N2/N1 dθ/dt)"),
    _out("applied_voltage", "V", "armature voltage after saturation"),
    _out("armature_current", "A", "armature current"),
    _out("motor_torque", "N.m", "actuator torque at the joint, N2/N1 K_t i"),
    _out("gravity_torque", "N.m", "static torque (M L + m_f l_f) g cos θ"),
    _out("joint_torque", "N.m", "paper's τ: J θ'' + static torque, the torque on the structure"),
    _out("energy", "J", "kinetic (load, forearm, rotor) + potential energy"),
)


def fmu_definition(p: ElbowParameters | None = None) -> FmuDefinition:
    p = p or default_parameters()
    return FmuDefinition(
        model_name=MODEL_NAME,
        description="Elbow assist exoskeleton: armature-controlled DC motor, gear, forearm "
        "with a point load, gravity and joint stops",
        source_dir="elbow_assist",
        variables=tuple(parameter_variables(p)) + INPUTS + OUTPUTS,
        n_states=2,
        step_size=1e-3,
    )


# The firmware's laws (fmus/c/firmware/elbow.c): a virtual wall past the therapist's
# range, and the position loop used for POSITION and for holding.
SPEED_CAP = 4.0  # rad/s
SENSORS = ("armature_current", "motor_speed", "applied_voltage")
COMMAND_UNIT = "V"


def start_state(p: ElbowParameters) -> tuple[np.ndarray, np.ndarray]:
    """The plant's start in the device's angles (rad) and their rates (rad/s)."""
    return np.array([p.angle_start]), np.array([p.velocity_start])


def joint_inertia(p: ElbowParameters) -> np.ndarray:
    """What the elbow moves (kg·m²): the forearm with its load and the reflected rotor."""
    return np.array([p.load_inertia + p.reflected_rotor_inertia])


def _firmware_param(name: str, value: float, unit: str, description: str) -> Variable:
    return Variable(name, "parameter", "fixed", unit, description, start=value, min=0.0,
                    max=1e4)


def _deadbeat_design(name: str, description: str, shape: tuple[int, ...]) -> Variable:
    return Variable(name, "parameter", "fixed", "1", description, start=(0.0,) * math.prod(shape),
                    min=-1e6, max=1e6, shape=shape)


# The paper's dead-beat regulator (fmus/c/firmware/deadbeat.c), the ASSIST law when
# `deadbeat` is 1; its design (sessions/controllers/elbow.py) arrives as these numbers.
DEADBEAT = (
    Variable("deadbeat", "parameter", "fixed", "1", "ASSIST by 0: the gravity model's k_g "
             "share, 1: the paper's dead-beat regulator (k_g of the observed disturbance)",
             start=0.0, min=0.0, max=1.0),
    Variable("deadbeat_order", "parameter", "fixed", "1", "observer order: 2 [τ, x₂], 3 with "
             "the input disturbance v", start=3.0, min=2.0, max=3.0),
    Variable("deadbeat_sample_time", "parameter", "fixed", "s", "the period the design is "
             "dead-beat at; control_period must equal it", start=IDENTIFICATION_STEP,
             min=1e-5, max=0.1),
    _deadbeat_design("deadbeat_phi", "observer state matrix Φ (Φ_a), row-major", (3, 3)),
    _deadbeat_design("deadbeat_gamma", "observer input vector Γ, per volt", (3,)),
    _deadbeat_design("deadbeat_c", "output row of the measured motor speed", (3,)),
    _deadbeat_design("deadbeat_l", "state feedback L (u = −L x̂)", (2,)),
    _deadbeat_design("deadbeat_k", "observer gain K", (3,)),
    Variable("deadbeat_estimate", "output", "discrete", "1", "the observer's x̂(k+1|k): "
             "τ̂ (N·m), x̂₂ (V), v̂ (V)", shape=(3,)),
)


def device_definition(p: ElbowParameters | None = None) -> FmuDefinition:
    """The elbow's virtual device: this plant, its firmware and a simulated wearer."""
    p = p or default_parameters()
    controller = (
        _firmware_param("wall_stiffness", 40.0, "N.m/rad", "virtual wall past the range"),
        _firmware_param("wall_damping", 2.0, "N.m.s/rad", "virtual wall damping"),
        _firmware_param("hold_stiffness", 30.0, "N.m/rad", "position loop stiffness"),
        _firmware_param("hold_damping", 3.0, "N.m.s/rad", "position loop damping"),
    ) + DEADBEAT
    device = controller + firmware_variables(
        1, len(SENSORS), ((p.angle_min, p.angle_max),), tuple(start_state(p)[0]), (SPEED_CAP,))
    return virtual_device_definition(fmu_definition(p), DEVICE_MODEL_NAME, "elbow",
                                     tuple(v.name for v in INPUTS), device)
