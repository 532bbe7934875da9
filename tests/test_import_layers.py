"""The commands that do not show the console do not load it: `exotwin --help` and a
simulated device process run for real in a subprocess under `python -X importtime`, whose
report names every module the process imported, lazy imports included."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CONSOLE_ONLY = ("viser", "plotly", "twin")


def imported_modules(*args: str) -> set[str]:
    """Top-level names of every module `python -m server.cli ARGS` imported."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    done = subprocess.run([sys.executable, "-X", "importtime", "-m", "server.cli", *args],
                          capture_output=True, text=True, env=env, cwd=REPO, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    names = {line.rsplit("|", 1)[1].strip().split(".")[0]
             for line in done.stderr.splitlines() if line.startswith("import time:")}
    return names


def test_help_does_not_load_the_console() -> None:
    names = imported_modules("--help")
    assert "server" in names
    assert not names & set(CONSOLE_ONLY)


def test_a_running_device_process_does_not_load_the_console(built_fmus) -> None:
    # --duration: the device runs its control loop (and publishes) for 0.2 s of device
    # time, then stops by itself, so lazy imports on the running path are counted too
    names = imported_modules("device", "--sim", "elbow", "--id", "el-layers0001",
                             "--duration", "0.2")
    assert {"zenoh", "fmpy", "sessions"} <= names
    assert not names & set(CONSOLE_ONLY)
