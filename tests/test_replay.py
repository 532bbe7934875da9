"""Headless replay: golden sessions, first-divergence reports, MCAP export."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from sessions import golden, store
from sessions.headless import run_headless
from sessions.mcap_export import TELEMETRY_TOPIC, session_mcap
from sessions.replay import replay_session
from sessions.telemetry import read_telemetry

GOLDENS = sorted(p.stem for p in golden.GOLDEN_DIR.glob("*.json"))


def test_there_is_a_golden_for_the_assist_protocols():
    assert {"elbow_assist", "knee_ankle_assist"} <= set(GOLDENS)


@pytest.mark.parametrize("name", GOLDENS)
def test_golden_command_timeline_replays_bit_identically(name):
    g = golden.load(name)
    assert golden.first_difference(g, golden.replay_golden(g)) is None


@pytest.mark.parametrize("name", GOLDENS)
def test_golden_case_reruns_to_the_same_session(name):
    g = golden.load(name)
    case = next(c for c in golden.CASES if c.name == name)
    fresh = golden.record(case)
    assert fresh["commands"] == g["commands"]
    assert fresh["digests"] == g["digests"]
    assert fresh["metrics"] == g["metrics"]


def test_golden_report_locates_a_changed_gain():
    g = golden.load("knee_ankle_assist")
    from sessions.replay import rebuild_device, replay_commands

    dev = rebuild_device(g["model"], {"kp": [600.0, 495.0]})  # the firmware's PD gains
    names = list(g["model"]["channels"])
    out = np.empty((g["samples"], len(names)))

    def keep(tick, row):
        out[tick - 1] = row
        return True

    replay_commands(dev, [store.DeviceCommand(*c) for c in g["commands"]], g["samples"], keep)
    report = golden.first_difference(g, {c: out[:, k] for k, c in enumerate(names)})
    assert report is not None and "differs in samples 1–1000" in report


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "replay.sqlite"
    conn = store.open_store(path)
    store.add_patient(conn, "R-1", body_mass_kg=80, height_m=1.8, sex="male")
    elbow = run_headless(conn, "elbow", "elbow_assist", "R-1", {"reps": 1, "period_s": 2},
                         seed=11).session_id
    knee = run_headless(conn, "knee_ankle", "knee_ankle_assist", "R-1",
                        {"reps": 1, "period_s": 2}, seed=11).session_id
    return path, conn, elbow, knee


def test_replay_of_a_stored_session_is_identical(recorded):
    _, conn, elbow, knee = recorded
    for sid in (elbow, knee):
        report = replay_session(conn, sid)
        assert report.identical, report.summary()
        assert report.samples > 2000


def test_an_assessment_s_replay_recomputes_its_results_too(recorded):
    """An assessment's results are its protocol's own findings, stored beside the common
    metrics: a replay recomputes them from the replayed record (it reported each as
    "recomputed nan", so every assessment's replay differed)."""
    _, conn, _, _ = recorded
    sid = run_headless(conn, "elbow", "isometric_strength", "R-1",
                       {"trials": 1, "rest_s": 0.5, "contraction_s": 2.0}, seed=5).session_id
    results = [m.name for m in store.list_metrics(conn, sid, whole_session_only=True)
               if m.name.startswith(("trials_", "at_least_", "peak_torque_"))]
    assert results  # the protocol's own, compared below with the rest
    report = replay_session(conn, sid)
    assert report.identical, report.summary()


def test_changed_gain_gives_the_true_first_divergence(recorded):
    _, conn, _, knee = recorded
    report = replay_session(conn, knee, device_options={"kp": [502.0, 520.0]})
    assert not report.identical
    d = report.divergence
    assert d is not None and d.stored != d.replayed
    stored = read_telemetry(conn, knee)
    i = d.tick - 1
    assert stored.ticks[i] == d.tick
    assert stored.channels[d.channel][i] == d.stored
    assert d.time_s == pytest.approx(d.tick / 1000)
    # an unchanged replay reproduces that sample, so the divergence is the gain's
    assert replay_session(conn, knee).identical


def test_cli_replay_exit_codes(recorded, tmp_path):
    path, conn, elbow, _ = recorded
    run = [sys.executable, "-m", "server.cli", "replay", str(elbow), "--db", str(path), "--json"]
    ok = subprocess.run(run, capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["identical"] is True
    # tamper with one stored sample: replay must point at it
    copy = tmp_path / "tampered.sqlite"
    copy.write_bytes(path.read_bytes())
    for suffix in ("-wal", "-shm"):
        src = Path(str(path) + suffix)
        if src.exists():
            Path(str(copy) + suffix).write_bytes(src.read_bytes())
    other = store.open_store(copy)
    chunk_index, channels, data = other.execute(
        "SELECT chunk_index, channels, data FROM telemetry_chunks WHERE session_id = ? "
        "ORDER BY chunk_index LIMIT 1", (elbow,)).fetchone()
    names = json.loads(channels)
    values = np.frombuffer(data, "<f8").reshape(len(names), -1).copy()
    values[names.index("elbow_angle"), 123] += 1e-9
    other.execute("UPDATE telemetry_chunks SET data = ? WHERE session_id = ? AND chunk_index = ?",
                  (values.tobytes(), elbow, chunk_index))
    other.close()
    bad = subprocess.run(run[:4] + [str(elbow), "--db", str(copy), "--json"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1
    divergence = json.loads(bad.stdout)["first_divergence"]
    assert divergence["channel"] == "elbow_angle"
    first_tick = int(read_telemetry(store.open_store(copy), elbow).ticks[0])
    assert divergence["tick"] == first_tick + 123


def test_mcap_export_round_trips_every_sample(recorded, tmp_path):
    _, conn, elbow, _ = recorded
    out = session_mcap(conn, elbow, tmp_path / "s.mcap")
    telemetry = read_telemetry(conn, elbow)
    rows = []
    with open(out, "rb") as f:
        reader = make_reader(f)
        assert {s.encoding for s in reader.get_summary().schemas.values()} == {"jsonschema"}
        for _, _, message in reader.iter_messages(topics=[TELEMETRY_TOPIC]):
            rows.append(json.loads(message.data))
    assert [r["tick"] for r in rows] == [int(t) for t in telemetry.ticks]
    for name, values in telemetry.channels.items():
        back = np.array([r[name] for r in rows])
        assert np.array_equal(back.view(np.uint64), values.view(np.uint64)), name
