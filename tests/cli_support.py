"""The real `exotwin` command line in a subprocess, and what a store file holds, so that a
test can say "refused, one line, exit 2, and the database is unchanged"."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def exotwin(*args: str, db: Path | None = None, cwd: Path | None = None,
            env: dict[str, str] | None = None,
            preexec: Callable[[], None] | None = None,
            python: str = sys.executable) -> subprocess.CompletedProcess:
    """Run `python -m server.cli ARGS [--db DB]`; the repository stays importable from `cwd`."""
    extra = ["--db", str(db)] if db is not None else []
    full_env = {**os.environ, **(env or {})}
    full_env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO),
                                                           full_env.get("PYTHONPATH")]))
    return subprocess.run([python, "-m", "server.cli", *args, *extra],
                          capture_output=True, text=True, timeout=300, cwd=cwd or REPO,
                          env=full_env, preexec_fn=preexec)


def make_clinic(path: Path) -> Path:
    """A store at `path` with patient P-7 and one short elbow session (id 1), closed."""
    out = exotwin("patients", "add", "P-7", "--mass", "81", "--height", "1.83", "--sex",
                  "male", db=path)
    assert out.returncode == 0, out.stderr
    out = exotwin("run", "elbow_assist", "--device", "elbow", "--patient", "P-7", "--set",
                  "reps=2", "--set", "period_s=2", "--headless", db=path)
    assert out.returncode == 0, out.stderr
    return path


def assert_refused(out: subprocess.CompletedProcess, *fragments: str) -> None:
    """Exit 2 and one line on stderr holding every fragment."""
    assert out.returncode == 2, (out.returncode, out.stdout, out.stderr)
    assert out.stderr.count("\n") == 1, out.stderr
    assert out.stderr.startswith("exotwin: error: "), out.stderr
    for fragment in fragments:
        assert fragment in out.stderr, (fragment, out.stderr)


@dataclass(frozen=True)
class StoreState:
    """The integrity check, schema version and row count of every table of a store file."""

    integrity: str
    user_version: int
    rows: dict[str, int]


def store_state(path: Path) -> StoreState:
    """Looking changes nothing: never created (mode=rw), nothing written; a file nobody here
    can write is read as immutable, since a read-only connection would leave -wal and -shm
    files beside it."""
    writable = os.access(path, os.W_OK) and os.access(path.parent, os.W_OK)
    mode = "rw" if writable else "ro&immutable=1"
    conn = sqlite3.connect(f"file:{path}?mode={mode}", uri=True)
    try:
        tables = [name for (name,) in conn.execute(
            "SELECT name FROM sqlite_schema WHERE type = 'table' ORDER BY name")]
        rows = {t: conn.execute(f'SELECT count(*) FROM "{t}"').fetchone()[0] for t in tables}
        integrity = "; ".join(r[0] for r in conn.execute("PRAGMA integrity_check"))
        return StoreState(integrity, conn.execute("PRAGMA user_version").fetchone()[0], rows)
    finally:
        conn.close()
