"""The therapist's words for device kinds, joints and protocol parameters (from the
device registry and the protocols' parameter definitions, never restated here)."""

from __future__ import annotations

from fmus.devices import DEVICES
from sessions.protocols.base import ParameterSpec


def kind_label(kind: str) -> str:
    return DEVICES[kind].label if kind in DEVICES else kind


def joint_label(kind: str, joint: str) -> str:
    """What a telemetry angle is, where it is not the plain joint angle."""
    return DEVICES[kind].joint_label(joint) if kind in DEVICES else joint


def parameter_label(spec: ParameterSpec) -> str:
    """A short label with the unit; the description becomes the hint."""
    words = spec.description.split(",")[0]
    name = spec.name
    for suffix in ("_deg", "_dps", "_nm", "_m", "_s"):  # the unit is shown after the label
        name = name.removesuffix(suffix)
    text = words if len(words) <= 32 else name.replace("_", " ")
    if is_share(spec):
        return f"{text} (%)"
    return text if spec.unit in ("", "1") else f"{text} ({spec.unit})"


def is_share(spec: ParameterSpec) -> bool:
    """A 0–1 parameter shown to the therapist as a percentage (assist gains)."""
    return spec.unit == "1" and spec.minimum == 0.0 and spec.maximum == 1.0
