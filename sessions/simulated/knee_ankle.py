"""The knee–ankle SEA exoskeleton as a simulated device (seed 000).

Joint angles are the paper's absolute angles θ1 (shank) and θ2 (thigh); the
motor commands are the SEA motor forces (N); the patient's torques are the
ankle torque and the knee extension torque."""

from __future__ import annotations

import numpy as np

from fmus.knee_ankle import JOINTS, KIND, KneeAnkleParameters, to_joint, torque_capacity
from sessions.controllers.knee_ankle import KneeAnkleController, KneeAnkleGains
from sessions.device_interface import ControlMode
from sessions.safety import SafetyLimits
from sessions.simulated.physics import ControlInput, Measured

HOLD_GAIN = np.ones(2)  # full gravity compensation while holding


class KneeAnklePhysics:
    kind = KIND
    joints = JOINTS
    plant_inputs = ("ankle_motor_force", "knee_motor_force", "human_ankle_torque",
                    "human_knee_torque", "brake")
    plant_outputs = ("ankle_angle", "knee_angle", "ankle_velocity", "knee_velocity",
                     "ankle_device_torque", "knee_device_torque", "ankle_spring_deflection",
                     "knee_spring_deflection", "ankle_actuator_force", "knee_actuator_force")
    sensor_names = ("ankle_spring_deflection", "knee_spring_deflection",
                    "ankle_actuator_force", "knee_actuator_force")
    command_unit = "N"
    patient_sides = (("right",), ("right",))  # one leg; which one is the device's side

    def __init__(self, parameters: KneeAnkleParameters, gains: KneeAnkleGains | None = None,
                 side: str = "right") -> None:
        self.parameters = parameters
        self.controller = KneeAnkleController(parameters, gains)
        self.initial_angle = np.array([parameters.ankle_angle_start,
                                       parameters.knee_angle_start])
        self.patient_sides = ((side,), (side,))
        rigid = self.controller._rigid
        q = np.array(to_joint(*self.initial_angle))
        self.joint_inertia = np.diag(rigid.mass_matrix(q)).copy()
        self.torque_capacity = torque_capacity(parameters)

    def limits(self) -> SafetyLimits:
        p = self.parameters
        return SafetyLimits(
            joints=self.joints,
            # the paper's exercise range is 0.785–1.57 rad; the stops allow a little more
            mechanical_range=((p.ankle_min, p.ankle_max), (0.6, 1.75)),
            command_cap=(p.ankle_force_limit, p.knee_force_limit),
            speed_cap=(2.0, 2.0),
        )

    def static_torque(self, angle: np.ndarray) -> np.ndarray:
        """g(θ): ankle and knee-extension torques that hold the leg still (N·m)."""
        return self.controller.gravity(angle)

    def measure(self, out: np.ndarray) -> Measured:
        return Measured(angle=out[0:2].copy(), velocity=out[2:4].copy(),
                        device_torque=out[4:6].copy(), sensors=out[6:10].copy())

    def control(self, m: Measured, c: ControlInput) -> np.ndarray:
        ctl = self.controller
        if c.mode == ControlMode.POSITION:
            return ctl(m.angle, m.velocity, c.target, HOLD_GAIN)
        if c.mode == ControlMode.TORQUE:
            torque = c.assist_gain * ctl.gravity(m.angle) + c.load_torque
            return ctl.motor_forces(torque)
        return ctl(m.angle, m.velocity, c.target, c.assist_gain)

    def hold(self, m: Measured, hold_angle: np.ndarray, dt: float) -> np.ndarray:
        return self.controller(m.angle, m.velocity, hold_angle, HOLD_GAIN)

    def inputs(self, command: np.ndarray, human_torque: np.ndarray, brake: float,
               out: np.ndarray) -> None:
        out[0:2] = command
        out[2:4] = human_torque
        out[4] = brake

    def reset(self) -> None:
        pass
