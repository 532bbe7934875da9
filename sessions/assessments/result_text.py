"""How an assessment's stored result reads in a report or on the console: its value and
unit, and for a result that is only a lower bound (a patient stronger than the device
holds, sessions/assessments/isometric_strength.py) that it is one."""

from __future__ import annotations

# a result named so is the least the patient has: the device's limit cut the test short
LOWER_BOUND = "at_least_"


def value_text(value: float, unit: str) -> str:
    """'3.2 N.m'; a dimensionless value without its unit."""
    unit = "" if unit in ("", "1") else f" {unit}"
    return f"{value:.4g}{unit}"


def result_text(name: str, value: float, unit: str) -> str:
    """A result's value as it reads: 'at least 3.9 N.m (device limit)' for a lower bound."""
    text = value_text(value, unit)
    return f"at least {text} (device limit)" if name.startswith(LOWER_BOUND) else text
