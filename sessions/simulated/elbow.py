"""The elbow assist exoskeleton as a simulated device (seed 002).

The patient moves the forearm; the device adds the assist share k_g of the
static torque M L g cos θ, turned into armature voltage with the motor's
torque per volt, plus the back-EMF of the present speed so that the motor
does not brake the patient's motion. Near the therapist's range limits it
adds a stiff virtual wall. Holding is a position loop on the voltage.

The paper's dead-beat design regulates the accelerating torque with an
observer that estimates the gravity voltage as an input disturbance; it
cannot tell the patient's torque from gravity, so inside a session the
gravity share comes from the model, and the dead-beat loop is reproduced on
its own (`exotwin reproduce elbow`)."""

from __future__ import annotations

import math

import numpy as np

from fmus.elbow import JOINTS, KIND, ElbowParameters, torque_capacity
from sessions.device_interface import ControlMode
from sessions.safety import SafetyLimits
from sessions.simulated.physics import ControlInput, Measured

WALL_STIFFNESS = 40.0  # N·m/rad past the range of motion
WALL_DAMPING = 2.0  # N·m·s/rad
HOLD_STIFFNESS = 30.0  # N·m/rad
HOLD_DAMPING = 3.0  # N·m·s/rad


class ElbowPhysics:
    kind = KIND
    joints = JOINTS
    plant_inputs = ("armature_voltage", "human_torque", "brake")
    plant_outputs = ("elbow_angle", "elbow_velocity", "motor_torque", "armature_current",
                     "motor_speed", "applied_voltage")
    sensor_names = ("armature_current", "motor_speed", "applied_voltage")
    command_unit = "V"
    patient_sides = (("right",),)

    def __init__(self, parameters: ElbowParameters, side: str = "right") -> None:
        p = parameters
        self.parameters = p
        self.initial_angle = np.array([p.angle_start])
        self.patient_sides = ((side,),)
        # joint torque per volt at stall, and the back-EMF per joint rad/s
        self._torque_per_volt = p.gear_ratio * p.torque_constant / p.armature_resistance
        self._emf = p.back_emf_constant * p.gear_ratio
        self.joint_inertia = np.array([p.load_inertia + p.reflected_rotor_inertia])
        self.torque_capacity = torque_capacity(p)

    def limits(self) -> SafetyLimits:
        p = self.parameters
        return SafetyLimits(joints=self.joints, mechanical_range=((p.angle_min, p.angle_max),),
                            command_cap=(p.voltage_limit,), speed_cap=(4.0,))

    def static_torque(self, angle: np.ndarray) -> np.ndarray:
        return np.array([self.gravity_torque(float(angle[0]))])

    def measure(self, out: np.ndarray) -> Measured:
        return Measured(angle=out[0:1].copy(), velocity=out[1:2].copy(),
                        device_torque=out[2:3].copy(), sensors=out[3:6].copy())

    def _volts(self, torque: float, velocity: float) -> float:
        return torque / self._torque_per_volt + self._emf * velocity

    def gravity_torque(self, angle: float) -> float:
        return self.parameters.static_moment * math.cos(angle)

    def control(self, m: Measured, c: ControlInput) -> np.ndarray:
        theta, omega = float(m.angle[0]), float(m.velocity[0])
        if c.mode == ControlMode.POSITION:
            return self._position(theta, omega, float(c.target[0]), float(c.target_velocity[0]))
        torque = float(c.assist_gain[0]) * self.gravity_torque(theta)
        if c.mode == ControlMode.TORQUE:
            torque += float(c.load_torque[0])
        lo, hi = c.range_of_motion[0]
        if theta > hi:
            torque -= WALL_STIFFNESS * (theta - hi) + WALL_DAMPING * max(omega, 0.0)
        elif theta < lo:
            torque += WALL_STIFFNESS * (lo - theta) - WALL_DAMPING * min(omega, 0.0)
        return np.array([self._volts(torque, omega)])

    def _position(self, theta: float, omega: float, target: float, rate: float) -> np.ndarray:
        torque = (HOLD_STIFFNESS * (target - theta) + HOLD_DAMPING * (rate - omega)
                  + self.gravity_torque(theta))
        return np.array([self._volts(torque, omega)])

    def hold(self, m: Measured, hold_angle: np.ndarray, dt: float) -> np.ndarray:
        return self._position(float(m.angle[0]), float(m.velocity[0]), float(hold_angle[0]), 0.0)

    def inputs(self, command: np.ndarray, human_torque: np.ndarray, brake: float,
               out: np.ndarray) -> None:
        out[0] = command[0]
        out[1] = human_torque[0]
        out[2] = brake

    def reset(self) -> None:
        pass
