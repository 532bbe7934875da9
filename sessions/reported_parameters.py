"""A device's reported `model_parameters`, checked against its kind's parameter set.

An outside device names its model in its info document (docs/device-protocol.md §6.1). The
twin, the shadow and the session metrics take only what fits the kind's parameter set: a
known name with a finite value inside that parameter's range. Anything else is set aside
and said so once, and the kind's default stands in for it; a foreign or missing name is
never a failure later (at the end of a session, in a replay).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from fmus.devices import device as device_spec
from fmus.variables import parameter_ranges

_LISTED = 6  # names quoted in a notice before "… (n more)"


def parameter_names(kind: str) -> frozenset[str]:
    """The `model_parameters` names of a device kind (its physical parameters)."""
    return frozenset(parameter_ranges(device_spec(kind).default_parameters()))


@dataclass(frozen=True)
class ParameterReport:
    """What the server makes of one info document's `model_parameters`."""

    kind: str
    used: dict[str, float]  # known names with acceptable values
    unknown: tuple[str, ...]  # names the kind does not have: ignored
    refused: tuple[str, ...]  # known names whose value is not a number in its range
    missing: tuple[str, ...]  # known names not reported (or refused): the defaults stand

    def notice(self) -> str | None:
        """One line for the therapist and the session's events; None when all fits."""
        parts = []
        if self.unknown:
            parts.append(f"unknown names ignored: {_listed(self.unknown)}")
        if self.refused:
            parts.append(f"values refused (not a number within the parameter's range): "
                         f"{_listed(self.refused)}")
        if self.missing:
            total = len(parameter_names(self.kind))
            parts.append(f"{len(self.missing)} of {total} parameters not reported")
        if not parts:
            return None
        return (f"model_parameters do not match the {self.kind} parameter set ("
                + "; ".join(parts) + "): the twin uses its defaults for those")

    def parameters(self) -> Any:
        """The kind's parameter dataclass: the defaults with the used values."""
        return dataclasses.replace(device_spec(self.kind).default_parameters(), **self.used)


def check_model_parameters(kind: str, reported: Mapping[str, Any]) -> ParameterReport:
    ranges = parameter_ranges(device_spec(kind).default_parameters())
    used: dict[str, float] = {}
    unknown, refused = [], []
    for name, value in reported.items():
        if name not in ranges:
            unknown.append(name)
        elif _acceptable(value, *ranges[name]):
            used[name] = float(value)
        else:
            refused.append(name)
    missing = tuple(sorted(set(ranges) - set(used)))
    return ParameterReport(kind, used, tuple(sorted(unknown)), tuple(sorted(refused)), missing)


def parameter_set(kind: str, reported: Mapping[str, Any]) -> Any:
    """The parameter dataclass a twin of this kind uses for these reported values."""
    return check_model_parameters(kind, reported).parameters()


def _acceptable(value: Any, low: float | None, high: float | None) -> bool:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    v = float(value)
    return math.isfinite(v) and (low is None or v >= low) and (high is None or v <= high)


def _listed(names: tuple[str, ...]) -> str:
    more = f", … ({len(names) - _LISTED} more)" if len(names) > _LISTED else ""
    return ", ".join(names[:_LISTED]) + more
