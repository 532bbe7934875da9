"""Export of stored sessions and patient histories to CSV and JSON.

Every function writes to `path` when one is given (and returns None), else
returns the text. A file is written whole or not at all, 0600, an existing one
replaced only with `replace=True`, and never the store's own files (see
`sessions.output_file`). Floats are written with Python's shortest round-trip repr,
so a value read back from the CSV or JSON is the stored float64 exactly.
CSV keeps NaN/inf as `nan`/`inf` (Python and numpy parse them); JSON has no
such numbers, so non-finite values become `null` there (strict JSON, which
browsers and other tools accept).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sqlite3
from collections.abc import Callable, Collection, Iterable
from dataclasses import asdict
from datetime import datetime
from typing import Any, TextIO

from sessions.history import patient_history
from sessions.output_file import store_files, write_text_file
from sessions.store import (
    get_protocol_parameters,
    get_session,
    list_events,
    list_metrics,
    list_parameter_changes,
)
from sessions.telemetry import read_telemetry

PathLike = str | os.PathLike[str]


def _emit(conn: sqlite3.Connection, path: PathLike | None, write: Callable[[TextIO], None],
          replace: bool) -> str | None:
    # newline="" (here and in write_text_file): the csv module writes its own line endings.
    if path is None:
        buffer = io.StringIO(newline="")
        write(buffer)
        return buffer.getvalue()
    write_text_file(path, write, replace=replace, protect=store_files(conn))
    return None


def _finite(values: Iterable[float]) -> list[float | None]:
    return [v if math.isfinite(v) else None for v in values]


def _plain(value: Any) -> Any:
    """Dataclass fields to JSON-ready values (datetimes as ISO text, NaN as null)."""
    if isinstance(value, datetime):
        return value.isoformat()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(item) for item in value]
    return value


def telemetry_csv(
    conn: sqlite3.Connection, session_id: int, path: PathLike | None = None,
    *, replace: bool = False
) -> str | None:
    """Columns tick, time_s, then the channels in recorded order; one row per sample."""
    telemetry = read_telemetry(conn, session_id)
    names = list(telemetry.channels)

    def write(out: TextIO) -> None:
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(["tick", "time_s", *names])
        columns = [telemetry.ticks.tolist(), telemetry.time_s.tolist()]
        columns += [telemetry.channels[name].tolist() for name in names]
        # str(float) is the shortest repr that parses back to the same float64.
        writer.writerows(zip(*columns, strict=True))

    return _emit(conn, path, write, replace)


def metrics_csv(
    conn: sqlite3.Connection, session_id: int, path: PathLike | None = None,
    *, replace: bool = False
) -> str | None:
    """Columns session_id, repetition (empty for whole-session), name, value, unit."""
    metrics = list_metrics(conn, session_id)

    def write(out: TextIO) -> None:
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(["session_id", "repetition", "name", "value", "unit"])
        for m in metrics:
            repetition = "" if m.repetition is None else m.repetition
            writer.writerow([m.session_id, repetition, m.name, m.value, m.unit])

    return _emit(conn, path, write, replace)


def session_json(
    conn: sqlite3.Connection,
    session_id: int,
    path: PathLike | None = None,
    *,
    replace: bool = False,
    include_telemetry: bool = True,
) -> str | None:
    """One JSON object: session, protocol parameters, parameter changes, events, metrics,
    and telemetry as {"ticks": [...], "time_s": [...], "channels": {name: [...]}}."""
    session = get_session(conn, session_id)
    document: dict[str, Any] = {
        "session": _plain(asdict(session)),
        "protocol_parameters": [
            _plain(asdict(p)) for p in get_protocol_parameters(conn, session.id).values()
        ],
        "parameter_changes": [_plain(asdict(c)) for c in list_parameter_changes(conn, session.id)],
        "events": [_plain(asdict(e)) for e in list_events(conn, session.id)],
        "metrics": [_plain(asdict(m)) for m in list_metrics(conn, session.id)],
    }
    if include_telemetry:
        telemetry = read_telemetry(conn, session.id)
        document["telemetry"] = {
            "ticks": telemetry.ticks.tolist(),
            "time_s": telemetry.time_s.tolist(),
            "channels": {name: _finite(a.tolist()) for name, a in telemetry.channels.items()},
        }

    def write(out: TextIO) -> None:
        json.dump(document, out, allow_nan=False)

    return _emit(conn, path, write, replace)


HISTORY_COLUMNS = (
    "patient_code",
    "session_id",
    "started_at",
    "protocol",
    "status",
    "metric",
    "value",
    "unit",
)


def patient_history_csv(
    conn: sqlite3.Connection,
    patient: int | str,
    path: PathLike | None = None,
    *,
    replace: bool = False,
    statuses: Collection[str] | None = None,
    protocol: str | None = None,
) -> str | None:
    """Long format: one row per (session, whole-session metric), sessions in time order.

    Long rather than one column per metric: sessions of different protocols
    have different metrics, and each value keeps its unit.
    """
    history = patient_history(conn, patient, statuses=statuses, protocol=protocol)

    def write(out: TextIO) -> None:
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(HISTORY_COLUMNS)
        for summary in history.sessions:
            s = summary.session
            for name in sorted(summary.metrics):
                metric = summary.metrics[name]
                writer.writerow(
                    [
                        history.patient.code,
                        s.id,
                        s.started_at.isoformat(),
                        s.protocol,
                        s.status,
                        name,
                        metric.value,
                        metric.unit,
                    ]
                )

    return _emit(conn, path, write, replace)


TREND_COLUMNS = (
    "metric",
    "unit",
    "n_sessions",
    "baseline",
    "latest",
    "change",
    "change_pct",
    "slope_per_day",
    "slope_per_session",
)


def patient_trends_csv(
    conn: sqlite3.Connection,
    patient: int | str,
    path: PathLike | None = None,
    *,
    replace: bool = False,
    statuses: Collection[str] | None = None,
    protocol: str | None = None,
) -> str | None:
    """One row per metric; undefined values (percent of a zero baseline, slope of
    a single session) are empty cells."""
    history = patient_history(conn, patient, statuses=statuses, protocol=protocol)

    def cell(value: float | None) -> float | str:
        return "" if value is None else value

    def write(out: TextIO) -> None:
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(TREND_COLUMNS)
        for trend in history.trends.values():
            writer.writerow(
                [
                    trend.name,
                    trend.unit,
                    len(trend.points),
                    trend.baseline,
                    trend.latest,
                    trend.change,
                    cell(trend.change_pct),
                    cell(trend.slope_per_day),
                    cell(trend.slope_per_session),
                ]
            )

    return _emit(conn, path, write, replace)
