"""What every therapy protocol shares: typed parameters, instructions, events.

A protocol is a state machine stepped at about 100 Hz. Each step it reads
the latest device sample and answers with an `Instruction`: the setpoint for
the device (never a motor command), optionally a control mode, and, for a
simulated patient, the cue the therapist gives. It emits events (phase
changes, repetition start and end) and says when it is done.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from fmus.devices import DEVICES, device
from sessions.device_interface import ControlMode


class ProtocolError(ValueError):
    """A protocol cannot run as asked (bad parameter, wrong device)."""


@dataclass(frozen=True)
class ParameterSpec:
    """One protocol parameter: its unit, default and allowed values."""

    name: str
    unit: str
    default: float | str
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] | None = None
    integer: bool = False

    def parse(self, value: Any) -> float | str:
        """The value, checked; raises ProtocolError naming the parameter."""
        unit = "" if self.unit == "1" else f" {self.unit}"
        if self.choices is not None:
            text = str(value)
            if text not in self.choices:
                raise ProtocolError(f"{self.name} must be one of {', '.join(self.choices)}, "
                                    f"not {text!r}")
            return text
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise ProtocolError(f"{self.name} must be a number, not {value!r}"
                                ) from None
        if not math.isfinite(number):
            raise ProtocolError(f"{self.name} must be finite, not {value!r}")
        if self.integer and number != int(number):
            raise ProtocolError(f"{self.name} must be a whole number, not {value!r}")
        if self.minimum is not None and number < self.minimum:
            raise ProtocolError(f"{self.name} = {number:g}{unit} is below its minimum "
                                f"{self.minimum:g}{unit}")
        if self.maximum is not None and number > self.maximum:
            raise ProtocolError(f"{self.name} = {number:g}{unit} is above its maximum "
                                f"{self.maximum:g}{unit}")
        return int(number) if self.integer else number


def parse_parameters(specs: Sequence[ParameterSpec], values: Mapping[str, Any]
                     ) -> dict[str, float | str]:
    """Defaults overridden by `values`; unknown names and bad values refused."""
    known = {s.name: s for s in specs}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ProtocolError(f"unknown parameter {unknown[0]!r}; this protocol takes "
                            f"{', '.join(known)}")
    return {s.name: s.parse(values.get(s.name, s.default)) for s in specs}


@dataclass
class Instruction:
    """What a protocol asks for at one step; None leaves a field unchanged."""

    target: np.ndarray | None = None  # rad per joint
    velocity: np.ndarray | None = None  # rad/s per joint
    mode: ControlMode | None = None
    load_torque: np.ndarray | None = None  # N·m per joint, with TORQUE mode
    cue_target: np.ndarray | None = None  # what the patient is asked to follow (rad)
    cue_velocity: np.ndarray | None = None  # rad/s
    cue_push: np.ndarray | None = None  # N·m of voluntary effort asked
    cue_relaxed: bool = False  # the patient is asked to relax (a passive test)
    # a maximal effort: cue_push is the share (−1..1) of the patient's maximal voluntary
    # torque in each joint's + or − direction (a strength test)
    cue_maximal: bool = False


@dataclass(frozen=True)
class ProtocolEvent:
    kind: str  # "phase", "repetition_start", "repetition_end", "finished", "timeout"
    message: str
    phase: str = ""
    repetition: int = 0


@dataclass
class SampleView:
    """Named access to one telemetry row (see telemetry_channels)."""

    channels: tuple[str, ...]
    joints: tuple[str, ...]
    row: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        index = {c: i for i, c in enumerate(self.channels)}
        self._index = index
        self._angle = [index[f"{j}_angle"] for j in self.joints]
        self._velocity = [index[f"{j}_velocity"] for j in self.joints]
        self._human = [index[f"{j}_human_torque"] for j in self.joints]
        self._device = [index[f"{j}_device_torque"] for j in self.joints]

    @property
    def t(self) -> float:
        return float(self.row[self._index["t"]])

    @property
    def angle(self) -> np.ndarray:
        return self.row[self._angle]

    @property
    def velocity(self) -> np.ndarray:
        return self.row[self._velocity]

    @property
    def human_torque(self) -> np.ndarray:
        return self.row[self._human]

    @property
    def device_torque(self) -> np.ndarray:
        return self.row[self._device]

    def __getitem__(self, channel: str) -> float:
        return float(self.row[self._index[channel]])


# Parameters that are angles of the exercised joint(s) (deg): the device's range of motion
# bounds them; a range's low end must be below its high end.
JOINT_ANGLE_PARAMETERS = ("low_deg", "high_deg", "angle_deg")
RANGE_PARAMETERS = ("low_deg", "high_deg")


class TherapyProtocol:
    """Base of the protocols; subclasses set the class attributes and `step`."""

    name: ClassVar[str]
    title: ClassVar[str]
    kinds: ClassVar[tuple[str, ...]]  # device kinds it runs on
    PARAMETERS: ClassVar[tuple[ParameterSpec, ...]]
    # "training", or "assessment": a test with a fixed procedure whose results go into
    # the patient's file (sessions/assessments/)
    category: ClassVar[str] = "training"

    def __init__(self, kind: str, joints: tuple[str, ...], values: Mapping[str, Any],
                 range_of_motion: np.ndarray) -> None:
        if kind not in self.kinds:
            raise ProtocolError(f"protocol {self.name} does not run on {kind}; it runs on "
                                f"{', '.join(self.kinds)}")
        self.kind = kind
        self.joints = joints
        self.params = parse_parameters(self.PARAMETERS, values)
        self.range_of_motion = np.array(range_of_motion, dtype=float)
        self.phase = "ready"
        self.repetition = 0
        self.completed = 0  # repetitions finished
        self.done = False
        self.goal_met = False  # done with every repetition and posture it asked for
        self.aborted = False  # ended by a safe stop or an emergency stop
        self.end_reason = ""  # why it ended short of its goal
        self.ended_in = ""  # the phase it was in then
        # set by results(): why an assessment that ran its course could not determine
        # its findings from the record (the session is then incomplete, saying so)
        self.not_determined = ""
        # and, set by results(), findings left out for being physically impossible (the
        # rest stands): the session's reason says which
        self.result_notes = ""
        self.events: list[ProtocolEvent] = []

    # -- hooks ---------------------------------------------------------------

    @classmethod
    def defaults_for(cls, kind: str, values: Mapping[str, Any] | None = None
                     ) -> dict[str, float | str]:
        """Every parameter's default on a device kind, given the values already chosen
        (a form shows these; the session fills in the same for what it is not given)."""
        return {spec.name: spec.default for spec in cls.PARAMETERS}

    @classmethod
    def bounds_for(cls, kind: str, values: Mapping[str, Any] | None = None
                   ) -> dict[str, tuple[float, float]]:
        """Bounds of parameters (in their units) that depend on the device kind beyond the
        parameters' own (the speeds its drive can test at), given the values chosen: a
        form offers only these, and the session refuses a value outside them."""
        return {}

    @classmethod
    def plant_parameters(cls, values: Mapping[str, Any]) -> dict[str, float]:
        """Model parameters a simulated device must be built with for this
        session (e.g. the chair height), from the protocol's parameters."""
        return {}

    def assist_gains(self) -> dict[str, float]:
        """Initial assist gain per joint (0–1) from the parameters."""
        return {}

    def initial_range(self) -> np.ndarray:
        """The range of motion (rad, joints × 2) the session starts with."""
        return self.range_of_motion.copy()

    def step(self, t: float, sample: SampleView) -> Instruction:
        raise NotImplementedError

    @classmethod
    def simulated_options(cls, values: Mapping[str, Any]) -> dict[str, Any]:
        """Options a simulated device must be built with for this session (the side an
        assessment tests), from the protocol's parameters."""
        return {}

    def results(self, channels: Mapping[str, np.ndarray], events: Sequence[Any], dt: float,
                model_parameters: Mapping[str, float], body_mass_kg: float
                ) -> dict[str, tuple[float, str]]:
        """Findings beyond the common metrics (name: (value, unit)) from the record,
        stored with the session's metrics: an assessment's results, a training mode's
        own measures; most protocols have none."""
        return {}

    def range_changed(self, range_of_motion: np.ndarray) -> None:
        """The therapist changed the range; later targets stay inside it."""
        self.range_of_motion = np.array(range_of_motion, dtype=float)

    # -- helpers for subclasses ----------------------------------------------

    def joint_index(self, name: str) -> int:
        if name not in self.joints:
            raise ProtocolError(f"joint {name!r} is not on {self.kind}: {', '.join(self.joints)}")
        return self.joints.index(name)

    def emit(self, kind: str, message: str) -> None:
        if kind == "repetition_end":
            self.completed += 1
        self.events.append(ProtocolEvent(kind, message, self.phase, self.repetition))

    def start_repetition(self, total: int) -> None:
        """A repetition begins; numbered after the completed ones, so an
        attempt that is not completed is retried under the same number."""
        self.repetition = self.completed + 1
        self.emit("repetition_start", f"repetition {self.repetition} of {total}")

    def end_repetition(self, note: str = "") -> None:
        self.emit("repetition_end", f"repetition {self.repetition} done" + (f": {note}" if note
                                                                            else ""))

    def enter(self, phase: str) -> None:
        if phase != self.phase:
            self.phase = phase
            self.emit("phase", f"phase {phase}")

    def finish(self) -> None:
        """The goal was met."""
        if not self.done:
            self.done = self.goal_met = True
            self.enter("finished")
            self.emit("finished", f"{self.title}: {self.completed} repetitions done")

    def give_up(self, reason: str) -> None:
        """The goal cannot be met (a posture not reached, a load not lifted): no more
        motion is asked; the session is incomplete, for `reason`."""
        if not self.done:
            self.done = True
            self.end_reason, self.ended_in = reason, self.phase
            self.emit("incomplete", f"{self.title} incomplete: {reason}")  # in its phase

    def abort(self, reason: str) -> None:
        """The device stopped for safety: no more motion is asked of it."""
        if not self.done:
            self.done = True
            self.aborted = True
            self.end_reason, self.ended_in = reason, self.phase
            self.enter("stopped")
            self.emit("stopped", f"{self.title} stopped: {reason}")

    def drain_events(self) -> list[ProtocolEvent]:
        events, self.events = self.events, []
        return events


def sweep(t: float, start: float, turn: float, period: float) -> tuple[float, float]:
    """Angle and rate of a smooth motion from `start` to `turn` and back in
    `period` seconds (rad, rad/s): half a cosine each way."""
    w = 2 * math.pi / period
    half = (turn - start) / 2
    return start + half * (1 - math.cos(w * t)), half * w * math.sin(w * t)


def approach(t: float, start: np.ndarray, end: np.ndarray, duration: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """Angles and rates (rad, rad/s) of a smooth move from `start` to `end`
    in `duration` s (half a cosine), held at `end` afterwards."""
    if t >= duration:
        return np.array(end, dtype=float), np.zeros(len(end))
    w = math.pi / duration
    half = (np.asarray(end, dtype=float) - start) / 2
    return start + half * (1 - math.cos(w * t)), half * w * math.sin(w * t)


def envelope(t: float, duration: float, edge: float) -> float:
    """0 → 1 → 0 over `duration` s with linear edges of `edge` s: a voluntary
    effort builds up and fades instead of jumping."""
    if edge <= 0:
        return 1.0 if 0 <= t < duration else 0.0
    return float(np.clip(min(t, duration - t) / edge, 0.0, 1.0))


@functools.cache
def _nominal_capacity(kind: str) -> tuple[float, ...]:
    spec = device(kind)
    return tuple(float(c) for c in spec.torque_capacity(spec.default_parameters()))


def nominal_torque_capacity(kind: str) -> np.ndarray:
    """The most each joint's actuators deliver (N·m) on the kind's device with
    its default parameters. A device scaled to a patient may differ a little
    (the knee actuator's lever is half the patient's thigh); it refuses loads
    beyond its own capacity whatever the protocol checked."""
    return np.array(_nominal_capacity(kind))


@functools.cache
def nominal_speed_cap(kind: str) -> tuple[float, ...]:
    """rad/s per joint: the speed at which the kind's firmware stops the session safely
    (its device definition's, fmus/devices.py)."""
    return device(kind).speed_caps()


MOVE_SPEED = 0.5  # rad/s, peak rate of the move to an exercise's start posture
MIN_MOVE_S = 1.0  # s


def move_duration(start: np.ndarray, end: np.ndarray) -> float:
    """Time (s) of an `approach` whose peak rate is MOVE_SPEED (π/2 · Δ / T)."""
    distance = float(np.max(np.abs(np.asarray(end) - start)))
    return max(MIN_MOVE_S, math.pi / 2 * distance / MOVE_SPEED)


# the kinds that run single-joint exercises, and the joint each exercises by default
EXERCISE_KINDS = tuple(d for d in DEVICES.values() if d.exercise_joint is not None)
JOINT_PARAMETER = ParameterSpec(
    "joint", "", EXERCISE_KINDS[0].exercise_joint,
    "exercised joint ({})".format("; ".join(f"{d.kind}: {' or '.join(d.joints)}"
                                            for d in EXERCISE_KINDS)),
    choices=tuple(dict.fromkeys(j for d in EXERCISE_KINDS for j in d.joints)))


class SingleJointExercise(TherapyProtocol):
    """Isometric, isotonic and isokinetic exercise of one joint of the
    knee–ankle or elbow device; any other joint is kept where the session
    found it. Defaults that depend on the device (the joint, angles, loads)
    come from KIND_DEFAULTS; efforts are checked against what the device's
    actuators deliver."""

    kinds = tuple(d.kind for d in EXERCISE_KINDS)
    MODE: ClassVar[ControlMode]  # the device's control mode for the whole session
    # defaults by device kind, then by "kind.joint" (e.g. a smaller push at the ankle)
    KIND_DEFAULTS: ClassVar[dict[str, dict[str, float | str]]] = {}

    def __init__(self, kind: str, joints: tuple[str, ...], values: Mapping[str, Any],
                 range_of_motion: np.ndarray) -> None:
        defaults = self._kind_defaults(kind, values)  # another kind is refused below
        super().__init__(kind, joints, {**defaults, **values}, range_of_motion)
        self.j = self.joint_index(str(self.params["joint"]))
        self.joint = self.joints[self.j]
        self.flexion = device(kind).flexion_sign
        self.capacity = float(nominal_torque_capacity(kind)[self.j])
        self.low, self.high = (float(v) for v in self.range_of_motion[self.j])  # rad
        self.start_posture: np.ndarray | None = None  # measured at the first step
        self.goal: np.ndarray | None = None  # the exercise's start posture (rad)
        self.move_s = 0.0  # s, the move from the one to the other
        self.phase_started = 0.0  # s

    @classmethod
    def _kind_defaults(cls, kind: str, values: Mapping[str, Any]) -> dict[str, Any]:
        """The defaults that depend on the device: its exercised joint (unless `values`
        names one) and KIND_DEFAULTS for the kind and for that joint."""
        spec = DEVICES.get(kind)
        joint = str(values.get("joint", spec.exercise_joint if spec else None) or "")
        defaults: dict[str, Any] = {"joint": joint}
        defaults |= cls.KIND_DEFAULTS.get(kind, {})
        defaults |= cls.KIND_DEFAULTS.get(f"{kind}.{joint}", {})
        return defaults

    @classmethod
    def defaults_for(cls, kind: str, values: Mapping[str, Any] | None = None
                     ) -> dict[str, float | str]:
        return super().defaults_for(kind) | cls._kind_defaults(kind, values or {})

    @classmethod
    def speed_limit_dps(cls, kind: str, values: Mapping[str, Any] | None, share: float
                        ) -> float:
        """deg/s, whole: `share` of the speed cap of the joint exercised on `kind` (the
        kind's default joint unless `values` name one; the slowest joint for a name the
        kind lacks, which the session refuses anyway)."""
        joint = cls._kind_defaults(kind, values or {})["joint"]
        caps = dict(zip(device(kind).joints, nominal_speed_cap(kind), strict=True))
        cap = caps.get(joint, min(caps.values()))
        return float(math.floor(share * math.degrees(cap)))

    @classmethod
    def speed_bounds(cls, kind: str, values: Mapping[str, Any] | None, share: float,
                     names: Sequence[str]) -> dict[str, tuple[float, float]]:
        """deg/s: the bounds of the speed parameters `names` on `kind`, each from its own
        minimum up to `share` of the joint's speed cap (speed_limit_dps), and never
        beyond its own maximum."""
        top = cls.speed_limit_dps(kind, values, share)
        specs = {spec.name: spec for spec in cls.PARAMETERS}
        return {name: (specs[name].minimum or 0.0, min(top, specs[name].maximum or top))
                for name in names}

    # -- checks for subclasses -----------------------------------------------

    def check_angle(self, name: str) -> float:
        """Parameter `name` (deg) as rad, inside the joint's range of motion."""
        lo, hi = self.range_of_motion[self.j]
        value = float(self.params[name])
        if not lo - 1e-9 <= math.radians(value) <= hi + 1e-9:
            raise ProtocolError(f"{name} = {value:g} deg is outside the {self.joint}'s range "
                                f"[{math.degrees(lo):.0f}, {math.degrees(hi):.0f}] deg")
        return math.radians(value)

    def check_range(self) -> tuple[float, float]:
        """low_deg and high_deg (rad), inside the joint's range and in order."""
        low, high = self.check_angle("low_deg"), self.check_angle("high_deg")
        if low >= high:
            raise ProtocolError(f"low_deg = {self.params['low_deg']:g} deg must be below "
                                f"high_deg = {self.params['high_deg']:g} deg")
        return low, high

    def use_range(self) -> None:
        """low_deg–high_deg, checked, as the exercised joint's range of motion
        from the start (initial_range); the therapist may change it later."""
        self.low, self.high = self.check_range()
        self.range_of_motion[self.j] = (self.low, self.high)

    def check_bounds(self) -> None:
        """Every parameter within its bounds on this device kind (bounds_for)."""
        for name, (low, high) in self.bounds_for(self.kind, self.params).items():
            value = float(self.params[name])
            if not low - 1e-9 <= value <= high + 1e-9:
                spec = next(s for s in self.PARAMETERS if s.name == name)
                raise ProtocolError(f"{name} = {value:g} {spec.unit} is outside what the "
                                    f"{self.kind} device can do at the {self.joint}: "
                                    f"{low:g} to {high:g} {spec.unit}")

    def check_torque(self, name: str, share: float = 1.0) -> float:
        """Parameter `name` (N·m), at most `share` of the joint's actuator capacity."""
        value = float(self.params[name])
        limit = share * self.capacity
        if abs(value) > limit:
            of = "" if share == 1.0 else f"{share:.0%} of "
            raise ProtocolError(
                f"{name} = {value:g} N·m is more than the {self.kind} device can take at the "
                f"{self.joint}: at most {limit:.2f} N·m ({of}its actuator's {self.capacity:.2f}"
                " N·m)")
        return value

    # -- helpers for subclasses ----------------------------------------------

    def sign(self, direction: str) -> float:
        """+1 or −1: the sign of the exercised joint's angle change in
        'flexion' or 'extension' on this device."""
        return self.flexion if direction == "flexion" else -self.flexion

    def move_to(self, t: float, sample: SampleView, angle: float) -> Instruction | None:
        """The 'move' from where the session found the joints to the start
        posture (the exercised joint at `angle`, rad): its instruction while
        it lasts, None once it is over. The first one sets the control mode
        (with no load: the exercise has not begun)."""
        if self.start_posture is None:
            self.start_posture = sample.angle.copy()
            self.goal = self.posture(angle)
            self.move_s = move_duration(self.start_posture, self.goal)
            self.go("move", t)
        tau = self.elapsed(t)
        if self.phase != "move" or tau >= self.move_s:
            return None
        assert self.goal is not None
        target, rate = approach(tau, self.start_posture, self.goal, self.move_s)
        instruction = Instruction(target=target, velocity=rate, cue_target=target,
                                  cue_velocity=rate)
        if tau == 0:
            instruction.mode = self.MODE
            if self.MODE == ControlMode.TORQUE:
                instruction.load_torque = np.zeros(len(self.joints))
        return instruction

    def go(self, phase: str, t: float) -> None:
        self.enter(phase)
        self.phase_started = t

    def elapsed(self, t: float) -> float:
        return t - self.phase_started

    def posture(self, angle: float) -> np.ndarray:
        """The start posture with the exercised joint at `angle` (rad)."""
        assert self.start_posture is not None
        q = self.start_posture.copy()
        q[self.j] = angle
        return q

    def along(self, value: float) -> np.ndarray:
        """A per-joint vector with `value` at the exercised joint, 0 elsewhere."""
        v = np.zeros(len(self.joints))
        v[self.j] = value
        return v
