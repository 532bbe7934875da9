"""The SQLite patient-history store: schema, migrations, telemetry, durability, history, export.

Real SQLite files in tmp_path throughout; the durability test SIGKILLs a real
child process (tests/store_child.py) in the middle of a session.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from sessions import export, store
from sessions.history import patient_history
from sessions.migrations import LATEST_VERSION, MIGRATIONS, Migration
from sessions.process_identity import current_owner, owner_alive
from sessions.store import StoreError
from sessions.telemetry import TelemetryWriter, read_telemetry

sys.path.insert(0, str(Path(__file__).parent))
import store_child  # noqa: E402  (shared signal generator of the child process)

REPO = Path(__file__).resolve().parents[1]
CHILD = Path(__file__).with_name("store_child.py")
T0 = datetime(2025, 1, 6, 8, 30, tzinfo=UTC)


@pytest.fixture
def conn(tmp_path: Path) -> sqlite3.Connection:
    connection = store.open_store(tmp_path / "store.db")
    yield connection
    connection.close()


def _patient(conn: sqlite3.Connection, code: str = "P-001", **overrides) -> store.Patient:
    fields = {"body_mass_kg": 72.0, "height_m": 1.74, "sex": "female", "affected_side": "left"}
    fields.update(overrides)
    return store.add_patient(conn, code, **fields)


def _session(
    conn: sqlite3.Connection,
    patient: int | str = "P-001",
    *,
    rate: float = 100.0,
    protocol: str = "isometric",
    started_at: datetime = T0,
) -> store.Session:
    if not store.list_devices(conn):
        store.register_device(conn, "knee-1", "knee_ankle", simulated=True, description={"v": 1})
    return store.start_session(
        conn,
        patient,
        "knee-1",
        protocol,
        seed=7,
        control_rate_hz=rate,
        model={"fmu": "knee_ankle", "k_g": 0.8},
        parameters={"gain": (0.5, "1"), "rom_max": (1.2, "rad"), "mode": "assist"},
        started_at=started_at,
    )


def _count(conn: sqlite3.Connection, table: str) -> int:
    return conn.execute(f"SELECT count(*) FROM {table}").fetchone()[0]


def _bits(values: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(values, dtype=np.float64).view(np.uint64)


# ---------------------------------------------------------------- opening, pragmas


def test_open_sets_wal_foreign_keys_full_sync_and_latest_version(tmp_path: Path) -> None:
    conn = store.open_store(tmp_path / "new.db")
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1
    assert conn.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    assert store.schema_version(conn) == LATEST_VERSION == len(MIGRATIONS)
    # Foreign keys are enforced, not just declared.
    with pytest.raises(sqlite3.IntegrityError):
        conn.execute(
            "INSERT INTO sessions (patient_id, device_id, protocol, seed, status, started_at,"
            " control_rate_hz) VALUES (99, 'nope', 'x', 0, 'running', 't', 100)"
        )
    conn.close()


def test_transaction_is_all_or_nothing_and_nests(conn: sqlite3.Connection) -> None:
    with pytest.raises(RuntimeError):
        with store.transaction(conn):
            _patient(conn, "A")
            raise RuntimeError("boom")
    assert _count(conn, "patients") == 0
    with store.transaction(conn):
        _patient(conn, "B")
        with pytest.raises(RuntimeError):
            with store.transaction(conn):
                _patient(conn, "C")
                raise RuntimeError("inner only")
    assert [p.code for p in store.list_patients(conn)] == ["B"]
    assert not conn.in_transaction


# ---------------------------------------------------------------- patients


def test_patient_round_trip_by_id_and_code(conn: sqlite3.Connection) -> None:
    p = _patient(conn, "  P-001 ", display_name="Ann", notes="post-stroke", created_at=T0)
    assert p.code == "P-001"  # surrounding blanks are not part of a code
    assert store.get_patient(conn, p.id) == p == store.get_patient(conn, "P-001")
    assert (p.body_mass_kg, p.height_m, p.sex, p.affected_side) == (72.0, 1.74, "female", "left")
    assert p.created_at == T0 and p.created_at.tzinfo is not None
    changed = store.update_patient(conn, "P-001", body_mass_kg=70.5, notes="",
                                   changed_by="test")
    assert (changed.body_mass_kg, changed.notes, changed.code) == (70.5, "", "P-001")
    assert store.get_patient(conn, p.id).body_mass_kg == 70.5


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("code", ""),
        ("code", "   "),
        ("body_mass_kg", 19.9),
        ("body_mass_kg", 300.1),
        ("body_mass_kg", float("nan")),
        ("body_mass_kg", True),
        ("body_mass_kg", "70"),
        ("height_m", 0.49),
        ("height_m", 2.51),
        ("sex", "other"),
        ("sex", None),
        ("affected_side", "both"),
        ("display_name", 5),
    ],
)
def test_bad_patient_field_is_named_and_nothing_is_written(
    conn: sqlite3.Connection, field: str, value: object
) -> None:
    fields = {"body_mass_kg": 72.0, "height_m": 1.74, "sex": "female", "affected_side": "left"}
    code = "P-9"
    if field == "code":
        code = value
    else:
        fields[field] = value
    with pytest.raises(StoreError, match=field):
        store.add_patient(conn, code, **fields)
    assert _count(conn, "patients") == 0


def test_patient_bounds_are_inclusive(conn: sqlite3.Connection) -> None:
    low = _patient(conn, "LOW", body_mass_kg=20, height_m=0.5)
    high = _patient(conn, "HIGH", body_mass_kg=300, height_m=2.5, affected_side="none")
    assert (low.body_mass_kg, high.height_m) == (20.0, 2.5)


def test_duplicate_code_unknown_ids_and_bad_update(conn: sqlite3.Connection) -> None:
    p = _patient(conn)
    _patient(conn, "P-002")
    with pytest.raises(StoreError, match="P-001.*already exists"):
        _patient(conn)
    with pytest.raises(StoreError, match="unknown patient id 4242"):
        store.get_patient(conn, 4242)
    with pytest.raises(StoreError, match="unknown patient code 'NOPE'"):
        store.get_patient(conn, "NOPE")
    assert issubclass(StoreError, ValueError)
    with pytest.raises(StoreError, match="height_m"):
        store.update_patient(conn, p.id, height_m=3.0, body_mass_kg=60, changed_by="test")
    with pytest.raises(StoreError, match="P-002.*already exists"):
        store.update_patient(conn, p.id, code="P-002", changed_by="test")
    with pytest.raises(StoreError, match="unknown patient field 'age'"):
        store.update_patient(conn, p.id, age=40, changed_by="test")
    assert store.get_patient(conn, p.id) == p  # none of the failed updates landed


def test_patient_edits_and_archiving_are_audited_and_keep_the_sessions(
        conn: sqlite3.Connection) -> None:
    p = _patient(conn, display_name="Ann")
    store.register_device(conn, "el-1", "elbow", simulated=True)
    session = store.start_session(conn, p.id, "el-1", "elbow_assist", seed=1,
                                  control_rate_hz=1000.0)
    store.end_session(conn, session.id, "completed")
    t1, t2 = T0 + timedelta(days=1), T0 + timedelta(days=2)
    store.update_patient(conn, p.id, height_m=1.68, body_mass_kg=72.0, display_name="Ann B",
                         changed_by="therapist A", changed_at=t1)  # the mass is unchanged
    archived = store.archive_patient(conn, p.id, changed_by="therapist B", changed_at=t2)
    assert archived.archived and archived.archived_at == t2
    assert store.archive_patient(conn, p.id, changed_by="therapist B") == archived  # no-op
    changes = [(c.field, c.old_value, c.new_value, c.changed_by, c.changed_at)
               for c in store.list_patient_changes(conn, p.id)]
    assert changes == [("height_m", "1.74", "1.68", "therapist A", t1),
                       ("display_name", "Ann", "Ann B", "therapist A", t1),
                       ("archived", "no", "yes", "therapist B", t2)]
    # the archived patient's sessions stay; no new one starts until they are restored
    assert [s.id for s in store.list_sessions(conn, patient=p.code)] == [session.id]
    with pytest.raises(StoreError, match="P-001 is archived"):
        store.start_session(conn, p.id, "el-1", "elbow_assist", seed=2, control_rate_hz=1e3)
    restored = store.archive_patient(conn, p.id, changed_by="therapist A", archived=False)
    assert not restored.archived
    assert store.list_patient_changes(conn, p.id)[-1].new_value == "no"
    with pytest.raises(StoreError, match="changed_by"):
        store.update_patient(conn, p.id, notes="x", changed_by="")


# ---------------------------------------------------------------- devices, sessions


def test_devices_register_update_and_refuse_kind_change(conn: sqlite3.Connection) -> None:
    d = store.register_device(conn, "elbow-7", "elbow", simulated=False, description={"fw": "1"})
    assert d == store.Device("elbow-7", "elbow", False, {"fw": "1"})
    again = store.register_device(
        conn, "elbow-7", "elbow", simulated=False, description={"fw": "2"}
    )
    assert again.description == {"fw": "2"} and len(store.list_devices(conn)) == 1
    with pytest.raises(StoreError, match="elbow-7.*registered as 'elbow'"):
        store.register_device(conn, "elbow-7", "sit_to_stand", simulated=False)
    with pytest.raises(StoreError, match="kind"):
        store.register_device(conn, "x", "hip", simulated=True)
    with pytest.raises(StoreError, match="description"):
        store.register_device(conn, "x", "elbow", simulated=True, description={"f": object()})
    with pytest.raises(StoreError, match="unknown device id 'ghost'"):
        store.get_device(conn, "ghost")


def test_session_lifecycle_and_protocol_parameters(conn: sqlite3.Connection) -> None:
    _patient(conn)
    s = _session(conn)
    assert (s.status, s.ended_at, s.seed, s.control_rate_hz) == ("running", None, 7, 100.0)
    assert s.model == {"fmu": "knee_ankle", "k_g": 0.8}
    assert s.owner == current_owner()
    params = store.get_protocol_parameters(conn, s.id)
    assert params["gain"] == store.ProtocolParameter("gain", 0.5, "1")
    assert params["mode"].value == "assist"
    done = store.end_session(conn, s.id, "stopped", ended_at=T0 + timedelta(minutes=3))
    assert (done.status, done.ended_at) == ("stopped", T0 + timedelta(minutes=3))
    with pytest.raises(StoreError, match=f"session {s.id} is 'stopped'"):
        store.end_session(conn, s.id)
    with pytest.raises(StoreError, match="status"):
        store.end_session(conn, s.id, "running")
    with pytest.raises(StoreError, match="unknown session id 999"):
        store.get_session(conn, 999)
    assert [x.id for x in store.list_sessions(conn, patient="P-001")] == [s.id]
    assert store.list_sessions(conn, statuses=("completed",)) == []


def test_failed_session_start_writes_nothing(conn: sqlite3.Connection) -> None:
    _patient(conn)
    store.register_device(conn, "knee-1", "knee_ankle", simulated=True)
    bad_calls = [
        ({"patient": 77}, "unknown patient id 77"),
        ({"device_id": "ghost"}, "unknown device id 'ghost'"),
        ({"parameters": {"gain": float("nan")}}, "'gain'"),
        ({"seed": -1}, "seed"),
        ({"control_rate_hz": 0.0}, "control_rate_hz"),
        ({"started_at": datetime(2025, 1, 1)}, "timezone-aware"),
        ({"model": {"x": float("inf")}}, "model"),
    ]
    for overrides, message in bad_calls:
        args = {"patient": "P-001", "device_id": "knee-1", "protocol": "isotonic"}
        args.update({k: v for k, v in overrides.items() if k in args})
        kwargs = {"seed": 1, "control_rate_hz": 100.0, "parameters": {"gain": 0.5}}
        kwargs.update({k: v for k, v in overrides.items() if k not in args})
        with pytest.raises(StoreError, match=message):
            store.start_session(
                conn, args["patient"], args["device_id"], args["protocol"], **kwargs
            )
    assert _count(conn, "sessions") == 0 and _count(conn, "protocol_parameters") == 0


def test_parameter_changes_and_parameters_at_tick(conn: sqlite3.Connection) -> None:
    _patient(conn)
    s = _session(conn)
    store.record_parameter_change(conn, s.id, 300, 3.0, "gain", 0.5, 0.7, "dr-b")
    change = store.record_parameter_change(
        conn, s.id, 100, 1.0, "gain", 0.5, 0.6, "dr-a", changed_at=T0 + timedelta(seconds=1)
    )
    store.record_parameter_change(conn, s.id, 200, 2.0, "assist_side", None, "left", "dr-a")
    logged = store.list_parameter_changes(conn, s.id)
    assert [(c.tick, c.new_value, c.changed_by) for c in logged] == [
        (100, 0.6, "dr-a"),
        (200, "left", "dr-a"),
        (300, 0.7, "dr-b"),
    ]
    assert logged[0] == change and logged[0].changed_at == T0 + timedelta(seconds=1)
    assert logged[1].old_value is None
    assert store.parameters_at(conn, s.id, 99)["gain"] == 0.5
    at_250 = store.parameters_at(conn, s.id, 250)
    assert (at_250["gain"], at_250["assist_side"], at_250["rom_max"]) == (0.6, "left", 1.2)
    with pytest.raises(StoreError, match="new value"):
        store.record_parameter_change(conn, s.id, 400, 4.0, "gain", 0.7, float("nan"), "dr-a")
    with pytest.raises(StoreError, match="changed_by"):
        store.record_parameter_change(conn, s.id, 400, 4.0, "gain", 0.7, 0.8, "")
    store.end_session(conn, s.id)
    with pytest.raises(StoreError, match="record a parameter change.*'completed'"):
        store.record_parameter_change(conn, s.id, 500, 5.0, "gain", 0.7, 0.8, "dr-a")
    with pytest.raises(StoreError, match="unknown session id 31"):
        store.record_parameter_change(conn, 31, 0, 0.0, "gain", 0.7, 0.8, "dr-a")
    assert len(store.list_parameter_changes(conn, s.id)) == 3


def test_events_and_metrics(conn: sqlite3.Connection) -> None:
    _patient(conn)
    s = _session(conn)
    store.record_event(conn, s.id, 50, 0.5, "phase", "extension", {"rep": 1})
    store.record_event(conn, s.id, 10, 0.1, "safety", "torque limit", {"tau": 41.5})
    store.record_event(conn, s.id, None, None, "note", "patient tired")
    assert [e.kind for e in store.list_events(conn, s.id)] == ["note", "safety", "phase"]
    (safety,) = store.list_events(conn, s.id, kind="safety")
    assert (safety.tick, safety.details) == (10, {"tau": 41.5})
    with pytest.raises(StoreError, match="details"):
        store.record_event(conn, s.id, 1, 0.0, "phase", "x", {"bad": float("nan")})
    with pytest.raises(StoreError, match="unknown session id 5"):
        store.record_event(conn, 5, 1, 0.0, "phase", "x")

    store.record_metrics(conn, s.id, {"peak_torque": (30.0, "N m"), "reps": 10})
    store.record_metrics(conn, s.id, {"peak_torque": (28.0, "N m")}, repetition=0)
    store.record_metric(conn, s.id, "peak_torque", 31.5, "N m")  # recomputed: replaces
    metrics = store.list_metrics(conn, s.id)
    assert [(m.repetition, m.name, m.value) for m in metrics] == [
        (None, "peak_torque", 31.5),
        (None, "reps", 10.0),
        (0, "peak_torque", 28.0),
    ]
    assert len(store.list_metrics(conn, s.id, whole_session_only=True)) == 2
    with pytest.raises(StoreError, match="metric 'rom'"):
        store.record_metrics(conn, s.id, {"ok": 1.0, "rom": float("nan")})
    with pytest.raises(StoreError, match="repetition"):
        store.record_metric(conn, s.id, "x", 1.0, repetition=-1)
    assert _count(conn, "metrics") == 3  # the half-good batch left nothing behind


# ---------------------------------------------------------------- telemetry


def test_telemetry_round_trip_is_bit_identical(conn: sqlite3.Connection) -> None:
    _patient(conn)
    s = _session(conn, rate=100.0)
    data = store_child.signal(np.arange(1000), salt=3)
    data[7] = [np.finfo(float).max, -np.inf, np.inf, -0.0, np.finfo(float).tiny]
    with TelemetryWriter(conn, s.id, store_child.CHANNELS) as writer:
        for tick in range(400):  # sample by sample ...
            writer.append(tick, data[tick])
        writer.append_block(400, data[400:1000])  # ... and as a block
    telemetry = read_telemetry(conn, s.id)
    assert len(telemetry) == 1000
    np.testing.assert_array_equal(telemetry.ticks, np.arange(1000))
    np.testing.assert_array_equal(telemetry.time_s, np.arange(1000) / 100.0)
    assert list(telemetry.channels) == list(store_child.CHANNELS)
    for i, name in enumerate(store_child.CHANNELS):
        assert telemetry.channels[name].dtype == np.float64
        np.testing.assert_array_equal(_bits(telemetry.channels[name]), _bits(data[:, i]))
    assert _bits(telemetry.channels["marker"])[5] == 0x7FF8_0000_0000_BEEF  # NaN payload kept


def test_chunks_are_one_second_channel_major_and_split_at_gaps(conn: sqlite3.Connection) -> None:
    _patient(conn)
    s = _session(conn, rate=100.0)
    writer = TelemetryWriter(conn, s.id, ["a", "b"])
    assert writer.chunk_samples == 100
    flushed = [writer.append(t, {"a": t, "b": -t}) for t in range(250)]
    # A chunk commits on the append that fills one second, never later.
    assert [t for t, f in enumerate(flushed) if f] == [99, 199]
    assert writer.buffered_samples == 50 and _count(conn, "telemetry_chunks") == 2
    writer.append(260, [1.0, 2.0])  # gap: the 50 buffered samples go out as their own chunk
    writer.append_block([261, 262, 300], np.array([[3.0, 4.0], [5.0, 6.0], [7.0, 8.0]]))
    writer.close()
    rows = conn.execute(
        "SELECT chunk_index, first_tick, n_samples, channels, data FROM telemetry_chunks"
        " WHERE session_id = ? ORDER BY chunk_index",
        (s.id,),
    ).fetchall()
    assert [r[:3] for r in rows] == [
        (0, 0, 100),
        (1, 100, 100),
        (2, 200, 50),
        (3, 260, 3),
        (4, 300, 1),
    ]
    assert all(json.loads(r[3]) == ["a", "b"] for r in rows)
    # Documented layout: little-endian float64, channel-major.
    first = np.frombuffer(rows[0][4], dtype="<f8").reshape(2, 100)
    np.testing.assert_array_equal(first[0], np.arange(100.0))
    np.testing.assert_array_equal(first[1], -np.arange(100.0))
    assert rows[3][4] == np.array([[1.0, 3.0, 5.0], [2.0, 4.0, 6.0]], "<f8").tobytes()
    telemetry = read_telemetry(conn, s.id)
    expected_ticks = [*range(250), 260, 261, 262, 300]
    np.testing.assert_array_equal(telemetry.ticks, expected_ticks)
    np.testing.assert_array_equal(telemetry.channels["b"][-4:], [2.0, 4.0, 6.0, 8.0])


def test_block_append_crosses_chunk_boundaries(conn: sqlite3.Connection) -> None:
    _patient(conn)
    s = _session(conn, rate=50.0)
    data = np.random.default_rng(5).standard_normal((333, 3))
    with TelemetryWriter(conn, s.id, ["x", "y", "z"]) as writer:
        writer.append(0, data[0])
        assert writer.append_block(1, {"x": data[1:, 0], "y": data[1:, 1], "z": data[1:, 2]}) == 6
        assert writer.buffered_samples == 333 - 6 * 50
    telemetry = read_telemetry(conn, s.id)
    np.testing.assert_array_equal(np.stack(list(telemetry.channels.values()), 1), data)
    sizes = conn.execute("SELECT n_samples FROM telemetry_chunks ORDER BY chunk_index").fetchall()
    assert [n for (n,) in sizes] == [50] * 6 + [33]


def test_telemetry_bad_input(conn: sqlite3.Connection) -> None:
    _patient(conn)
    s = _session(conn)
    with pytest.raises(StoreError, match="reserved"):
        TelemetryWriter(conn, s.id, ["tick", "q"])
    with pytest.raises(StoreError, match="duplicate"):
        TelemetryWriter(conn, s.id, ["q", "q"])
    with pytest.raises(StoreError, match="max_chunk_s"):
        TelemetryWriter(conn, s.id, ["q"], max_chunk_s=2.0)
    writer = TelemetryWriter(conn, s.id, ["q", "qd"])
    writer.append(5, [0.0, 1.0])
    with pytest.raises(StoreError, match="tick 5 does not follow tick 5"):
        writer.append(5, [0.0, 1.0])
    with pytest.raises(StoreError, match="shape"):
        writer.append(6, [0.0])
    with pytest.raises(StoreError, match="lacks channel 'qd'"):
        writer.append(6, {"q": 1.0})
    with pytest.raises(StoreError, match="strictly increase"):
        writer.append_block([7, 9, 8], np.zeros((3, 2)))
    with pytest.raises(StoreError, match="shape"):
        writer.append_block(7, np.zeros((3, 3)))
    writer.close()
    assert len(read_telemetry(conn, s.id)) == 1
    store.end_session(conn, s.id)
    with pytest.raises(StoreError, match="write telemetry.*'completed'"):
        TelemetryWriter(conn, s.id, ["q"])
    with pytest.raises(StoreError, match="unknown session id 404"):
        read_telemetry(conn, 404)
    empty = _session(conn)
    assert len(read_telemetry(conn, empty.id)) == 0


def test_writer_recreated_mid_session_continues(conn: sqlite3.Connection) -> None:
    _patient(conn)
    s = _session(conn)
    with TelemetryWriter(conn, s.id, ["q"]) as writer:
        writer.append_block(0, np.ones((30, 1)))
    with pytest.raises(StoreError, match=r"already has telemetry with channels \['q'\]"):
        TelemetryWriter(conn, s.id, ["q", "qd"])
    with TelemetryWriter(conn, s.id, ["q"]) as writer:
        assert writer.last_tick == 29
        with pytest.raises(StoreError, match="does not follow"):
            writer.append(10, [0.0])
        writer.append(30, [2.0])
    telemetry = read_telemetry(conn, s.id)
    np.testing.assert_array_equal(telemetry.ticks, np.arange(31))
    assert telemetry.channels["q"][-1] == 2.0


def test_failed_commit_keeps_samples_for_the_next_one(tmp_path: Path) -> None:
    db = tmp_path / "busy.db"
    conn = store.open_store(db, timeout_s=0.05)
    _patient(conn)
    s = _session(conn, rate=10.0)
    writer = TelemetryWriter(conn, s.id, ["q"])
    locker = sqlite3.connect(db, isolation_level=None)
    locker.execute("BEGIN IMMEDIATE")  # another writer holds the lock too long
    for tick in range(9):
        writer.append(tick, [float(tick)])
    with pytest.raises(sqlite3.OperationalError, match="locked"):
        writer.append(9, [9.0])  # fills the chunk; its commit times out
    with pytest.raises(sqlite3.OperationalError, match="locked"):
        writer.append_block(10, np.array([[10.0], [11.0]]))
    locker.execute("ROLLBACK")
    locker.close()
    assert writer.append(10, [10.0])  # commits the full chunk left over, then buffers tick 10
    writer.close()
    telemetry = read_telemetry(conn, s.id)
    np.testing.assert_array_equal(telemetry.channels["q"], np.arange(11.0))
    assert not conn.in_transaction
    conn.close()


# ---------------------------------------------------------------- crash recovery


def _dump_session(conn: sqlite3.Connection, session_id: int) -> dict[str, list[tuple]]:
    """Every stored row of a session, raw (blobs as bytes), for byte-level comparison."""
    dump = {
        "sessions": conn.execute("SELECT * FROM sessions WHERE id = ?", (session_id,)).fetchall()
    }
    for table in (
        "protocol_parameters",
        "parameter_changes",
        "events",
        "metrics",
        "telemetry_chunks",
    ):
        dump[table] = conn.execute(
            f"SELECT * FROM {table} WHERE session_id = ? ORDER BY rowid", (session_id,)
        ).fetchall()
    return dump


@pytest.mark.parametrize(
    ("kill_after_flushes", "then_ticks", "pace"),
    # Unpaced, the kill lands wherever the child is, mostly inside a commit;
    # paced, it lands a chosen number of ticks after a commit: 950, deep into
    # the buffer; 1500, where a writer buffering over 1 s would lose over 1 s.
    [(1, 0, 0), (4, 0, 0), (2, 1500, 20000), (3, 950, 20000)],
)
def test_sigkill_mid_session_leaves_a_clean_store(
    tmp_path: Path, kill_after_flushes: int, then_ticks: int, pace: float
) -> None:
    db = tmp_path / "killed.db"
    rate, completed_samples = 1000.0, 2345
    proc = subprocess.Popen(
        [sys.executable, str(CHILD), str(db), str(rate), str(completed_samples), str(pace)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=REPO,
    )
    lines: list[str] = []
    try:
        done_id = live_id = None
        snapshot = None
        flushes, kill_at = 0, None
        for raw in iter(proc.stdout.readline, b""):
            line = raw.decode().strip()
            lines.append(line)
            word, value = line.split()
            if word == "completed":
                done_id = int(value)
                reader = sqlite3.connect(db)  # a concurrent reader while the child writes
                snapshot = _dump_session(reader, done_id)
                reader.close()
            elif word == "running":
                live_id = int(value)
                # Another process opening the store must not abort a live session.
                other = store.open_store(db)
                assert store.get_session(other, live_id).status == "running"
                other.close()
            elif word == "f":
                flushes += 1
                if flushes == kill_after_flushes:
                    kill_at = int(value) + then_ticks
            elif word == "a" and kill_at is not None and int(value) >= kill_at:
                os.kill(proc.pid, signal.SIGKILL)
                break
        else:
            pytest.fail(f"child ended early: {proc.stderr.read().decode()[-2000:]}")
        proc.wait(timeout=10)
        # Whatever the child wrote before dying is still in the pipe.
        lines += proc.stdout.read().decode().split()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    tokens = " ".join(lines).split()
    words = list(zip(tokens[::2], tokens[1::2], strict=True))
    last_append = max(int(v) for w, v in words if w == "a")
    last_commit = max(int(v) for w, v in words if w == "f")
    param_ticks = [int(v) for w, v in words if w == "p"]

    raw = sqlite3.connect(db)
    assert raw.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
    assert raw.execute("SELECT status FROM sessions WHERE id = ?", (live_id,)).fetchone() == (
        "running",
    )
    raw.close()

    conn = store.open_store(db)
    try:
        assert conn.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        # The completed session is untouched, byte for byte, and equal to what was written.
        assert store.get_session(conn, done_id).status == "completed"
        assert _dump_session(conn, done_id) == snapshot
        done = read_telemetry(conn, done_id)
        expected = store_child.signal(np.arange(completed_samples), salt=1)
        np.testing.assert_array_equal(done.ticks, np.arange(completed_samples))
        for i, name in enumerate(store_child.CHANNELS):
            np.testing.assert_array_equal(_bits(done.channels[name]), _bits(expected[:, i]))

        # The interrupted session is aborted, with an event saying why.
        live = store.get_session(conn, live_id)
        assert (live.status, live.ended_at) == ("aborted", None)
        telemetry = read_telemetry(conn, live_id)
        stored = len(telemetry)
        (event,) = store.list_events(conn, live_id, kind="aborted")
        assert "no longer running" in event.message and event.details["last_tick"] == stored - 1
        assert event.details["owner"] == live.owner

        # Loss: less than one second of device time (the unflushed buffer).
        assert stored >= last_commit
        assert last_append + 1 - stored < rate
        assert stored <= last_append + 2  # at most the one append the kill interrupted
        np.testing.assert_array_equal(telemetry.ticks, np.arange(stored))
        expected = store_child.signal(np.arange(stored), salt=2)
        for i, name in enumerate(store_child.CHANNELS):
            np.testing.assert_array_equal(_bits(telemetry.channels[name]), _bits(expected[:, i]))
        logged = [c.tick for c in store.list_parameter_changes(conn, live_id)]
        assert set(param_ticks) <= set(logged)

        # Recovery happens once.
        assert store.recover_interrupted_sessions(conn) == []
    finally:
        conn.close()
    again = store.open_store(db)
    assert len(store.list_events(again, live_id, kind="aborted")) == 1
    again.close()


def test_recovery_spares_live_owners_and_aborts_dead_ones(tmp_path: Path) -> None:
    db = tmp_path / "owners.db"
    conn = store.open_store(db)
    _patient(conn)
    mine = _session(conn)
    orphan = _session(conn)
    with TelemetryWriter(conn, orphan.id, ["q"]) as writer:
        writer.append_block(0, np.zeros((42, 1)))
    # The identity of a process that has exited (and been reaped).
    child = subprocess.run(
        [sys.executable, "-c",
         "from sessions.process_identity import current_owner; print(current_owner())"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    )
    dead_owner = child.stdout.strip()
    assert owner_alive(current_owner()) and not owner_alive(dead_owner)
    assert not owner_alive(None) and not owner_alive("garbage")
    conn.execute("UPDATE sessions SET owner = ? WHERE id = ?", (dead_owner, orphan.id))
    conn.close()

    conn = store.open_store(db)
    assert store.get_session(conn, mine.id).status == "running"
    assert store.get_session(conn, orphan.id).status == "aborted"
    (event,) = store.list_events(conn, orphan.id)
    assert (event.kind, event.tick, event.time_s) == ("aborted", 41, 0.41)
    assert "telemetry kept up to tick 41" in event.message
    # A server that knows it is the only writer may abort everything still running.
    assert store.recover_interrupted_sessions(conn, all_running=True) == [mine.id]
    assert store.get_session(conn, mine.id).status == "aborted"
    assert store.list_events(conn, mine.id)[0].details["reason"] == "forced"
    conn.close()


# ---------------------------------------------------------------- migrations


def _raw_at_version(path: Path, version: int) -> sqlite3.Connection:
    conn = sqlite3.connect(path, isolation_level=None)
    conn.execute("PRAGMA foreign_keys = ON")
    assert store.migrate(conn, target=version) == version
    return conn


def _fill_old_database(conn: sqlite3.Connection, version: int, blob: bytes) -> None:
    """Rows as code of that schema version would have written them."""
    conn.execute(
        "INSERT INTO patients (id, code, display_name, body_mass_kg, height_m, sex,"
        " affected_side, notes, created_at) VALUES (1, 'OLD-1', NULL, 64.0, 1.6, 'female',"
        " 'right', 'from v1', '2024-05-01T10:00:00.000000+00:00')"
    )
    conn.execute("INSERT INTO devices VALUES ('sts-1', 'sit_to_stand', 1, '{\"m\": 2}')")
    for sid, status, day in ((1, "completed", 1), (2, "running", 8)):
        conn.execute(
            "INSERT INTO sessions (id, patient_id, device_id, protocol, seed, status, started_at,"
            " ended_at, control_rate_hz, model) VALUES (?, 1, 'sts-1', 'sit_to_stand', 3, ?, ?,"
            " NULL, 100.0, '{}')",
            (sid, status, f"2024-05-{day:02d}T10:00:00.000000+00:00"),
        )
    conn.execute("INSERT INTO protocol_parameters VALUES (1, 'gain', 0.25, '1')")
    conn.execute(
        "INSERT INTO parameter_changes (session_id, tick, time_s, name, old_value, new_value,"
        " changed_by, changed_at) VALUES (1, 5, 0.05, 'gain', 0.25, 0.3, 'dr-old',"
        " '2024-05-01T10:00:05.000000+00:00')"
    )
    conn.execute(
        "INSERT INTO events (session_id, tick, time_s, kind, message) VALUES (1, 1, 0.01,"
        " 'phase', 'rise')"
    )
    # Before v3, recomputing a metric appended a second row.
    for value in (10.0, 11.0) if version < 3 else (11.0,):
        conn.execute(
            "INSERT INTO metrics (session_id, repetition, name, value, unit)"
            " VALUES (1, NULL, 'sts_time', ?, 's')",
            (value,),
        )
    conn.execute(
        "INSERT INTO metrics (session_id, repetition, name, value) VALUES (1, 0, 'sts_time', 3)"
    )
    conn.execute('INSERT INTO telemetry_chunks VALUES (1, 0, 0, 4, \'["q", "tau"]\', ?)', (blob,))
    if version >= 2:
        conn.execute("UPDATE sessions SET owner = 'elsewhere/boot/1/1' WHERE id = 2")


@pytest.mark.parametrize("version", range(LATEST_VERSION))
def test_migrate_forward_from_every_earlier_version(tmp_path: Path, version: int) -> None:
    path = tmp_path / f"v{version}.db"
    data = np.array([[0.1, -0.0], [np.nan, 2.0], [1e-310, 3.0], [4.0, np.inf]])
    blob = np.ascontiguousarray(data.T, dtype="<f8").tobytes()
    old = _raw_at_version(path, version)
    assert old.execute("PRAGMA user_version").fetchone()[0] == version
    if version >= 1:
        _fill_old_database(old, version, blob)
    old.close()

    conn = store.open_store(path)
    assert store.schema_version(conn) == LATEST_VERSION
    assert conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    indexes = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'index'")}
    assert {"events_by_session", "parameter_changes_by_session", "metrics_unique",
            "device_commands_by_session", "patients_code_nocase"} <= indexes
    if version == 0:
        assert store.list_patients(conn) == []
        conn.close()
        return
    patient = store.get_patient(conn, "OLD-1")
    assert (patient.body_mass_kg, patient.affected_side, patient.notes) == (
        64.0,
        "right",
        "from v1",
    )
    assert store.get_device(conn, "sts-1").description == {"m": 2}
    assert store.get_protocol_parameters(conn, 1)["gain"].value == 0.25
    assert store.list_parameter_changes(conn, 1)[0].changed_by == "dr-old"
    assert store.list_events(conn, 1)[0].message == "rise"
    telemetry = read_telemetry(conn, 1)
    np.testing.assert_array_equal(telemetry.ticks, np.arange(4))
    np.testing.assert_array_equal(_bits(telemetry.channels["q"]), _bits(data[:, 0]))
    np.testing.assert_array_equal(_bits(telemetry.channels["tau"]), _bits(data[:, 1]))
    # v3 dedup kept the latest value of the duplicated whole-session metric.
    metrics = [(m.repetition, m.name, m.value) for m in store.list_metrics(conn, 1)]
    assert metrics == [(None, "sts_time", 11.0), (0, "sts_time", 3.0)]
    # The running session of the old file has no live owner (none recorded before v2).
    assert store.get_session(conn, 2).status == "aborted"
    assert store.get_session(conn, 1).status == "completed"
    # New-version features work on migrated data.
    store.record_metric(conn, 1, "sts_time", 9.5, "s")
    assert store.list_metrics(conn, 1, whole_session_only=True)[0].value == 9.5
    assert patient_history(conn, "OLD-1").trends["sts_time"].baseline == 9.5
    conn.close()


def test_failed_migration_step_leaves_last_whole_version(tmp_path: Path) -> None:
    def broken(conn: sqlite3.Connection) -> None:
        conn.execute("CREATE TABLE half_done (x)")
        raise RuntimeError("step 2 fails midway")

    steps = (MIGRATIONS[0], Migration(2, "broken", broken))
    conn = sqlite3.connect(tmp_path / "m.db", isolation_level=None)
    with pytest.raises(RuntimeError, match="midway"):
        store.migrate(conn, steps=steps)
    assert store.schema_version(conn) == 1
    tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    assert "patients" in tables and "half_done" not in tables
    with pytest.raises(StoreError, match="numbered"):
        store.migrate(conn, steps=(MIGRATIONS[1],))
    conn.close()


def test_database_newer_than_code_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "future.db"
    raw = sqlite3.connect(path)
    raw.execute(f"PRAGMA user_version = {LATEST_VERSION + 1}")
    raw.close()
    with pytest.raises(StoreError, match="newer"):
        store.open_store(path)


def test_v5_refuses_a_pair_of_codes_differing_only_in_case(tmp_path: Path) -> None:
    """Which of P1 and p1 is the other patient is not the program's to guess: the store
    stays at version 4, whole, and the message names both."""
    path = tmp_path / "pair.db"
    old = _raw_at_version(path, 4)
    for pid, code in ((1, "P1"), (2, "OTHER"), (3, "p1")):
        old.execute("INSERT INTO patients (id, code, body_mass_kg, height_m, sex, affected_side,"
                    " created_at) VALUES (?, ?, 70, 1.7, 'male', 'none', '2024-01-01')",
                    (pid, code))
    old.close()
    with pytest.raises(StoreError, match=r"version 5: patient codes 'P1' \(id 1\) and 'p1' "
                                         r"\(id 3\) differ only in case") as refused:
        store.open_store(path)
    assert str(path) in str(refused.value) and "UPDATE patients SET code" in str(refused.value)
    raw = sqlite3.connect(path)
    assert raw.execute("PRAGMA user_version").fetchone()[0] == 4
    assert raw.execute("SELECT count(*) FROM patients").fetchone()[0] == 3
    raw.execute("UPDATE patients SET code = 'p1-2' WHERE id = 3")  # what the message says
    raw.commit()
    raw.close()
    conn = store.open_store(path)
    assert store.schema_version(conn) == LATEST_VERSION
    conn.close()


# ---------------------------------------------------------------- patient identifiers


@pytest.mark.parametrize("code", [
    "", " ", "P 1", "P1\n", "P\x1b[31m1", "P\u202e1", "#3", "P1;", "Ünal",
    "x" * (store.CODE_MAX_LENGTH + 1), "x" * 10_000,
])
def test_codes_outside_the_character_set_are_refused(conn: sqlite3.Connection,
                                                      code: str) -> None:
    with pytest.raises(StoreError, match="patient code must be 1 to 32 of") as refused:
        _patient(conn, code)
    assert "\n" not in str(refused.value) and "\x1b" not in str(refused.value)
    assert len(str(refused.value)) < 200
    assert _count(conn, "patients") == 0


def test_codes_are_unique_and_found_without_regard_to_case(conn: sqlite3.Connection) -> None:
    first = _patient(conn, "P1")
    with pytest.raises(StoreError, match="'p1' already exists as 'P1'"):
        _patient(conn, "p1")
    other = _patient(conn, "x" * store.CODE_MAX_LENGTH)
    with pytest.raises(StoreError, match="already exists"):
        store.update_patient(conn, other.id, code="p1", changed_by="test")
    assert store.get_patient(conn, "p1") == first
    # its own code
    assert store.update_patient(conn, first.id, code="p1", changed_by="test").code == "p1"
    with pytest.raises(sqlite3.IntegrityError):  # the schema holds it, not only the Python
        conn.execute("INSERT INTO patients (code, body_mass_kg, height_m, sex, affected_side,"
                     " created_at) VALUES ('P1', 70, 1.7, 'male', 'none', 't')")
    assert _count(conn, "patients") == 2


def test_a_numeric_code_is_a_code(conn: sqlite3.Connection) -> None:
    demo = _patient(conn, "DEMO-01")
    coded_one = _patient(conn, "1")
    assert demo.id == 1 and coded_one.id == 2
    assert store.get_patient(conn, "1") == coded_one
    assert store.get_patient(conn, 1) == demo


@pytest.mark.parametrize("field, value", [
    ("display_name", "Ann\x1b]0;owned\x07"),
    ("display_name", "Ann\u202eenoj"),
    ("display_name", "Ann\nSmith"),
    ("display_name", "A" * 101),
    ("notes", "fine\x1b[2J"),
])
def test_names_and_notes_are_plain_text(conn: sqlite3.Connection, field: str,
                                        value: str) -> None:
    with pytest.raises(StoreError, match=field):
        _patient(conn, "P-1", **{field: value})
    assert _count(conn, "patients") == 0


def test_notes_keep_their_lines_and_printable_escapes_old_values() -> None:
    assert store.printable("P\x1b[31m1\u202e") == "P\\x1b[31m1\\u202e"
    assert store.printable("Ann Smith") == "Ann Smith"


# ---------------------------------------------------------------- history


def _history_fixture(conn: sqlite3.Connection) -> list[store.Session]:
    _patient(conn)
    days = [7, 0, 14, 2]  # recorded out of order on purpose
    torque = {0: 10.0, 2: 12.0, 7: 13.0, 14: 18.0}
    made = {}
    for day in days:
        s = _session(conn, started_at=T0 + timedelta(days=day))
        store.record_metrics(conn, s.id, {"peak_torque": (torque[day], "N m")})
        store.record_metrics(conn, s.id, {"peak_torque": (99.0, "N m")}, repetition=0)
        if day in (2, 14):
            store.record_metrics(conn, s.id, {"rom": (0.0 if day == 2 else 0.4, "rad")})
        store.end_session(conn, s.id)
        made[day] = s
    return [made[d] for d in sorted(made)]


def test_patient_history_trends(conn: sqlite3.Connection) -> None:
    sessions = _history_fixture(conn)
    history = patient_history(conn, "P-001")
    assert [s.session.id for s in history.sessions] == [s.id for s in sessions]
    assert history.sessions[0].metrics["peak_torque"].value == 10.0  # not the repetition's 99
    trend = history.trends["peak_torque"]
    assert [p.value for p in trend.points] == [10.0, 12.0, 13.0, 18.0]
    assert (trend.baseline, trend.latest, trend.change, trend.unit) == (10.0, 18.0, 8.0, "N m")
    assert trend.change_pct == pytest.approx(80.0)
    assert trend.slope_per_session == pytest.approx(2.5)  # worked by hand
    expected = np.polyfit([0.0, 2.0, 7.0, 14.0], [10.0, 12.0, 13.0, 18.0], 1)[0]
    assert trend.slope_per_day == pytest.approx(expected, rel=1e-12)
    rom = history.trends["rom"]
    assert [p.session_id for p in rom.points] == [sessions[1].id, sessions[3].id]
    assert (rom.baseline, rom.change_pct) == (0.0, None)  # percent of zero is undefined
    assert rom.slope_per_session == pytest.approx(0.4)
    assert rom.slope_per_day == pytest.approx(0.4 / 12)


def test_patient_history_filters_and_degenerate_cases(conn: sqlite3.Connection) -> None:
    _history_fixture(conn)
    extra = _session(conn, protocol="isokinetic", started_at=T0 + timedelta(days=20))
    store.record_metric(conn, extra.id, "peak_torque", 50.0, "N m")
    store.end_session(conn, extra.id, "aborted")
    assert patient_history(conn, "P-001").trends["peak_torque"].latest == 50.0
    kept = patient_history(conn, "P-001", statuses=("completed", "stopped"))
    assert kept.trends["peak_torque"].latest == 18.0 and len(kept.sessions) == 4
    only = patient_history(conn, "P-001", protocol="isokinetic")
    trend = only.trends["peak_torque"]
    assert (len(trend.points), trend.change, trend.change_pct) == (1, 0.0, 0.0)
    assert trend.slope_per_day is None and trend.slope_per_session is None
    assert [s.session.id for s in only.sessions] == [extra.id]
    newcomer = _patient(conn, "P-NEW")
    empty = patient_history(conn, newcomer.id)
    assert empty.sessions == () and empty.trends == {}
    with pytest.raises(StoreError, match="unknown patient code 'P-404'"):
        patient_history(conn, "P-404")
    with pytest.raises(StoreError, match="status"):
        patient_history(conn, "P-001", statuses=("finished",))


# ---------------------------------------------------------------- export


def _exported_session(conn: sqlite3.Connection) -> tuple[store.Session, np.ndarray]:
    _patient(conn)
    s = _session(conn, rate=250.0)
    data = store_child.signal(np.arange(300), salt=4)[:, 2:]
    data[3, 1] = np.inf
    with TelemetryWriter(conn, s.id, ["q", "qd", "tau"]) as writer:
        writer.append_block(0, data)
    store.record_parameter_change(conn, s.id, 100, 0.4, "gain", 0.5, 0.75, "dr-a")
    store.record_event(conn, s.id, 120, 0.48, "phase", "flexion", {"rep": 2})
    store.record_metrics(conn, s.id, {"peak_torque": (31.25, "N m"), "rom": (1.05, "rad")})
    store.record_metric(conn, s.id, "peak_torque", 30.0, "N m", repetition=1)
    store.end_session(conn, s.id)
    return s, data


def test_telemetry_csv_round_trips_exactly(conn: sqlite3.Connection, tmp_path: Path) -> None:
    s, data = _exported_session(conn)
    text = export.telemetry_csv(conn, s.id)
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == ["tick", "time_s", "q", "qd", "tau"]
    assert len(rows) == 301
    ticks = np.array([int(r[0]) for r in rows[1:]])
    np.testing.assert_array_equal(ticks, np.arange(300))
    assert [float(r[1]) for r in rows[1:]] == (np.arange(300) / 250.0).tolist()
    values = np.array([[float(x) for x in r[2:]] for r in rows[1:]])
    finite = ~np.isnan(data)
    np.testing.assert_array_equal(_bits(values[finite]), _bits(data[finite]))
    assert np.array_equal(np.isnan(values), np.isnan(data)) and np.isnan(data).any()
    assert export.telemetry_csv(conn, s.id, tmp_path / "t.csv") is None
    assert (tmp_path / "t.csv").read_text(encoding="utf-8") == text


def test_metrics_csv_and_session_json(conn: sqlite3.Connection, tmp_path: Path) -> None:
    s, data = _exported_session(conn)
    rows = list(csv.reader(io.StringIO(export.metrics_csv(conn, s.id))))
    assert rows == [
        ["session_id", "repetition", "name", "value", "unit"],
        [str(s.id), "", "peak_torque", "31.25", "N m"],
        [str(s.id), "", "rom", "1.05", "rad"],
        [str(s.id), "1", "peak_torque", "30.0", "N m"],
    ]

    def no_constants(name: str) -> None:
        raise AssertionError(f"non-standard JSON constant {name}")

    doc = json.loads(export.session_json(conn, s.id), parse_constant=no_constants)
    assert doc["session"]["id"] == s.id and doc["session"]["status"] == "completed"
    assert doc["session"]["started_at"] == T0.isoformat()
    assert doc["parameter_changes"][0]["new_value"] == 0.75
    assert doc["events"][0]["details"] == {"rep": 2}
    assert {(m["name"], m["repetition"]) for m in doc["metrics"]} == {
        ("peak_torque", None),
        ("rom", None),
        ("peak_torque", 1),
    }
    assert doc["telemetry"]["ticks"] == list(range(300))
    tau = doc["telemetry"]["channels"]["tau"]
    assert tau == [None if math.isnan(v) else v for v in data[:, 2].tolist()]
    assert doc["telemetry"]["channels"]["qd"][3] is None  # inf has no JSON form either
    export.session_json(conn, s.id, tmp_path / "s.json", include_telemetry=False)
    assert "telemetry" not in json.loads((tmp_path / "s.json").read_text(encoding="utf-8"))
    with pytest.raises(StoreError, match="unknown session id 77"):
        export.session_json(conn, 77)


def test_patient_history_and_trends_csv(conn: sqlite3.Connection, tmp_path: Path) -> None:
    sessions = _history_fixture(conn)
    rows = list(csv.DictReader(io.StringIO(export.patient_history_csv(conn, "P-001"))))
    assert list(rows[0]) == list(export.HISTORY_COLUMNS)
    assert len(rows) == 6  # 4 sessions x peak_torque + 2 x rom, no repetition rows
    assert [int(r["session_id"]) for r in rows if r["metric"] == "peak_torque"] == [
        s.id for s in sessions
    ]
    assert rows[0]["started_at"] == T0.isoformat() and rows[0]["value"] == "10.0"
    export.patient_history_csv(conn, "P-001", tmp_path / "h.csv", statuses=("aborted",))
    assert (tmp_path / "h.csv").read_text(encoding="utf-8").strip() == ",".join(
        export.HISTORY_COLUMNS
    )
    trends = {
        r["metric"]: r for r in csv.DictReader(io.StringIO(export.patient_trends_csv(conn, 1)))
    }
    assert trends["peak_torque"]["change_pct"] == "80.0"
    assert trends["rom"]["change_pct"] == "" and trends["rom"]["n_sessions"] == "2"
    assert float(trends["peak_torque"]["slope_per_session"]) == pytest.approx(2.5)


def test_opening_the_store_again_keeps_the_locks_of_this_process(tmp_path: Path):
    """A second connection in the same process (the server's reading connection beside
    the session thread's) must not release the first one's locks. Seen from another
    process: when it closes its own connection, it must still see ours and leave the
    write-ahead log alone (a process that believes it is the last one checkpoints and
    deletes it under us)."""
    path = tmp_path / "locks.db"
    conn = store.open_store(path)
    store.add_patient(conn, "LOCK-1", body_mass_kg=70, height_m=1.7, sex="male")
    store.open_store(path).close()  # what every console refresh does
    probe = ("import sqlite3, sys\n"
             "c = sqlite3.connect(sys.argv[1])\n"
             "c.execute('SELECT count(*) FROM patients').fetchone()\n"
             "c.close()\n")
    subprocess.run([sys.executable, "-c", probe, str(path)], check=True, timeout=60)
    assert path.with_name(path.name + "-wal").exists()  # we are still known to be there
    store.add_patient(conn, "LOCK-2", body_mass_kg=70, height_m=1.7, sex="male")
    assert [p.code for p in store.list_patients(conn)] == ["LOCK-1", "LOCK-2"]
    conn.close()
