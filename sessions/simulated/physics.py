"""What differs between the three devices, behind one small interface.

Each kind says which FMU variables it drives and reads, how its controller
turns a setpoint into motor commands, and how it holds still. The generic
loop in `device.py` does the rest.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from sessions.device_interface import ControlMode
from sessions.safety import SafetyLimits


@dataclass
class Measured:
    """One sample of what the device senses (SI units, per joint)."""

    angle: np.ndarray  # rad
    velocity: np.ndarray  # rad/s
    device_torque: np.ndarray  # N·m delivered by the actuators
    sensors: np.ndarray  # device-specific channels, named by `sensor_names`


@dataclass
class ControlInput:
    """Everything the session has asked of the device, as of this tick."""

    mode: ControlMode
    target: np.ndarray  # rad, inside the range of motion
    target_velocity: np.ndarray  # rad/s
    target_acceleration: np.ndarray  # rad/s²
    assist_gain: np.ndarray  # k_g per joint, [0, 1]
    load_torque: np.ndarray  # N·m per joint (TORQUE mode)
    range_of_motion: np.ndarray  # rad, (joints, 2)
    dt: float  # s


class DevicePhysics(Protocol):
    kind: str
    joints: tuple[str, ...]
    parameters: Any
    plant_inputs: tuple[str, ...]
    plant_outputs: tuple[str, ...]
    sensor_names: tuple[str, ...]
    command_unit: str  # of the motor command: "N", "N.m" or "V"
    initial_angle: np.ndarray  # rad
    patient_sides: tuple[tuple[str, ...], ...]  # body sides acting on each joint
    joint_inertia: np.ndarray  # kg·m², diagonal of the mass matrix at the start posture
    torque_capacity: np.ndarray  # N·m, the most each joint's actuators deliver

    def limits(self) -> SafetyLimits: ...

    def measure(self, outputs: np.ndarray) -> Measured: ...

    def static_torque(self, angle: np.ndarray) -> np.ndarray:
        """Joint torques that hold the posture still against gravity (N·m)."""
        ...

    def control(self, m: Measured, c: ControlInput) -> np.ndarray:
        """Motor commands for this tick."""
        ...

    def hold(self, m: Measured, hold_angle: np.ndarray, dt: float) -> np.ndarray: ...

    def inputs(self, command: np.ndarray, human_torque: np.ndarray, brake: float,
               out: np.ndarray) -> None:
        """Fill the plant's input vector: motor commands, human torques and the
        joint brakes' engagement (0 released, 1 full)."""
        ...

    def reset(self) -> None:
        """Clear controller state (integrators) for a new run."""
        ...
