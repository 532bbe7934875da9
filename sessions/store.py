"""The patient-history store: one SQLite file (stdlib sqlite3, WAL).

Use `open_store(path)` for every connection that writes: it sets the pragmas, migrates
the schema forward and marks sessions orphaned by a dead process as aborted; a command
that only reads uses `open_for_reading(path)`, which never creates or migrates a file. All
other functions take that connection as first argument. A connection belongs
to one thread (sqlite3's default check); open one per thread, WAL lets readers
run beside the single writer.

Telemetry (chunks of samples) is written and read by sessions/telemetry.py, the
trends of a patient's history are computed by sessions/history.py, and the identity of
the process writing a session is sessions/process_identity.py.

Time: `time_s` of a telemetry sample is `tick / control_rate_hz` of its
session. Wall-clock timestamps are timezone-aware UTC `datetime`s, stored as
ISO 8601 text with microseconds so that text order is time order.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import itertools
import json
import math
import os
import re
import sqlite3
import unicodedata
import urllib.parse
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from fmus.devices import DEVICES
from sessions.migrations import LATEST_VERSION, MIGRATIONS, Migration, MigrationRefused
from sessions.process_identity import current_owner, owner_alive

SEXES = ("male", "female")
SIDES = ("left", "right", "none")
DEVICE_KINDS = tuple(DEVICES)  # the registry's kinds
STATUSES = ("running", "completed", "incomplete", "aborted", "stopped")
END_STATUSES = ("completed", "incomplete", "aborted", "stopped")
CATEGORIES = ("training", "assessment")
MASS_RANGE_KG = (20.0, 300.0)
HEIGHT_RANGE_M = (0.5, 2.5)
# Channel names that would collide with the first two export columns.
RESERVED_CHANNELS = ("tick", "time_s")

ParamValue = int | float | str


class StoreError(ValueError):
    """Bad input to the store: unknown id, invalid field, wrong session state."""


# ---------------------------------------------------------------- records


@dataclass(frozen=True)
class Patient:
    id: int
    code: str
    display_name: str | None
    body_mass_kg: float
    height_m: float
    sex: str
    affected_side: str
    notes: str
    created_at: datetime
    archived_at: datetime | None = None  # archived: kept with its sessions, not offered

    @property
    def archived(self) -> bool:
        return self.archived_at is not None


@dataclass(frozen=True)
class PatientChange:
    """One audited change to a patient's file: a field's value before and after (as text;
    'archived' for archiving and restoring), who made it and when."""

    patient_id: int
    field: str
    old_value: str | None
    new_value: str | None
    changed_by: str
    changed_at: datetime


@dataclass(frozen=True)
class Device:
    device_id: str
    kind: str
    simulated: bool
    description: dict[str, Any]


@dataclass(frozen=True)
class Session:
    id: int
    patient_id: int
    device_id: str
    protocol: str
    seed: int
    status: str
    started_at: datetime
    # None while running, and for a session aborted by recovery: the moment
    # its process died is not known (the abort event records when it was found).
    ended_at: datetime | None
    control_rate_hz: float
    model: dict[str, Any]
    owner: str | None
    # why the session ended as it did (sessions/lifecycle.py); "" while running
    # and for sessions stored before schema version 5
    outcome_reason: str = ""
    category: str = "training"  # or "assessment" (sessions/assessments/)


@dataclass(frozen=True)
class Plan:
    """A protocol configured for a patient on a kind of device: their next session of it
    starts from these settings."""

    patient_id: int
    kind: str
    protocol: str
    settings: dict[str, Any]
    saved_at: datetime


@dataclass(frozen=True)
class ProtocolParameter:
    name: str
    value: ParamValue
    unit: str


@dataclass(frozen=True)
class ParameterChange:
    id: int
    session_id: int
    tick: int
    time_s: float
    name: str
    old_value: ParamValue | None
    new_value: ParamValue
    changed_by: str
    changed_at: datetime


@dataclass(frozen=True)
class Event:
    id: int
    session_id: int
    tick: int | None
    time_s: float | None
    kind: str
    message: str
    details: dict[str, Any]


@dataclass(frozen=True)
class Metric:
    session_id: int
    repetition: int | None
    name: str
    value: float
    unit: str


# ---------------------------------------------------------------- opening


def open_store(
    path: str | os.PathLike[str], *, recover: bool = True, timeout_s: float = 10.0,
    create: bool = True,
) -> sqlite3.Connection:
    """Open (creating if needed, unless `create=False`) the store at `path` for writing,
    migrated to the latest schema.

    A new file is created 0600 (its -wal and -shm take the database's mode from SQLite).
    Anything that keeps the file from being opened (a missing folder, not a database, a
    damaged file, a newer schema, a read-only medium or file) is a StoreError naming the
    file and the cause. With `recover`, sessions left 'running' by a process that no longer
    exists are marked 'aborted' (see `recover_interrupted_sessions`); sessions of a live
    process, e.g. the server while a CLI export opens the file, are left alone, so recovery
    is safe from any process.
    """
    if os.fspath(path) == ":memory:":
        return _configure(sqlite3.connect(":memory:", isolation_level=None), path, recover)
    file = Path(path)
    _check_location(file)
    if not file.exists():
        if not create:
            raise StoreError(f"no database at {file}")
        _create_private(file)
    refusal = _write_refusal(file)
    if refusal is not None:
        raise StoreError(f"store {file}: {refusal[1]}; only reading commands (patients list, "
                         "history, export) work on it")
    with file_errors(file):
        # isolation_level=None: we issue BEGIN/COMMIT ourselves (see `transaction`), so no
        # statement is ever silently part of an implicit transaction. mode=rw: a file
        # removed since the checks above is not silently re-created.
        conn = sqlite3.connect(_uri(file, "rw"), uri=True, timeout=timeout_s,
                               isolation_level=None)
        return _configure(conn, file, recover)


def open_for_reading(path: str | os.PathLike[str], *, timeout_s: float = 10.0
                     ) -> sqlite3.Connection:
    """Open an existing store to read it: never created, never migrated.

    A file this process may write is opened read-write only so that recovery can mark
    sessions of a dead process aborted (no session should read as running when nothing
    runs it); the connection is then query_only. A file it may not write (read-only media,
    an immutable file, permissions) is opened read-only, and as immutable where SQLite
    could not create the -shm file (a read-only file system or folder) or nobody can write
    the file (chattr +i), if no write-ahead log is pending. An empty file, or a schema older
    or newer than this program's, is a StoreError: reading it would need a migration.
    """
    file = Path(path)
    _check_location(file)
    if not file.exists():
        raise StoreError(f"no database at {file}")
    refusal = _write_refusal(file)
    with file_errors(file):
        if refusal is None:
            conn = sqlite3.connect(_uri(file, "rw"), uri=True, timeout=timeout_s,
                                   isolation_level=None)
        else:
            # Immutable (no locks, no -shm) where SQLite could not create the -shm file or
            # nobody can write the file; never with a write-ahead log pending, whose commits
            # it would not see. Without a -wal file no writer has the store open.
            wal = Path(f"{file}-wal")
            pending = wal.exists() and wal.stat().st_size > 0
            no_shm = refusal[0] in (errno.EROFS, errno.EPERM) or not os.access(file.parent,
                                                                               os.W_OK)
            immutable = "&immutable=1" if no_shm and not pending else ""
            conn = sqlite3.connect(_uri(file, "ro") + immutable, uri=True, timeout=timeout_s,
                                   isolation_level=None)
        try:
            version = schema_version(conn)
            if version != LATEST_VERSION:
                raise StoreError(f"store {file}: {_schema_mismatch(version)}")
            if refusal is None:
                recover_interrupted_sessions(conn)
                conn.execute("PRAGMA query_only = ON")
        except BaseException:
            conn.close()
            raise
    return conn


def _configure(conn: sqlite3.Connection, path: str | os.PathLike[str], recover: bool
               ) -> sqlite3.Connection:
    try:
        conn.execute("PRAGMA foreign_keys = ON")
        mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
        if mode != "wal" and str(path) != ":memory:":
            raise StoreError(f"store {path}: cannot enable WAL (journal_mode is {mode!r})")
        # FULL rather than NORMAL. In WAL mode both survive a killed process
        # (a commit is in the OS page cache once COMMIT returns) and neither can
        # corrupt the file on power loss; NORMAL may lose the last commits on
        # power loss or OS crash, FULL cannot. Those commits are a clinical
        # record: a therapist's parameter change, needed to replay the session,
        # and session completion. The price is one fsync per commit, and the
        # writer commits about once per second per session plus human-rate
        # events: negligible.
        conn.execute("PRAGMA synchronous = FULL")
        try:
            migrate(conn)
        except StoreError as exc:
            raise StoreError(f"store {path}: {exc}") from None
        if recover:
            recover_interrupted_sessions(conn)
    except BaseException:
        conn.close()
        raise
    return conn


def _schema_mismatch(version: int, known: int = LATEST_VERSION) -> str:
    """Why a store at schema `version` (not this program's `known`) cannot be read as is."""
    if version == 0:
        return "holds no exotwin schema (an empty or foreign database)"
    if version > known:
        return (f"database schema version {version} is newer than this program's "
                f"({known}): upgrade exotwin rather than open it with an old one")
    return (f"database schema version {version} is older than this program's "
            f"({known}); a command that writes (exotwin serve, patients add, run) "
            "migrates it")


def _check_location(file: Path) -> None:
    if not file.parent.is_dir():
        raise StoreError(f"store {file}: folder {file.parent} does not exist")
    if file.is_dir():
        raise StoreError(f"store {file}: is a folder, not a database file")


def _create_private(file: Path) -> None:
    """An empty file (SQLite's empty database) readable by this user only."""
    try:
        os.close(os.open(file, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o600))
    except FileExistsError:
        pass  # another process created it first: open theirs
    except OSError as exc:
        raise StoreError(f"store {file}: cannot create it: {exc.strerror}") from None


def _write_refusal(file: Path) -> tuple[int, str] | None:
    """Why this process cannot write the store (errno, cause), or None if it can.

    Asked with access(2), never by opening the file: closing any descriptor of a database
    file releases every POSIX lock this process holds on it, the locks of its other SQLite
    connections included (the server opens a reading connection beside the session
    thread's), and another process could then write under them."""
    code = _access_errno(file, os.W_OK)
    if code:
        if code == errno.EROFS:
            return code, "on a read-only file system"
        if code == errno.EPERM:
            return code, "the file is immutable or append-only (lsattr shows the flag)"
        if code == errno.EACCES:
            return code, "the file is read-only for this user"
        return code, f"cannot be opened for writing: {os.strerror(code)}"
    folder = file.parent
    if not os.access(folder, os.W_OK):
        readonly_fs = os.statvfs(folder).f_flag & os.ST_RDONLY
        return (errno.EROFS, "on a read-only file system") if readonly_fs else (
            errno.EACCES, f"its folder {folder} is not writable (SQLite keeps the -wal and "
                          "-shm files beside the database)")
    return None


def _access_errno(file: Path, mode: int) -> int:
    """access(2)'s errno for `mode` on `file` (0: allowed); os.access gives no errno."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.access(os.fsencode(file), mode) == 0:
        return 0
    return ctypes.get_errno()


def _uri(file: Path, mode: str) -> str:
    return f"file:{urllib.parse.quote(os.path.abspath(file))}?mode={mode}"


# SQLite result codes (the part before an extended code's suffix) that say something about
# the file or its medium rather than about our SQL: shown to the user, not as a bug.
_FILE_CAUSES = {
    "SQLITE_CORRUPT": "the file is damaged (truncated or corrupted); restore it from a backup",
    "SQLITE_NOTADB": "not an SQLite database",
    "SQLITE_BUSY": "locked by another program for longer than the timeout",
    "SQLITE_READONLY": "cannot be written",
    "SQLITE_CANTOPEN": "cannot be opened",
    "SQLITE_IOERR": "an input/output error on its medium",
    "SQLITE_FULL": "the disk is full",
    "SQLITE_PERM": "permission denied",
}


@contextlib.contextmanager
def file_errors(path: str | os.PathLike[str]) -> Iterator[None]:
    """sqlite3 errors about the store file at `path` (damaged, locked, read-only, full disk)
    as a StoreError naming the file and the cause; other sqlite3 errors are bugs and pass."""
    try:
        yield
    except sqlite3.DatabaseError as exc:
        name = getattr(exc, "sqlite_errorname", "") or ""
        cause = _FILE_CAUSES.get("_".join(name.split("_")[:2]))
        if cause is None:
            raise
        raise StoreError(f"store {path}: {cause} ({exc})") from None


_savepoints = itertools.count()


@contextlib.contextmanager
def transaction(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """All-or-nothing block; nests (inner blocks become savepoints).

    IMMEDIATE takes the write lock at BEGIN: a deferred transaction that reads
    then writes can fail with SQLITE_BUSY mid-way when another connection
    writes, while IMMEDIATE simply waits (busy timeout) before doing anything.
    """
    if conn.in_transaction:
        name = f"sp{next(_savepoints)}"
        conn.execute(f"SAVEPOINT {name}")
        try:
            yield conn
        except BaseException:
            # Some errors (disk full, I/O) make SQLite roll back on its own;
            # a ROLLBACK TO then fails and would hide the real error.
            if conn.in_transaction:
                conn.execute(f"ROLLBACK TO {name}")
                conn.execute(f"RELEASE {name}")
            raise
        conn.execute(f"RELEASE {name}")
    else:
        conn.execute("BEGIN IMMEDIATE")
        try:
            yield conn
            conn.execute("COMMIT")
        except BaseException:
            if conn.in_transaction:
                conn.execute("ROLLBACK")
            raise


@contextlib.contextmanager
def commits_synced_at_exit(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """Commits inside skip their fsync (synchronous = NORMAL); the first commit after the
    block syncs them all. For a headless run, which commits its telemetry every second of
    device time, milliseconds of wall time apart: each commit still survives a killed
    process (it is in the WAL once COMMIT returns, which the kill test checks), and only
    power loss or an OS crash during the block may lose the block's last commits, whose
    session the next open then records as interrupted. The session's end is committed
    after the block, with its fsync."""
    conn.execute("PRAGMA synchronous = NORMAL")
    try:
        yield conn
    finally:
        conn.execute("PRAGMA synchronous = FULL")


def schema_version(conn: sqlite3.Connection) -> int:
    return int(conn.execute("PRAGMA user_version").fetchone()[0])


def migrate(
    conn: sqlite3.Connection,
    *,
    target: int | None = None,
    steps: Sequence[Migration] = MIGRATIONS,
) -> int:
    """Apply the pending forward steps up to `target` (default: the last); return the version.

    Each step and its version bump commit together, so an interrupted or
    failing migration leaves the database at the last whole version.
    """
    versions = [step.version for step in steps]
    if versions != list(range(1, len(steps) + 1)):
        raise StoreError(f"migration steps must be numbered 1..n in order, got {versions}")
    target = len(steps) if target is None else target
    if not 0 <= target <= len(steps):
        raise StoreError(f"unknown schema version {target} (known: 0..{len(steps)})")
    current = schema_version(conn)
    if current > len(steps):
        raise StoreError(_schema_mismatch(current, len(steps)))
    for step in steps[current:target]:
        with transaction(conn):
            # Re-read under the write lock: another process may have migrated
            # between our first read and BEGIN IMMEDIATE.
            if schema_version(conn) >= step.version:
                continue
            try:
                step.apply(conn)
            except MigrationRefused as exc:
                raise StoreError(f"cannot migrate to schema version {step.version}: {exc}"
                                 ) from None
            # user_version is in the database header, written in this transaction.
            conn.execute(f"PRAGMA user_version = {int(step.version)}")
    return schema_version(conn)


# ---------------------------------------------------------------- helpers


def _now() -> datetime:
    return datetime.now(UTC)


def _ts(value: datetime | None, name: str) -> str:
    value = _now() if value is None else value
    if not isinstance(value, datetime):
        raise StoreError(f"{name} must be a datetime, got {value!r}")
    if value.tzinfo is None or value.utcoffset() is None:
        raise StoreError(f"{name} must be timezone-aware, got naive {value.isoformat()}")
    return value.astimezone(UTC).isoformat(timespec="microseconds")


def _parse_ts(text: str | None) -> datetime | None:
    return None if text is None else datetime.fromisoformat(text)


def _json(value: Mapping[str, Any] | None, name: str) -> str:
    value = {} if value is None else value
    if not isinstance(value, Mapping):
        raise StoreError(f"{name} must be a JSON object (mapping), got {type(value).__name__}")
    try:
        # allow_nan=False: NaN is not JSON and other readers of the file would choke.
        return json.dumps(dict(value), sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise StoreError(f"{name} is not JSON-serialisable: {exc}") from None


def check_text(value: Any, name: str, *, allow_empty: bool = False) -> str:
    if not isinstance(value, str):
        raise StoreError(f"{name} must be a string, got {value!r}")
    if not allow_empty and not value.strip():
        raise StoreError(f"{name} must not be empty")
    return value


def _choice(value: Any, name: str, choices: Sequence[str]) -> str:
    if value not in choices:
        raise StoreError(f"{name} must be one of {', '.join(choices)}; got {value!r}")
    return value


def check_number(value: Any, name: str, *, allow_nan: bool = False) -> float:
    # bool is an int subclass; True kg is a bug in the caller, not a mass.
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise StoreError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if math.isnan(value) and not allow_nan:
        raise StoreError(f"{name} must not be NaN")
    return value


def _in_range(value: Any, name: str, bounds: tuple[float, float], unit: str) -> float:
    number = check_number(value, name)
    low, high = bounds
    if not low <= number <= high:
        raise StoreError(f"{name} must be between {low:g} and {high:g} {unit}, got {number:g}")
    return number


def check_integer(value: Any, name: str, *, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise StoreError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise StoreError(f"{name} must be >= {minimum}, got {value}")
    if not -(2**63) <= value < 2**63:
        raise StoreError(f"{name} does not fit in 64 bits: {value}")
    return value


def _param_value(value: Any, name: str, *, allow_none: bool = False) -> ParamValue | None:
    if value is None and allow_none:
        return None
    if isinstance(value, str):
        return value
    if isinstance(value, bool | int | np.integer) and not isinstance(value, float):
        return check_integer(int(value), name)
    # SQLite stores a NaN REAL as NULL, which would silently lose the value.
    return check_number(value, name)


# ---------------------------------------------------------------- patients

_PATIENT_COLUMNS = (
    "id, code, display_name, body_mass_kg, height_m, sex, affected_side, notes, created_at,"
    " archived_at"
)


def _patient_from_row(row: tuple[Any, ...]) -> Patient:
    return Patient(*row[:8], created_at=_parse_ts(row[8]), archived_at=_parse_ts(row[9]))


# A patient code: pseudonymous, typed on a command line and read off a screen, so plain
# characters only; no terminal escapes, bidirectional overrides or line breaks, no '#'
# (the command line's `#ID` means an id) and no spaces. Unique without regard to case.
CODE_CHARACTERS = "A-Z a-z 0-9 . _ -"
CODE_MAX_LENGTH = 32
_CODE = re.compile(rf"[A-Za-z0-9._-]{{1,{CODE_MAX_LENGTH}}}")
DISPLAY_NAME_MAX_LENGTH = 100
NOTES_MAX_LENGTH = 10_000


def _shown(text: str, limit: int = 40) -> str:
    """`text` quoted for an error message: escapes visible, long text cut."""
    return ascii(text[:limit]) + (f" ({len(text)} characters)" if len(text) > limit else "")


def _code(value: Any) -> str:
    code = check_text(value, "code", allow_empty=True).strip(" ")  # spaces around a paste only
    if not _CODE.fullmatch(code):
        raise StoreError(f"patient code must be 1 to {CODE_MAX_LENGTH} of {CODE_CHARACTERS}, "
                         f"got {_shown(code)}")
    return code


def _plain_text(value: Any, name: str, limit: int, *, lines: bool) -> str:
    """Text for a screen: no control or format characters (terminal escapes, bidirectional
    overrides, zero-width marks); line breaks and tabs only where `lines`."""
    text = check_text(value, name, allow_empty=True)
    allowed = "\n\t" if lines else ""
    bad = [c for c in text if unicodedata.category(c)[0] in "CZ" and c not in allowed + " "]
    if bad:
        raise StoreError(f"{name} must not contain control characters, got {_shown(text)}")
    if len(text) > limit:
        raise StoreError(f"{name} must be at most {limit} characters, got {len(text)}")
    return text


def printable(text: str) -> str:
    """`text` safe to print on a terminal: control and format characters as escapes (for
    values stored before they were validated)."""
    return "".join(ascii(c)[1:-1] if unicodedata.category(c)[0] in "CZ" and c != " " else c
                   for c in text)


def _validated_patient_fields(fields: Mapping[str, Any]) -> dict[str, Any]:
    checked: dict[str, Any] = {}
    for name, value in fields.items():
        if name == "code":
            checked[name] = _code(value)
        elif name == "display_name":
            checked[name] = (None if value is None else
                             _plain_text(value, name, DISPLAY_NAME_MAX_LENGTH, lines=False))
        elif name == "body_mass_kg":
            checked[name] = _in_range(value, "body_mass_kg", MASS_RANGE_KG, "kg")
        elif name == "height_m":
            checked[name] = _in_range(value, "height_m", HEIGHT_RANGE_M, "m")
        elif name == "sex":
            checked[name] = _choice(value, "sex", SEXES)
        elif name == "affected_side":
            checked[name] = _choice(value, "affected_side", SIDES)
        elif name == "notes":
            checked[name] = _plain_text(value, "notes", NOTES_MAX_LENGTH, lines=True)
        else:
            raise StoreError(f"unknown patient field {name!r}")
    return checked


def check_patient_field(name: str, value: Any) -> Any:
    """`value` as the store would keep it for the patient field `name`; StoreError if it
    would refuse it (lets a form check each field before saving any)."""
    return _validated_patient_fields({name: value})[name]


def _code_taken(conn: sqlite3.Connection, code: str, *, other_than: int | None = None) -> None:
    row = conn.execute("SELECT code FROM patients WHERE code = ? COLLATE NOCASE AND id IS NOT ?",
                       (code, other_than)).fetchone()
    if row is not None:
        same = "" if row[0] == code else f" as {row[0]!r} (codes ignore case)"
        raise StoreError(f"patient code {code!r} already exists{same}")


def add_patient(
    conn: sqlite3.Connection,
    code: str,
    *,
    body_mass_kg: float,
    height_m: float,
    sex: str,
    affected_side: str = "none",
    display_name: str | None = None,
    notes: str = "",
    created_at: datetime | None = None,
) -> Patient:
    """Add a patient under a pseudonymous `code` (`CODE_CHARACTERS`, at most
    `CODE_MAX_LENGTH`, unique without regard to case). Raise StoreError on bad fields."""
    fields = _validated_patient_fields(
        {
            "code": code,
            "display_name": display_name,
            "body_mass_kg": body_mass_kg,
            "height_m": height_m,
            "sex": sex,
            "affected_side": affected_side,
            "notes": notes,
        }
    )
    stamp = _ts(created_at, "created_at")
    with transaction(conn):
        _code_taken(conn, fields["code"])
        cur = conn.execute(
            "INSERT INTO patients (code, display_name, body_mass_kg, height_m, sex,"
            " affected_side, notes, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (*fields.values(), stamp),
        )
        return get_patient(conn, int(cur.lastrowid))


def get_patient(conn: sqlite3.Connection, patient: int | str) -> Patient:
    """The patient with this id (int) or pseudonymous code (str, any case: codes are unique
    without regard to case). A str is always a code, even "3"."""
    if isinstance(patient, str):
        row = conn.execute(
            f"SELECT {_PATIENT_COLUMNS} FROM patients WHERE code = ? COLLATE NOCASE",
            (patient.strip(),),
        ).fetchone()
        if row is None:
            raise StoreError(f"unknown patient code {_shown(patient)}")
    else:
        pid = check_integer(patient, "patient id")
        sql = f"SELECT {_PATIENT_COLUMNS} FROM patients WHERE id = ?"
        row = conn.execute(sql, (pid,)).fetchone()
        if row is None:
            raise StoreError(f"unknown patient id {pid}")
    return _patient_from_row(row)


def list_patients(conn: sqlite3.Connection) -> list[Patient]:
    rows = conn.execute(f"SELECT {_PATIENT_COLUMNS} FROM patients ORDER BY code").fetchall()
    return [_patient_from_row(row) for row in rows]


def update_patient(conn: sqlite3.Connection, patient: int | str, *, changed_by: str,
                   changed_at: datetime | None = None, **changes: Any) -> Patient:
    """Change some of code, display_name, body_mass_kg, height_m, sex, affected_side,
    notes; each field whose value changes is audited (who, when, before and after)."""
    current = get_patient(conn, patient)
    fields = _validated_patient_fields(changes)
    fields = {name: value for name, value in fields.items()
              if getattr(current, name) != value}
    if not fields:
        return current
    changed_by = check_text(changed_by, "changed_by")
    stamp = _ts(changed_at, "changed_at")
    with transaction(conn):
        if "code" in fields:
            _code_taken(conn, fields["code"], other_than=current.id)
        assignments = ", ".join(f"{name} = ?" for name in fields)
        conn.execute(
            f"UPDATE patients SET {assignments} WHERE id = ?", (*fields.values(), current.id)
        )
        for name, value in fields.items():
            _audit(conn, current.id, name, getattr(current, name), value, changed_by, stamp)
        return get_patient(conn, current.id)


def archive_patient(conn: sqlite3.Connection, patient: int | str, *, changed_by: str,
                    archived: bool = True, changed_at: datetime | None = None) -> Patient:
    """Archive a patient (or restore one, `archived` False), audited. Nothing is deleted:
    their sessions stay and are read as before; a session is not started for them."""
    current = get_patient(conn, patient)
    if current.archived == archived:
        return current
    changed_by = check_text(changed_by, "changed_by")
    stamp = _ts(changed_at, "changed_at")
    with transaction(conn):
        conn.execute("UPDATE patients SET archived_at = ? WHERE id = ?",
                     (stamp if archived else None, current.id))
        _audit(conn, current.id, "archived", current.archived, archived, changed_by, stamp)
        return get_patient(conn, current.id)


def require_active(patient: Patient) -> Patient:
    """`patient`, unless archived (no session starts for an archived patient)."""
    if patient.archived:
        raise StoreError(f"patient {patient.code} is archived: restore them to start a "
                         "session (their past sessions stay readable)")
    return patient


def _audit(conn: sqlite3.Connection, patient_id: int, name: str, old: Any, new: Any,
           changed_by: str, stamp: str) -> None:
    def shown(value: Any) -> str | None:
        return None if value is None else (("yes" if value else "no")
                                           if isinstance(value, bool) else f"{value}")
    conn.execute("INSERT INTO patient_changes (patient_id, field, old_value, new_value,"
                 " changed_by, changed_at) VALUES (?, ?, ?, ?, ?, ?)",
                 (patient_id, name, shown(old), shown(new), changed_by, stamp))


def list_patient_changes(conn: sqlite3.Connection, patient: int | str) -> list[PatientChange]:
    """The audited changes to a patient's file, oldest first."""
    owner = get_patient(conn, patient)
    rows = conn.execute("SELECT patient_id, field, old_value, new_value, changed_by,"
                        " changed_at FROM patient_changes WHERE patient_id = ? ORDER BY id",
                        (owner.id,)).fetchall()
    return [PatientChange(*row[:5], changed_at=datetime.fromisoformat(row[5]))
            for row in rows]


# ---------------------------------------------------------------- devices


def register_device(
    conn: sqlite3.Connection,
    device_id: str,
    kind: str,
    *,
    simulated: bool,
    description: Mapping[str, Any] | None = None,
) -> Device:
    """Add a device, or update the description of a known one (devices re-announce at boot).

    A known device_id announcing another kind is refused: its past sessions
    were recorded as that kind.
    """
    device_id = check_text(device_id, "device_id")
    kind = _choice(kind, "kind", DEVICE_KINDS)
    if not isinstance(simulated, bool):
        raise StoreError(f"simulated must be a bool, got {simulated!r}")
    text = _json(description, "description")
    with transaction(conn):
        row = conn.execute("SELECT kind FROM devices WHERE device_id = ?", (device_id,)).fetchone()
        if row is not None and row[0] != kind:
            raise StoreError(f"device {device_id!r} is registered as {row[0]!r}, not {kind!r}")
        conn.execute(
            "INSERT INTO devices (device_id, kind, simulated, description) VALUES (?, ?, ?, ?)"
            " ON CONFLICT (device_id) DO UPDATE SET"
            " simulated = excluded.simulated, description = excluded.description",
            (device_id, kind, int(simulated), text),
        )
        return get_device(conn, device_id)


def get_device(conn: sqlite3.Connection, device_id: str) -> Device:
    row = conn.execute(
        "SELECT device_id, kind, simulated, description FROM devices WHERE device_id = ?",
        (device_id,),
    ).fetchone()
    if row is None:
        raise StoreError(f"unknown device id {device_id!r}")
    return Device(row[0], row[1], bool(row[2]), json.loads(row[3]))


def list_devices(conn: sqlite3.Connection) -> list[Device]:
    ids = conn.execute("SELECT device_id FROM devices ORDER BY device_id").fetchall()
    return [get_device(conn, device_id) for (device_id,) in ids]


# ---------------------------------------------------------------- sessions

_SESSION_COLUMNS = (
    "id, patient_id, device_id, protocol, seed, status, started_at, ended_at,"
    " control_rate_hz, model, owner, outcome_reason, category"
)


def _session_from_row(row: tuple[Any, ...]) -> Session:
    return Session(
        id=row[0],
        patient_id=row[1],
        device_id=row[2],
        protocol=row[3],
        seed=row[4],
        status=row[5],
        started_at=_parse_ts(row[6]),
        ended_at=_parse_ts(row[7]),
        control_rate_hz=row[8],
        model=json.loads(row[9]),
        owner=row[10],
        outcome_reason=row[11] or "",
        category=row[12],
    )


def _parameter_items(
    parameters: Mapping[str, ParamValue | tuple[ParamValue, str]] | None,
) -> list[tuple[str, ParamValue, str]]:
    items = []
    for name, spec in (parameters or {}).items():
        name = check_text(name, "protocol parameter name")
        value, unit = spec if isinstance(spec, tuple) else (spec, "")
        items.append(
            (
                name,
                _param_value(value, f"protocol parameter {name!r}"),
                check_text(unit, f"unit of {name!r}", allow_empty=True),
            )
        )
    return items


def start_session(
    conn: sqlite3.Connection,
    patient: int | str,
    device_id: str,
    protocol: str,
    *,
    seed: int,
    control_rate_hz: float,
    model: Mapping[str, Any] | None = None,
    parameters: Mapping[str, ParamValue | tuple[ParamValue, str]] | None = None,
    started_at: datetime | None = None,
    category: str = "training",
) -> Session:
    """Create a 'running' session owned by this process, with its protocol parameters;
    `category`: training, or an assessment.

    `parameters` maps name -> value or (value, unit); `model` is the JSON
    description of the model (FMU name and version, start values...).
    """
    protocol = check_text(protocol, "protocol")
    seed = check_integer(seed, "seed", minimum=0)
    rate = check_number(control_rate_hz, "control_rate_hz")
    if not (rate > 0 and math.isfinite(rate)):
        raise StoreError(f"control_rate_hz must be positive and finite, got {rate:g}")
    model_text = _json(model, "model")
    category = _choice(category, "category", CATEGORIES)
    items = _parameter_items(parameters)
    stamp = _ts(started_at, "started_at")
    with transaction(conn):
        owner = require_active(get_patient(conn, patient))
        get_device(conn, device_id)
        cur = conn.execute(
            "INSERT INTO sessions (patient_id, device_id, protocol, seed, status, started_at,"
            " control_rate_hz, model, owner, category)"
            " VALUES (?, ?, ?, ?, 'running', ?, ?, ?, ?, ?)",
            (owner.id, device_id, protocol, seed, stamp, rate, model_text, current_owner(),
             category),
        )
        session_id = int(cur.lastrowid)
        conn.executemany(
            "INSERT INTO protocol_parameters (session_id, name, value, unit) VALUES (?, ?, ?, ?)",
            [(session_id, *item) for item in items],
        )
        return get_session(conn, session_id)


def get_session(conn: sqlite3.Connection, session_id: int) -> Session:
    sid = check_integer(session_id, "session id")
    row = conn.execute(f"SELECT {_SESSION_COLUMNS} FROM sessions WHERE id = ?", (sid,)).fetchone()
    if row is None:
        raise StoreError(f"unknown session id {sid}")
    return _session_from_row(row)


def list_sessions(
    conn: sqlite3.Connection,
    *,
    patient: int | str | None = None,
    statuses: Collection[str] | None = None,
    category: str | None = None,
) -> list[Session]:
    """Sessions in start-time order, optionally of one patient, some statuses and/or one
    category (training or assessment)."""
    where, args = [], []
    if patient is not None:
        where.append("patient_id = ?")
        args.append(get_patient(conn, patient).id)
    if statuses is not None:
        for status in statuses:
            _choice(status, "status", STATUSES)
        where.append(f"status IN ({', '.join('?' * len(statuses))})")
        args.extend(statuses)
    if category is not None:
        where.append("category = ?")
        args.append(_choice(category, "category", CATEGORIES))
    clause = f" WHERE {' AND '.join(where)}" if where else ""
    rows = conn.execute(
        f"SELECT {_SESSION_COLUMNS} FROM sessions{clause} ORDER BY started_at, id", args
    ).fetchall()
    return [_session_from_row(row) for row in rows]


def running_session(conn: sqlite3.Connection, session_id: int, action: str) -> Session:
    session = get_session(conn, session_id)
    if session.status != "running":
        raise StoreError(f"cannot {action}: session {session.id} is {session.status!r}")
    return session


def end_session(
    conn: sqlite3.Connection,
    session_id: int,
    status: str = "completed",
    *,
    reason: str = "",
    ended_at: datetime | None = None,
) -> Session:
    """Close a running session as completed, incomplete, stopped or aborted, with the
    reason (what happened and why, sessions/lifecycle.py).

    Close its TelemetryWriter first: samples still buffered there are not
    written by this call.
    """
    status = _choice(status, "status", END_STATUSES)
    reason = check_text(reason, "outcome reason", allow_empty=True)
    stamp = _ts(ended_at, "ended_at")
    with transaction(conn):
        session = running_session(conn, session_id, f"end it as {status!r}")
        conn.execute(
            "UPDATE sessions SET status = ?, ended_at = ?, outcome_reason = ? WHERE id = ?",
            (status, stamp, reason, session.id),
        )
        return get_session(conn, session.id)


def get_protocol_parameters(
    conn: sqlite3.Connection, session_id: int
) -> dict[str, ProtocolParameter]:
    session = get_session(conn, session_id)
    rows = conn.execute(
        "SELECT name, value, unit FROM protocol_parameters WHERE session_id = ? ORDER BY name",
        (session.id,),
    ).fetchall()
    return {name: ProtocolParameter(name, value, unit) for name, value, unit in rows}


# ---------------------------------------------------------------- plans


def save_plan(conn: sqlite3.Connection, patient: int | str, kind: str, protocol: str,
              settings: Mapping[str, ParamValue], *, saved_at: datetime | None = None) -> Plan:
    """Save (or replace) the patient's plan for `protocol` on `kind`. The caller checks
    the settings against the protocol; here they must be plain values."""
    protocol = check_text(protocol, "protocol")
    kind = _choice(kind, "kind", DEVICE_KINDS)
    text = _json(dict(settings), "settings")
    stamp = _ts(saved_at, "saved_at")
    with transaction(conn):
        owner = get_patient(conn, patient)
        conn.execute(
            "INSERT INTO plans (patient_id, kind, protocol, settings, saved_at)"
            " VALUES (?, ?, ?, ?, ?) ON CONFLICT (patient_id, kind, protocol)"
            " DO UPDATE SET settings = excluded.settings, saved_at = excluded.saved_at",
            (owner.id, kind, protocol, text, stamp))
    plan = get_plan(conn, owner.id, kind, protocol)
    assert plan is not None
    return plan


def get_plan(conn: sqlite3.Connection, patient: int | str, kind: str, protocol: str
             ) -> Plan | None:
    owner = get_patient(conn, patient)
    row = conn.execute(
        "SELECT patient_id, kind, protocol, settings, saved_at FROM plans"
        " WHERE patient_id = ? AND kind = ? AND protocol = ?", (owner.id, kind, protocol)
    ).fetchone()
    return None if row is None else _plan_from_row(row)


def list_plans(conn: sqlite3.Connection, patient: int | str) -> list[Plan]:
    owner = get_patient(conn, patient)
    rows = conn.execute(
        "SELECT patient_id, kind, protocol, settings, saved_at FROM plans"
        " WHERE patient_id = ? ORDER BY kind, protocol", (owner.id,)).fetchall()
    return [_plan_from_row(row) for row in rows]


def _plan_from_row(row: tuple[Any, ...]) -> Plan:
    saved_at = _parse_ts(row[4])
    assert saved_at is not None
    return Plan(row[0], row[1], row[2], json.loads(row[3]), saved_at)


# ------------------------------------------------- owners and crash recovery


def recover_interrupted_sessions(
    conn: sqlite3.Connection, *, all_running: bool = False
) -> list[int]:
    """Mark 'running' sessions whose writing process is gone as 'aborted'; return their ids.

    Each gets an event of kind 'aborted' saying why and up to which tick its
    telemetry survived. `all_running` also aborts sessions of live processes:
    only for a server that knows it is the sole writer of this file.
    """
    me = current_owner()
    query = "SELECT id, owner, control_rate_hz FROM sessions WHERE status = 'running' ORDER BY id"

    def orphans() -> list[tuple[int, str | None, float]]:
        rows = conn.execute(query).fetchall()
        return [row for row in rows if all_running or not owner_alive(row[1])]

    # Look before taking the write lock: every open runs this, most find nothing.
    if not orphans():
        return []
    aborted = []
    with transaction(conn):
        for session_id, owner, rate in orphans():  # again, under the lock
            last_tick = conn.execute(
                "SELECT max(first_tick + n_samples - 1) FROM telemetry_chunks WHERE session_id = ?",
                (session_id,),
            ).fetchone()[0]
            who = f"by {owner}" if owner else "by an unknown process (written before schema v2)"
            kept = (
                "no telemetry was saved"
                if last_tick is None
                else f"telemetry kept up to tick {last_tick}"
            )
            if all_running:
                why = f"it was being written {who}; aborted on request of the new server"
            else:
                why = (
                    f"it was being written {who}, which is no longer running "
                    "(killed, crashed or power loss)"
                )
            message = (
                f"session {session_id} was still running when the store was opened by {me}; "
                f"{why}; {kept}"
            )
            details = {
                "reason": "writer_gone" if not all_running else "forced",
                "owner": owner,
                "recovered_by": me,
                "recovered_at": _ts(None, "recovered_at"),
                "last_tick": last_tick,
            }
            conn.execute("UPDATE sessions SET status = 'aborted' WHERE id = ?", (session_id,))
            conn.execute(
                "INSERT INTO events (session_id, tick, time_s, kind, message, details)"
                " VALUES (?, ?, ?, 'aborted', ?, ?)",
                (
                    session_id,
                    last_tick,
                    None if last_tick is None else last_tick / rate,
                    message,
                    _json(details, "details"),
                ),
            )
            aborted.append(session_id)
    return aborted


# ------------------------------------------------- parameter changes, events


def record_parameter_change(
    conn: sqlite3.Connection,
    session_id: int,
    tick: int,
    time_s: float,
    name: str,
    old: ParamValue | None,
    new: ParamValue,
    changed_by: str,
    *,
    changed_at: datetime | None = None,
) -> ParameterChange:
    """Log a parameter change during a running session (who, when, old -> new)."""
    tick = check_integer(tick, "tick")
    time_s = check_number(time_s, "time_s")
    name = check_text(name, "parameter name")
    old = _param_value(old, "old value", allow_none=True)
    new = _param_value(new, "new value")
    changed_by = check_text(changed_by, "changed_by")
    stamp = _ts(changed_at, "changed_at")
    with transaction(conn):
        session = running_session(conn, session_id, "record a parameter change")
        cur = conn.execute(
            "INSERT INTO parameter_changes (session_id, tick, time_s, name, old_value, new_value,"
            " changed_by, changed_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (session.id, tick, time_s, name, old, new, changed_by, stamp),
        )
        return ParameterChange(
            int(cur.lastrowid),
            session.id,
            tick,
            time_s,
            name,
            old,
            new,
            changed_by,
            _parse_ts(stamp),
        )


def list_parameter_changes(conn: sqlite3.Connection, session_id: int) -> list[ParameterChange]:
    """The session's parameter changes in tick order (ties in recording order)."""
    session = get_session(conn, session_id)
    rows = conn.execute(
        "SELECT id, session_id, tick, time_s, name, old_value, new_value, changed_by, changed_at"
        " FROM parameter_changes WHERE session_id = ? ORDER BY tick, id",
        (session.id,),
    ).fetchall()
    return [ParameterChange(*row[:8], changed_at=_parse_ts(row[8])) for row in rows]


def parameters_at(conn: sqlite3.Connection, session_id: int, tick: int) -> dict[str, ParamValue]:
    """Parameter values in force at `tick`: initial protocol parameters plus changes <= tick."""
    values: dict[str, ParamValue] = {
        name: param.value for name, param in get_protocol_parameters(conn, session_id).items()
    }
    for change in list_parameter_changes(conn, session_id):
        if change.tick > tick:
            break
        values[change.name] = change.new_value
    return values


def record_event(
    conn: sqlite3.Connection,
    session_id: int,
    tick: int | None,
    time_s: float | None,
    kind: str,
    message: str,
    details: Mapping[str, Any] | None = None,
) -> Event:
    """Log an event (phase change, safety stop, note...). Allowed in any session state."""
    tick = None if tick is None else check_integer(tick, "tick")
    time_s = None if time_s is None else check_number(time_s, "time_s")
    kind = check_text(kind, "event kind")
    message = check_text(message, "event message", allow_empty=True)
    text = _json(details, "details")
    with transaction(conn):
        session = get_session(conn, session_id)
        cur = conn.execute(
            "INSERT INTO events (session_id, tick, time_s, kind, message, details)"
            " VALUES (?, ?, ?, ?, ?, ?)",
            (session.id, tick, time_s, kind, message, text),
        )
        return Event(int(cur.lastrowid), session.id, tick, time_s, kind, message, json.loads(text))


def list_events(
    conn: sqlite3.Connection, session_id: int, *, kind: str | None = None
) -> list[Event]:
    """Events in tick order; events without a tick (session-level notes) come first."""
    session = get_session(conn, session_id)
    sql = "SELECT id, session_id, tick, time_s, kind, message, details FROM events"
    sql += " WHERE session_id = ?" + (" AND kind = ?" if kind is not None else "")
    args = (session.id,) if kind is None else (session.id, kind)
    rows = conn.execute(sql + " ORDER BY tick, id", args).fetchall()
    return [Event(*row[:6], details=json.loads(row[6])) for row in rows]


# ---------------------------------------------------------------- metrics


def record_metrics(
    conn: sqlite3.Connection,
    session_id: int,
    metrics: Mapping[str, float | tuple[float, str]],
    *,
    repetition: int | None = None,
) -> list[Metric]:
    """Store metrics (name -> value or (value, unit)) of a session or one repetition of it.

    A metric already stored for the same (session, repetition, name) is
    replaced, so recomputing a session's metrics is idempotent.
    """
    if repetition is not None:
        repetition = check_integer(repetition, "repetition", minimum=0)
    rows = []
    for name, spec in metrics.items():
        name = check_text(name, "metric name")
        value, unit = spec if isinstance(spec, tuple) else (spec, "")
        value = check_number(value, f"metric {name!r}")
        rows.append((name, value, check_text(unit, f"unit of {name!r}", allow_empty=True)))
    with transaction(conn):
        session = get_session(conn, session_id)
        conn.executemany(
            "INSERT INTO metrics (session_id, repetition, name, value, unit) VALUES (?, ?, ?, ?, ?)"
            " ON CONFLICT (session_id, ifnull(repetition, -1), name)"
            " DO UPDATE SET value = excluded.value, unit = excluded.unit",
            [(session.id, repetition, *row) for row in rows],
        )
    return [Metric(session.id, repetition, *row) for row in rows]


def record_metric(
    conn: sqlite3.Connection,
    session_id: int,
    name: str,
    value: float,
    unit: str = "",
    *,
    repetition: int | None = None,
) -> Metric:
    return record_metrics(conn, session_id, {name: (value, unit)}, repetition=repetition)[0]


def list_metrics(
    conn: sqlite3.Connection, session_id: int, *, whole_session_only: bool = False
) -> list[Metric]:
    """Metrics of a session: whole-session ones first, then by repetition; by name within."""
    session = get_session(conn, session_id)
    sql = "SELECT session_id, repetition, name, value, unit FROM metrics WHERE session_id = ?"
    if whole_session_only:
        sql += " AND repetition IS NULL"
    rows = conn.execute(sql + " ORDER BY repetition IS NOT NULL, repetition, name", (session.id,))
    return [Metric(*row) for row in rows.fetchall()]


# ---------------------------------------------------------------- telemetry


@dataclass(frozen=True)
class DeviceCommand:
    tick: int
    command: str  # the device method: set_setpoint, set_assist_gain, ...
    arguments: list[Any]  # its positional arguments (JSON: numbers, lists, strings)


# one encoder for every command: json.dumps with an option builds a new one per call
_COMMAND_JSON = json.JSONEncoder(allow_nan=False).encode


def record_device_commands(conn: sqlite3.Connection, session_id: int,
                           commands: Sequence[DeviceCommand]) -> None:
    """Append commands as applied by the device (tick from its ack)."""
    if not commands:
        return
    rows = [(session_id, check_integer(c.tick, "tick", minimum=0), check_text(c.command, "command"),
             _COMMAND_JSON(c.arguments)) for c in commands]
    with transaction(conn):
        running_session(conn, session_id, "record device commands for")
        conn.executemany(
            "INSERT INTO device_commands (session_id, tick, command, arguments) "
            "VALUES (?, ?, ?, ?)", rows)


def list_device_commands(conn: sqlite3.Connection, session_id: int) -> list[DeviceCommand]:
    get_session(conn, session_id)
    rows = conn.execute(
        "SELECT tick, command, arguments FROM device_commands WHERE session_id = ? "
        "ORDER BY tick, id", (session_id,)).fetchall()
    return [DeviceCommand(t, c, json.loads(a)) for t, c, a in rows]
