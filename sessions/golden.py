"""Golden sessions: small recorded sessions that every test run replays.

Each golden is a compact JSON export of one short headless session per
protocol: how it was made (device, protocol, settings, seed, patient), the
device's parameters and patient profile, the command timeline the device
accepted, per-channel SHA-256 digests of the telemetry in 1 s blocks, a
50 Hz preview of every channel and the whole-session metrics. Verifying a
golden (a) replays its command timeline on a freshly built device and (b)
runs the case again from scratch; both must reproduce every digest.

A deliberate change to a model or controller changes the telemetry:
regenerate with

    .venv/bin/python -m sessions.golden --regenerate

and review the metric differences in the diff of tests/replay/*.json.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sessions import store
from sessions.headless import run_headless
from sessions.output_file import make_files_private
from sessions.protocols import PROTOCOLS
from sessions.replay import rebuild_device, replay_commands
from sessions.telemetry import read_telemetry

GOLDEN_DIR = Path(__file__).resolve().parent.parent / "tests" / "replay"
BLOCK = 1000  # samples per digest: 1 s at 1 kHz
PREVIEW_EVERY = 20  # samples: 50 Hz
PATIENT = {"code": "GOLDEN-01", "body_mass_kg": 68.0, "height_m": 1.72, "sex": "female",
           "affected_side": "right"}


@dataclass(frozen=True)
class GoldenCase:
    name: str
    kind: str
    protocol: str
    settings: dict[str, Any]
    seed: int = 7
    # profile fields of the simulated patient beyond the golden patient's (an assessment's
    # known patient)
    wearer: dict[str, Any] = field(default_factory=dict)


CASES = (
    GoldenCase("elbow_assist", "elbow", "elbow_assist", {"reps": 1, "period_s": 2.0,
                                                          "rest_s": 0.5}),
    GoldenCase("knee_ankle_assist", "knee_ankle", "knee_ankle_assist",
               {"reps": 1, "period_s": 3.0}),
    GoldenCase("isometric", "elbow", "isometric", {"joint": "elbow", "reps": 1, "hold_s": 1.0,
                                                   "rest_s": 0.5, "angle_deg": 60.0}),
    GoldenCase("isotonic", "elbow", "isotonic", {"joint": "elbow", "reps": 1, "period_s": 3.0,
                                                 "rest_s": 0.5}),
    GoldenCase("isokinetic", "elbow", "isokinetic", {"joint": "elbow", "reps": 1,
                                                     "speed_dps": 60.0, "low_deg": 30.0,
                                                     "high_deg": 90.0, "rest_s": 0.5}),
    GoldenCase("sit_to_stand", "sit_to_stand", "sit_to_stand", {"reps": 1, "speed": "normal",
                                                                "erect_s": 0.5, "rest_s": 0.5}),
    # the training modes of issue 15: CPM on a spastic patient (it reverses once, then
    # the second spasm in the cycle ends it incomplete), eccentric on a quiet one
    GoldenCase("cpm", "elbow", "cpm", {"low_deg": 40.0, "high_deg": 120.0, "speed_dps": 30.0,
                                        "cycles": 1, "resistance_nm": 0.5, "spasm_limit": 2},
               wearer={"spastic_joint": "elbow", "reflex_catch_deg": 80.0,
                       "reflex_threshold_dps": 10.0, "reflex_gain": 2.0, "noise_torque": 0.1}),
    GoldenCase("eccentric", "elbow", "eccentric", {"reps": 1, "push_nm": 1.0, "low_deg": 30.0,
                                                   "high_deg": 90.0, "speed_dps": 30.0}),
    # the assessments, on known patients (tests/test_assessments.py's, shortened)
    GoldenCase("passive_stiffness", "elbow", "passive_stiffness",
               {"start_deg": 120.0, "end_deg": 70.0, "slow_dps": 30.0, "stretches": 1,
                "rest_s": 0.5},
               wearer={"passive_stiffness": 1.5, "passive_neutral_deg": 90.0,
                       "passive_damping": 0.2, "spastic_joint": "elbow",
                       "reflex_catch_deg": 100.0, "reflex_threshold_dps": 40.0,
                       "reflex_gain": 0.8}),
    GoldenCase("isometric_strength", "elbow", "isometric_strength",
               {"trials": 1, "contraction_s": 2.0, "rest_s": 0.5},
               wearer={"strength": 0.04, "extension_strength": 0.7}),
    GoldenCase("isokinetic_test", "elbow", "isokinetic_test",
               {"cycles": 1, "speed_2_dps": 90.0, "low_deg": 60.0, "high_deg": 130.0,
                "rest_s": 0.5},
               wearer={"strength": 0.015, "max_shortening_velocity_dps": 600.0}),
    GoldenCase("range_of_motion", "elbow", "range_of_motion",
               {"passive_dps": 30.0, "active_dps": 60.0, "hold_s": 0.5},
               wearer={"strength": 0.03, "passive_stiffness": 0.5, "passive_neutral_deg": 90.0,
                       "passive_low_deg": 30.0, "passive_high_deg": 110.0,
                       "end_range_torque": 0.8}),
)


def digests(channels: list[str], data: dict[str, np.ndarray]) -> dict[str, list[str]]:
    """SHA-256 (first 16 hex digits) of each channel's float64 bytes per block."""
    out = {}
    for c in channels:
        values = np.ascontiguousarray(data[c], dtype="<f8")
        out[c] = [hashlib.sha256(values[i:i + BLOCK].tobytes()).hexdigest()[:16]
                  for i in range(0, len(values), BLOCK)]
    return out


def _record(case: GoldenCase, folder: Path) -> dict[str, Any]:
    conn = store.open_store(folder / f"{case.name}.sqlite")
    store.add_patient(conn, PATIENT["code"], **{k: v for k, v in PATIENT.items() if k != "code"})
    runner = run_headless(conn, case.kind, case.protocol, PATIENT["code"], case.settings,
                          seed=case.seed, wearer=case.wearer)
    session = store.get_session(conn, runner.session_id)
    telemetry = read_telemetry(conn, session.id)
    channels = list(session.model["channels"])
    commands = store.list_device_commands(conn, session.id)
    metrics = {m.name: m.value for m in store.list_metrics(conn, session.id,
                                                           whole_session_only=True)}
    conn.close()
    return {
        "format": 1,
        "case": {"name": case.name, "kind": case.kind, "protocol": case.protocol,
                 "settings": case.settings, "seed": case.seed, "patient": PATIENT}
        | ({"wearer": case.wearer} if case.wearer else {}),
        "model": session.model,
        "samples": len(telemetry.ticks),
        "commands": [[c.tick, c.command, c.arguments] for c in commands],
        "digests": digests(channels, telemetry.channels),
        "preview": {c: [float(v) for v in telemetry.channels[c][::PREVIEW_EVERY]]
                    for c in channels},
        "metrics": metrics,
    }


def record(case: GoldenCase) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        return _record(case, Path(tmp))


def replay_golden(golden: dict[str, Any]) -> dict[str, np.ndarray]:
    """Replay a golden's command timeline; returns the telemetry channels."""
    model = golden["model"]
    names = list(model["channels"])
    n = int(golden["samples"])
    out = np.empty((n, len(names)))
    dev = rebuild_device(model)

    def keep(tick: int, row: np.ndarray) -> bool:
        out[tick - 1] = row
        return True

    commands = [store.DeviceCommand(t, c, a) for t, c, a in golden["commands"]]
    try:
        replay_commands(dev, commands, n, keep)
    finally:
        dev.close()
    return {c: out[:, k] for k, c in enumerate(names)}


def first_difference(golden: dict[str, Any], data: dict[str, np.ndarray]) -> str | None:
    """None when every digest matches; else where the first mismatch lies."""
    names = list(golden["model"]["channels"])
    fresh = digests(names, data)
    for block in range(len(next(iter(fresh.values()), []))):
        for c in names:
            if fresh[c][block] != golden["digests"][c][block]:
                start = block * BLOCK
                stop = min(start + BLOCK, int(golden["samples"]))
                segment = data[c][start:stop]
                preview = golden["preview"][c][start // PREVIEW_EVERY:
                                               -(-stop // PREVIEW_EVERY)]
                now = segment[::PREVIEW_EVERY]
                k = next((i for i, (a, b) in enumerate(zip(preview, now, strict=False))
                          if a != b), None)
                where = (f"; at t = {(start + k * PREVIEW_EVERY + 1) / 1000:.3f} s stored "
                         f"{preview[k]!r}, now {float(now[k])!r}" if k is not None else "")
                return (f"channel {c} differs in samples {start + 1}–{stop} "
                        f"(t = {start / 1000:.0f}–{stop / 1000:.0f} s){where}")
    return None


def load(name: str) -> dict[str, Any]:
    return json.loads((GOLDEN_DIR / f"{name}.json").read_text())


def regenerate(names: list[str] | None = None) -> list[Path]:
    GOLDEN_DIR.mkdir(parents=True, exist_ok=True)
    written = []
    for case in CASES:
        if names and case.name not in names:
            continue
        if case.protocol not in PROTOCOLS:
            print(f"skipping {case.name}: protocol {case.protocol} is not registered")
            continue
        path = GOLDEN_DIR / f"{case.name}.json"
        path.write_text(json.dumps(record(case), indent=1) + "\n")
        written.append(path)
        print(path)
    return written


def main() -> None:
    make_files_private()  # its stores and files, as the exotwin commands do
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--regenerate", action="store_true")
    parser.add_argument("names", nargs="*")
    args = parser.parse_args()
    if args.regenerate:
        regenerate(args.names)
    else:
        for case in CASES:
            path = GOLDEN_DIR / f"{case.name}.json"
            if path.exists():
                diff = first_difference(load(case.name), replay_golden(load(case.name)))
                print(f"{case.name}: {'identical' if diff is None else diff}")


if __name__ == "__main__":
    main()
