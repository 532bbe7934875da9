"""The sit-to-stand exoskeleton as a simulated device (seed 001).

The device tracks the protocol's Bézier setpoints with the thesis' GPI
controller (or its PID tracking), scaled by the assist level, and splits the
torque equally between the left and right actuators. The motor command per
joint is the total of both sides (N·m)."""

from __future__ import annotations

from typing import Literal

import numpy as np

from fmus.devices import DEVICES
from fmus.sit_to_stand import JOINTS, KIND, SEATED, SIDES, SitToStandParameters, torque_capacity
from sessions.controllers.gpi import GPIController
from sessions.controllers.joint_pid import PD_REGULATION_GAINS, TRACKING_GAINS_NO_PATIENT, JointPID
from sessions.device_interface import ControlMode
from sessions.safety import SafetyLimits
from sessions.simulated.physics import ControlInput, Measured

Tracking = Literal["gpi", "pid"]


class SitToStandPhysics:
    kind = KIND
    joints = JOINTS
    plant_inputs = tuple(f"{j}_torque_{s}" for j in JOINTS for s in SIDES) + tuple(
        f"human_{j}_torque" for j in JOINTS) + ("brake",)
    plant_outputs = (
        tuple(f"{j}_angle" for j in JOINTS) + tuple(f"{j}_velocity" for j in JOINTS)
        + tuple(f"{j}_device_torque" for j in JOINTS)
        + ("seat_reaction", "seated", "com_x", "com_y")
    )
    sensor_names = ("seat_reaction", "seated", "com_x", "com_y")
    command_unit = "N.m"
    patient_sides = (SIDES, SIDES, SIDES)

    def __init__(self, parameters: SitToStandParameters, tracking: Tracking = "gpi") -> None:
        self.parameters = parameters
        self.initial_angle = np.array([parameters.ankle_angle_start,
                                       parameters.knee_angle_start,
                                       parameters.hip_angle_start])
        self._rigid = DEVICES[KIND].rigid_body(parameters)
        # The independent-joint laws act on accelerations; J_e turns them into
        # torques with each joint's own inertia at the seated posture.
        inertia = np.diag(self._rigid.mass_matrix(SEATED)).copy()
        self.joint_inertia = inertia
        limit = torque_capacity(parameters)  # both sides
        if tracking == "gpi":
            self.tracker: GPIController | JointPID = GPIController(
                effective_inertia=inertia, torque_limit=limit)
        elif tracking == "pid":
            self.tracker = JointPID(TRACKING_GAINS_NO_PATIENT, effective_inertia=1.0,
                                    torque_limit=limit)
        else:
            raise ValueError(f"tracking must be 'gpi' or 'pid', not {tracking!r}")
        self.holder = JointPID(PD_REGULATION_GAINS, torque_limit=limit)
        self._limit = limit
        self.torque_capacity = limit

    def limits(self) -> SafetyLimits:
        p = self.parameters
        return SafetyLimits(joints=self.joints,
                            mechanical_range=tuple(map(tuple, p.joint_limits())),
                            # the thesis' rise peaks near 4 rad/s at hip and knee
                            command_cap=tuple(self._limit), speed_cap=(4.0, 7.0, 7.0))

    def static_torque(self, angle: np.ndarray) -> np.ndarray:
        """G(q) that holds the body still off the seat (N·m)."""
        return self._rigid.gravity_torques(angle)

    def measure(self, out: np.ndarray) -> Measured:
        return Measured(angle=out[0:3].copy(), velocity=out[3:6].copy(),
                        device_torque=out[6:9].copy(), sensors=out[9:13].copy())

    def control(self, m: Measured, c: ControlInput) -> np.ndarray:
        if c.mode == ControlMode.TORQUE:
            return c.assist_gain * self._rigid.gravity_torques(m.angle) + c.load_torque
        tau = self.tracker.step(m.angle, m.velocity, c.target, c.target_velocity,
                                c.target_acceleration, c.dt)
        return tau if c.mode == ControlMode.POSITION else c.assist_gain * tau

    def hold(self, m: Measured, hold_angle: np.ndarray, dt: float) -> np.ndarray:
        zero = np.zeros(3)
        brake = self.holder.step(m.angle, m.velocity, hold_angle, zero, zero, dt)
        return brake + self._rigid.gravity_torques(m.angle)

    def inputs(self, command: np.ndarray, human_torque: np.ndarray, brake: float,
               out: np.ndarray) -> None:
        out[0:6] = np.repeat(command / 2, 2)  # left, right per joint
        out[6:9] = human_torque
        out[9] = brake

    def reset(self) -> None:
        self.tracker.reset()
        self.holder.reset()
