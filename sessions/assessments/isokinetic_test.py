"""Isokinetic test: maximal reciprocal flexion and extension at set speeds (in the manner
of a dynamometer's isokinetic test).

The device (ControlMode.POSITION) moves the joint between `low_deg` and `high_deg` at
each speed in turn, `cycles` flexion-and-extension cycles per speed, with `rest_s` between
the speeds. The patient pushes as hard as they can: with the motion (concentric), or
against it (eccentric; the device must overpower the patient, so only where its actuator
can):

    move ─▶ flexion 60 ─▶ extension 60 ─▶ … ─▶ rest ─▶ flexion 180 ─▶ … ─▶ finished

Speeds by joint, from the literature: knee 60 and 180 °/s; elbow 60 and 180 °/s;
ankle 30 and 120 °/s (docs/assessments.md cites the sources). A device drives only up to
DRIVE_SHARE of its speed cap (its device definition's): its position loop lets a pushing
patient overshoot the set speed, and at the cap it stops safely (the elbow's overshoot
reached its 229 °/s cap from 120 °/s). So a device's valid speeds are bounded
(`bounds_for`), and its defaults lie within them (KIND_DEFAULTS).

Results per speed and direction of the patient's torque (the muscles working: in an
eccentric test the flexors work in the extension strokes), from the record with the
twin's estimate of the patient's torque (gravity-corrected), over the load range only
(the samples within LOAD_RANGE of the set speed, in the stroke's direction: ramping up
to speed, and an overshoot, are not isokinetic): peak torque (20 ms mean), per kg of
body mass, and the angle of the peak (best repetition), the average torque, the work
(∫τ dθ of the torque in the pushed direction) and the mean power (work per second in
the load range), averaged over the repetitions, the coefficient of variation of their
peaks, and per speed the agonist/antagonist ratio (flexion peak / extension peak).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from sessions.assessments.record import (
    Results,
    coefficient_of_variation,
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
)
from sessions.protocols.isokinetic import stroke

DIRECTIONS = ("flexion", "extension")
LOAD_RANGE = 0.1  # within this share of the set speed: the isokinetic part of a stroke
PEAK_MEAN_S = 0.02  # s
# of the joint's speed cap: the fastest set speed a device drives a pushing patient at
DRIVE_SHARE = 0.5
EASE = 0.1  # of the set speed: slower (a stroke's very ends), the patient's effort eases


class IsokineticTest(TestedSide, SingleJointExercise):
    name = "isokinetic_test"
    title = "Isokinetic test"
    category = "assessment"
    PARAMETERS: ClassVar[tuple[ParameterSpec, ...]] = (
        JOINT_PARAMETER,
        SIDE_PARAMETER,
        ParameterSpec("speed_1_dps", "deg/s", 60.0, "first test speed (the literature's "
                      "knee, elbow: 60; ankle: 30), up to half the device's speed cap", 5.0,
                      300.0),
        ParameterSpec("speed_2_dps", "deg/s", 90.0, "second test speed (the literature's "
                      "knee, elbow: 180; ankle: 120), up to half the device's speed cap", 5.0,
                      300.0),
        ParameterSpec("contraction", "", "concentric", "the patient pushes with the motion "
                      "(concentric) or against it (eccentric)",
                      choices=("concentric", "eccentric")),
        ParameterSpec("cycles", "1", 3, "flexion-and-extension cycles per speed", 1, 10,
                      integer=True),
        ParameterSpec("low_deg", "deg", 40.0, "the stroke's extended end", 0.0, 180.0),
        ParameterSpec("high_deg", "deg", 120.0, "the stroke's flexed end", 0.0, 180.0),
        ParameterSpec("rest_s", "s", 30.0, "rest between the speeds", 0.0, 180.0),
    )
    MODE = ControlMode.POSITION
    # its results' test points (peak_torque_flexion_60_elbow) are speeds, deg/s
    TESTS_AT_SPEEDS = True
    KIND_DEFAULTS: ClassVar[dict[str, dict[str, float | str]]] = {
        # up to half the 115 °/s speed cap (bounds_for): the literature's 60 and 180 °/s
        # (knee), 30 and 120 °/s (ankle) are beyond it. The device stands its wearer up,
        # its SEA giving 12 N·m: only within 10° of the straight knee (θ2 = 90°) does it
        # carry what a pushing patient leaves of their body's weight, and on those 7° a
        # stroke reaches 20 and 30 °/s (45 °/s hardly at all) between its 0.2 s ramps
        "knee_ankle": {"speed_1_dps": 20.0, "speed_2_dps": 30.0, "low_deg": 80.0,
                       "high_deg": 87.0},
    }

    @classmethod
    def bounds_for(cls, kind: str, values: Mapping[str, Any] | None = None
                   ) -> dict[str, tuple[float, float]]:
        return cls.speed_bounds(kind, values, DRIVE_SHARE, ("speed_1_dps", "speed_2_dps"))

    def __init__(self, kind: str, joints: tuple[str, ...], values: Mapping[str, Any],
                 range_of_motion: np.ndarray) -> None:
        super().__init__(kind, joints, values, range_of_motion)
        self.check_bounds()
        self.low, self.high = self.check_range()
        self.speeds = [math.radians(float(self.params[f"speed_{i}_dps"])) for i in (1, 2)]
        self.reps = int(self.params["cycles"])
        self.concentric = self.params["contraction"] == "concentric"
        # the flexed and the extended end
        self.flexed, self.extended = ((self.high, self.low) if self.flexion > 0
                                      else (self.low, self.high))
        self.level = 0  # index in self.speeds
        self.direction = DIRECTIONS[0]

    def step(self, t: float, sample: SampleView) -> Instruction:
        n = len(self.joints)
        if self.completed == 0 and self.phase in ("ready", "move"):
            moving = self.move_to(t, sample, self.extended)
            if moving is not None:
                return moving
            self._stroke("flexion", t)
        if self.phase == "rest":
            if self.elapsed(t) < float(self.params["rest_s"]):
                target = self.posture(self.extended)
                return Instruction(target=target, velocity=np.zeros(n), cue_target=target,
                                   cue_velocity=np.zeros(n), cue_push=np.zeros(n))
            self._stroke("flexion", t)
        begin, end = ((self.extended, self.flexed) if self.direction == "flexion"
                      else (self.flexed, self.extended))
        travel, speed, duration = stroke(self.elapsed(t), abs(end - begin),
                                         self.speeds[self.level])
        if self.elapsed(t) >= duration:
            self._next(t)
            return self.step(t, sample) if not self.done else Instruction(
                target=self.posture(end), velocity=np.zeros(n), cue_target=self.posture(end),
                cue_velocity=np.zeros(n), cue_push=np.zeros(n))
        sign = math.copysign(1.0, end - begin)
        target, rate = self.posture(begin + sign * travel), self.along(sign * speed)
        # a maximal effort (the share of the patient's own maximum) once the stroke is
        # under way; eased at its very ends, as the device turns
        push = sign * (1.0 if self.concentric else -1.0) * min(
            1.0, speed / (EASE * self.speeds[self.level]))
        return Instruction(target=target, velocity=rate, cue_target=target, cue_velocity=rate,
                           cue_push=self.along(push), cue_maximal=True)

    def _stroke(self, direction: str, t: float) -> None:
        if direction == "flexion":
            self.start_repetition(self.reps * len(self.speeds))
        self.direction = direction
        self.go(f"{direction} {math.degrees(self.speeds[self.level]):g}", t)

    def _next(self, t: float) -> None:
        if self.direction == "flexion":
            self._stroke("extension", t)
            return
        self.end_repetition()
        if self.completed >= self.reps * len(self.speeds):
            self.finish()
        elif self.completed % self.reps == 0:
            self.level += 1
            self.go("rest", t)
        else:
            self._stroke("flexion", t)

    def results(self, channels: Mapping[str, np.ndarray], events: Sequence[Any], dt: float,
                model_parameters: Mapping[str, float], body_mass_kg: float) -> Results:
        return isokinetic_results(self.kind, self.joints, self.joint, self.flexion,
                                  self.concentric, channels, events, dt, model_parameters,
                                  body_mass_kg)


def isokinetic_results(kind: str, joints: Sequence[str], joint: str, flexion_sign: float,
                       concentric: bool, channels: Mapping[str, np.ndarray],
                       events: Sequence[Any], dt: float,
                       model_parameters: Mapping[str, float], body_mass_kg: float) -> Results:
    """The assessment's findings (see the module's docstring), per stroke phase
    'DIRECTION SPEED' of the record."""
    n = len(channels["t"])
    j = list(joints).index(joint)
    tau = human_torque(kind, joints, channels, dt, model_parameters)[:, j]
    angle, velocity = channels[f"{joint}_angle"], channels[f"{joint}_velocity"]
    keep = not_held(events, n)
    smooth = max(1, round(PEAK_MEAN_S / dt))
    # per stroke: peak, its angle, work, mean power, average torque
    strokes: dict[str, list[tuple[float, float, float, float, float]]] = {}
    for phase, _, sl in phase_windows(events, n):
        direction, _, speed = phase.partition(" ")
        if direction not in DIRECTIONS or not keep[sl].all():
            continue
        motion = flexion_sign if direction == "flexion" else -flexion_sign
        pushed = motion if concentric else -motion
        # results by the muscles that work: eccentric, the flexors resist extension
        muscles = direction if concentric else DIRECTIONS[1 - DIRECTIONS.index(direction)]
        set_speed = math.radians(float(speed))
        load = np.abs(motion * velocity[sl] - set_speed) <= LOAD_RANGE * set_speed
        if load.sum() < smooth:
            continue  # the device never reached the speed: no isokinetic part
        effort = moving_mean(pushed * tau[sl], smooth)[load]
        k = int(np.argmax(effort))
        work = float(np.sum(pushed * tau[sl][load] * motion * velocity[sl][load]) * dt)
        strokes.setdefault(f"{muscles}_{speed}", []).append(
            (float(effort[k]), float(angle[sl][load][k]), work, work / (load.sum() * dt),
             float(np.mean(pushed * tau[sl][load]))))
    out: Results = {}
    for key, done in strokes.items():
        peaks = [p for p, *_ in done]
        best = int(np.argmax(peaks))
        out[f"peak_torque_{key}_{joint}"] = (peaks[best], "N.m")
        out[f"peak_torque_per_kg_{key}_{joint}"] = (peaks[best] / body_mass_kg, "N.m/kg")
        out[f"angle_of_peak_{key}_{joint}"] = (math.degrees(done[best][1]), "deg")
        out[f"average_torque_{key}_{joint}"] = (float(np.mean([d[4] for d in done])), "N.m")
        out[f"work_{key}_{joint}"] = (float(np.mean([d[2] for d in done])), "J")
        out[f"mean_power_{key}_{joint}"] = (float(np.mean([d[3] for d in done])), "W")
        out[f"repetitions_{key}_{joint}"] = (float(len(done)), "1")
        if len(done) > 1:
            out[f"cv_peak_torque_{key}_{joint}"] = (coefficient_of_variation(peaks), "1")
    for key in [k for k in strokes if k.startswith("flexion_")]:
        speed = key.removeprefix("flexion_")
        extension = out.get(f"peak_torque_extension_{speed}_{joint}")
        if extension and extension[0] > 0:
            out[f"flexion_extension_ratio_{speed}_{joint}"] = (
                out[f"peak_torque_{key}_{joint}"][0] / extension[0], "1")
    return out
