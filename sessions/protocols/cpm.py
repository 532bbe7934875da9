"""Continuous passive motion (CPM) with spasm protection: a training mode.

The patient relaxed, the device (ControlMode.POSITION) moves the joint from `low_deg` to
`high_deg` and back at `speed_dps`, `cycles` times, without rest:

    move ─▶ up ─▶ down ─▶ up ─▶ … ─▶ finished

Spasm protection: when the patient resists the motion with more than `resistance_nm`
(the device's reported human torque, over SPASM_STEPS protocol steps in a row), the
device reverses at once (`on_spasm` = reverse) or holds still for `pause_s` and then goes
on the same way (pause). Each one is logged as a 'spasm' event: where, against what, and
what the device did. A cycle is one up and one down stroke, cut short by a reversal; it
still counts, and its note says it was reversed. `spasm_limit` spasms in one cycle end the
session, incomplete: the patient needs the therapist, not more motion.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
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
from sessions.protocols.isokinetic import stroke

SPASM_STEPS = 3  # protocol steps in a row above the resistance: not a noise spike


class ContinuousPassiveMotion(SingleJointExercise):
    name = "cpm"
    title = "Continuous passive motion"
    PARAMETERS: ClassVar[tuple[ParameterSpec, ...]] = (
        JOINT_PARAMETER,
        ParameterSpec("low_deg", "deg", 40.0, "range of motion, lower end", 0.0, 180.0),
        ParameterSpec("high_deg", "deg", 120.0, "range of motion, upper end", 0.0, 180.0),
        ParameterSpec("speed_dps", "deg/s", 20.0, "joint speed", 2.0, 90.0),
        ParameterSpec("cycles", "1", 5, "up-and-down cycles", 1, 500, integer=True),
        ParameterSpec("resistance_nm", "N.m", 1.5, "the patient's resistance that counts as a "
                      "spasm (within the device's actuator)", 0.1, 100.0),
        ParameterSpec("on_spasm", "", "reverse", "what the device does on a spasm",
                      choices=("reverse", "pause")),
        ParameterSpec("pause_s", "s", 2.0, "how long a pause on a spasm lasts", 0.5, 30.0),
        ParameterSpec("spasm_limit", "1", 3, "spasms in one cycle that end the session", 1,
                      20, integer=True),
    )
    MODE = ControlMode.POSITION

    def __init__(self, kind: str, joints: tuple[str, ...], values: Mapping[str, Any],
                 range_of_motion: np.ndarray) -> None:
        super().__init__(kind, joints, values, range_of_motion)
        # the device's range stays as it is: the session may find the joint outside
        # low–high, and the move brings it in
        self.low, self.high = self.check_range()
        self.speed = math.radians(float(self.params["speed_dps"]))
        self.resistance = self.check_torque("resistance_nm")
        self.cycles = int(self.params["cycles"])
        self.ends = (self.low, self.high)  # rad: the present stroke's (from, to)
        self.above = 0
        self.spasms = 0  # in this cycle
        self.paused_at = 0.0  # rad
        self.resume_phase = "up"

    def step(self, t: float, sample: SampleView) -> Instruction:
        if self.completed == 0 and self.phase in ("ready", "move"):
            moving = self.move_to(t, sample, self.low)
            if moving is not None:
                moving.cue_relaxed = True
                return moving
            self._cycle(t)
        angle, rate = self._advance(t, sample)
        target, velocity = self.posture(angle), self.along(rate)
        return Instruction(target=target, velocity=velocity, cue_target=target,
                           cue_velocity=velocity, cue_push=np.zeros(len(self.joints)),
                           cue_relaxed=True)

    def _cycle(self, t: float) -> None:
        self.start_repetition(self.cycles)
        self.spasms = 0
        self._stroke("up", (self.low, self.high), t)

    def _stroke(self, phase: str, ends: tuple[float, float], t: float) -> None:
        self.ends, self.above = ends, 0
        self.go(phase, t)

    def _advance(self, t: float, sample: SampleView) -> tuple[float, float]:
        """The exercised joint's angle and rate now (rad, rad/s)."""
        if self.phase == "paused":
            if self.elapsed(t) < float(self.params["pause_s"]):
                return self.paused_at, 0.0
            self._stroke(self.resume_phase, (self.paused_at, self.ends[1]), t)
        begin, end = self.ends
        travel, speed, duration = stroke(self.elapsed(t), abs(end - begin), self.speed)
        sign = math.copysign(1.0, end - begin)
        angle = begin + sign * travel
        if self.elapsed(t) >= duration:
            return self._stroke_done(t)
        resisting = -sign * float(sample.human_torque[self.j])
        self.above = self.above + 1 if resisting >= self.resistance else 0
        if self.above >= SPASM_STEPS:
            return self._spasm(t, angle, resisting)
        return angle, sign * speed

    def _stroke_done(self, t: float) -> tuple[float, float]:
        if self.phase == "up":
            self._stroke("down", (self.high, self.low), t)
            return self.high, 0.0
        self.end_repetition(f"{self.spasms} spasm(s)" if self.spasms else "")
        if self.completed >= self.cycles:
            self.finish()
        else:
            self._cycle(t)
        return self.low, 0.0

    def _spasm(self, t: float, angle: float, resisting: float) -> tuple[float, float]:
        action = str(self.params["on_spasm"])
        self.spasms += 1
        if self.spasms >= int(self.params["spasm_limit"]):
            self.emit("spasm", f"spasm at {math.degrees(angle):.1f}°: the patient resisted the "
                               f"{self.phase} motion with {resisting:.2f} N·m; the device "
                               "holds")
            self.give_up(f"{self.spasms} spasms in one cycle: the therapist should see the "
                         "patient")
            return angle, 0.0
        self.emit("spasm", f"spasm at {math.degrees(angle):.1f}°: the patient resisted the "
                           f"{self.phase} motion with {resisting:.2f} N·m (over "
                           f"{self.resistance:.2f}); the device "
                           + ("reverses" if action == "reverse" else
                              f"pauses {float(self.params['pause_s']):g} s"))
        if action == "pause":
            self.paused_at, self.resume_phase = angle, self.phase
            self.go("paused", t)
            return angle, 0.0
        if self.phase == "up":
            self._stroke("down", (angle, self.low), t)
        else:  # resisted on the way down: back up a stroke, then down again
            self._stroke("up", (angle, self.high), t)
        return angle, 0.0
