"""The vocabulary every device shares, simulated or real: run states, the
acknowledgement of a command, and the per-joint fields of a state sample.
The wire protocol (server/protocol.py) encodes exactly these."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from sessions.safety import SafetyFlag

__all__ = ["HOLDING_FLAGS", "JOINT_FIELDS", "Ack", "ControlMode", "RunState", "SafetyFlag"]

# Per joint, in this order, in every sample (SI units: rad, rad/s, rad, N·m,
# N·m, and the motor command in the device's own unit: N, N·m or V).
JOINT_FIELDS = ("angle", "velocity", "setpoint", "device_torque", "human_torque",
                "motor_command")

# Safety states in which a device holds the joints with its brakes: the torque that then
# acts is the brakes', not the wearer's.
HOLDING_FLAGS = SafetyFlag.ESTOP | SafetyFlag.FAULT | SafetyFlag.WATCHDOG


class ControlMode(IntEnum):
    """What the device's controller does with the setpoints.

    ASSIST: the device's own assistance (seed 000: PD tracking with k_g
    gravity share; seed 001: trajectory tracking scaled by the assist level;
    seed 002: k_g share of the static torque, the patient leads).
    POSITION: stiff position tracking of the setpoint (isometric holds,
    isokinetic ramps), with full gravity compensation.
    TORQUE: a constant load torque per joint (isotonic) plus the k_g
    gravity share; no position loop."""

    ASSIST = 0
    POSITION = 1
    TORQUE = 2


class RunState(IntEnum):
    IDLE = 0
    RUNNING = 1
    PAUSED = 2
    STOPPED = 3


@dataclass(frozen=True)
class Ack:
    """A device's answer to a command."""

    accepted: bool
    tick: int  # the control tick from which it takes effect (or was refused)
    message: str = ""
