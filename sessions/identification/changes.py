"""What changed between two fits of a patient's model on a device kind: per parameter the
old and the new value with both standard errors, and whether the change is beyond what the
two fits' uncertainties explain. The console's preview panel and `exotwin identify` show it.
"""

from __future__ import annotations

import math
import sqlite3
from dataclasses import dataclass
from typing import Any

from sessions.identification.models import FittedModel, list_models

# a change larger than this many standard errors of the difference is not the fits' noise
SIGNIFICANT_SE = 2.0


@dataclass(frozen=True)
class FittedValue:
    """One parameter as one fit gave it (standard_error None: the data did not bound it)."""

    value: float
    standard_error: float | None
    identifiable: bool

    def as_dict(self) -> dict[str, Any]:
        return {"value": self.value, "standard_error": self.standard_error,
                "identifiable": self.identifiable}


@dataclass(frozen=True)
class ParameterChange:
    name: str
    joint: str | None
    unit: str
    side: str  # "wearer" (the patient) or "device"
    old: FittedValue | None  # None: the earlier fit did not have this parameter
    new: FittedValue | None  # None: the latest fit no longer has it

    @property
    def label(self) -> str:
        return self.name + (f" ({self.joint})" if self.joint else "")

    @property
    def difference(self) -> float | None:
        """new − old, when both fits determined the parameter."""
        if not (self.old and self.new and self.old.identifiable and self.new.identifiable):
            return None
        return self.new.value - self.old.value

    @property
    def significant(self) -> bool:
        """Whether the difference exceeds SIGNIFICANT_SE standard errors of the difference
        (the two fits' errors combined as independent; their sessions may overlap, which
        makes this cautious)."""
        d = self.difference
        if d is None or self.old is None or self.new is None:
            return False
        errors = (self.old.standard_error, self.new.standard_error)
        if any(e is None for e in errors):
            return False
        return abs(d) > SIGNIFICANT_SE * math.hypot(*errors)  # type: ignore[arg-type]

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "joint": self.joint, "unit": self.unit, "side": self.side,
                "old": None if self.old is None else self.old.as_dict(),
                "new": None if self.new is None else self.new.as_dict(),
                "difference": self.difference, "significant": self.significant}


@dataclass(frozen=True)
class FitChanges:
    """The latest fit against the one before it (`old_version` None: there is none)."""

    patient_id: int
    kind: str
    old_version: int | None
    new_version: int
    changes: tuple[ParameterChange, ...]

    def as_dict(self) -> dict[str, Any]:
        return {"patient_id": self.patient_id, "kind": self.kind,
                "old_version": self.old_version, "new_version": self.new_version,
                "changes": [c.as_dict() for c in self.changes]}


# parameters stored under an earlier name: the strength lost per repetition was
# `fatigue_per_repetition`, bounded at >= 0, before it was signed (the same quantity)
RENAMED = {"fatigue_per_repetition": "strength_loss_per_repetition"}


def _values(model: FittedModel) -> dict[tuple[str, str | None], tuple[str, str, FittedValue]]:
    out = {}
    for side in ("wearer", "device"):
        for e in model.model.get(side, ()):
            name = RENAMED.get(e["name"], e["name"])
            out[(name, e["joint"])] = (side, e["unit"], FittedValue(
                float(e["value"]), e["standard_error"], bool(e["identifiable"])))
    return out


def compare(old: FittedModel | None, new: FittedModel) -> FitChanges:
    """Every parameter of `new` (and any only `old` had), in `new`'s order."""
    before = _values(old) if old is not None else {}
    after = _values(new)
    changes = []
    for key in [*after, *(k for k in before if k not in after)]:
        side, unit, _ = after.get(key) or before[key]
        changes.append(ParameterChange(key[0], key[1], unit, side,
                                       before[key][2] if key in before else None,
                                       after[key][2] if key in after else None))
    return FitChanges(new.patient_id, new.kind, None if old is None else old.version,
                      new.version, tuple(changes))


def changes_since_last_fit(conn: sqlite3.Connection, patient: int | str, kind: str
                           ) -> FitChanges | None:
    """The patient's latest model on `kind` against the one fitted before it; None when
    they have no fitted model on `kind`."""
    models = list_models(conn, patient, kind)
    if not models:
        return None
    return compare(models[-2] if len(models) > 1 else None, models[-1])
