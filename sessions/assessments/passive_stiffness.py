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

The fit is only as true as the stretches were: a limb the device cannot move (a patient
whose tissue and limb need more torque than its actuator gives) meets setpoints that run
ahead of a joint that barely moves, and a fit over such samples is noise (hundreds of
N·m/rad, a negative damping). So where a stretch speed's achieved speed is below
SPEED_SHARE of the planned one, the range swept is below RANGE_SHARE of the planned one,
or the device was at its torque limit for more than LIMIT_SHARE of the stretch samples,
no stiffness, damping, neutral angle or reflex is claimed: the achieved stretch speeds
are stored (they are what happened) and `not_determined` says why in words, which the
session's outcome carries (incomplete). A fit giving a negative stiffness or damping (no
tissue has one; a patient without measurable tone, within the twin's model error) does
not store that value: `result_notes` says so, in the outcome's reason.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from fmus.devices import device
from sessions.assessments.isometric_strength import DEVICE_LIMIT_SHARE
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
from sessions.reported_parameters import parameter_set

SPEEDS = ("slow", "medium", "fast")
MOVING = 0.5  # of a stroke's top speed: its samples under way
SMOOTH_S = 0.02  # s, running mean of the reflex residual
REFLEX_DETECTION = 0.15  # N·m at least, and 4 × the residual's RMS where no reflex acts
NOISE_FACTOR = 4.0
# of the joint's speed cap: the fastest stretch a device drives a relaxed limb at (the
# position loop's overshoot must stay below the cap, where the session stops safely)
STRETCH_SHARE = 0.8
# below these the stretches did not happen as planned and the fit says nothing of the
# tissue: of the planned speed (a stroke's samples under way average about 0.8 of its
# top speed, the known patients' 0.75-0.9), of the planned range (the returns sweep it
# whole even where a hold cut a stretch short), of the stretch samples at the device's
# torque limit (its position loop saturated: the motion was the limit's, not the plan's)
SPEED_SHARE = 0.5
RANGE_SHARE = 0.8
LIMIT_SHARE = 0.05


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
        out, self.not_determined, self.result_notes = passive_stiffness_assessment(
            self.kind, self.joints, self.joint, channels, events, dt, model_parameters,
            math.copysign(1.0, self.end - self.start), self.speeds,
            abs(self.end - self.start))
        return out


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


def _stretch_speeds(windows: list[tuple[str, int, slice]], velocity: np.ndarray,
                    keep: np.ndarray) -> dict[str, float]:
    """Per stretch speed that has samples: the mean achieved speed (rad/s) of its
    strokes' samples under way."""
    out = {}
    for level in SPEEDS:
        speeds = [float(np.mean(np.abs(velocity[idx])))
                  for idx in _strokes(windows, velocity, keep, f"stretch {level}") if idx.size]
        if speeds:
            out[level] = float(np.mean(speeds))
    return out


def not_achieved(kind: str, joints: Sequence[str], joint: str,
                 channels: Mapping[str, np.ndarray], events: Sequence[Any],
                 model_parameters: Mapping[str, float], planned_speeds: Sequence[float],
                 planned_range: float) -> str:
    """Why the record's stretches cannot vouch for a fit ('' if they can): the speeds
    (rad/s) and range (rad) planned against those achieved, and the device's torque
    limit (see the module's docstring)."""
    n = len(channels["t"])
    j = list(joints).index(joint)
    angle, velocity = channels[f"{joint}_angle"], channels[f"{joint}_velocity"]
    keep = not_held(events, n)
    windows = phase_windows(events, n)
    stretching = np.zeros(n, dtype=bool)
    for name, _, sl in windows:
        if name.startswith(("stretch ", "return")):
            stretching[sl] = True
    stretching &= keep
    if not stretching.any():
        return "not determined: no stretch was recorded"
    achieved = _stretch_speeds(windows, velocity, keep)
    short = [(level, achieved.get(level, 0.0), planned)
             for level, planned in zip(SPEEDS, planned_speeds, strict=True)
             if achieved.get(level, 0.0) < SPEED_SHARE * planned]
    swept = float(np.ptp(angle[stretching]))
    capacity = float(device(kind).torque_capacity(parameter_set(kind, model_parameters))[j])
    limited = np.abs(channels[f"{joint}_device_torque"][stretching]) >= (
        DEVICE_LIMIT_SHARE * capacity)
    causes = []
    if float(np.mean(limited)) > LIMIT_SHARE:
        causes.append(f"the device reached its torque limit ({capacity:.3g} N·m)")
    if short:
        # the speed furthest short of its plan
        level, got, planned = min(short, key=lambda s: s[1] / s[2])
        causes.append(f"the {level} stretches moved {math.degrees(got):.2g} °/s of the "
                      f"planned {math.degrees(planned):.3g} °/s")
    if swept < RANGE_SHARE * planned_range:
        causes.append(f"they swept {math.degrees(swept):.2g}° of the planned "
                      f"{math.degrees(planned_range):.3g}°")
    if not causes:
        return ""
    if short or swept < RANGE_SHARE * planned_range:
        listed = causes[0] if len(causes) == 1 else (", ".join(causes[:-1]) + " and "
                                                     + causes[-1])
        return "not determined: " + listed
    return ("not determined: " + causes[0] + " for "
            f"{100 * float(np.mean(limited)):.0f} % of the stretches")


def passive_stiffness_assessment(kind: str, joints: Sequence[str], joint: str,
                                 channels: Mapping[str, np.ndarray], events: Sequence[Any],
                                 dt: float, model_parameters: Mapping[str, float],
                                 stretch_sign: float, planned_speeds: Sequence[float],
                                 planned_range: float) -> tuple[Results, str, str]:
    """The assessment's findings; why the stretches cannot vouch for any of them ('' if
    they can: then only the achieved stretch speeds are stored); and what of the fit is
    not a result for being physically impossible, a negative stiffness or damping (''
    if none: the rest stands). See the module's docstring."""
    why = not_achieved(kind, joints, joint, channels, events, model_parameters,
                       planned_speeds, planned_range)
    out = passive_stiffness_results(kind, joints, joint, channels, events, dt,
                                    model_parameters, stretch_sign)
    if why:
        return {name: v for name, v in out.items() if name.startswith("stretch_speed_")}, \
            why, ""
    impossible = [(key, f"passive {name} not determined: the fit gave {out[key][0]:.3g} "
                        f"{unit}, which no tissue has")
                  for name, key, unit in (
                      ("stiffness", f"passive_stiffness_{joint}", "N·m/rad"),
                      ("damping", f"passive_damping_{joint}", "N·m·s/rad"))
                  if key in out and out[key][0] < 0]
    for key, _ in impossible:
        del out[key]
    return out, "", "; ".join(text for _, text in impossible)


def passive_stiffness_results(kind: str, joints: Sequence[str], joint: str,
                              channels: Mapping[str, np.ndarray], events: Sequence[Any],
                              dt: float, model_parameters: Mapping[str, float],
                              stretch_sign: float) -> Results:
    """The fit's findings, whatever the stretches achieved (passive_stiffness_assessment
    judges that); `stretch_sign`: the sign of the joint's angle change in a stretch."""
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
