"""What one browser is looking at. Each browser has its own: another browser's choice of
patient, device, protocol, language or "show names" never changes it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from twin.i18n import DEFAULT_LANGUAGE


@dataclass
class Selection:
    device_id: str | None = None
    patient_id: int | None = None
    protocol: str | None = None
    language: str = DEFAULT_LANGUAGE
    show_names: bool = False
    scene_key: tuple[Any, ...] | None = None  # (device, kind, patient) the 3D twin was built for
