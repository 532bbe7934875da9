"""Shared fixtures: the FMUs are built once (make test builds them first)."""

from __future__ import annotations

from pathlib import Path

import pytest

from fmus.build import build_all, fmu_dir
from fmus.devices import DEVICES


@pytest.fixture(scope="session")
def built_fmus() -> dict[str, Path]:
    """Paths of the three FMUs by device kind, building them if missing."""
    paths = {kind: fmu_dir() / f"{d.model_name}.fmu" for kind, d in DEVICES.items()}
    if not all(p.exists() for p in paths.values()):
        build_all()
    return paths
