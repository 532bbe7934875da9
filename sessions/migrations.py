"""Forward-only schema migrations of the patient-history store.

The schema version lives in `PRAGMA user_version`: 0 is an empty file, step N
takes a database from version N-1 to N. `sessions.store.migrate` runs each
pending step in its own IMMEDIATE transaction together with the version bump,
so a crash or a failing step leaves the database at the last whole version.

Rules for adding a step: append, never edit a released step (databases in the
field were built by it); steps run with foreign keys ON, so a step that
rebuilds a table must copy rows in an order the keys accept; do not use
`executescript` (it commits the surrounding transaction).
"""

from __future__ import annotations

import sqlite3
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Migration:
    version: int
    description: str
    apply: Callable[[sqlite3.Connection], None]


def _statements(*sql: str) -> Callable[[sqlite3.Connection], None]:
    def apply(conn: sqlite3.Connection) -> None:
        for statement in sql:
            conn.execute(statement)

    return apply


# Version 1: the schema of the original issue. CHECK constraints repeat the
# Python validation on purpose: they guard the file against other writers
# (sqlite3 shell, a future C tool), the Python side gives the readable error.
_V1 = _statements(
    """
    CREATE TABLE patients (
        id            INTEGER PRIMARY KEY,
        code          TEXT NOT NULL UNIQUE CHECK (length(trim(code)) > 0),
        display_name  TEXT,
        body_mass_kg  REAL NOT NULL CHECK (body_mass_kg BETWEEN 20 AND 300),
        height_m      REAL NOT NULL CHECK (height_m BETWEEN 0.5 AND 2.5),
        sex           TEXT NOT NULL CHECK (sex IN ('male', 'female')),
        affected_side TEXT NOT NULL CHECK (affected_side IN ('left', 'right', 'none')),
        notes         TEXT NOT NULL DEFAULT '',
        created_at    TEXT NOT NULL
    )
    """,
    """
    CREATE TABLE devices (
        device_id   TEXT PRIMARY KEY CHECK (length(device_id) > 0),
        kind        TEXT NOT NULL CHECK (kind IN ('knee_ankle', 'sit_to_stand', 'elbow')),
        simulated   INTEGER NOT NULL CHECK (simulated IN (0, 1)),
        description TEXT NOT NULL DEFAULT '{}'
    )
    """,
    """
    CREATE TABLE sessions (
        id              INTEGER PRIMARY KEY,
        patient_id      INTEGER NOT NULL REFERENCES patients(id),
        device_id       TEXT NOT NULL REFERENCES devices(device_id),
        protocol        TEXT NOT NULL,
        seed            INTEGER NOT NULL,
        status          TEXT NOT NULL
                        CHECK (status IN ('running', 'completed', 'aborted', 'stopped')),
        started_at      TEXT NOT NULL,
        ended_at        TEXT,
        control_rate_hz REAL NOT NULL CHECK (control_rate_hz > 0),
        model           TEXT NOT NULL DEFAULT '{}'
    )
    """,
    "CREATE INDEX sessions_by_patient ON sessions(patient_id, started_at)",
    # `value` has no declared type on purpose: no affinity, so an int stays an
    # int, a float stays the same 8 bytes and a text value stays text.
    """
    CREATE TABLE protocol_parameters (
        session_id INTEGER NOT NULL REFERENCES sessions(id),
        name       TEXT NOT NULL,
        value,
        unit       TEXT NOT NULL DEFAULT '',
        PRIMARY KEY (session_id, name)
    )
    """,
    """
    CREATE TABLE parameter_changes (
        id         INTEGER PRIMARY KEY,
        session_id INTEGER NOT NULL REFERENCES sessions(id),
        tick       INTEGER NOT NULL,
        time_s     REAL NOT NULL,
        name       TEXT NOT NULL,
        old_value,
        new_value,
        changed_by TEXT NOT NULL,
        changed_at TEXT NOT NULL
    )
    """,
    """
    CREATE TABLE events (
        id         INTEGER PRIMARY KEY,
        session_id INTEGER NOT NULL REFERENCES sessions(id),
        tick       INTEGER,
        time_s     REAL,
        kind       TEXT NOT NULL,
        message    TEXT NOT NULL,
        details    TEXT NOT NULL DEFAULT '{}'
    )
    """,
    """
    CREATE TABLE metrics (
        id         INTEGER PRIMARY KEY,
        session_id INTEGER NOT NULL REFERENCES sessions(id),
        repetition INTEGER CHECK (repetition IS NULL OR repetition >= 0),
        name       TEXT NOT NULL,
        value      REAL NOT NULL,
        unit       TEXT NOT NULL DEFAULT ''
    )
    """,
    # One row per chunk: `data` holds n_samples x len(channels) little-endian
    # float64 values, channel-major (all samples of channel 0, then channel 1,
    # ...), so reading one channel is a contiguous slice. Ticks inside a chunk
    # are consecutive from first_tick; a gap in ticks starts a new chunk.
    """
    CREATE TABLE telemetry_chunks (
        session_id  INTEGER NOT NULL REFERENCES sessions(id),
        chunk_index INTEGER NOT NULL CHECK (chunk_index >= 0),
        first_tick  INTEGER NOT NULL,
        n_samples   INTEGER NOT NULL CHECK (n_samples > 0),
        channels    TEXT NOT NULL,
        data        BLOB NOT NULL,
        PRIMARY KEY (session_id, chunk_index)
    )
    """,
)

# Version 2: who is writing a running session. Without it, a second process
# opening the store (a CLI export while the server runs) could not tell a live
# session from one whose server was killed, and recovery would abort live
# sessions. Sessions of a v1 database have no owner and count as orphaned.
# Also indexes for the per-session logs, read in tick order by replay.
_V2 = _statements(
    "ALTER TABLE sessions ADD COLUMN owner TEXT",
    "CREATE INDEX parameter_changes_by_session ON parameter_changes(session_id, tick, id)",
    "CREATE INDEX events_by_session ON events(session_id, tick, id)",
)

# Version 3: at most one value per (session, repetition, metric), so that
# recomputing a session's metrics replaces rather than duplicates them (v1
# allowed duplicates, which made trends count a session twice). Existing
# duplicates keep the most recently recorded value. NULL repetition (whole
# session) is folded to -1 because NULLs never collide in a UNIQUE index;
# repetitions are >= 0 by the v1 CHECK, so -1 is free.
_V3 = _statements(
    """
    DELETE FROM metrics WHERE id NOT IN (
        SELECT max(id) FROM metrics GROUP BY session_id, ifnull(repetition, -1), name
    )
    """,
    "CREATE UNIQUE INDEX metrics_unique ON metrics(session_id, ifnull(repetition, -1), name)",
)

# Version 4: every command the session sent its device, at the tick the
# device applied it (from its acknowledgement). Replay re-applies them there,
# which reproduces a session exactly whether its device ran in-process or
# across Zenoh with a network delay between protocol and device.
_V4 = _statements(
    """
    CREATE TABLE device_commands (
        id          INTEGER PRIMARY KEY,
        session_id  INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
        tick        INTEGER NOT NULL CHECK (tick >= 0),
        command     TEXT NOT NULL,
        arguments   TEXT NOT NULL
    )
    """,
    "CREATE INDEX device_commands_by_session ON device_commands(session_id, tick, id)",
)



class MigrationRefused(ValueError):
    """A step cannot apply to this database's contents; the message says what to change."""


def _v5(conn: sqlite3.Connection) -> None:
    """Version 5: patient codes unique without regard to case, so that P1 and p1 cannot
    name two people. A database that already holds such a pair is left at version 4 with
    the pair named: which of the two is the other patient is a clinician's decision."""
    pair = conn.execute(
        "SELECT a.id, a.code, b.id, b.code FROM patients a JOIN patients b"
        " ON a.code = b.code COLLATE NOCASE AND a.id < b.id ORDER BY a.id, b.id LIMIT 1"
    ).fetchone()
    if pair is not None:
        first_id, first, second_id, second = pair
        raise MigrationRefused(
            f"patient codes {first!r} (id {first_id}) and {second!r} (id {second_id}) differ "
            "only in case, which this version forbids: give one of them another code (in "
            f"the sqlite3 shell, e.g. UPDATE patients SET code = '{second}-2' WHERE id = "
            f"{second_id};) and open the store again")
    conn.execute("CREATE UNIQUE INDEX patients_code_nocase ON patients(code COLLATE NOCASE)")


def _v6(conn: sqlite3.Connection) -> None:
    """Version 6: the `incomplete` outcome (the protocol's goal was not met) and the
    outcome's reason. SQLite cannot alter a CHECK, and rebuilding `sessions` would
    cascade-delete its device commands under the foreign keys the steps run with, so
    the constraint's text is widened in place: the values it accepts grow, the stored
    rows are unchanged (SQLite's documented way to relax a constraint). The column is
    added first because ADD COLUMN edits the schema text SQLite parsed."""
    conn.execute("ALTER TABLE sessions ADD COLUMN outcome_reason TEXT NOT NULL DEFAULT ''")
    version = conn.execute("PRAGMA schema_version").fetchone()[0]
    conn.execute("PRAGMA writable_schema = ON")
    try:
        changed = conn.execute(
            "UPDATE sqlite_master SET sql = replace(sql, ?, ?) WHERE type = 'table'"
            " AND name = 'sessions'",
            ("'aborted', 'stopped')", "'aborted', 'stopped', 'incomplete')")).rowcount
        conn.execute(f"PRAGMA schema_version = {int(version) + 1}")
    finally:
        conn.execute("PRAGMA writable_schema = OFF")
    if changed != 1:
        raise sqlite3.DatabaseError("sessions table: status CHECK not found")


# Version 7: assessments are their own kind of session (issue 15), stored and shown apart
# from training; every session before them was training.
_V7 = _statements(
    "ALTER TABLE sessions ADD COLUMN category TEXT NOT NULL DEFAULT 'training'"
    " CHECK (category IN ('training', 'assessment'))",
)


# Version 8: a patient's protocol plans (issue 15): the settings of a protocol on a kind of
# device that the patient's next session of it starts from.
_V8 = _statements(
    """
    CREATE TABLE plans (
        patient_id INTEGER NOT NULL REFERENCES patients(id),
        kind       TEXT NOT NULL,
        protocol   TEXT NOT NULL CHECK (length(protocol) > 0),
        settings   TEXT NOT NULL DEFAULT '{}',
        saved_at   TEXT NOT NULL,
        PRIMARY KEY (patient_id, kind, protocol)
    )
    """,
)


# Version 9: fitted models (issue 16): a patient's model on a kind of device, identified from
# their sessions, numbered per patient and kind, with the sessions it came from.
_V9 = _statements(
    """
    CREATE TABLE fitted_models (
        id          INTEGER PRIMARY KEY,
        patient_id  INTEGER NOT NULL REFERENCES patients(id),
        kind        TEXT NOT NULL CHECK (length(kind) > 0),
        version     INTEGER NOT NULL CHECK (version >= 1),
        fitted_at   TEXT NOT NULL,
        sessions    TEXT NOT NULL CHECK (json_valid(sessions)),
        model       TEXT NOT NULL CHECK (json_valid(model)),
        UNIQUE (patient_id, kind, version)
    )
    """,
)


# Version 10: patients are edited and archived, never deleted (issue 14): an archived
# patient's sessions stay; each change says who made it, when, and the value before and
# after (the patient's file is a clinical document).
_V10 = _statements(
    "ALTER TABLE patients ADD COLUMN archived_at TEXT",
    """
    CREATE TABLE patient_changes (
        id         INTEGER PRIMARY KEY,
        patient_id INTEGER NOT NULL REFERENCES patients(id),
        field      TEXT NOT NULL CHECK (length(field) > 0),
        old_value  TEXT,
        new_value  TEXT,
        changed_by TEXT NOT NULL CHECK (length(changed_by) > 0),
        changed_at TEXT NOT NULL
    )
    """,
    "CREATE INDEX patient_changes_by_patient ON patient_changes (patient_id, id)",
)


MIGRATIONS: tuple[Migration, ...] = (
    Migration(1, "initial schema", _V1),
    Migration(2, "session owner; indexes on parameter changes and events", _V2),
    Migration(3, "one value per (session, repetition, metric)", _V3),
    Migration(4, "device command timeline", _V4),
    Migration(5, "patient codes unique without regard to case", _v5),
    Migration(6, "incomplete sessions and the outcome's reason", _v6),
    Migration(7, "session category: training or assessment", _V7),
    Migration(8, "protocol plans per patient", _V8),
    Migration(9, "fitted patient and device models", _V9),
    Migration(10, "patients edited and archived, with their audit", _V10),
)

LATEST_VERSION = MIGRATIONS[-1].version
