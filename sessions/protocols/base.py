"""What every therapy protocol shares: typed parameters, instructions, events.

A protocol is a state machine stepped at about 100 Hz. Each step it reads
the latest device sample and answers with an `Instruction`: the setpoint for
the device (never a motor command), optionally a control mode, and, for a
simulated patient, the cue the therapist gives. It emits events (phase
changes, repetition start and end) and says when it is done.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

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


class Protocol:
    """Base of the protocols; subclasses set the class attributes and `step`."""

    name: ClassVar[str]
    title: ClassVar[str]
    kinds: ClassVar[tuple[str, ...]]  # device kinds it runs on
    PARAMETERS: ClassVar[tuple[ParameterSpec, ...]]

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
        self.events: list[ProtocolEvent] = []

    # -- hooks ---------------------------------------------------------------

    def assist_gains(self) -> dict[str, float]:
        """Initial assist gain per joint (0–1) from the parameters."""
        return {}

    def initial_range(self) -> np.ndarray:
        """The range of motion (rad, joints × 2) the session starts with."""
        return self.range_of_motion.copy()

    def step(self, t: float, sample: SampleView) -> Instruction:
        raise NotImplementedError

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

    def enter(self, phase: str) -> None:
        if phase != self.phase:
            self.phase = phase
            self.emit("phase", f"phase {phase}")

    def finish(self) -> None:
        if not self.done:
            self.done = True
            self.enter("finished")
            self.emit("finished", f"{self.title}: {self.repetition} repetitions done")

    def drain_events(self) -> list[ProtocolEvent]:
        events, self.events = self.events, []
        return events


def sweep(t: float, start: float, turn: float, period: float) -> tuple[float, float]:
    """Angle and rate of a smooth motion from `start` to `turn` and back in
    `period` seconds (rad, rad/s): half a cosine each way."""
    w = 2 * math.pi / period
    half = (turn - start) / 2
    return start + half * (1 - math.cos(w * t)), half * w * math.sin(w * t)
