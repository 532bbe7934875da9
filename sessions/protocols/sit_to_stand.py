"""Sit-to-stand on the lower-limb exoskeleton (seed 001, section 5.3 and 7.6).

The thesis' state machine, repeated `reps` times:

    relaxed ─▶ legs ─▶ hip ─▶ up ─▶ erect ─▶ sit ─▶ seated ─▶ legs …

legs, hip and up play the three segments of the stand-up trajectory of
Table VI.2 (10th-order Bézier, eq. 6.3–6.6), time-scaled to the healthy
subject's stand-up of Table V.3 ('normal' 2.64 s, 'slow' 3.66 s); erect holds
the standing posture for erect_s; sit plays the sit-down trajectory (Table
VI.2 reversed, 3.52 s or 5.09 s); relaxed and seated are rests on the chair.
The device tracks the trajectory in ControlMode.ASSIST (its tracking law,
by default the PID with J_e = M(q), scaled by the assist level, the same for the
three joints) and the simulated patient is
cued with the same trajectory.

Closed loop, as the thesis' future work asks: a state ends only when its
motion's time is over AND every measured joint angle is within
tolerance_deg of the state's target posture. A state that is not there
after TIMEOUT_FACTOR × its time + TIMEOUT_MARGIN_S emits a 'timeout' event
and the protocol stops sending motion: it holds the present posture and
finishes (the runner then stops the device, which brakes and holds).

The chair height is a parameter of the plant, which a protocol cannot
change: `plant_parameters` hands it to whoever builds a simulated device
(headless runs); a real chair is measured, not set. The trajectories are
Table VI.2's whatever the chair (the thesis' future work asks for adapted
ones), so a chair much higher or lower than the patient's knee puts the
seated posture of the trajectory into or above the seat.

'slow' is the default: a patient's pace, with the hip peaking at 2.9 rad/s
during the rise ('normal': 4.1 rad/s). A safe stop or an emergency stop ends
the protocol at once (the runner aborts it); the timeout covers a body that
does not follow while the device is still tracking.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from sessions.controllers.bezier import (
    MultiJointTrajectory,
    sit_down_trajectory,
    stand_up_trajectory,
)
from sessions.device_interface import ControlMode
from sessions.protocols.base import (
    Instruction,
    ParameterSpec,
    ProtocolError,
    SampleView,
    TherapyProtocol,
    parse_parameters,
)

TIMEOUT_FACTOR = 2.0  # a state times out after this many times its nominal duration
TIMEOUT_MARGIN_S = 1.0  # … plus this (s)


@dataclass(frozen=True)
class State:
    """One state: a stretch of a trajectory (or a still posture) and its target."""

    name: str
    duration: float  # s, nominal
    trajectory: MultiJointTrajectory | None = None  # None: hold `target`
    begin: float = 0.0  # s, start of the stretch on the trajectory's clock
    target: np.ndarray | None = None  # rad; a trajectory's stretch ends at its own

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Setpoint angles and rates (rad, rad/s) `t` s into the state."""
        if self.trajectory is None:
            assert self.target is not None
            return self.target.copy(), np.zeros(len(self.target))
        clock = self.begin + min(t, self.duration)
        rate = self.trajectory.velocity(clock) if t < self.duration else 0.0
        return self.trajectory.position(clock), np.zeros(3) + rate

    @functools.cached_property
    def goal(self) -> np.ndarray:
        """The posture the state ends in (rad); asked every step, computed once."""
        return self.at(self.duration)[0]

    @property
    def timeout(self) -> float:
        return TIMEOUT_FACTOR * self.duration + TIMEOUT_MARGIN_S


def states(speed: str, erect_s: float, rest_s: float) -> dict[str, State]:
    """The machine's states for a speed, by name."""
    up = stand_up_trajectory(speed)  # type: ignore[arg-type]
    down = sit_down_trajectory(speed)  # type: ignore[arg-type]
    # Table VI.2's three rows are the three joints' common segment times
    legs, hip, rise = up.joints[0].segments
    standing, seated = up.final, up.initial
    return {
        "relaxed": State("relaxed", rest_s, target=seated),
        "legs": State("legs", legs.duration, up, legs.t_i),
        "hip": State("hip", hip.duration, up, hip.t_i),
        "up": State("up", rise.duration, up, rise.t_i),
        "erect": State("erect", erect_s, target=standing),
        "sit": State("sit", down.duration, down, down.start_time),
        "seated": State("seated", rest_s, target=seated),
    }


NEXT = {"relaxed": "legs", "legs": "hip", "hip": "up", "up": "erect", "erect": "sit",
        "sit": "seated", "seated": "legs"}


class SitToStand(TherapyProtocol):
    name = "sit_to_stand"
    title = "Sit to stand"
    kinds = ("sit_to_stand",)
    PARAMETERS: ClassVar[tuple[ParameterSpec, ...]] = (
        ParameterSpec("reps", "1", 3, "stand up and sit down, this many times", 1, 20,
                      integer=True),
        ParameterSpec("speed", "", "slow", "Table V.3: stand 2.64 s / sit 3.52 s ('normal'), "
                      "3.66 s / 5.09 s ('slow')", choices=("slow", "normal")),
        ParameterSpec("assist_level", "1", 1.0, "share of the tracking torque the device gives, "
                      "all joints", 0.0, 1.0),
        ParameterSpec("tolerance_deg", "deg", 5.0, "a state ends when every joint is this close "
                      "to its target", 0.5, 30.0),
        ParameterSpec("erect_s", "s", 2.0, "standing hold before sitting down", 0.0, 60.0),
        ParameterSpec("rest_s", "s", 1.0, "seated rest before each stand-up", 0.1, 60.0),
        ParameterSpec("chair_height_m", "m", 0.42, "seat above the floor (a plant parameter, "
                      "see plant_parameters)", 0.30, 0.60),
    )

    def __init__(self, kind: str, joints: tuple[str, ...], values: Mapping[str, Any],
                 range_of_motion: np.ndarray) -> None:
        super().__init__(kind, joints, values, range_of_motion)
        if len(joints) != 3:
            raise ProtocolError(f"sit_to_stand needs ankle, knee and hip, not {joints}")
        self.states = states(str(self.params["speed"]), float(self.params["erect_s"]),
                             float(self.params["rest_s"]))
        self.tolerance = math.radians(float(self.params["tolerance_deg"]))
        self.state: State | None = None
        self.state_started = 0.0  # s
        self.holding: np.ndarray | None = None  # rad, the safe hold after a timeout

    @classmethod
    def plant_parameters(cls, values: Mapping[str, Any]) -> dict[str, float]:
        params = parse_parameters(cls.PARAMETERS, values)
        return {"chair_height": float(params["chair_height_m"])}

    def assist_gains(self) -> dict[str, float]:
        level = float(self.params["assist_level"])
        return {j: level for j in self.joints}

    def _go(self, name: str, t: float) -> None:
        if name == "legs":
            self.start_repetition(int(self.params["reps"]))
        elif name == "seated":
            self.end_repetition()
        self.state, self.state_started = self.states[name], t
        self.enter(name)

    def step(self, t: float, sample: SampleView) -> Instruction:
        mode = None
        if self.state is None:
            self._go("relaxed", t)
            mode = ControlMode.ASSIST
        assert self.state is not None
        tau = t - self.state_started
        off = np.abs(sample.angle - self.state.goal)
        if tau >= self.state.duration and np.all(off <= self.tolerance):
            if self.state.name == "seated" and self.completed >= int(self.params["reps"]):
                self.finish()
                return self._hold(sample.angle)
            self._go(NEXT[self.state.name], t)
            tau = 0.0
        elif tau > self.state.timeout:
            worst = int(np.argmax(off))
            reason = (f"{self.state.name} did not reach its posture within "
                      f"{self.state.timeout:.1f} s: the {self.joints[worst]} is at "
                      f"{math.degrees(sample.angle[worst]):.1f}°, "
                      f"{math.degrees(off[worst]):.1f}° from "
                      f"{math.degrees(self.state.goal[worst]):.1f}° (tolerance "
                      f"{math.degrees(self.tolerance):.1f}°)")
            self.emit("timeout", f"{reason}; holding the present posture")
            self.give_up(reason)
            return self._hold(sample.angle)
        target, rate = self.state.at(tau)
        return Instruction(target=target, velocity=rate, mode=mode, cue_target=target,
                           cue_velocity=rate)

    def _hold(self, posture: np.ndarray) -> Instruction:
        """Stop sending motion: hold where the body is."""
        self.holding = posture.copy()
        zero = np.zeros(len(posture))
        return Instruction(target=self.holding, velocity=zero, cue_target=self.holding,
                           cue_velocity=zero)
