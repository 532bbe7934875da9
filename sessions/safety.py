"""The safety supervisor: the rules a device enforces on itself, every tick.

It sits in the device path (inside a simulated device here, in the firmware
of a real one), so it holds whatever the page, the protocol or the network
does:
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

from dataclasses import dataclass, field
from enum import IntFlag

import numpy as np


class SafetyFlag(IntFlag):
    """Bits of the safety word in every state sample (docs/device-protocol.md)."""

    ESTOP = 1 << 0  # emergency stop latched: the device holds
    ROM_LIMIT = 1 << 1  # a setpoint was clamped into the range of motion
    TORQUE_CAP = 1 << 2  # a motor command was capped
    WATCHDOG = 1 << 3  # no command from the session within the watchdog time
    FAULT = 1 << 4  # a latched safe stop (range exceeded, over-speed)
    SENSOR_FAULT = 1 << 5  # a measurement is not a finite number
    OVER_VELOCITY = 1 << 6  # a joint exceeded its speed cap


# Plain ints for the per-tick bit operations (IntFlag arithmetic is slow).
_ESTOP, _ROM_LIMIT, _TORQUE_CAP, _WATCHDOG, _FAULT, _SENSOR_FAULT, _OVER_VELOCITY = (
    int(f) for f in (SafetyFlag.ESTOP, SafetyFlag.ROM_LIMIT, SafetyFlag.TORQUE_CAP,
                     SafetyFlag.WATCHDOG, SafetyFlag.FAULT, SafetyFlag.SENSOR_FAULT,
                     SafetyFlag.OVER_VELOCITY))
_LATCHED = _ESTOP | _FAULT | _WATCHDOG


# s without any command before a device holds (WATCHDOG); docs/device-protocol.md §5.3
WATCHDOG_TIMEOUT_S = 0.5


@dataclass(frozen=True)
class SafetyLimits:
    """What a device may never exceed, in SI units."""

    joints: tuple[str, ...]
    mechanical_range: tuple[tuple[float, float], ...]  # rad, per joint
    command_cap: tuple[float, ...]  # per motor command, in its unit (N, N·m or V)
    speed_cap: tuple[float, ...]  # rad/s, per joint
    margin: float = 0.087  # rad (5°) past the range before a safe stop
    watchdog: float = WATCHDOG_TIMEOUT_S  # s without any command from the session


@dataclass(frozen=True)
class SafetyEvent:
    kind: str  # "refused", "estop", "safe_stop", "watchdog", "cleared", "rom_clamp"
    message: str
    joint: str | None = None


@dataclass
class Supervisor:
    limits: SafetyLimits
    range_of_motion: np.ndarray = field(init=False)
    estop: bool = field(default=False, init=False)
    fault: str | None = field(default=None, init=False)
    flags: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        self._mechanical = np.array(self.limits.mechanical_range, dtype=float)
        self.range_of_motion = self._mechanical.copy()
        self._cap = np.array(self.limits.command_cap, dtype=float)
        self._speed = np.array(self.limits.speed_cap, dtype=float)
        # float copies for the per-tick checks
        self._rom = self.range_of_motion.tolist()
        self._caps = self._cap.tolist()
        self._speeds = self._speed.tolist()
        self._silent_for = 0.0

    @property
    def holding(self) -> bool:
        """True while the device must hold still (e-stop, fault or watchdog)."""
        return self.estop or self.fault is not None or bool(self.flags & _WATCHDOG)

    # ---------------------------------------------------------- therapist's settings

    def set_range_of_motion(self, joint: int, low: float, high: float
                            ) -> tuple[np.ndarray, list[SafetyEvent]]:
        """Set one joint's allowed range; returns the range in force and what
        was refused or clamped. A range is clamped into the mechanical one."""
        name = self.limits.joints[joint]
        if not (np.isfinite(low) and np.isfinite(high)) or low >= high:
            return self.range_of_motion[joint].copy(), [SafetyEvent(
                "refused", f"range of motion for {name} refused: need low < high, got "
                f"[{low:.3f}, {high:.3f}] rad", name)]
        lo_mech, hi_mech = self._mechanical[joint]
        new = np.array([max(low, lo_mech), min(high, hi_mech)])
        events = []
        if new[0] >= new[1]:
            return self.range_of_motion[joint].copy(), [SafetyEvent(
                "refused", f"range of motion for {name} refused: [{low:.3f}, {high:.3f}] rad "
                f"lies outside the mechanical range [{lo_mech:.3f}, {hi_mech:.3f}] rad", name)]
        if new[0] != low or new[1] != high:
            events.append(SafetyEvent(
                "rom_clamp", f"range of motion for {name} clamped to the mechanical range: "
                f"[{new[0]:.3f}, {new[1]:.3f}] rad", name))
        self.range_of_motion[joint] = new
        self._rom = self.range_of_motion.tolist()
        return new.copy(), events

    # ---------------------------------------------------------- every tick

    def heard_from_session(self) -> None:
        self._silent_for = 0.0

    def clamp_setpoint(self, target: np.ndarray) -> np.ndarray:
        """The setpoint inside the therapist's range."""
        values = target.tolist()
        clamped = False
        for j, (lo, hi) in enumerate(self._rom):
            x = values[j]
            if x < lo or x > hi:
                values[j] = lo if x < lo else hi
                clamped = True
        if not clamped:
            return target
        self.flags |= _ROM_LIMIT
        return np.array(values)

    def cap_command(self, command: np.ndarray) -> np.ndarray:
        values = command.tolist()
        capped = False
        for j, cap in enumerate(self._caps):
            x = values[j]
            if x > cap or x < -cap:
                values[j] = cap if x > cap else -cap
                capped = True
        if not capped:
            return command
        self.flags |= _TORQUE_CAP
        return np.array(values)

    def check(self, angle: np.ndarray, velocity: np.ndarray, dt: float) -> list[SafetyEvent]:
        """Inspect the measured state; latches a safe stop when a rule breaks.

        Runs every control tick, so the common case (nothing wrong) is a few
        float comparisons; the reasons are worked out only when needed."""
        self.flags &= _LATCHED
        self._silent_for += dt
        watchdog = self._silent_for > self.limits.watchdog
        m = self.limits.margin
        suspect = False
        for (lo, hi), cap, x, w in zip(self._rom, self._speeds, angle.tolist(),
                                       velocity.tolist(), strict=True):
            # written so that NaN (which fails every comparison) is suspect too
            if not (lo - m <= x <= hi + m and -cap <= w <= cap):
                suspect = True
        if not suspect and watchdog == bool(self.flags & _WATCHDOG):
            return []
        return self._explain(angle, velocity, watchdog)

    def _explain(self, angle: np.ndarray, velocity: np.ndarray, watchdog: bool
                 ) -> list[SafetyEvent]:
        events: list[SafetyEvent] = []
        if not (np.all(np.isfinite(angle)) and np.all(np.isfinite(velocity))):
            self.flags |= _SENSOR_FAULT
            return self._latch("measurement is not a number (sensor fault)", None)
        if watchdog and not self.flags & _WATCHDOG:
            self.flags |= _WATCHDOG
            events.append(SafetyEvent(
                "watchdog", f"no command from the session for {self.limits.watchdog:.2f} s: "
                "holding the joints where they are"))
        elif not watchdog and self.flags & _WATCHDOG:
            self.flags &= ~_WATCHDOG
            events.append(SafetyEvent("cleared", "session is back: watchdog hold released"))
        if self.fault is None:
            m = self.limits.margin
            outside = ((angle < self.range_of_motion[:, 0] - m)
                       | (angle > self.range_of_motion[:, 1] + m))
            for j in np.flatnonzero(outside)[:1]:
                name = self.limits.joints[j]
                lo, hi = self.range_of_motion[j]
                events += self._latch(
                    f"{name} at {np.degrees(angle[j]):.1f}° is more than "
                    f"{np.degrees(m):.0f}° outside the allowed range "
                    f"[{np.degrees(lo):.1f}°, {np.degrees(hi):.1f}°]", name)
        if self.fault is None:
            for j in np.flatnonzero(np.abs(velocity) > self._speed)[:1]:
                self.flags |= _OVER_VELOCITY
                name = self.limits.joints[j]
                events += self._latch(
                    f"{name} moved at {abs(velocity[j]):.2f} rad/s, above its cap of "
                    f"{self._speed[j]:.2f} rad/s", name)
        return events

    def _latch(self, reason: str, joint: str | None) -> list[SafetyEvent]:
        if self.fault is not None:
            return []
        self.fault = reason
        self.flags |= _FAULT
        return [SafetyEvent("safe_stop", f"safe stop: {reason}; the device holds", joint)]

    # ---------------------------------------------------------- e-stop

    def emergency_stop(self, source: str) -> list[SafetyEvent]:
        if self.estop:
            return []
        self.estop = True
        self.flags |= _ESTOP
        return [SafetyEvent("estop", f"emergency stop from {source}: the device holds")]

    def clear(self, source: str) -> list[SafetyEvent]:
        """Clear the e-stop and any latched fault (a deliberate therapist act)."""
        if not self.estop and self.fault is None:
            return []
        self.estop = False
        self.fault = None
        self.flags &= ~(_ESTOP | _FAULT | _OVER_VELOCITY | _SENSOR_FAULT)
        return [SafetyEvent("cleared", f"emergency stop and faults cleared by {source}")]
