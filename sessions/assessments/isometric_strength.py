"""Isometric strength: the maximal voluntary torque (MVT) of one joint at up to three
angles, in flexion and extension, three trials each with rest (in the manner of a
dynamometer's isometric test).

At each angle in turn the device holds the joint (ControlMode.POSITION) while the patient
is asked for a maximal effort in one direction for `contraction_s`, building up over
RAMP_S (the patient cue's maximal effort: a share of the patient's own maximum, whatever
the device's actuators give), then rests `rest_s`; `trials` times, then the other
direction:

    move ─▶ flexion 90 ─▶ rest ─▶ flexion 90 … extension 90 … move ─▶ flexion 60 … ─▶ finished

Results per direction and angle, from the record with the twin's estimate of the
patient's torque (gravity-corrected: the limb's weight is the twin's, so the torque is
the muscles'): the peak torque (the highest PEAK_WINDOW_S running mean of the torque in
the asked direction, best trial), per kg of body mass, the time to peak (from the cue
until the torque first reaches RISE_SHARE of that trial's peak: a maximal contraction's
plateau is flat within its noise, so the instant of its highest value says nothing) and
the coefficient of variation of the trials' peaks.

A patient stronger than the device holds drives its actuator to its torque limit
(DEVICE_LIMIT_SHARE of its capacity for LIMIT_STEPS protocol steps) or moves the joint
more than GIVE_WAY_DEG from the test angle: the contraction ends there (the patient is
asked to stop before the device's safety limits stop the session) and is counted in
trials_not_held and trials_at_device_limit. The device's actuators bound what it can
measure (docs/assessments.md), so then no peak torque is claimed: only a lower bound,
at_least_peak_torque, the most the patient was measured giving while the joint was held
("at least X N·m, the device's limit"), never the device's limit as their strength.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from fmus.devices import device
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
    approach,
    envelope,
    move_duration,
)
from sessions.reported_parameters import parameter_set

DIRECTIONS = ("flexion", "extension")
RAMP_S = 0.5  # s for the effort to build up (and to fade)
PEAK_WINDOW_S = 0.5  # s, the running mean whose highest value is the peak
RISE_WINDOW_S = 0.05  # s, the running mean whose rise gives the time to peak
RISE_SHARE = 0.9  # of the peak: "reached" it
GIVE_WAY_DEG = 10.0  # deg from the test angle: the device did not hold
# of the actuator's capacity: the device is at its limit (its controller saturates there,
# and the patient's torque beyond it moves the joint)
DEVICE_LIMIT_SHARE = 0.95
LIMIT_STEPS = 3  # protocol steps in a row (30 ms): not one noisy sample


class IsometricStrength(TestedSide, SingleJointExercise):
    name = "isometric_strength"
    title = "Isometric strength"
    category = "assessment"
    PARAMETERS: ClassVar[tuple[ParameterSpec, ...]] = (
        JOINT_PARAMETER,
        SIDE_PARAMETER,
        ParameterSpec("angles", "1", 1, "test angles used (of angle_1..3_deg)", 1, 3,
                      integer=True),
        ParameterSpec("angle_1_deg", "deg", 90.0, "first test angle", 0.0, 180.0),
        ParameterSpec("angle_2_deg", "deg", 60.0, "second test angle", 0.0, 180.0),
        ParameterSpec("angle_3_deg", "deg", 120.0, "third test angle", 0.0, 180.0),
        ParameterSpec("directions", "", "both", "directions tested",
                      choices=("both", "flexion", "extension")),
        ParameterSpec("trials", "1", 3, "maximal contractions per direction and angle", 1, 5,
                      integer=True),
        ParameterSpec("contraction_s", "s", 5.0, "one maximal contraction", 2.0, 10.0),
        ParameterSpec("rest_s", "s", 30.0, "rest after each contraction", 0.0, 120.0),
    )
    MODE = ControlMode.POSITION

    def __init__(self, kind: str, joints: tuple[str, ...], values: Mapping[str, Any],
                 range_of_motion: np.ndarray) -> None:
        super().__init__(kind, joints, values, range_of_motion)
        self.angles = [self.check_angle(f"angle_{i + 1}_deg")
                       for i in range(int(self.params["angles"]))]
        chosen = str(self.params["directions"])
        self.directions = DIRECTIONS if chosen == "both" else (chosen,)
        self.trials = int(self.params["trials"])
        # (angle, direction) of every contraction, in order
        self.plan = [(a, d) for a in self.angles for d in self.directions
                     for _ in range(self.trials)]
        self.at_limit = 0  # protocol steps in a row with the device at its torque limit
        self.at = self.angles[0]
        self.move_from = self.at

    def step(self, t: float, sample: SampleView) -> Instruction:
        n = len(self.joints)
        if self.completed == 0 and self.phase in ("ready", "move"):  # to the first angle
            moving = self.move_to(t, sample, self.angles[0])
            if moving is not None:
                return moving
            self._contract(t)
        contraction_s = float(self.params["contraction_s"])
        contracting = self.phase.startswith(DIRECTIONS)
        gave_way = contracting and abs(sample.angle[self.j] - self.at) > math.radians(
            GIVE_WAY_DEG)
        limited = abs(sample.device_torque[self.j]) >= DEVICE_LIMIT_SHARE * self.capacity
        self.at_limit = self.at_limit + 1 if contracting and limited else 0
        at_limit = self.at_limit >= LIMIT_STEPS
        if contracting and (self.elapsed(t) >= contraction_s or gave_way or at_limit):
            self.at_limit = 0
            self.end_repetition(f"the {self.joint} gave way: stronger than the device "
                                "holds" if gave_way else "the device reached its torque "
                                "limit: the patient is stronger than it holds" if at_limit
                                else "")
            if self.completed >= len(self.plan):
                self.finish()
            else:
                self.go("rest", t)
        elif self.phase == "rest" and self.elapsed(t) >= float(self.params["rest_s"]):
            angle = self.plan[self.completed][0]
            if angle != self.at:
                self.move_from, self.at = self.at, angle
                self.go("move", t)
            else:
                self._contract(t)
        if self.phase == "move":  # to the next angle
            duration = self._move_s()
            if self.elapsed(t) >= duration:
                self._contract(t)
            else:
                target, rate = approach(self.elapsed(t), self.posture(self.move_from),
                                        self.posture(self.at), duration)
                return Instruction(target=target, velocity=rate, cue_target=target,
                                   cue_velocity=rate, cue_push=np.zeros(n))
        goal = self.posture(self.at)
        push = np.zeros(n)
        cue = goal
        if self.phase.startswith(DIRECTIONS):
            direction = self.plan[self.completed][1]
            # the share of the patient's own maximum: "as hard as you can"
            push = self.along(self.sign(direction)
                              * envelope(self.elapsed(t), contraction_s, RAMP_S))
            cue = sample.angle.copy()  # the patient pushes; the device holds the angle
            return Instruction(target=goal, velocity=np.zeros(n), cue_target=cue,
                               cue_velocity=np.zeros(n), cue_push=push, cue_maximal=True)
        return Instruction(target=goal, velocity=np.zeros(n), cue_target=cue,
                           cue_velocity=np.zeros(n), cue_push=push)

    def _move_s(self) -> float:
        return move_duration(self.posture(self.move_from), self.posture(self.at))

    def _contract(self, t: float) -> None:
        self.start_repetition(len(self.plan))
        angle, direction = self.plan[self.completed]
        self.go(f"{direction} {math.degrees(angle):g}", t)

    def results(self, channels: Mapping[str, np.ndarray], events: Sequence[Any], dt: float,
                model_parameters: Mapping[str, float], body_mass_kg: float) -> Results:
        return isometric_strength_results(self.kind, self.joints, self.joint, self.flexion,
                                          float(self.params["contraction_s"]), channels,
                                          events, dt, model_parameters, body_mass_kg)


def isometric_strength_results(kind: str, joints: Sequence[str], joint: str,
                               flexion_sign: float, contraction_s: float,
                               channels: Mapping[str, np.ndarray],
                               events: Sequence[Any], dt: float,
                               model_parameters: Mapping[str, float],
                               body_mass_kg: float) -> Results:
    """The assessment's findings (see the module's docstring), per contraction phase
    'DIRECTION ANGLE' of the record; a contraction counts if it lasted `contraction_s`
    with the joint held and the device short of its torque limit."""
    n = len(channels["t"])
    j = list(joints).index(joint)
    tau = human_torque(kind, joints, channels, dt, model_parameters)[:, j]
    angle = channels[f"{joint}_angle"]
    capacity = float(device(kind).torque_capacity(parameter_set(kind, model_parameters))[j])
    at_limit = np.abs(channels[f"{joint}_device_torque"]) >= DEVICE_LIMIT_SHARE * capacity
    keep = not_held(events, n)
    window = max(1, round(PEAK_WINDOW_S / dt))
    rise = max(1, round(RISE_WINDOW_S / dt))
    # (peak, time to peak, held, at the device's limit, the highest RISE_WINDOW_S mean)
    trials: dict[str, list[tuple[float, float, bool, bool, float]]] = {}
    for phase, _, sl in phase_windows(events, n):
        direction, _, at = phase.partition(" ")
        if direction not in DIRECTIONS:
            continue
        sign = flexion_sign if direction == "flexion" else -flexion_sign
        off = np.degrees(np.abs(angle[sl] - math.radians(float(at)))) > GIVE_WAY_DEG
        effort = moving_mean(sign * tau[sl], window)
        # a held device's brake is not the patient, and a joint given way is not held
        effort[~keep[sl] | off] = -np.inf
        peak = float(effort.max())
        rising = moving_mean(sign * tau[sl], rise)
        reached = int(np.argmax(rising >= RISE_SHARE * peak))
        rising[~keep[sl] | off] = -np.inf
        limited = bool(off.any() or at_limit[sl].any())
        trials.setdefault(f"{direction}_{at}", []).append(
            (peak, reached * dt, not limited and bool(keep[sl].all())
             and (sl.stop - sl.start) * dt >= contraction_s - 2 * dt, limited,
             float(rising.max())))
    out: Results = {}
    for key, done in trials.items():
        held = [(p, t) for p, t, ok, *_ in done if ok]
        limited = [lim for *_, lim, _ in done if lim]
        out[f"trials_{key}_{joint}"] = (float(len(done)), "1")
        out[f"trials_not_held_{key}_{joint}"] = (float(len(done) - len(held)), "1")
        out[f"trials_at_device_limit_{key}_{joint}"] = (float(len(limited)), "1")
        if limited:
            # stronger than the device holds: what was measured is a lower bound of the
            # patient's strength, never their peak (nor is the device's limit); the
            # contraction ended while still building up, so its short mean is the bound
            bound = max(fast for *_, fast in done)
            if math.isfinite(bound):
                out[f"at_least_peak_torque_{key}_{joint}"] = (bound, "N.m")
            continue
        if not held:
            continue
        peak, time_to_peak = max(held)
        out[f"peak_torque_{key}_{joint}"] = (peak, "N.m")
        out[f"peak_torque_per_kg_{key}_{joint}"] = (peak / body_mass_kg, "N.m/kg")
        out[f"time_to_peak_{key}_{joint}"] = (time_to_peak, "s")
        if len(held) > 1:
            out[f"cv_peak_torque_{key}_{joint}"] = (
                coefficient_of_variation([p for p, _ in held]), "1")
    return out
