"""What the console is looking at: the selected device, patient and protocol."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass
class Selection:
    """What every browser is looking at (shared, like the rest of the console)."""

    device_id: str | None = None
    patient_id: int | None = None
    protocol: str | None = None
    scene_key: tuple[Any, ...] | None = None  # (device, kind, patient) the 3D twin was built for
