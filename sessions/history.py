"""A patient's progress: every session with its whole-session metrics, and per metric
its trend (baseline, latest, change, least-squares slope per day and per session)."""

from __future__ import annotations

import sqlite3
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from datetime import datetime

import numpy as np

from sessions.store import Metric, Patient, Session, get_patient, list_metrics, list_sessions


@dataclass(frozen=True)
class HistoryPoint:
    session_id: int
    started_at: datetime
    protocol: str
    status: str
    value: float


@dataclass(frozen=True)
class MetricTrend:
    name: str
    unit: str
    points: tuple[HistoryPoint, ...]  # sessions having this metric, in time order
    baseline: float  # first session's value
    latest: float
    change: float  # latest - baseline
    change_pct: float | None  # None when the baseline is 0
    slope_per_day: float | None  # least squares on days since baseline; None if undefined
    slope_per_session: float | None  # least squares on session index 0, 1, ...


@dataclass(frozen=True)
class SessionSummary:
    session: Session
    metrics: dict[str, Metric]  # whole-session metrics by name


@dataclass(frozen=True)
class PatientHistory:
    patient: Patient
    sessions: tuple[SessionSummary, ...]  # time order
    trends: dict[str, MetricTrend] = field(default_factory=dict)  # by metric name


def _slope(x: Sequence[float], y: Sequence[float]) -> float | None:
    if len(x) < 2:
        return None
    xs, ys = np.asarray(x, float), np.asarray(y, float)
    dx = xs - xs.mean()
    denominator = float(dx @ dx)
    if denominator == 0.0:  # all sessions at the same instant: no time axis
        return None
    return float(dx @ (ys - ys.mean())) / denominator


def patient_history(
    conn: sqlite3.Connection,
    patient: int | str,
    *,
    statuses: Collection[str] | None = None,
    protocol: str | None = None,
    category: str | None = None,
) -> PatientHistory:
    """Every session of a patient with its whole-session metrics, and a trend per metric.

    `statuses`/`protocol`/`category` (training or assessment) restrict the sessions
    considered (default: all);
    pass statuses=("completed", "stopped") to keep aborted sessions' partial
    metrics out of the trends. A metric's trend uses the sessions that have it.
    """
    who = get_patient(conn, patient)
    sessions = [
        s
        for s in list_sessions(conn, patient=who.id, statuses=statuses, category=category)
        if protocol is None or s.protocol == protocol
    ]
    summaries = []
    series: dict[str, list[HistoryPoint]] = {}
    units: dict[str, str] = {}
    for session in sessions:
        metrics = {m.name: m for m in list_metrics(conn, session.id, whole_session_only=True)}
        summaries.append(SessionSummary(session, metrics))
        for name, metric in metrics.items():
            point = HistoryPoint(
                session.id, session.started_at, session.protocol, session.status, metric.value
            )
            series.setdefault(name, []).append(point)
            units[name] = metric.unit  # the latest session's unit names the trend
    trends = {}
    for name in sorted(series):
        points = series[name]
        baseline, latest = points[0].value, points[-1].value
        t0 = points[0].started_at
        days = [(p.started_at - t0).total_seconds() / 86400.0 for p in points]
        values = [p.value for p in points]
        trends[name] = MetricTrend(
            name=name,
            unit=units[name],
            points=tuple(points),
            baseline=baseline,
            latest=latest,
            change=latest - baseline,
            change_pct=None if baseline == 0 else 100.0 * (latest - baseline) / abs(baseline),
            slope_per_day=_slope(days, values),
            slope_per_session=_slope(range(len(points)), values),
        )
    return PatientHistory(who, tuple(summaries), trends)
