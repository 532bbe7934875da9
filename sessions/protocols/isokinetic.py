"""Isokinetic exercise on the knee–ankle and elbow devices.

Seed 000's definition: constant joint velocity over the range of motion;
the resistance varies in response to the force the muscle applies. The
device tracks a constant-speed ramp of the exercised joint between the ends
of the range (ControlMode.POSITION, setpoint and velocity), so whatever the
patient pushes in the direction of motion the device's torque takes up: the
resistance adapts to the patient, the speed does not.

Per repetition, by `direction`:

    flexion     flexion stroke (working) ─▶ return (passive) ─▶ rest
    extension   extension stroke (working) ─▶ return (passive) ─▶ rest
    both        flexion stroke ─▶ extension stroke (both working) ─▶ rest

after a first move to the start end (the extended end, or the flexed end
for 'extension'). The speed ramps up and down in ACCEL_S at each end of a
stroke: a pure ramp would ask for an infinite acceleration there.

The push the device can take is its actuator's (about 4.2 N·m at the elbow,
1.7 at the knee–ankle's ankle, 12 at its knee), so push_nm is limited to
PUSH_SHARE of it. The simulated patient is cued to move with the machine
(the ramp) and push; like a person, their adaptation (the integral term of
their muscle model) takes back part of a push held for long. On the
knee–ankle device the knee actuator cannot hold the loaded leg below about
83° (POSITION mode asks it for the whole gravity torque, up to ~100 N·m for
a 70 kg patient): there the patient, following the ramp, keeps the speed.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from sessions.device_interface import ControlMode
from sessions.protocols.base import (
    JOINT_PARAMETER,
    Instruction,
    ParameterSpec,
    SampleView,
    SingleJointExercise,
)

PUSH_SHARE = 0.8  # of the actuator's capacity, at most, for the push it takes
ACCEL_S = 0.2  # s to reach the stroke speed and to stop from it

# the strokes of one repetition: (phase, working?); the first leaves the start end
STROKES: dict[str, tuple[tuple[str, bool], ...]] = {
    "flexion": (("flexion", True), ("return", False)),
    "extension": (("extension", True), ("return", False)),
    "both": (("flexion", True), ("extension", True)),
}


def stroke(t: float, distance: float, speed: float, accel_s: float = ACCEL_S
           ) -> tuple[float, float, float]:
    """(travel, rate, duration) of a stroke of `distance` rad at `speed`
    rad/s with linear speed ramps of `accel_s` s at both ends (trapezoid)."""
    duration = distance / speed + accel_s
    a = speed / accel_s
    if t <= 0:
        return 0.0, 0.0, duration
    if t >= duration:
        return distance, 0.0, duration
    if t < accel_s:
        return 0.5 * a * t * t, a * t, duration
    left = duration - t
    if left < accel_s:
        return distance - 0.5 * a * left * left, a * left, duration
    return 0.5 * speed * accel_s + speed * (t - accel_s), speed, duration


class Isokinetic(SingleJointExercise):
    name = "isokinetic"
    title = "Isokinetic exercise"
    PARAMETERS: ClassVar[tuple[ParameterSpec, ...]] = (
        JOINT_PARAMETER,
        ParameterSpec("reps", "1", 3, "repetitions", 1, 50, integer=True),
        # the slowest speed cap of the two devices is 2 rad/s (115°/s, knee–ankle)
        ParameterSpec("speed_dps", "deg/s", 30.0, "joint speed of the strokes", 5.0, 90.0),
        ParameterSpec("direction", "", "both", "working strokes (elbow: both; knee–ankle: "
                      "extension)", choices=("flexion", "extension", "both")),
        ParameterSpec("low_deg", "deg", 20.0, "range of motion, lower end (elbow: 20; "
                      "knee–ankle: 60)", 0.0, 180.0),
        ParameterSpec("high_deg", "deg", 110.0, "range of motion, upper end (elbow: 110; "
                      "knee–ankle: 88)", 0.0, 180.0),
        ParameterSpec("push_nm", "N.m", 1.5, f"patient's push in the direction of motion, at "
                      f"most {PUSH_SHARE:.0%} of the actuator's (elbow 1.5; knee 4; ankle 0.5)",
                      0.0, 100.0),
        ParameterSpec("rest_s", "s", 1.0, "rest between repetitions", 0.0, 60.0),
    )
    MODE = ControlMode.POSITION
    KIND_DEFAULTS: ClassVar[dict[str, dict[str, float | str]]] = {
        "knee_ankle": {"direction": "extension", "low_deg": 60.0, "high_deg": 88.0,
                       "push_nm": 4.0},
        "knee_ankle.ankle": {"push_nm": 0.5},
    }

    def __init__(self, kind: str, joints: tuple[str, ...], values: dict[str, Any],
                 range_of_motion: np.ndarray) -> None:
        super().__init__(kind, joints, values, range_of_motion)
        self.use_range()
        self.push = self.check_torque("push_nm", PUSH_SHARE)
        self.speed = math.radians(float(self.params["speed_dps"]))
        self.strokes = STROKES[str(self.params["direction"])]
        self.stroke = 0  # index in self.strokes
        self.ends = (0.0, 0.0)  # rad: (from, to) of the present stroke

    def _start_end(self) -> float:
        low, high = self.range_of_motion[self.j]
        return low if self.sign(self.strokes[0][0]) > 0 else high

    def step(self, t: float, sample: SampleView) -> Instruction:
        moving = self.move_to(t, sample, self._start_end())
        if moving is not None:
            return moving
        if self.phase == "move":
            self._begin_stroke(0, t)
        angle, rate, push = self._advance(t)
        target, velocity = self.posture(angle), self.along(rate)
        return Instruction(target=target, velocity=velocity, cue_target=target,
                           cue_velocity=velocity, cue_push=self.along(push))

    def _advance(self, t: float) -> tuple[float, float, float]:
        """Angle, rate (rad, rad/s) and push (N·m) of the exercised joint now."""
        if self.phase == "rest":
            if self.elapsed(t) >= float(self.params["rest_s"]):
                self._begin_stroke(0, t)
            else:
                return self.ends[1], 0.0, 0.0
        begin, end = self.ends
        travel, speed, duration = stroke(self.elapsed(t), abs(end - begin), self.speed)
        if self.elapsed(t) >= duration:
            if self.stroke + 1 < len(self.strokes):
                self._begin_stroke(self.stroke + 1, t)
                return self._advance(t)
            self.end_repetition()
            if self.completed >= int(self.params["reps"]):
                self.finish()
            else:
                self.go("rest", t)
            return end, 0.0, 0.0
        sign = math.copysign(1.0, end - begin)
        working = self.strokes[self.stroke][1]
        push = sign * self.push * speed / self.speed if working else 0.0
        return begin + sign * travel, sign * speed, push

    def _begin_stroke(self, index: int, t: float) -> None:
        if index == 0:
            self.start_repetition(int(self.params["reps"]))
        self.stroke = index
        start = self._start_end()  # the present range: a change takes effect here
        low, high = self.range_of_motion[self.j]
        far = high if start == low else low
        self.ends = (start, far) if index == 0 else (far, start)
        self.go(self.strokes[index][0], t)
