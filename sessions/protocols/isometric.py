"""Isometric holds on the knee–ankle and elbow devices.

Seed 000's definition: the muscle contracts, its length stays constant, the
joint does not move. The device moves the exercised joint to the hold angle
and holds it there (ControlMode.POSITION, the hold angle as setpoint) while
the patient pushes with a voluntary torque for hold_s, rests for rest_s, and
again, reps times:

    move ─▶ hold ─▶ rest ─▶ hold … hold ─▶ finished

A push the device can resist is one its actuators deliver, and they are
weak next to a patient's muscles (tens to hundreds of N·m): the elbow motor
gives about 4.2 N·m at stall with its 45 V armature limit, the knee–ankle
SEA 1.7 N·m at the ankle (45 N on a 38 mm lever) and about 12 N·m at the knee
(60 N on half the thigh). So push_nm is small, and limited to PUSH_SHARE of
the actuator's capacity to leave the position loop room to hold.

The simulated patient is asked to push, not to hold an angle (the device
does that): during a hold their cue is the posture they are in, so their own
position feedback does not cancel the push.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from sessions.device_interface import ControlMode
from sessions.protocols.base import (
    JOINT_PARAMETER,
    Instruction,
    ParameterSpec,
    SampleView,
    SingleJointExercise,
    envelope,
)

PUSH_SHARE = 0.8  # of the actuator's capacity, at most, for the push it resists
PUSH_EDGE_S = 0.3  # s for the push to build up and to fade


class Isometric(SingleJointExercise):
    name = "isometric"
    title = "Isometric hold"
    PARAMETERS: ClassVar[tuple[ParameterSpec, ...]] = (
        JOINT_PARAMETER,
        ParameterSpec("reps", "1", 3, "holds", 1, 50, integer=True),
        ParameterSpec("hold_s", "s", 5.0, "one hold, the patient pushing", 0.5, 60.0),
        ParameterSpec("rest_s", "s", 3.0, "rest between holds, the device still holding",
                      0.0, 120.0),
        ParameterSpec("angle_deg", "deg", 90.0, "hold angle of the exercised joint (elbow: 90, "
                      "where the forearm's weight needs no torque; knee–ankle: 80)", 0.0, 180.0),
        ParameterSpec("push_direction", "", "flexion", "the way the patient pushes (elbow: "
                      "flexion; knee–ankle: extension, straightening the leg)",
                      choices=("flexion", "extension")),
        ParameterSpec("push_nm", "N.m", 1.5, f"voluntary torque the patient holds, at most "
                      f"{PUSH_SHARE:.0%} of the actuator's (elbow 1.5; knee 5; ankle 0.6)",
                      0.0, 100.0),
    )
    MODE = ControlMode.POSITION
    KIND_DEFAULTS: ClassVar[dict[str, dict[str, float | str]]] = {
        "knee_ankle": {"angle_deg": 80.0, "push_direction": "extension", "push_nm": 5.0},
        "knee_ankle.ankle": {"push_nm": 0.6},
    }

    def __init__(self, kind: str, joints: tuple[str, ...], values: dict[str, Any],
                 range_of_motion: np.ndarray) -> None:
        super().__init__(kind, joints, values, range_of_motion)
        self.angle = self.check_angle("angle_deg")
        self.push = self.sign(str(self.params["push_direction"])) * self.check_torque(
            "push_nm", PUSH_SHARE)

    def step(self, t: float, sample: SampleView) -> Instruction:
        n = len(self.joints)
        moving = self.move_to(t, sample, self.angle)
        if moving is not None:
            return moving
        assert self.goal is not None  # the hold posture
        if self.phase == "move":
            self._hold(t)
        hold_s, reps = float(self.params["hold_s"]), int(self.params["reps"])
        if self.phase == "hold" and self.elapsed(t) >= hold_s:
            self.end_repetition()
            if self.completed >= reps:
                self.finish()
            else:
                self.go("rest", t)
        elif self.phase == "rest" and self.elapsed(t) >= float(self.params["rest_s"]):
            self._hold(t)
        push = np.zeros(n)
        cue = self.goal
        if self.phase == "hold":
            push = self.along(self.push * envelope(self.elapsed(t), hold_s, PUSH_EDGE_S))
            cue = sample.angle.copy()
        return Instruction(target=self.goal, velocity=np.zeros(n), cue_target=cue,
                           cue_velocity=np.zeros(n), cue_push=push)

    def _hold(self, t: float) -> None:
        self.start_repetition(int(self.params["reps"]))
        self.go("hold", t)
