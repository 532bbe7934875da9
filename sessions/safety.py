"""The safety vocabulary: the flags of the safety word, a device's limits and the events
a session hears.

The rules themselves run every tick in the device path, in the firmware (the C
supervisor of fmus/c/firmware/supervisor.c in a simulated device, a real device's
own firmware), so they hold whatever the page, the protocol or the network does:
- the therapist's range of motion is clamped into the mechanical range, and
  every setpoint into the therapist's range;
- a measured angle beyond the range by more than `margin` or a joint faster
  than its speed cap latches a safe stop;
- every motor command is capped (force, torque or voltage, per device);
- an emergency stop latches a safe stop until it is cleared;
- a device that hears nothing from its session for `watchdog` seconds
  holds still.
A safe stop means hold: the device brakes the joints where they are (a leg
exoskeleton must not drop its patient). Every refusal and every safety event
comes back with a reason the therapist can read.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntFlag

from fmus import virtual_device


class SafetyFlag(IntFlag):
    """Bits of the safety word in every state sample (docs/device-protocol.md)."""

    ESTOP = 1 << 0  # emergency stop latched: the device holds
    ROM_LIMIT = 1 << 1  # a setpoint was clamped into the range of motion
    TORQUE_CAP = 1 << 2  # a motor command was capped
    WATCHDOG = 1 << 3  # no command from the session within the watchdog time
    FAULT = 1 << 4  # a latched safe stop (range exceeded, over-speed)
    SENSOR_FAULT = 1 << 5  # a measurement is not a finite number
    OVER_VELOCITY = 1 << 6  # a joint exceeded its speed cap



# s without any command before a device holds (WATCHDOG); docs/device-protocol.md §5.3
WATCHDOG_TIMEOUT_S = virtual_device.WATCHDOG


@dataclass(frozen=True)
class SafetyLimits:
    """What a device may never exceed, in SI units."""

    joints: tuple[str, ...]
    mechanical_range: tuple[tuple[float, float], ...]  # rad, per joint
    command_cap: tuple[float, ...]  # per motor command, in its unit (N, N·m or V)
    speed_cap: tuple[float, ...]  # rad/s, per joint
    margin: float = virtual_device.SAFETY_MARGIN  # rad (5°) past the range before a safe stop
    watchdog: float = WATCHDOG_TIMEOUT_S  # s without any command from the session


@dataclass(frozen=True)
class SafetyEvent:
    kind: str  # "refused", "estop", "safe_stop", "watchdog", "cleared", "rom_clamp"
    message: str
    joint: str | None = None
