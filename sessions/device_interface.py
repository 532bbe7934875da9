"""The vocabulary every device shares, simulated or real: run states, the
acknowledgement of a command, and the per-joint fields of a state sample.
The wire protocol (server/protocol.py) encodes exactly these."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from sessions.safety import SafetyFlag

__all__ = ["JOINT_FIELDS", "Ack", "RunState", "SafetyFlag"]

# Per joint, in this order, in every sample (SI units: rad, rad/s, rad, N·m,
# N·m, and the motor command in the device's own unit: N, N·m or V).
JOINT_FIELDS = ("angle", "velocity", "setpoint", "device_torque", "human_torque",
                "motor_command")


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
