"""Child process for the SIGKILL test of headless sessions (tests/test_sessions_headless.py).

    python tests/kill_child.py DB_PATH

Runs one short headless session to completion, then a long one until it is
killed. Progress goes to stdout, one line per step, written with os.write so
nothing sits in a Python buffer when the kill lands:

    completed <session id>      the short session is completed and stored
    running <session id>        the long session exists in the store
    a <tick>                    the long session's runner recorded that sample

The sessions are pure functions of COMPLETED / LONG and their seeds, so the
parent can run them again and compare the stored telemetry bit for bit.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

PATIENT = {"code": "KILL-1", "body_mass_kg": 70.0, "height_m": 1.75, "sex": "male"}
# (kind, protocol, settings, seed)
COMPLETED = ("elbow", "isometric", {"reps": 1, "hold_s": 1.0, "rest_s": 0.5}, 11)
LONG = ("elbow", "isokinetic", {"reps": 50, "rest_s": 0.0}, 12)
REPORT_EVERY = 100  # samples


def _say(text: str) -> None:
    os.write(1, (text + "\n").encode())


def main() -> None:
    from sessions import store
    from sessions.headless import run_headless

    conn = store.open_store(sys.argv[1])
    store.add_patient(conn, PATIENT["code"], body_mass_kg=PATIENT["body_mass_kg"],
                      height_m=PATIENT["height_m"], sex=PATIENT["sex"])
    kind, protocol, settings, seed = COMPLETED
    done = run_headless(conn, kind, protocol, PATIENT["code"], settings, seed=seed)
    _say(f"completed {done.session_id}")

    def report(runner, dev) -> None:
        _say(f"running {runner.session_id}")
        record = runner.on_batch

        def on_batch(rows) -> None:
            before = runner.tick
            record(rows)
            if runner.tick // REPORT_EVERY > before // REPORT_EVERY:
                _say(f"a {runner.tick // REPORT_EVERY * REPORT_EVERY}")
        runner.on_batch = on_batch

    kind, protocol, settings, seed = LONG
    run_headless(conn, kind, protocol, PATIENT["code"], settings, seed=seed, on_runner=report)
    _say("finished")  # not expected: the parent kills us long before


if __name__ == "__main__":
    main()
