"""What reviewing a patient's sessions needs beyond sessions/history.py: each session's
settings (k_g per joint, range of motion), a metric's trend under a stated baseline rule,
and the angle and torque curves of each repetition.

    store ─▶ session_settings ─▶ Settings (k_g at start and at the end, range)
    PatientHistory + Settings ─▶ review_trend ─▶ ReviewTrend (every session shown, the
                                                  comparable completed ones counted)
    telemetry + repetition events ─▶ repetition_curves ─▶ RepetitionCurve per repetition
"""

from __future__ import annotations

import math
import sqlite3
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np

from fmus.devices import DEVICES
from sessions.history import SessionSummary
from sessions.store import Session, get_protocol_parameters, list_events, list_parameter_changes
from sessions.telemetry import read_telemetry

KG_TOLERANCE = 0.05  # k_g (0–1): 5 percentage points
RANGE_TOLERANCE_DEG = 5.0
BASELINE_RULE = (
    "Baseline: the first completed session of the same protocol at comparable settings "
    f"(every k_g within {100 * KG_TOLERANCE:.0f} percentage points and the range within "
    f"{RANGE_TOLERANCE_DEG:.0f}° of the latest completed session's). Sessions not completed "
    "or at other settings are shown but not counted.")
COUNTED_STATUS = "completed"
CURVE_POINTS = 200  # per repetition, resampled over its progress 0–1
GRID = np.linspace(0.0, 1.0, CURVE_POINTS)


@dataclass(frozen=True)
class Settings:
    """What the therapist set: k_g per joint (0–1) at the start and at the end of the
    session (changed live when they differ), and the range of motion set at the start
    (deg; None when the protocol has none)."""

    assist: Mapping[str, tuple[float, float]]
    range_deg: tuple[float, float] | None

    def comparable(self, other: Settings) -> bool:
        """The same joints assisted at k_g within KG_TOLERANCE (the end values: what the
        session was mostly done at is not known, its last setting is), and ranges within
        RANGE_TOLERANCE_DEG."""
        if set(self.assist) != set(other.assist):
            return False
        if any(abs(self.assist[j][1] - other.assist[j][1]) > KG_TOLERANCE for j in self.assist):
            return False
        if (self.range_deg is None) != (other.range_deg is None):
            return False
        return self.range_deg is None or all(
            abs(a - b) <= RANGE_TOLERANCE_DEG
            for a, b in zip(self.range_deg, other.range_deg or (), strict=True))


def _assisted_joint(name: str, joints: Sequence[str]) -> str | None:
    """The joint a protocol's k_g parameter assists: assist_gain_<joint>, or assist_gain
    on a one-joint device; assist_level is the sit-to-stand's for all joints."""
    if name.startswith("assist_gain_"):
        return name.removeprefix("assist_gain_")
    if name == "assist_gain" and len(joints) == 1:
        return joints[0]
    if name == "assist_level":
        return "all joints"
    return None


def session_settings(conn: sqlite3.Connection, session: Session) -> Settings:
    """The session's k_g per joint and range, from its protocol parameters and its log of
    live changes (assist_gain.<joint>)."""
    joints = tuple(session.model.get("joints", ()))
    parameters = get_protocol_parameters(conn, session.id)
    start: dict[str, float] = {}
    for name, p in parameters.items():
        joint = _assisted_joint(name, joints)
        if joint is not None:
            start[joint] = float(p.value)
    end = dict(start)
    for change in list_parameter_changes(conn, session.id):
        kind, _, joint = change.name.partition(".")
        if kind == "assist_gain" and joint in end:
            end[joint] = float(change.new_value)
    low, high = parameters.get("low_deg"), parameters.get("high_deg")
    rom = None if low is None or high is None else (float(low.value), float(high.value))
    return Settings({j: (start[j], end[j]) for j in start}, rom)


@dataclass(frozen=True)
class ReviewPoint:
    session_id: int
    started_at: datetime
    status: str
    value: float
    counted: bool
    why_not: str = ""  # why a session is shown but not counted


@dataclass(frozen=True)
class ReviewTrend:
    metric: str
    unit: str
    protocol: str
    points: tuple[ReviewPoint, ...]  # every session of the protocol with the metric
    baseline: ReviewPoint | None  # the rule's baseline; None: no counted session
    latest: ReviewPoint | None

    @property
    def change(self) -> float | None:
        if self.baseline is None or self.latest is None:
            return None
        return self.latest.value - self.baseline.value

    @property
    def change_pct(self) -> float | None:
        change = self.change
        if change is None or self.baseline is None or self.baseline.value == 0:
            return None
        return 100.0 * change / abs(self.baseline.value)


def review_trend(sessions: Sequence[SessionSummary], settings: Mapping[int, Settings],
                 metric: str, protocol: str) -> ReviewTrend:
    """The metric over the protocol's sessions, counted by the BASELINE_RULE."""
    mine = [s for s in sessions if s.session.protocol == protocol and metric in s.metrics]
    completed = [s for s in mine if s.session.status == COUNTED_STATUS]
    reference = settings[completed[-1].session.id] if completed else None
    points = []
    unit = ""
    for summary in mine:
        session, m = summary.session, summary.metrics[metric]
        unit = m.unit
        if session.status != COUNTED_STATUS:
            why = f"{session.status}, not completed"
        elif reference is not None and not settings[session.id].comparable(reference):
            why = "other settings"
        else:
            why = ""
        points.append(ReviewPoint(session.id, session.started_at, session.status, m.value,
                                  not why, why))
    counted = [p for p in points if p.counted]
    return ReviewTrend(metric, unit, protocol, tuple(points),
                       counted[0] if counted else None, counted[-1] if counted else None)


@dataclass(frozen=True)
class RepetitionCurve:
    """One repetition resampled over its progress (0 at its start, 1 at its end)."""

    repetition: int
    progress: np.ndarray
    angle_deg: np.ndarray
    human_torque_nm: np.ndarray
    device_torque_nm: np.ndarray


def exercised_joint(kind: str, joints: Sequence[str], parameters: Mapping[str, Any]) -> str:
    """The joint an exercise works: the protocol's `joint` parameter if it has one, else
    the device kind's exercise joint, else its first joint."""
    chosen = parameters.get("joint")
    if isinstance(chosen, str) and chosen in joints:
        return chosen
    spec = DEVICES.get(kind)
    if spec is not None and spec.exercise_joint in joints:
        return str(spec.exercise_joint)
    return joints[0]


def session_joint(conn: sqlite3.Connection, session: Session) -> str:
    """The joint a stored session's curves are drawn for."""
    parameters = {n: p.value for n, p in get_protocol_parameters(conn, session.id).items()}
    return exercised_joint(str(session.model.get("kind")),
                           tuple(session.model.get("joints", ())), parameters)


def repetition_curves(conn: sqlite3.Connection, session: Session,
                      joint: str | None = None) -> list[RepetitionCurve]:
    """Angle and torques of each completed repetition (repetition_start to _end events);
    none for a session without a recorded device (one only entered in the store)."""
    if joint is None and not session.model.get("joints"):
        return []
    joint = joint or session_joint(conn, session)
    telemetry = read_telemetry(conn, session.id)
    starts = {e.details.get("repetition"): e.tick for e in
              list_events(conn, session.id, kind="repetition_start")}
    curves = []
    for end in list_events(conn, session.id, kind="repetition_end"):
        rep = end.details.get("repetition")
        first, last = starts.get(rep), end.tick
        if first is None or last is None or last <= first:
            continue
        keep = (telemetry.ticks >= first) & (telemetry.ticks <= last)
        if keep.sum() < 2:
            continue
        ticks = telemetry.ticks[keep].astype(float)
        progress = (ticks - first) / (last - first)
        curves.append(RepetitionCurve(
            int(rep), GRID, _resampled(telemetry.channels, f"{joint}_angle", keep, progress,
                                       180 / math.pi),
            _resampled(telemetry.channels, f"{joint}_human_torque", keep, progress),
            _resampled(telemetry.channels, f"{joint}_device_torque", keep, progress)))
    return curves


def _resampled(channels: Mapping[str, np.ndarray], channel: str, rows: np.ndarray,
               progress: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """A channel over `rows`, at GRID's progress; NaN where the session lacks it."""
    values = channels.get(channel)
    if values is None:
        return np.full(CURVE_POINTS, math.nan)
    return scale * np.interp(GRID, progress, values[rows])
