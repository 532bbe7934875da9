"""Isotonic exercise on the knee–ankle and elbow devices.

Seed 000's definition: dynamic, constant load or resistance, velocity not
controlled. The device applies a constant torque to the exercised joint
(ControlMode.TORQUE, no position loop) opposing the resisted motion, and
the patient moves the joint over the range of motion at their own pace:

    move ─▶ sweep ─▶ rest ─▶ sweep … ─▶ finished

The simulated patient is cued to sweep from the extended end of the range
to the flexed end and back in period_s, then rest for rest_s; a real patient
keeps their own pace. Either way a repetition counts only for a full sweep
measured at the joint: leaving the start end, coming within tolerance_deg
of the far end and back within tolerance_deg of the start. A sweep that
turns back early is reported ('partial') and not counted; after
MAX_ATTEMPTS × reps cued sweeps the protocol gives up with a 'timeout'.

The load is what the actuator delivers at most (the device refuses more):
about 4.2 N·m at the elbow, 1.7 N·m at the knee–ankle's ankle and 12 N·m at
its knee. The device carries none of the limb's weight here (assist gain 0):
the patient lifts their limb and the load, as with a free weight. On the
elbow the resisted motion is flexion (lifting); on the knee–ankle, whose
angles are absolute segment angles of a standing leg, it is extension
(rising from the flexed leg): a load opposing flexion there would push the
patient up, an assistance, not a resistance.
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
    sweep,
)

MAX_ATTEMPTS = 2  # cued sweeps per repetition asked, before giving up


class Isotonic(SingleJointExercise):
    name = "isotonic"
    title = "Isotonic exercise"
    PARAMETERS: ClassVar[tuple[ParameterSpec, ...]] = (
        JOINT_PARAMETER,
        ParameterSpec("reps", "1", 5, "full sweeps to do", 1, 50, integer=True),
        ParameterSpec("period_s", "s", 5.0, "pace cued to the patient: one sweep there and back",
                      1.0, 30.0),
        ParameterSpec("rest_s", "s", 1.0, "rest between sweeps, at the start end", 0.0, 60.0),
        ParameterSpec("low_deg", "deg", 20.0, "range of motion, lower end (elbow: 20, extended; "
                      "knee–ankle: 50, flexed)", 0.0, 180.0),
        ParameterSpec("high_deg", "deg", 110.0, "range of motion, upper end (elbow: 110, flexed; "
                      "knee–ankle: 88, upright)", 0.0, 180.0),
        ParameterSpec("load_nm", "N.m", 1.0, "constant load torque, at most the actuator's "
                      "(elbow 1; knee 4; ankle 0.5)", 0.0, 100.0),
        ParameterSpec("resisted", "", "flexion", "the motion the load opposes (elbow: flexion; "
                      "knee–ankle: extension)", choices=("flexion", "extension")),
        ParameterSpec("tolerance_deg", "deg", 5.0, "how close to an end of the range counts as "
                      "reaching it", 0.5, 20.0),
    )
    MODE = ControlMode.TORQUE
    KIND_DEFAULTS: ClassVar[dict[str, dict[str, float | str]]] = {
        "knee_ankle": {"low_deg": 50.0, "high_deg": 88.0, "load_nm": 4.0,
                       "resisted": "extension"},
        "knee_ankle.ankle": {"load_nm": 0.5},
    }

    def __init__(self, kind: str, joints: tuple[str, ...], values: dict[str, Any],
                 range_of_motion: np.ndarray) -> None:
        super().__init__(kind, joints, values, range_of_motion)
        self.use_range()
        self.load = -self.sign(str(self.params["resisted"])) * self.check_torque("load_nm")
        self.tolerance = np.radians(float(self.params["tolerance_deg"]))
        self.exercise_started = 0.0  # s
        self.attempt = -1  # cued sweep, from 0
        self.ends = (0.0, 0.0)  # rad: (start, far) of the present sweep
        self.armed = False  # the joint has been at the start end since the exercise began
        self.out = False  # the joint has left the start end
        self.reached = False  # … and came within tolerance of the far end

    def _ends(self) -> tuple[float, float]:
        """(start, far): sweeps start at the extended end of the present range."""
        low, high = self.range_of_motion[self.j]
        return (low, high) if self.flexion > 0 else (high, low)

    def step(self, t: float, sample: SampleView) -> Instruction:
        n = len(self.joints)
        moving = self.move_to(t, sample, self._ends()[0])  # no load while moving in
        if moving is not None:
            return moving
        instruction = Instruction()
        if self.phase == "move":  # the exercise begins: the load on
            self.exercise_started = t
            instruction.mode, instruction.load_torque = ControlMode.TORQUE, self.along(self.load)
        self._count(float(sample.angle[self.j]))
        period, rest = float(self.params["period_s"]), float(self.params["rest_s"])
        attempt, tau = divmod(t - self.exercise_started, period + rest)
        if int(attempt) != self.attempt:
            self.attempt = int(attempt)
            self.ends = self._ends()
        reps = int(self.params["reps"])
        if self.completed >= reps:
            self.finish()
        elif (reason := self._gave_up()) is not None:
            self.give_up(reason)
        if self.done:
            instruction.mode, instruction.load_torque = ControlMode.TORQUE, np.zeros(n)
        start, far = self.ends
        angle, rate = start, 0.0
        if tau < period and not self.done:
            self.enter("sweep")
            angle, rate = sweep(tau, start, far, period)
        elif not self.done:
            self.enter("rest")
        instruction.target = instruction.cue_target = self.posture(angle)
        instruction.velocity = instruction.cue_velocity = self.along(rate)
        return instruction

    def _count(self, angle: float) -> None:
        """Repetitions from the measured angle: full sweeps only."""
        start, far = self.ends
        near_start = abs(angle - start) <= self.tolerance
        self.armed = self.armed or near_start
        if not self.out and not near_start and self.armed:
            self.out, self.reached = True, False
            self.start_repetition(int(self.params["reps"]))
        elif self.out and abs(angle - far) <= self.tolerance:
            self.reached = True
        elif self.out and near_start:
            self.out = False
            if self.reached:
                self.end_repetition("full sweep")
            else:
                self.emit("partial", f"repetition {self.repetition}: the sweep turned back "
                          f"before coming within {np.degrees(self.tolerance):.1f}° of "
                          f"{np.degrees(far):.1f}°; not counted")

    def _gave_up(self) -> str | None:
        """Why the exercise stops short of its repetitions, or None while it goes on."""
        reps = int(self.params["reps"])
        limit = MAX_ATTEMPTS * reps
        if self.attempt < limit or (self.out and self.attempt < limit + 1):
            return None
        reason = (f"{self.completed} of {reps} full sweeps after {limit} cued sweeps: the "
                  f"{self.joint} did not cover the range of motion against "
                  f"{abs(self.load):g} N·m")
        self.emit("timeout", f"{reason}; stopping")
        return reason
