"""`exotwin reproduce [DEVICE]`: the three papers' results rerun on our models.

``reproduce(device, out_dir)`` runs one device's reproductions (all three when
``device`` is None), writes their PNG figures into ``out_dir`` and returns the
table rows; ``format_table(rows)`` prints them. What each reproduction does and
why it differs from its paper is in the device modules' docstrings and in
docs/reproductions.md.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sessions.reproduce import elbow, knee_ankle, sit_to_stand
from sessions.reproduce.report import Row, format_markdown, format_table

__all__ = ["REPRODUCTIONS", "Row", "format_markdown", "format_table", "reproduce"]

# device kind → its reproductions (figures into the folder given)
REPRODUCTIONS: dict[str, Callable[[Path], list[Row]]] = {
    knee_ankle.DEVICE: knee_ankle.reproduce,
    sit_to_stand.DEVICE: sit_to_stand.reproduce,
    elbow.DEVICE: elbow.reproduce,
}


def reproduce(device: str | None, out_dir: Path) -> list[Row]:
    """Rows of every reproduction of ``device`` (every device when None); PNGs into
    ``out_dir``, which is created if needed."""
    if device is not None and device not in REPRODUCTIONS:
        raise ValueError(f"unknown device {device!r}; known: {', '.join(REPRODUCTIONS)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    kinds = list(REPRODUCTIONS) if device is None else [device]
    rows: list[Row] = []
    for kind in kinds:
        rows += REPRODUCTIONS[kind](out_dir)
    return rows
