"""What became of a device process the server started: the view the console shows of a
demo device before (or instead of) its telemetry (server/demo_devices.py launches them)."""

from __future__ import annotations

import enum
from dataclasses import dataclass


class LaunchState(enum.Enum):
    """Where a launched device process is (the value is its label on the page)."""

    STARTING = "starting"
    READY = "ready"
    FAILED = "failed"


@dataclass(frozen=True)
class DeviceLaunch:
    """What became of one demo device process (what the console and the log show)."""

    device_id: str
    kind: str
    state: LaunchState
    reason: str = ""  # why it failed: its exit code, or that it sent no telemetry
    stderr: str = ""  # the last lines the process wrote to stderr
