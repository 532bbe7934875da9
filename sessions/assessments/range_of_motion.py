"""Range of motion, passive and active, of one joint (in the manner of the Lokomat's
L-ROM).

    move ─▶ passive flexion ─▶ return ─▶ passive extension ─▶ return
         ─▶ active flexion ─▶ return ─▶ active extension ─▶ return ─▶ finished

Passive: the patient relaxed, the device (ControlMode.POSITION) moves the joint from
`start_deg` at `passive_dps` until the patient's tissue resists with `resistance_nm`
(the device's reported human torque, over STOP_STEPS protocol steps in a row) or the
joint's range of motion ends, and brings it back. Active: the device transparent
(ControlMode.TORQUE with no load), the patient moves as far as they can, following a cue
that goes from `start_deg` to the end of the range at `active_dps` and stays there
`hold_s`; the device then brings the joint back.

Results, from the record with the twin's estimate of the patient's torque: the passive
end in each direction is the angle where the torque resisting the motion (20 ms mean)
first reached `resistance_nm` (none if it did not before the range ended); the active
end is the farthest angle (ACTIVE_MEAN_S mean) reached; each range is the span between
the two ends.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from sessions.assessments.record import (
    Results,
    human_torque,
    moving_mean,
    not_held,
    phase_windows,
)
from sessions.assessments.side import SIDE_PARAMETER, TestedSide
from sessions.device_interface import ControlMode
from sessions.protocols.base import (
    JOINT_PARAMETER,
    Instruction,
    ParameterSpec,
    SampleView,
    SingleJointExercise,
    approach,
    move_duration,
)

STOP_STEPS = 3  # protocol steps in a row above the resistance: not a noise spike
RESIST_MEAN_S = 0.02  # s, running mean of the resisting torque in the results
ACTIVE_MEAN_S = 0.2  # s, running mean of the angle whose extreme is the active end
# the test, in order: (phase, direction)
SWEEPS = (("passive", "flexion"), ("passive", "extension"), ("active", "flexion"),
          ("active", "extension"))


class RangeOfMotion(TestedSide, SingleJointExercise):
    name = "range_of_motion"
    title = "Range of motion"
    category = "assessment"
    PARAMETERS: ClassVar[tuple[ParameterSpec, ...]] = (
        JOINT_PARAMETER,
        SIDE_PARAMETER,
        ParameterSpec("start_deg", "deg", 90.0, "where each sweep starts", 0.0, 180.0),
        ParameterSpec("passive_dps", "deg/s", 10.0, "the device's speed in the passive "
                      "sweeps", 2.0, 30.0),
        ParameterSpec("resistance_nm", "N.m", 1.0, "the tissue's resistance that ends a "
                      "passive sweep (within the device's actuator)", 0.1, 100.0),
        ParameterSpec("active_dps", "deg/s", 30.0, "the speed of the cue the patient "
                      "follows in the active sweeps", 5.0, 90.0),
        ParameterSpec("hold_s", "s", 2.0, "the cue stays at the end of the range", 0.5,
                      10.0),
    )
    MODE = ControlMode.POSITION

    def __init__(self, kind: str, joints: tuple[str, ...], values: Mapping[str, Any],
                 range_of_motion: np.ndarray) -> None:
        super().__init__(kind, joints, values, range_of_motion)
        self.start = self.check_angle("start_deg")
        self.resistance = self.check_torque("resistance_nm")
        self.sweep = 0  # index in SWEEPS
        self.above = 0  # protocol steps in a row above the resistance
        self.stop_angle = self.start  # where the present sweep's setpoint stopped
        self.mode_due: ControlMode | None = None

    def _end(self, direction: str) -> float:
        low, high = self.range_of_motion[self.j]
        return float(high if self.sign(direction) > 0 else low)

    def step(self, t: float, sample: SampleView) -> Instruction:
        if self.completed == 0 and self.phase in ("ready", "move"):
            moving = self.move_to(t, sample, self.start)
            if moving is not None:
                return moving
            self._begin_sweep(t)
        if self.phase == "return":
            instruction = self._return(t, sample)
        elif self.phase.startswith("passive"):
            instruction = self._passive(t, sample)
        else:
            instruction = self._active(t, sample)
        if self.mode_due is not None:
            instruction.mode, self.mode_due = self.mode_due, None
            instruction.load_torque = np.zeros(len(self.joints))
        return instruction

    def _begin_sweep(self, t: float) -> None:
        self.start_repetition(len(SWEEPS))
        kind, direction = SWEEPS[self.sweep]
        self.above = 0
        self.go(f"{kind} {direction}", t)
        if kind == "active":
            self.mode_due = ControlMode.TORQUE

    def _passive(self, t: float, sample: SampleView) -> Instruction:
        direction = SWEEPS[self.sweep][1]
        sign, end = self.sign(direction), self._end(direction)
        speed = math.radians(float(self.params["passive_dps"]))
        angle = self.start + sign * speed * self.elapsed(t)
        resisting = -sign * float(sample.human_torque[self.j])
        self.above = self.above + 1 if resisting >= self.resistance else 0
        if self.above >= STOP_STEPS or sign * (angle - end) >= 0:
            self.stop_angle = float(np.clip(angle, *sorted((self.start, end))))
            return self._back(t, sample)
        target = self.posture(angle)
        return Instruction(target=target, velocity=self.along(sign * speed), cue_target=target,
                           cue_velocity=self.along(sign * speed),
                           cue_push=np.zeros(len(self.joints)), cue_relaxed=True)

    def _active(self, t: float, sample: SampleView) -> Instruction:
        direction = SWEEPS[self.sweep][1]
        sign, end = self.sign(direction), self._end(direction)
        speed = math.radians(float(self.params["active_dps"]))
        travel = abs(end - self.start) / speed
        if self.elapsed(t) >= travel + float(self.params["hold_s"]):
            return self._back(t, sample)
        moving = self.elapsed(t) < travel
        cue = self.posture(self.start + sign * speed * min(self.elapsed(t), travel))
        rate = self.along(sign * speed if moving else 0.0)
        # the device is transparent: its setpoint only follows the joint
        return Instruction(target=sample.angle.copy(), velocity=np.zeros(len(self.joints)),
                           cue_target=cue, cue_velocity=rate,
                           cue_push=np.zeros(len(self.joints)))

    def _back(self, t: float, sample: SampleView) -> Instruction:
        """Leave the sweep: back to the start posture, the device in position control."""
        self.end_repetition()
        self.stop_angle = float(sample.angle[self.j]) if SWEEPS[self.sweep][0] == "active" \
            else self.stop_angle
        self.go("return", t)
        self.mode_due = ControlMode.POSITION
        return self._return(t, sample)

    def _return(self, t: float, sample: SampleView) -> Instruction:
        start, goal = self.posture(self.stop_angle), self.posture(self.start)
        duration = move_duration(start, goal)
        relaxed = SWEEPS[self.sweep][0] == "passive"
        if self.elapsed(t) >= duration:
            self.sweep += 1
            if self.sweep == len(SWEEPS):
                self.finish()
            else:
                self._begin_sweep(t)
                return self.step(t, sample)
        target, rate = approach(self.elapsed(t), start, goal, duration)
        return Instruction(target=target, velocity=rate, cue_target=target, cue_velocity=rate,
                           cue_push=np.zeros(len(self.joints)), cue_relaxed=relaxed)

    def results(self, channels: Mapping[str, np.ndarray], events: Sequence[Any], dt: float,
                model_parameters: Mapping[str, float], body_mass_kg: float) -> Results:
        return range_of_motion_results(self.kind, self.joints, self.joint, self.flexion,
                                       self.resistance, channels, events, dt,
                                       model_parameters)


def range_of_motion_results(kind: str, joints: Sequence[str], joint: str,
                            flexion_sign: float, resistance_nm: float,
                            channels: Mapping[str, np.ndarray], events: Sequence[Any],
                            dt: float, model_parameters: Mapping[str, float]) -> Results:
    """The assessment's findings (see the module's docstring)."""
    n = len(channels["t"])
    j = list(joints).index(joint)
    tau = human_torque(kind, joints, channels, dt, model_parameters)[:, j]
    angle = channels[f"{joint}_angle"]
    keep = not_held(events, n)
    ends: dict[str, float] = {}
    for phase, _, sl in phase_windows(events, n):
        kind_, _, direction = phase.partition(" ")
        if kind_ not in ("passive", "active") or not keep[sl].all():
            continue
        sign = flexion_sign if direction == "flexion" else -flexion_sign
        if kind_ == "passive":
            resisting = -sign * moving_mean(tau[sl], max(1, round(RESIST_MEAN_S / dt)))
            reached = np.flatnonzero(resisting >= resistance_nm)
            if reached.size:
                ends[f"passive_{direction}"] = float(angle[sl][reached[0]])
        else:
            smooth = moving_mean(angle[sl], max(1, round(ACTIVE_MEAN_S / dt)))
            ends[f"active_{direction}"] = float(smooth[np.argmax(sign * smooth)])
    out: Results = {f"{key}_end_{joint}": (math.degrees(v), "deg") for key, v in ends.items()}
    for kind_ in ("passive", "active"):
        flexion, extension = ends.get(f"{kind_}_flexion"), ends.get(f"{kind_}_extension")
        if flexion is not None and extension is not None:
            out[f"{kind_}_rom_{joint}"] = (math.degrees(abs(flexion - extension)), "deg")
    return out
