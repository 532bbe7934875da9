"""Child process for the store's SIGKILL test (tests/test_store.py).

    python tests/store_child.py DB_PATH RATE_HZ COMPLETED_SAMPLES [PACE]

Writes one whole session and completes it, then starts a second session and
appends samples until it is killed: as fast as it can, or at PACE samples
per second of wall time (so that the parent, reading the progress lines,
can aim its kill at a point inside the telemetry buffer rather than wherever
the fast child happens to be, usually inside a commit's fsync). Progress goes to stdout,
one line per step, written with os.write so nothing sits in a Python buffer
when the kill lands (the pipe keeps what was written):

    completed <session id>      the first session is committed and completed
    running <session id>        the second session exists
    a <tick>                    append(tick) returned
    f <committed samples>       that append committed a chunk
    p <tick>                    a parameter change at that tick was committed

The signal values are a pure function of (salt, tick), shared with the test so
it can check every stored sample bit for bit.
"""

from __future__ import annotations

import os
import sys
import time
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

from sessions.telemetry import TelemetryWriter

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CHANNELS = ("q_knee", "qd_knee", "tau_motor", "tau_human", "marker")
PARAM_EVERY = 2500  # ticks between the simulated therapist's gain changes


def signal(ticks: np.ndarray, salt: int) -> np.ndarray:
    """(N, len(CHANNELS)) float64 samples, with values that text round-trips would spoil."""
    t = np.asarray(ticks, dtype=np.float64)
    out = np.empty((len(t), len(CHANNELS)))
    out[:, 0] = np.sin(t * 1e-3 * (salt + 1))
    out[:, 1] = np.cos(t * 7e-4) / 3.0
    out[:, 2] = np.exp(-t * 1e-5) * np.pi * salt
    out[:, 3] = t / 7.0
    out[:, 4] = 1.0 / (t + 3.0)
    bits = out.view(np.uint64)
    special = np.asarray(ticks) % 97 == 5
    bits[special, 4] = np.uint64(0x7FF8_0000_0000_BEEF)  # a NaN with a payload
    out[np.asarray(ticks) % 89 == 3, 3] = -0.0
    out[np.asarray(ticks) % 83 == 1, 2] = 5e-324  # smallest subnormal
    return out


def _say(text: str) -> None:
    os.write(1, (text + "\n").encode())


def main() -> None:
    from sessions import store

    db, rate, completed_samples = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
    pace = float(sys.argv[4]) if len(sys.argv) > 4 else 0.0
    conn = store.open_store(db)
    store.add_patient(conn, "KILL-1", body_mass_kg=81.5, height_m=1.78, sex="male")
    store.register_device(conn, "twin-knee", "knee_ankle", simulated=True)
    t0 = datetime(2025, 3, 1, 9, 0, tzinfo=UTC)

    done = store.start_session(
        conn,
        "KILL-1",
        "twin-knee",
        "isokinetic",
        seed=11,
        control_rate_hz=rate,
        parameters={"gain": (0.4, "1")},
        started_at=t0,
    )
    with TelemetryWriter(conn, done.id, CHANNELS) as writer:
        ticks = np.arange(completed_samples)
        writer.append_block(0, signal(ticks, salt=1))
    store.record_parameter_change(conn, done.id, 10, 10 / rate, "gain", 0.4, 0.5, "therapist-a")
    store.record_event(conn, done.id, 20, 20 / rate, "phase", "flexion", {"rep": 1})
    store.record_metrics(conn, done.id, {"peak_torque": (41.25, "N m"), "rom": (1.1, "rad")})
    store.end_session(conn, done.id, "completed", ended_at=t0 + timedelta(minutes=5))
    _say(f"completed {done.id}")

    live = store.start_session(
        conn,
        "KILL-1",
        "twin-knee",
        "isokinetic",
        seed=12,
        control_rate_hz=rate,
        parameters={"gain": (0.4, "1")},
        started_at=t0 + timedelta(days=1),
    )
    _say(f"running {live.id}")
    writer = TelemetryWriter(conn, live.id, CHANNELS)
    gain = 0.4
    block = 1000
    began = time.monotonic()
    for start in range(0, 2**62, block):
        rows = signal(np.arange(start, start + block), salt=2)
        for i, row in enumerate(rows):
            tick = start + i
            if writer.append(tick, row):
                _say(f"f {writer.committed_samples}")
            _say(f"a {tick}")
            if pace and tick % 10 == 0:
                ahead = began + tick / pace - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)
            if tick and tick % PARAM_EVERY == 0:
                store.record_parameter_change(
                    conn, live.id, tick, tick / rate, "gain", gain, gain + 0.01, "therapist-b"
                )
                gain += 0.01
                _say(f"p {tick}")


if __name__ == "__main__":
    main()
