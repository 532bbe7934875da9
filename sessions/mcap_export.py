"""A session's telemetry and events as MCAP, for Foxglove and other robotics tools.

Two channels with JSON Schema-described JSON messages (MCAP's well-known
"json" message encoding): `/exotwin/telemetry`, one message per control
sample with every channel of the session, and `/exotwin/events`. Log times
are the session's device time in nanoseconds from its start, so the file
plays back in device time; the wall-clock start is in the metadata. An event
without a tick (a note about the whole session) is logged at the start, its
`tick` null. JSON
numbers are written with Python's shortest round-trip repr, so every
float64 reads back bit-identical.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import BinaryIO

from mcap.writer import Writer

from sessions import store
from sessions.output_file import check_target, store_files, write_file
from sessions.telemetry import read_telemetry

TELEMETRY_TOPIC = "/exotwin/telemetry"
EVENTS_TOPIC = "/exotwin/events"


def _telemetry_schema(channels: list[str], units: dict[str, str]) -> bytes:
    props = {"tick": {"type": "integer", "description": "control period, from 1"}}
    props |= {c: {"type": "number", "description": units.get(c, "")} for c in channels}
    return json.dumps({"title": "exotwin telemetry sample", "type": "object",
                       "properties": props}).encode()


_EVENT_SCHEMA = json.dumps({
    "title": "exotwin session event", "type": "object",
    "properties": {"tick": {"type": ["integer", "null"]}, "time_s": {"type": ["number", "null"]},
                   "kind": {"type": "string"}, "message": {"type": "string"},
                   "details": {"type": "object"}},
}).encode()


def _unit(channel: str) -> str:
    for suffix, unit in (("_angle", "rad"), ("_velocity", "rad/s"), ("_setpoint", "rad"),
                         ("_torque", "N.m"), ("_effort_share", "1"), ("t", "s")):
        if channel.endswith(suffix):
            return unit
    return ""


def session_mcap(conn: sqlite3.Connection, session_id: int, path: Path, *,
                 replace: bool = False) -> Path:
    """Write the session to `path`: whole or not at all, 0600, an existing file only with
    `replace` and never the store's own files (`sessions.output_file`)."""
    session = store.get_session(conn, session_id)
    check_target(path, replace=replace, protect=store_files(conn))  # before the long read
    telemetry = read_telemetry(conn, session_id)
    channels = list(session.model.get("channels") or telemetry.channels)
    period_ns = round(1e9 / session.control_rate_hz)

    def write(f: BinaryIO) -> None:
        writer = Writer(f)
        writer.start(profile="", library="exotwin")
        writer.add_metadata("session", {
            "id": str(session.id), "protocol": session.protocol, "device": session.device_id,
            "started_at": session.started_at.isoformat(), "status": session.status,
            "control_rate_hz": repr(session.control_rate_hz)})
        schema = writer.register_schema("exotwin.Telemetry", "jsonschema",
                                        _telemetry_schema(channels, {c: _unit(c)
                                                                     for c in channels}))
        tele = writer.register_channel(TELEMETRY_TOPIC, "json", schema)
        events_schema = writer.register_schema("exotwin.Event", "jsonschema", _EVENT_SCHEMA)
        events = writer.register_channel(EVENTS_TOPIC, "json", events_schema)
        columns = [telemetry.channels[c] for c in channels]
        for i, tick in enumerate(telemetry.ticks):
            message = {"tick": int(tick)} | {c: float(col[i]) for c, col in
                                             zip(channels, columns, strict=True)}
            t = int(tick) * period_ns
            writer.add_message(tele, t, json.dumps(message).encode(), t, sequence=int(tick))
        for e in store.list_events(conn, session_id):
            t = 0 if e.tick is None else e.tick * period_ns  # a session-level note: its start
            writer.add_message(events, t, json.dumps({
                "tick": e.tick, "time_s": e.time_s, "kind": e.kind, "message": e.message,
                "details": e.details or {}}).encode(), t)
        writer.finish()

    return write_file(path, write, replace=replace, protect=store_files(conn))
