"""Passive stiffness and spasticity: passive stretches at three velocities, the patient
relaxed (in the manner of the Tardieu scale and the Lokomat's L-STIFF).

The device moves the joint (ControlMode.POSITION) from `start_deg` to `end_deg` — the
direction that stretches the muscle under test — at the slow, medium and fast speed in
turn, `stretches` each, returning after each (at the same speed, the medium one at
most) and resting:

    move ─▶ stretch slow ─▶ return ─▶ rest ─▶ … stretch medium … stretch fast … ─▶ finished

Results (from the record, the twin's estimate of the patient's torque τ):
- the passive part, fitted by least squares on the slow stretches and all the returns
  (motion no reflex acts in: too slow, or shortening the muscle; the returns at every
  speed separate the viscous from the elastic part):
  τ = −k (θ − θ₀) − b θ̇, giving the elastic stiffness k and the viscous damping b;
- the reflex part: what the faster stretches resist beyond the passive fit. Where it
  rises above the noise (RELEX_DETECTION), its onset angle is the catch (Tardieu R1 at
  the fastest speed) and its level the reflex torque at that speed; across the speeds
  that caught, reflex torque = g (v − v_th) gives the reflex gain g and the threshold
  velocity v_th, and the onset angle against speed, extrapolated to speed 0, the catch
  angle free of the reflex delay.
The stretch range must lie inside the passive range (measure that first): the fit is
linear and an end-of-range rise would be booked as stiffness.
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
    ProtocolError,
    SampleView,
    SingleJointExercise,
)
from sessions.protocols.isokinetic import stroke

SPEEDS = ("slow", "medium", "fast")
MOVING = 0.5  # of a stroke's top speed: its samples under way
SMOOTH_S = 0.02  # s, running mean of the reflex residual
REFLEX_DETECTION = 0.15  # N·m at least, and 4 × the residual's RMS where no reflex acts
NOISE_FACTOR = 4.0
# of the joint's speed cap: the fastest stretch a device drives a relaxed limb at (the
# position loop's overshoot must stay below the cap, where the session stops safely)
STRETCH_SHARE = 0.8


class PassiveStiffness(TestedSide, SingleJointExercise):
    name = "passive_stiffness"
    title = "Passive stiffness and spasticity"
    category = "assessment"
    PARAMETERS: ClassVar[tuple[ParameterSpec, ...]] = (
        JOINT_PARAMETER,
        SIDE_PARAMETER,
        ParameterSpec("start_deg", "deg", 130.0, "where each stretch starts (the muscle "
                      "short)", 0.0, 180.0),
        ParameterSpec("end_deg", "deg", 60.0, "where each stretch ends (the muscle long)",
                      0.0, 180.0),
        ParameterSpec("slow_dps", "deg/s", 10.0, "slow stretch (Tardieu V1: below any "
                      "reflex)", 1.0, 60.0),
        ParameterSpec("medium_dps", "deg/s", 90.0, "medium stretch", 5.0, 200.0),
        ParameterSpec("fast_dps", "deg/s", 180.0, "fast stretch (Tardieu V3; up to 80 % "
                      "of the device's speed cap)", 5.0, 200.0),
        ParameterSpec("stretches", "1", 3, "stretches at each speed", 1, 10, integer=True),
        ParameterSpec("rest_s", "s", 1.0, "rest at the start between stretches", 0.0, 30.0),
    )
    MODE = ControlMode.POSITION
    # inside the joints' 34–100° and up to 80 % of their 115 °/s speed cap (bounds_for):
    # the flexors stretched by extension, as at the elbow
    KIND_DEFAULTS: ClassVar[dict[str, dict[str, float | str]]] = {
        "knee_ankle": {"start_deg": 45.0, "end_deg": 95.0, "medium_dps": 45.0,
                       "fast_dps": 90.0},
    }

    @classmethod
    def bounds_for(cls, kind: str, values: Mapping[str, Any] | None = None
                   ) -> dict[str, tuple[float, float]]:
        return cls.speed_bounds(kind, values, STRETCH_SHARE, [f"{s}_dps" for s in SPEEDS])

    def __init__(self, kind: str, joints: tuple[str, ...], values: Mapping[str, Any],
                 range_of_motion: np.ndarray) -> None:
        super().__init__(kind, joints, values, range_of_motion)
        self.check_bounds()
        self.start, self.end = self.check_angle("start_deg"), self.check_angle("end_deg")
        if self.start == self.end:
            raise ProtocolError("start_deg and end_deg must differ: a stretch needs a range")
        self.speeds = [math.radians(float(self.params[f"{s}_dps"])) for s in SPEEDS]
        if not self.speeds[0] < self.speeds[1] < self.speeds[2]:
            raise ProtocolError("slow_dps < medium_dps < fast_dps is needed to separate the "
                                "viscous from the reflex part")
        self.reps = int(self.params["stretches"])
        self.total = self.reps * len(SPEEDS)
        self.ends = (self.start, self.end)
        self.speed = self.speeds[0]

    def step(self, t: float, sample: SampleView) -> Instruction:
        moving = self.move_to(t, sample, self.start)
        if moving is not None:
            moving.cue_relaxed = True
            return moving
        if self.phase == "move":
            self._stretch(t)
        angle, rate = self._advance(t)
        target, velocity = self.posture(angle), self.along(rate)
        return Instruction(target=target, velocity=velocity, cue_target=target,
                           cue_velocity=velocity, cue_push=np.zeros(len(self.joints)),
                           cue_relaxed=True)

    def _advance(self, t: float) -> tuple[float, float]:
        """The exercised joint's angle and rate now (rad, rad/s)."""
        if self.phase == "rest":
            if self.elapsed(t) < float(self.params["rest_s"]):
                return self.start, 0.0
            self._stretch(t)
        begin, end = self.ends
        travel, speed, duration = stroke(self.elapsed(t), abs(end - begin), self.speed)
        if self.elapsed(t) < duration:
            sign = math.copysign(1.0, end - begin)
            return begin + sign * travel, sign * speed
        if self.phase.startswith("stretch"):
            # back no faster than the medium speed: a fast return overshoots its end
            self.ends, self.speed = (self.end, self.start), min(self.speed, self.speeds[1])
            self.go("return", t)
            return self._advance(t)
        self.end_repetition()
        if self.completed >= self.total:
            self.finish()
        else:
            self.go("rest", t)
        return self.start, 0.0

    def _stretch(self, t: float) -> None:
        self.start_repetition(self.total)
        level = (self.repetition - 1) // self.reps
        self.ends, self.speed = (self.start, self.end), self.speeds[level]
        self.go(f"stretch {SPEEDS[level]}", t)

    def results(self, channels: Mapping[str, np.ndarray], events: Sequence[Any], dt: float,
                model_parameters: Mapping[str, float], body_mass_kg: float) -> Results:
        return passive_stiffness_results(self.kind, self.joints, self.joint, channels, events,
                                         dt, model_parameters,
                                         math.copysign(1.0, self.end - self.start))


def _strokes(windows: list[tuple[str, int, slice]], velocity: np.ndarray, keep: np.ndarray,
             phase: str) -> list[np.ndarray]:
    """Per stroke of `phase`, the indices of its samples at MOVING of its top speed or
    faster (not held)."""
    out = []
    for name, _, sl in windows:
        if name != phase:
            continue
        idx = np.arange(sl.start, sl.stop)
        v = np.abs(velocity[idx])
        if v.size:
            out.append(idx[(v >= MOVING * v.max()) & keep[idx]])
    return out


def passive_stiffness_results(kind: str, joints: Sequence[str], joint: str,
                              channels: Mapping[str, np.ndarray], events: Sequence[Any],
                              dt: float, model_parameters: Mapping[str, float],
                              stretch_sign: float) -> Results:
    """The assessment's findings (see the module's docstring); `stretch_sign`: the sign
    of the joint's angle change in a stretch."""
    n = len(channels["t"])
    j = list(joints).index(joint)
    tau = human_torque(kind, joints, channels, dt, model_parameters)[:, j]
    angle, velocity = channels[f"{joint}_angle"], channels[f"{joint}_velocity"]
    keep = not_held(events, n)
    windows = phase_windows(events, n)
    strokes = {s: _strokes(windows, velocity, keep, f"stretch {s}") for s in SPEEDS}
    fit_idx = np.concatenate([np.zeros(0, dtype=int)] + strokes["slow"]
                             + _strokes(windows, velocity, keep, "return"))
    if fit_idx.size < 100:
        return {}
    x = np.column_stack([angle[fit_idx], velocity[fit_idx], np.ones(fit_idx.size)])
    (a, bv, c), *_ = np.linalg.lstsq(x, tau[fit_idx], rcond=None)
    stiffness, damping = -a, -bv

    def resisting(idx: np.ndarray) -> np.ndarray:
        """What the stretch meets beyond the passive fit (N·m, + resists it), smoothed."""
        passive = a * angle[idx] + bv * velocity[idx] + c
        return -stretch_sign * moving_mean(tau[idx] - passive, smooth)

    smooth = max(1, round(SMOOTH_S / dt))
    noise = float(np.sqrt(np.mean(resisting(fit_idx)**2)))
    detection = max(REFLEX_DETECTION, NOISE_FACTOR * noise)
    out: Results = {
        f"passive_stiffness_{joint}": (float(stiffness), "N.m/rad"),
        f"passive_damping_{joint}": (float(damping), "N.m.s/rad"),
        f"residual_rms_{joint}": (noise, "N.m"),
    }
    if stiffness > 0:
        out[f"passive_neutral_angle_{joint}"] = (float(np.degrees(c / stiffness)), "deg")
    # per speed that caught: (its mean stretch speed, onset angle); and every sample
    # after a catch: (stretch speed, reflex torque)
    caught: list[tuple[float, float]] = []
    reflex_speed: list[np.ndarray] = []
    reflex_torque: list[np.ndarray] = []
    for level in SPEEDS:
        onsets, speeds = [], []
        for idx in strokes[level]:
            if idx.size == 0:
                continue
            r = resisting(idx)
            above = np.flatnonzero(r > detection)
            speeds.append(float(np.mean(np.abs(velocity[idx]))))
            if above.size:
                onsets.append(float(angle[idx[above[0]]]))
                # a stroke cut short by a hold may end within `smooth` of its catch
                after = idx[above[0] + smooth:]
                if after.size:
                    reflex_speed.append(stretch_sign * velocity[after])
                    reflex_torque.append(r[above[0] + smooth:])
        if not speeds:
            continue
        out[f"stretch_speed_{level}_{joint}"] = (math.degrees(float(np.mean(speeds))), "deg/s")
        out[f"catches_{level}_{joint}"] = (float(len(onsets)), "1")
        if len(onsets) * 2 > len(speeds):  # a speed catches where most stretches caught
            onset = float(np.median(onsets))
            out[f"catch_angle_{level}_{joint}"] = (math.degrees(onset), "deg")
            caught.append((float(np.mean(speeds)), onset))
    out[f"reflex_detected_{joint}"] = (float(bool(caught)), "1")
    if caught:
        out[f"catch_angle_fastest_{joint}"] = (math.degrees(caught[-1][1]), "deg")
    if reflex_speed:
        v, r = np.concatenate(reflex_speed), np.concatenate(reflex_torque)
        if np.ptp(v) > 0:
            gain, offset = np.polyfit(v, r, 1)
            if gain > 0:
                out[f"reflex_gain_{joint}"] = (float(gain), "N.m.s/rad")
                out[f"reflex_threshold_velocity_{joint}"] = (math.degrees(-offset / gain),
                                                             "deg/s")
    if len(caught) >= 2:
        slope, intercept = np.polyfit([sp for sp, _ in caught], [o for _, o in caught], 1)
        out[f"catch_angle_{joint}"] = (math.degrees(intercept), "deg")
        # how far the catch moves per unit of speed: the reflex's latency
        out[f"reflex_latency_{joint}"] = (float(stretch_sign * slope), "s")
    return out
