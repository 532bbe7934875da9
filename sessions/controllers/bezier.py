"""10th-order Bézier joint trajectories of the sit-to-stand thesis (eq. 6.3–6.6).

One segment moves a joint from ``q_i`` at ``t_i`` to ``q_f`` at ``t_f``::

    q_d(t) = q_i + (q_f − q_i) σ(μ) μ⁵,   μ = (t − t_i)/(t_f − t_i),
    σ(μ)   = 252 − 1050 μ + 1800 μ² − 1575 μ³ + 700 μ⁴ − 126 μ⁵,

and is held at ``q_i`` before ``t_i`` and at ``q_f`` after ``t_f``. ``s(μ) = σ(μ) μ⁵`` is a
degree-10 smooth step with ``s'(μ) = 1260 μ⁴ (1 − μ)⁵`` (the Beta(5, 6) distribution
function), so its first four derivatives vanish at both ends: position, velocity,
acceleration, jerk and snap are continuous across the holds. It is not symmetric: the
fifth derivative also vanishes at μ = 1 but jumps to 30240/T⁵ at μ = 0.

Angles are in rad, times in s, derivatives in rad/sⁿ. Joint order of the sit-to-stand
exoskeleton is :data:`SIT_TO_STAND_JOINTS`: ``q1`` shank angle at the ankle (absolute,
from the ground), ``q2`` knee, ``q3`` hip (relative); seated ``q = (90°, 90°, 90°)``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.polynomial import Polynomial
from numpy.typing import ArrayLike

from sessions.controllers.validation import (
    FloatArray,
    finite_scalar,
    nonnegative_int,
    positive_scalar,
)

SIT_TO_STAND_JOINTS: tuple[str, str, str] = ("ankle", "knee", "hip")

# γ1…γ6 of eq. 6.4, with the alternating signs folded in.
SIGMA_COEFFICIENTS: tuple[float, ...] = (252.0, -1050.0, 1800.0, -1575.0, 700.0, -126.0)

_SIGMA = Polynomial(SIGMA_COEFFICIENTS)
# σ(μ) μ⁵ as one polynomial, so every derivative is exact (no finite differences).
_STEP = _SIGMA * Polynomial([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
_STEP_DERIVATIVES: tuple[Polynomial, ...] = tuple(_STEP.deriv(k) for k in range(11))
# Their coefficients as floats, lowest power first, for `_horner`.
_STEP_COEFFICIENTS: tuple[tuple[float, ...], ...] = tuple(
    tuple(float(c) for c in p.coef) for p in _STEP_DERIVATIVES)


def _horner(coefficients: tuple[float, ...], x: float | FloatArray) -> float | FloatArray:
    """The polynomial at x in numpy's polyval order of operations, so that a float and an
    array evaluate bit-identically: the protocols evaluate one time per step, 100 times a
    second, where numpy's per-call overhead would dominate."""
    value = coefficients[-1] + x * 0
    for c in coefficients[-2::-1]:
        value = c + value * x
    return value


# s(0) and s(1): a segment is held at one or the other outside its interval
_STEP_AT_START = _horner(_STEP_COEFFICIENTS[0], 0.0)
_STEP_AT_END = _horner(_STEP_COEFFICIENTS[0], 1.0)

# Table VI.2: stand-up segments, degrees, columns (shank q1, thigh/knee q2, hip q3).
TABLE_VI2_STAND_UP_DEG: tuple[tuple[float, float, tuple[tuple[float, float], ...]], ...] = (
    (0.0, 0.4, ((90.0, 82.0), (90.0, 90.0), (90.0, 90.0))),
    (0.4, 1.3, ((82.0, 72.0), (90.0, 75.0), (90.0, 107.0))),
    (1.3, 2.3, ((72.0, 84.0), (75.0, 4.0), (107.0, 4.0))),
)

# Whole-movement durations of the healthy subject (s). Table V.19 (encoders) gives the
# sit/stand ratio used to derive the sit-down trajectory from Table VI.2's stand-up;
# Table V.3 (video) gives the 'normal' and 'slow' speeds.
STAND_DURATION_TABLE_V19 = 3.31
SIT_DURATION_TABLE_V19 = 3.45
DURATIONS_TABLE_V3: dict[tuple[str, str], float] = {
    ("stand", "normal"): 2.64,
    ("stand", "slow"): 3.66,
    ("sit", "normal"): 3.52,
    ("sit", "slow"): 5.09,
}

Speed = Literal["thesis", "normal", "slow"]

# Relative tolerance (of the largest |angle|) for two segments to count as joined.
_CONTINUITY_TOL = 1e-9


def sigma(mu: ArrayLike) -> FloatArray:
    """σ(μ) of eq. 6.4 (dimensionless); σ(0) = 252, σ(1) = 1."""
    return np.asarray(_SIGMA(np.asarray(mu, dtype=float)), dtype=float)


def smooth_step(mu: ArrayLike, order: int = 0) -> FloatArray:
    """``order``-th derivative in μ of σ(μ) μ⁵, held at 0 for μ < 0 and at 1 for μ > 1.
    A float gives a float, bit-identical to the same value in an array."""
    order = nonnegative_int(order, "order")
    if isinstance(mu, float):
        return _step_at(mu, order)  # type: ignore[return-value]
    mu = np.asarray(mu, dtype=float)
    if order == 0:
        return np.asarray(_horner(_STEP_COEFFICIENTS[0], np.clip(mu, 0.0, 1.0)), dtype=float)
    if order >= len(_STEP_DERIVATIVES):
        return np.zeros_like(mu)
    inside = (mu >= 0.0) & (mu <= 1.0)
    return np.where(inside, _horner(_STEP_COEFFICIENTS[order], mu), 0.0)


def _step_at(mu: float, order: int) -> float:
    """`smooth_step` at one μ, order checked by the caller."""
    if order == 0:
        if mu <= 0.0:
            return _STEP_AT_START  # type: ignore[return-value]
        return _STEP_AT_END if mu >= 1.0 else _horner(_STEP_COEFFICIENTS[0], mu)  # type: ignore[return-value]
    if order >= len(_STEP_COEFFICIENTS) or not 0.0 <= mu <= 1.0:
        return 0.0
    return _horner(_STEP_COEFFICIENTS[order], mu)  # type: ignore[return-value]


@dataclass(frozen=True)
class BezierSegment:
    """One Bézier move of one joint: ``q_i`` → ``q_f`` (rad) over ``[t_i, t_f]`` (s)."""

    t_i: float
    t_f: float
    q_i: float
    q_f: float

    def __post_init__(self) -> None:
        t_i = finite_scalar(self.t_i, "t_i")
        t_f = finite_scalar(self.t_f, "t_f")
        if t_f <= t_i:
            raise ValueError(f"t_f: must be > t_i = {t_i}, got {t_f}")
        finite_scalar(self.q_i, "q_i")
        finite_scalar(self.q_f, "q_f")
        # for the one-time path: the same floats `increment` computes each call
        object.__setattr__(self, "_rise", self.q_f - self.q_i)
        object.__setattr__(self, "_span", self.t_f - self.t_i)

    @property
    def duration(self) -> float:
        """``t_f − t_i`` (s)."""
        return self.t_f - self.t_i

    def increment(self, t: ArrayLike, order: int = 0) -> FloatArray:
        """``order``-th time derivative of ``q_d(t) − q_i`` (rad/sⁿ), vectorized over t
        (a float t gives a float)."""
        if isinstance(t, float) and type(order) is int and order >= 0:
            span = self._span  # type: ignore[attr-defined]
            return self._rise * _step_at((t - self.t_i) / span, order) / span**order  # type: ignore[attr-defined]
        mu = (np.asarray(t, dtype=float) - self.t_i) / self.duration
        return (self.q_f - self.q_i) * smooth_step(mu, order) / self.duration**order

    def evaluate(self, t: ArrayLike, order: int = 0) -> FloatArray:
        """``order``-th time derivative of ``q_d`` at ``t`` (rad/sⁿ)."""
        return self.increment(t, order) + (self.q_i if order == 0 else 0.0)

    def position(self, t: ArrayLike) -> FloatArray:
        """Desired angle (rad)."""
        return self.evaluate(t, 0)

    def velocity(self, t: ArrayLike) -> FloatArray:
        """Desired angular velocity (rad/s)."""
        return self.evaluate(t, 1)

    def acceleration(self, t: ArrayLike) -> FloatArray:
        """Desired angular acceleration (rad/s²)."""
        return self.evaluate(t, 2)


@dataclass(frozen=True)
class JointTrajectory:
    """Consecutive Bézier segments of one joint, held before the first and after the last.

    Segments must be time-ordered (gaps allowed: the joint rests) and joined in position.
    """

    segments: tuple[BezierSegment, ...]

    def __post_init__(self) -> None:
        segs = tuple(self.segments)
        object.__setattr__(self, "segments", segs)
        if not segs:
            raise ValueError("segments: at least one segment is required")
        scale = max(1.0, *(max(abs(s.q_i), abs(s.q_f)) for s in segs))
        for k, (prev, nxt) in enumerate(zip(segs, segs[1:], strict=False)):
            if nxt.t_i < prev.t_f:
                raise ValueError(
                    f"segments[{k + 1}].t_i: {nxt.t_i} s starts before the previous segment "
                    f"ends ({prev.t_f} s)"
                )
            if abs(nxt.q_i - prev.q_f) > _CONTINUITY_TOL * scale:
                raise ValueError(
                    f"segments[{k + 1}].q_i: {nxt.q_i} rad does not continue from the previous "
                    f"segment's q_f = {prev.q_f} rad"
                )

    @property
    def start_time(self) -> float:
        """Start of the first segment (s)."""
        return self.segments[0].t_i

    @property
    def end_time(self) -> float:
        """End of the last segment (s)."""
        return self.segments[-1].t_f

    @property
    def initial(self) -> float:
        """Angle held before the first segment (rad)."""
        return self.segments[0].q_i

    @property
    def final(self) -> float:
        """Angle held after the last segment (rad)."""
        return self.segments[-1].q_f

    def evaluate(self, t: ArrayLike, order: int = 0) -> FloatArray:
        """``order``-th time derivative of the desired angle at ``t`` (rad/sⁿ)."""
        # Each segment is held outside its interval, so the trajectory is the first angle
        # plus the sum of the segment increments — no search for the active segment.
        zero = 0.0 if isinstance(t, float) else np.zeros(np.shape(t))
        total = zero + (self.initial if order == 0 else 0.0)
        for seg in self.segments:
            total = total + seg.increment(t, order)
        return total

    def retimed(self, offset: float, factor: float) -> JointTrajectory:
        """The same path with time mapped by ``t' = offset + factor t`` (s).

        ``factor > 1`` slows the motion down; ``factor < 0`` runs the waypoints backwards
        (segments reversed, end angles swapped, so the result is again time-ordered; see
        :meth:`MultiJointTrajectory.reversed`).
        """
        offset = finite_scalar(offset, "offset")
        factor = finite_scalar(factor, "factor")
        if factor == 0.0:
            raise ValueError("factor: must be non-zero")
        segs = self.segments if factor > 0 else tuple(reversed(self.segments))
        mapped = []
        for s in segs:
            t_a, t_b = offset + factor * s.t_i, offset + factor * s.t_f
            q_a, q_b = s.q_i, s.q_f
            if factor < 0:
                t_a, t_b, q_a, q_b = t_b, t_a, q_b, q_a
            mapped.append(BezierSegment(t_a, t_b, q_a, q_b))
        return JointTrajectory(tuple(mapped))


@dataclass(frozen=True)
class MultiJointTrajectory:
    """One :class:`JointTrajectory` per joint; evaluations have shape ``t.shape + (n,)``."""

    joints: tuple[JointTrajectory, ...]
    names: tuple[str, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "joints", tuple(self.joints))
        object.__setattr__(self, "names", tuple(self.names))
        if not self.joints:
            raise ValueError("joints: at least one joint is required")
        if len(self.names) != len(self.joints):
            raise ValueError(f"names: expected {len(self.joints)} names, got {len(self.names)}")

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return len(self.joints)

    @property
    def start_time(self) -> float:
        """Earliest segment start over all joints (s)."""
        return min(j.start_time for j in self.joints)

    @property
    def end_time(self) -> float:
        """Latest segment end over all joints (s)."""
        return max(j.end_time for j in self.joints)

    @property
    def duration(self) -> float:
        """``end_time − start_time`` (s)."""
        return self.end_time - self.start_time

    @property
    def initial(self) -> FloatArray:
        """Angles held before the motion (rad), shape ``(n,)``."""
        return np.array([j.initial for j in self.joints])

    @property
    def final(self) -> FloatArray:
        """Angles held after the motion (rad), shape ``(n,)``."""
        return np.array([j.final for j in self.joints])

    def evaluate(self, t: ArrayLike, order: int = 0) -> FloatArray:
        """``order``-th time derivative of the desired angles (rad/sⁿ), ``t.shape + (n,)``."""
        if isinstance(t, float) and type(order) is int and order >= 0:
            return self._at(t, order)
        return np.stack([j.evaluate(t, order) for j in self.joints], axis=-1)

    @functools.cached_property
    def _plan(self) -> tuple[tuple[tuple[float, float], ...],
                             tuple[tuple[float, tuple[tuple[int, float, float], ...]], ...]]:
        """The segments' distinct intervals (t_i, span), and per joint its initial angle
        and, per segment, (its interval, q_f - q_i, span)."""
        intervals = list(dict.fromkeys((s.t_i, s._span) for j in self.joints  # type: ignore[attr-defined]
                                       for s in j.segments))
        joints = tuple((j.initial, tuple((intervals.index((s.t_i, s._span)), s._rise, s._span)  # type: ignore[attr-defined]
                                         for s in j.segments)) for j in self.joints)
        return tuple(intervals), joints

    def _at(self, t: float, order: int) -> FloatArray:
        """`evaluate` at one time, each joint summed as JointTrajectory.evaluate sums it,
        the smooth step of an interval computed once for the joints whose segments share
        it (Table VI.2's joints move in common segments): a protocol asks 100 times a
        second."""
        intervals, joints = self._plan
        steps = [_step_at((t - t_i) / span, order) for t_i, span in intervals]
        values = []
        for initial, segments in joints:
            total = 0.0 + (initial if order == 0 else 0.0)
            for k, rise, span in segments:
                total = total + rise * steps[k] / span**order
            values.append(total)
        return np.array(values)

    def position(self, t: ArrayLike) -> FloatArray:
        """Desired angles (rad)."""
        return self.evaluate(t, 0)

    def velocity(self, t: ArrayLike) -> FloatArray:
        """Desired angular velocities (rad/s)."""
        return self.evaluate(t, 1)

    def acceleration(self, t: ArrayLike) -> FloatArray:
        """Desired angular accelerations (rad/s²)."""
        return self.evaluate(t, 2)

    def retimed(self, offset: float, factor: float) -> MultiJointTrajectory:
        """Every joint retimed by ``t' = offset + factor t`` (see :meth:`JointTrajectory.retimed`).

        One map for all joints keeps them synchronized.
        """
        return MultiJointTrajectory(
            tuple(j.retimed(offset, factor) for j in self.joints), self.names
        )

    def time_scaled(self, factor: float) -> MultiJointTrajectory:
        """Same motion ``factor`` times slower (> 1) or faster (< 1), same start time."""
        factor = positive_scalar(factor, "factor")
        return self.retimed(self.start_time * (1.0 - factor), factor)

    def with_duration(self, duration: float) -> MultiJointTrajectory:
        """Same motion stretched to last ``duration`` s from the same start time."""
        duration = positive_scalar(duration, "duration")
        return self.time_scaled(duration / self.duration)

    def reversed(self) -> MultiJointTrajectory:
        """The waypoints visited backwards over the same time interval.

        Each segment is again an eq. 6.3 Bézier from its later to its earlier angle. As
        ``σ(μ)μ⁵`` is not time-symmetric this is not the exact time mirror of the motion
        (between waypoints the angles differ slightly), but every reversed segment keeps
        the thesis' smoothness properties.
        """
        return self.retimed(self.start_time + self.end_time, -1.0)

    def shifted(self, offset: float) -> MultiJointTrajectory:
        """Same motion starting ``offset`` s later (e.g. when a state-machine phase begins)."""
        return self.retimed(offset, 1.0)


def trajectory_from_table(
    rows: Sequence[tuple[float, float, Sequence[tuple[float, float]]]],
    names: Sequence[str] = SIT_TO_STAND_JOINTS,
    *,
    degrees: bool = True,
) -> MultiJointTrajectory:
    """Build a trajectory from rows ``(t_i, t_f, ((q_i, q_f) per joint))`` like Table VI.2.

    Angles are converted from degrees when ``degrees`` (the thesis' tables are in degrees).
    """
    names = tuple(names)
    to_rad = np.deg2rad if degrees else float
    per_joint: list[list[BezierSegment]] = [[] for _ in names]
    for r, (t_i, t_f, angles) in enumerate(rows):
        if len(angles) != len(names):
            raise ValueError(
                f"rows[{r}]: expected {len(names)} (q_i, q_f) pairs, got {len(angles)}"
            )
        for j, (q_i, q_f) in enumerate(angles):
            per_joint[j].append(
                BezierSegment(float(t_i), float(t_f), float(to_rad(q_i)), float(to_rad(q_f)))
            )
    return MultiJointTrajectory(tuple(JointTrajectory(tuple(s)) for s in per_joint), names)


def _duration_for(movement: str, speed: Speed, thesis_duration: float) -> float:
    if speed == "thesis":
        return thesis_duration
    try:
        return DURATIONS_TABLE_V3[(movement, speed)]
    except KeyError:
        raise ValueError(f"speed: expected 'thesis', 'normal' or 'slow', got {speed!r}") from None


def stand_up_trajectory(speed: Speed = "thesis") -> MultiJointTrajectory:
    """Stand-up of Table VI.2 in rad, starting at t = 0 seated at (90°, 90°, 90°).

    ``speed='thesis'`` keeps Table VI.2's 2.3 s; ``'normal'`` / ``'slow'`` stretch it to
    the healthy subject's 2.64 s / 3.66 s of Table V.3.
    """
    base = trajectory_from_table(TABLE_VI2_STAND_UP_DEG)
    return base.with_duration(_duration_for("stand", speed, base.duration))


def sit_down_trajectory(speed: Speed = "thesis") -> MultiJointTrajectory:
    """Sit-down: Table VI.2's stand-up reversed, starting at t = 0 from its final posture.

    The thesis gives no sit-down table. Reversal keeps its structure (ankle and hip flex
    to their maximum, then everything returns to seated; the knee only flexes).
    ``speed='thesis'`` scales the duration by the measured sit/stand ratio of Table V.19
    (3.45 s / 3.31 s); ``'normal'`` / ``'slow'`` use 3.52 s / 5.09 s of Table V.3.
    """
    stand = trajectory_from_table(TABLE_VI2_STAND_UP_DEG)
    thesis = stand.duration * SIT_DURATION_TABLE_V19 / STAND_DURATION_TABLE_V19
    return stand.reversed().with_duration(_duration_for("sit", speed, thesis))
