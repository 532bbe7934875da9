"""Rows of the reproduction table, their text and Markdown forms, and figure output.

A :class:`Row` sets one number of ours beside the paper's. How it is judged is
part of the row, so the table, the docs and the tests read the same criterion:

- ``check="rel"``: |ours − paper| / |paper| ≤ tolerance;
- ``check="abs"``: |ours − paper| ≤ tolerance (in the row's unit);
- ``check="max"`` / ``"min"``: ours ≤ / ≥ tolerance (a bound, the paper may be silent);
- ``tolerance=None``: reported only; the note says why the numbers differ.

Figures are drawn on :class:`matplotlib.figure.Figure` directly (no pyplot), so
writing them changes no global backend state of the calling process.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from matplotlib.axes import Axes
from matplotlib.figure import Figure

from sessions.output_file import write_file

Check = Literal["rel", "abs", "max", "min"]

# Above this relative difference a row must carry a note saying why.
NOTE_REQUIRED_ABOVE = 0.05


@dataclass(frozen=True)
class Row:
    """One reproduced quantity: the paper's value (None when it prints none), ours."""

    device: str
    quantity: str
    paper: float | None
    ours: float
    unit: str
    rel_diff: float | None
    tolerance: float | None
    note: str = ""
    check: Check = "rel"

    @property
    def passed(self) -> bool | None:
        """Whether ``ours`` meets the row's criterion; None for report-only rows."""
        if self.tolerance is None:
            return None
        if self.check == "max":
            return self.ours <= self.tolerance
        if self.check == "min":
            return self.ours >= self.tolerance
        if self.paper is None:
            raise ValueError(f"{self.quantity}: a {self.check!r} check needs the paper's value")
        if self.check == "abs":
            return abs(self.ours - self.paper) <= self.tolerance
        if self.rel_diff is None:
            raise ValueError(f"{self.quantity}: relative check against a zero paper value")
        return abs(self.rel_diff) <= self.tolerance

    def tolerance_text(self) -> str:
        if self.tolerance is None:
            return "—"
        if self.check == "rel":
            return f"±{_number(100 * self.tolerance)} %"
        unit = "" if self.unit == "1" else self.unit
        if self.check == "abs":
            return f"±{_number(self.tolerance)} {unit}".rstrip()
        sign = "≤" if self.check == "max" else "≥"
        return f"{sign} {_number(self.tolerance)} {unit}".rstrip()


def relative_difference(paper: float | None, ours: float) -> float | None:
    """(ours − paper) / |paper|, None when the paper gives no (or a zero) value."""
    if paper is None or paper == 0.0:
        return None
    return (ours - paper) / abs(paper)


def make_row(device: str, quantity: str, paper: float | None, ours: float, unit: str, *,
             tolerance: float | None = None, check: Check = "rel", note: str = "") -> Row:
    """A row with its relative difference; refuses a large difference left unexplained."""
    ours = float(ours)
    paper = None if paper is None else float(paper)
    rel = relative_difference(paper, ours)
    if rel is not None and abs(rel) > NOTE_REQUIRED_ABOVE and not note:
        raise ValueError(f"{device} / {quantity}: ours differs from the paper by "
                         f"{100 * rel:+.1f} % and the row has no note saying why")
    return Row(device, quantity, paper, ours, unit, rel, tolerance, note, check)


def _number(x: float | None) -> str:
    if x is None:
        return "—"
    if x == 0.0:
        return "0"
    if not math.isfinite(x):
        return str(x)
    return f"{x:.6g}" if 1e-3 <= abs(x) < 1e6 else f"{x:.3e}"


def _percent(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:+.3g} %"


def _status(row: Row) -> str:
    return {None: "", True: "ok", False: "FAIL"}[row.passed]


_HEADER = ("device", "quantity", "paper", "ours", "unit", "rel. diff", "tolerance", "", "note")


def _cells(row: Row) -> tuple[str, ...]:
    return (row.device, row.quantity, _number(row.paper), _number(row.ours), row.unit,
            _percent(row.rel_diff), row.tolerance_text(), _status(row), row.note)


def format_table(rows: Sequence[Row]) -> str:
    """Plain-text table, one line per row; the note is the last column, unwrapped."""
    table = [_HEADER] + [_cells(r) for r in rows]
    widths = [max(len(line[i]) for line in table) for i in range(len(_HEADER) - 1)]
    lines = []
    for k, line in enumerate(table):
        cols = [c.ljust(w) if i < 2 or i == 4 or i >= 6 else c.rjust(w)
                for i, (c, w) in enumerate(zip(line, widths, strict=False))]
        lines.append("  ".join(cols + [line[-1]]).rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths) + "  ----")
    failed = sum(r.passed is False for r in rows)
    checked = sum(r.passed is not None for r in rows)
    lines.append(f"{checked - failed}/{checked} checked rows within tolerance; "
                 f"{len(rows) - checked} rows reported only")
    return "\n".join(lines)


def format_markdown(rows: Sequence[Row]) -> str:
    """The same table in Markdown, one section per device."""
    out: list[str] = []
    for device in dict.fromkeys(r.device for r in rows):
        out += [f"### {device}", "",
                "| quantity | paper | ours | unit | rel. diff | tolerance | | note |",
                "|---|---:|---:|---|---:|---|---|---|"]
        for r in rows:
            if r.device != device:
                continue
            cells = _cells(r)[1:]
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        out.append("")
    return "\n".join(out)


# ---------------------------------------------------------------- figures


def new_figure(nrows: int, ncols: int = 1, *, title: str, size: tuple[float, float] = (8, 6)
               ) -> tuple[Figure, list[Axes]]:
    """A figure and its axes as a flat list (row-major)."""
    fig = Figure(figsize=size, layout="constrained")
    grid = fig.subplots(nrows, ncols, squeeze=False)
    fig.suptitle(title)
    return fig, [ax for row in grid for ax in row]


def save_figure(fig: Figure, out_dir: Path, name: str) -> Path:
    """Write ``out_dir/name`` (PNG, 110 dpi), creating the folder; a plot of an earlier run
    is replaced, whole (`sessions.output_file`)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    return write_file(out_dir / name, lambda f: fig.savefig(f, format="png", dpi=110),
                      replace=True)
