"""The therapist's words for device kinds, joints, protocols and their parameters (from the
device registry and the protocols' definitions, never restated here; their Spanish is
twin/i18n.py's)."""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from fmus.devices import DEVICES
from sessions.protocols.base import ParameterSpec
from twin import i18n

if TYPE_CHECKING:
    from twin.page import Page

# the protocols' units as the therapist reads them
UNIT_SYMBOLS = {"deg": "°", "deg/s": "°/s", "N.m": "N·m"}


def kind_label(kind: str, lang: str = i18n.DEFAULT_LANGUAGE) -> str:
    """The kind's label: the registry's (English), or the catalogue's "kind.<kind>"."""
    if kind not in DEVICES:
        return kind
    return DEVICES[kind].label if lang == i18n.DEFAULT_LANGUAGE else \
        i18n.text(lang, f"kind.{kind}")


def joint_label(kind: str, joint: str, lang: str = i18n.DEFAULT_LANGUAGE) -> str:
    """What a telemetry angle is, where it is not the plain joint angle: the registry's
    words (English), or the catalogue's "joint.<kind>.<joint>"."""
    if kind not in DEVICES:
        return joint
    return DEVICES[kind].joint_label(joint) if lang == i18n.DEFAULT_LANGUAGE else \
        i18n.text(lang, f"joint.{kind}.{joint}")


def phase_label(page: Page, phase: str) -> str:
    """A protocol's phase in the page's language (as the protocol names it if the
    catalogue does not know it)."""
    key = f"phase.{phase}"
    return page.t(key) if key in i18n.CATALOGUE else phase


def state_label(page: Page, label: str) -> str:
    """A device's or session's state (its backend label) in the page's language."""
    return page.t(f"state.{label}")


def protocol_title(name: str, lang: str = i18n.DEFAULT_LANGUAGE) -> str:
    """A protocol's title (its own, in English; the catalogue's "protocol.<name>")."""
    key = f"protocol.{name}"
    return i18n.text(lang, key) if key in i18n.CATALOGUE else name.replace("_", " ")


def description(spec: ParameterSpec, lang: str = i18n.DEFAULT_LANGUAGE) -> str:
    """A parameter's description in `lang` (the hint of its field)."""
    return i18n.text(lang, f"parameter.{spec.description}")


def choice_label(value: str, lang: str = i18n.DEFAULT_LANGUAGE) -> str:
    """One of a parameter's choices as a field shows it."""
    return i18n.text(lang, f"choice.{value}")


def parameter_label(spec: ParameterSpec, detailed: bool = False,
                    lang: str = i18n.DEFAULT_LANGUAGE) -> str:
    """A short label with its unit; the description becomes the hint. `detailed`: up to
    the second comma of the description (to tell two alike labels apart)."""
    # device notes go in the hint
    words = re.sub(r"\s*\([^)]*\)", "", description(spec, lang))
    parts = [p.strip() for p in words.split(",")]
    text = ", ".join(parts[:2]) if detailed else parts[0]
    # the English descriptions are the protocols' own; the Spanish ones are written short
    if len(text) > 40 and lang == i18n.DEFAULT_LANGUAGE:
        name = spec.name
        for suffix in ("_deg", "_dps", "_nm", "_m", "_s"):  # the unit is shown after it
            name = name.removesuffix(suffix)
        text = name.replace("_", " ")
    return text + unit_text(spec, brackets=True)


def unit_text(spec: ParameterSpec, brackets: bool = False) -> str:
    """' (°)', ' (%)', ' (s)' … after a label (`brackets`) or ' °', ' %' after a number;
    nothing for a count or a choice."""
    if is_share(spec):
        unit = "%"
    elif spec.unit in ("", "1"):
        return ""
    else:
        unit = UNIT_SYMBOLS.get(spec.unit, spec.unit)
    return f" ({unit})" if brackets else ("" if unit == "°" else " ") + unit


def is_share(spec: ParameterSpec) -> bool:
    """A 0–1 parameter shown to the therapist as a percentage (assist gains)."""
    return spec.unit == "1" and spec.minimum == 0.0 and spec.maximum == 1.0
