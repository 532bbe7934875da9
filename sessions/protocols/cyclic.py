"""Repeated flexion–extension with assistance: the elbow assist exercise and
the knee–ankle exercise of seed 000 (Fig. 8).

Each repetition sweeps the joints from one end of the range of motion to the
other and back; between repetitions the patient rests. The exercise range
is the therapist's range of motion: narrowing it while the session runs
takes effect at once in the device (which clamps and walls) and for the
next sweep in the protocol."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from sessions.protocols.base import (
    Instruction,
    ParameterSpec,
    SampleView,
    TherapyProtocol,
    approach,
    sweep,
)
from sessions.simulated_patient import HumanMSD

DEG = math.pi / 180


PREPARE_S = 1.5  # s to bring the joints from where they are to the exercise's start


class CyclicProtocol(TherapyProtocol):
    """Shared timing: a smooth approach to the start, then sweep and rest,
    `reps` times. The approach spares the patient a jump of the target from
    wherever the session finds the joints."""

    _start: np.ndarray | None = None

    def _prepare(self, t: float, sample: SampleView, goal: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray] | None:
        """(target, rate) during the approach; None once it is over."""
        if t >= PREPARE_S:
            return None
        if self._start is None:
            self._start = sample.angle.copy()
            self.enter("prepare")
        return approach(t, self._start, goal, PREPARE_S)

    def _timing(self, t: float) -> tuple[int, float, bool]:
        """(repetition index from 0, time within it, in the sweep?)."""
        period, rest = float(self.params["period_s"]), float(self.params["rest_s"])
        cycle = period + rest
        k = int(t // cycle)
        return k, t - k * cycle, (t - k * cycle) < period

    def _advance(self, t: float) -> tuple[float, bool] | None:
        """Repetition bookkeeping; returns (time in sweep, sweeping) or None when done."""
        reps = int(self.params["reps"])
        k, tau, sweeping = self._timing(t)
        if k >= reps:
            if self.repetition and self.phase == "sweep":
                self.emit("repetition_end", f"repetition {self.repetition} done")
            self.finish()
            return None
        if sweeping and self.repetition != k + 1:
            if self.repetition and self.phase == "sweep":
                self.emit("repetition_end", f"repetition {self.repetition} done")
            self.repetition = k + 1
            self.enter("sweep")
            self.emit("repetition_start", f"repetition {self.repetition} of {reps}")
        elif not sweeping and self.phase == "sweep":
            self.emit("repetition_end", f"repetition {self.repetition} done")
            self.enter("rest")
        return tau, sweeping


class ElbowAssist(CyclicProtocol):
    name = "elbow_assist"
    title = "Elbow assist"
    kinds = ("elbow",)
    PARAMETERS: ClassVar[tuple[ParameterSpec, ...]] = (
        ParameterSpec("reps", "1", 5, "repetitions", 1, 100, integer=True),
        ParameterSpec("period_s", "s", 4.0, "one flexion and extension", 1.0, 30.0),
        ParameterSpec("rest_s", "s", 1.0, "rest between repetitions", 0.0, 60.0),
        ParameterSpec("assist_gain", "1", 0.5, "k_g, share of the static torque the device "
                      "carries", 0.0, 1.0),
        ParameterSpec("low_deg", "deg", 20.0, "range of motion, extended end", 0.0, 150.0),
        ParameterSpec("high_deg", "deg", 110.0, "range of motion, flexed end", 0.0, 150.0),
    )

    def __init__(self, kind: str, joints: tuple[str, ...], values: dict[str, Any],
                 range_of_motion: np.ndarray) -> None:
        super().__init__(kind, joints, values, range_of_motion)
        if self.params["low_deg"] >= self.params["high_deg"]:
            raise ValueError("low_deg must be below high_deg")

    def initial_range(self) -> np.ndarray:
        return np.array([[self.params["low_deg"] * DEG, self.params["high_deg"] * DEG]])

    def assist_gains(self) -> dict[str, float]:
        return {"elbow": float(self.params["assist_gain"])}

    def step(self, t: float, sample: SampleView) -> Instruction:
        low, high = self.range_of_motion[0]
        approach = self._prepare(t, sample, np.array([low]))
        if approach is not None:
            target, velocity = approach
            return Instruction(target=target, velocity=velocity, cue_target=target,
                               cue_velocity=velocity)
        timing = self._advance(t - PREPARE_S)
        if timing is None or not timing[1]:
            target = np.array([low])
            return Instruction(target=target, velocity=np.zeros(1), cue_target=target,
                               cue_velocity=np.zeros(1))
        angle, rate = sweep(timing[0], low, high, float(self.params["period_s"]))
        target, velocity = np.array([angle]), np.array([rate])
        return Instruction(target=target, velocity=velocity, cue_target=target,
                           cue_velocity=velocity)


class KneeAnkleAssist(CyclicProtocol):
    """Seed 000's exercise: the desired flexion–extension passes through the
    patient's neuromuscular model (eq. 33) and becomes the device's
    reference; the device tracks it with PD and carries k_g of gravity."""

    name = "knee_ankle_assist"
    title = "Knee–ankle assist"
    kinds = ("knee_ankle",)
    PARAMETERS: ClassVar[tuple[ParameterSpec, ...]] = (
        ParameterSpec("reps", "1", 3, "repetitions", 1, 100, integer=True),
        ParameterSpec("period_s", "s", 8.0, "one flexion and extension", 2.0, 60.0),
        ParameterSpec("rest_s", "s", 0.0, "rest between repetitions", 0.0, 60.0),
        ParameterSpec("assist_gain_ankle", "1", 0.5, "k_g1", 0.0, 1.0),
        ParameterSpec("assist_gain_knee", "1", 0.5, "k_g2", 0.0, 1.0),
        ParameterSpec("low_deg", "deg", 45.0, "flexed end, both angles (paper: 0.785 rad)",
                      34.0, 100.0),
        # the paper's 1.57 rad for both angles is the straight knee on its stop;
        # 88° keeps the exercise off the stop, whose impacts are not exercise
        ParameterSpec("high_deg", "deg", 88.0, "upright end, both angles (paper: 1.57 rad)",
                      34.0, 100.0),
    )

    def __init__(self, kind: str, joints: tuple[str, ...], values: dict[str, Any],
                 range_of_motion: np.ndarray) -> None:
        super().__init__(kind, joints, values, range_of_motion)
        if self.params["low_deg"] >= self.params["high_deg"]:
            raise ValueError("low_deg must be below high_deg")
        self.human_model = HumanMSD(dt=0.01)
        self.human_model.reset(self.initial_range()[:, 1])

    def initial_range(self) -> np.ndarray:
        lo, hi = self.params["low_deg"] * DEG, self.params["high_deg"] * DEG
        return np.array([[lo, hi], [lo, hi]])

    def assist_gains(self) -> dict[str, float]:
        return {"ankle": float(self.params["assist_gain_ankle"]),
                "knee": float(self.params["assist_gain_knee"])}

    def step(self, t: float, sample: SampleView) -> Instruction:
        rom = self.range_of_motion
        approach = self._prepare(t, sample, rom[:, 1].copy())
        timing = None if approach is not None else self._advance(t - PREPARE_S)
        if approach is not None:
            desired, rate = approach
        elif timing is None or not timing[1]:
            desired, rate = rom[:, 1].copy(), np.zeros(2)
        else:
            pairs = [sweep(timing[0], hi, lo, float(self.params["period_s"])) for lo, hi in rom]
            desired = np.array([p[0] for p in pairs])
            rate = np.array([p[1] for p in pairs])
        reference = self.human_model.step(desired, rate)
        return Instruction(target=reference, velocity=rate, cue_target=desired,
                           cue_velocity=rate)
