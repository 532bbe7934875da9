"""How a stored result or session metric reads in a report or on the console: its human
name, its value in its display unit, and for a result that is only a lower bound (a
patient stronger than the device holds, sessions/assessments/isometric_strength.py) that
it is one.

A stored name is a quantity with its qualifiers, in one of these shapes (the
assessments' modules make them):

    QUANTITY_DIRECTION_AT_JOINT   peak_torque_flexion_90_elbow (isometric: at 90°; at
                                  90 °/s for a protocol that TESTS_AT_SPEEDS, isokinetic)
    QUANTITY_SPEED_JOINT          flexion_extension_ratio_60_elbow
    QUANTITY_LEVEL_JOINT          catch_angle_fast_elbow (a stretch speed's level)
    QUANTITY_JOINT                passive_stiffness_elbow, rom_elbow
    QUANTITY                      duration

`result_name` takes a name apart (None for a name it does not know); `result_label`
says it in English. The console says it in Spanish from the same parts (twin/i18n.py).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from sessions.protocols import PROTOCOLS

# a result named so is the least the patient has: the device's limit cut the test short
LOWER_BOUND = "at_least_"
LEVELS = ("slow", "medium", "fast")  # the passive stretches' speeds
# the heading of every session's own measures, after the protocol's results
SESSION_MEASURES = "Session measures"


@dataclass(frozen=True)
class Quantity:
    label: str  # English
    scale: float = 1.0  # stored value × scale = shown value
    unit: str | None = None  # shown unit where it is not the stored one's (a share in %)


# quantity → how it reads. The assessments' results, the training modes' own measures
# and the common session metrics (sessions/metrics.py)
QUANTITIES: dict[str, Quantity] = {
    # isometric strength, isokinetic test
    "peak_torque": Quantity("Peak torque"),
    "at_least_peak_torque": Quantity("Peak torque"),
    "peak_torque_per_kg": Quantity("Peak torque per kg of body mass"),
    "time_to_peak": Quantity("Time to peak torque"),
    "cv_peak_torque": Quantity("Coefficient of variation of the peaks", 100.0, "%"),
    "trials": Quantity("Contractions done"),
    "trials_not_held": Quantity("Contractions not counted"),
    "trials_at_device_limit": Quantity("Contractions at the device's limit"),
    "angle_of_peak": Quantity("Angle of peak torque"),
    "average_torque": Quantity("Average torque"),
    "work": Quantity("Work"),
    "mean_power": Quantity("Mean power"),
    "repetitions": Quantity("Repetitions done"),
    "flexion_extension_ratio": Quantity("Flexion/extension ratio of the peaks "
                                        "(agonist/antagonist)"),
    # passive stiffness and spasticity
    "passive_stiffness": Quantity("Passive stiffness"),
    "passive_damping": Quantity("Passive damping"),
    "passive_neutral_angle": Quantity("Passive neutral angle"),
    "residual_rms": Quantity("What the passive fit leaves (RMS)"),
    "stretch_speed": Quantity("Stretch speed"),
    "catches": Quantity("Stretches that caught"),
    "catch_angle": Quantity("Catch angle"),
    "catch_angle_fastest": Quantity("Catch angle at the fastest stretch (Tardieu R1)"),
    "reflex_detected": Quantity("Stretch reflex detected (1 yes, 0 no)"),
    "reflex_gain": Quantity("Reflex gain"),
    "reflex_threshold_velocity": Quantity("Reflex threshold velocity"),
    "reflex_latency": Quantity("Reflex latency"),
    # range of motion
    "passive_flexion_end": Quantity("Passive flexion end"),
    "passive_extension_end": Quantity("Passive extension end"),
    "active_flexion_end": Quantity("Active flexion end"),
    "active_extension_end": Quantity("Active extension end"),
    "passive_rom": Quantity("Passive range of motion"),
    "active_rom": Quantity("Active range of motion"),
    # reactive eccentric training
    "eccentric_work": Quantity("Eccentric work"),
    "eccentric_power": Quantity("Eccentric power"),
    # sit-to-stand, isometric holds (sessions/metrics.py's protocol-specific measures)
    "seat_off_time": Quantity("Seat-off time (from the session's start)"),
    "stand_up_duration": Quantity("Stand-up duration"),
    "sit_down_duration": Quantity("Sit-down duration"),
    "success": Quantity("Stood up (1 yes, 0 no)"),
    "hold_time": Quantity("Time held"),
    "hold_mean_human_torque": Quantity("Mean patient torque in the holds"),
    # every session's (SESSION_METRICS)
    "effort_share": Quantity("Patient's share of the effort", 100.0, "%"),
    "rom": Quantity("Range of motion"),
    "peak_human_torque": Quantity("Peak patient torque"),
    "mean_human_torque": Quantity("Mean patient torque"),
    "human_work": Quantity("Patient's work"),
    "human_power": Quantity("Patient's mean power"),
    "angle_at_peak_human_torque": Quantity("Angle at peak patient torque"),
    "time_of_peak_human_torque": Quantity("Time of peak patient torque"),
    "cov_peak_human_torque": Quantity("Variability of the peak patient torque between "
                                      "repetitions", 100.0, "%"),
    "cov_rom": Quantity("Variability of the range between repetitions", 100.0, "%"),
    "tracking_error_rms": Quantity("Tracking error (RMS)"),
    "peak_device_torque": Quantity("Peak device torque"),
    "mean_device_torque": Quantity("Mean device torque"),
    "device_work": Quantity("Device's work"),
    "device_power": Quantity("Device's mean power"),
    "human_torque_estimate_error_rms": Quantity("Error of the twin's patient-torque "
                                                "estimate (RMS)"),
    "duration": Quantity("Duration"),
}
SESSION_METRICS = frozenset([*list(QUANTITIES)[list(QUANTITIES).index("effort_share"):],
                             "repetitions"])
# stored unit → as shown
UNITS = {"N.m": "N·m", "N.m/kg": "N·m/kg", "N.m/rad": "N·m/rad", "N.m.s/rad": "N·m·s/rad",
         "deg": "°", "deg/s": "°/s", "1": ""}

_AT = re.compile(r"^(?P<q>[a-z_]+?)_(?P<direction>flexion|extension)_(?P<at>[0-9.]+)_"
                 r"(?P<joint>[a-z]+)$")
_SPEED = re.compile(r"^(?P<q>[a-z_]+?)_(?P<at>[0-9.]+)_(?P<joint>[a-z]+)$")
_LEVEL = re.compile(rf"^(?P<q>[a-z_]+?)_(?P<level>{'|'.join(LEVELS)})_(?P<joint>[a-z]+)$")
_JOINT = re.compile(r"^(?P<q>[a-z_]+)_(?P<joint>[a-z]+)$")


@dataclass(frozen=True)
class ResultName:
    """A stored name taken apart."""

    quantity: str  # a key of QUANTITIES
    joint: str | None = None
    direction: str | None = None  # flexion or extension
    at: float | None = None  # the test angle (deg) or speed (deg/s)
    at_unit: str = ""  # "°" or "°/s"
    level: str | None = None  # one of LEVELS


def result_name(name: str, protocol: str = "") -> ResultName | None:
    """`name` taken apart, a result of `protocol` (whose test points are speeds if it
    TESTS_AT_SPEEDS, angles otherwise). None for a name of no known quantity."""
    cls = PROTOCOLS.get(protocol)
    at_unit = "°/s" if getattr(cls, "TESTS_AT_SPEEDS", False) else "°"
    if name in QUANTITIES:
        return ResultName(name)
    if (m := _AT.match(name)) and m["q"] in QUANTITIES:
        return ResultName(m["q"], m["joint"], m["direction"], float(m["at"]), at_unit)
    if (m := _SPEED.match(name)) and m["q"] in QUANTITIES:
        return ResultName(m["q"], m["joint"], at=float(m["at"]), at_unit="°/s")
    if (m := _LEVEL.match(name)) and m["q"] in QUANTITIES:
        return ResultName(m["q"], m["joint"], level=m["level"])
    if (m := _JOINT.match(name)) and m["q"] in QUANTITIES:
        return ResultName(m["q"], m["joint"])
    return None


def at_text(parts: ResultName) -> str:
    """'90°', '60 °/s' (the test point as shown)."""
    assert parts.at is not None
    return f"{parts.at:g}{parts.at_unit}" if parts.at_unit == "°" else \
        f"{parts.at:g} {parts.at_unit}"


def result_label(name: str, protocol: str = "") -> str:
    """'Peak torque, flexion at 90°, elbow' (English), a result of `protocol`; the stored
    name itself for one of no known quantity."""
    parts = result_name(name, protocol)
    if parts is None:
        return name
    label = QUANTITIES[parts.quantity].label
    if parts.direction is not None:
        label += f", {parts.direction} at {at_text(parts)}"
    elif parts.at is not None:
        label += f", at {at_text(parts)}"
    if parts.level is not None:
        label += f", {parts.level} stretch"
    return label + (f", {parts.joint}" if parts.joint else "")


def value_text(value: float, unit: str) -> str:
    """'3.2 N·m' (in the unit as shown); a dimensionless value without a unit."""
    shown = UNITS.get(unit, unit)
    if shown == "":
        return f"{value:.4g}"
    return f"{value:.4g}{shown}" if shown == "°" else f"{value:.4g} {shown}"


def display(name: str, unit: str) -> tuple[float, str]:
    """(scale, unit shown) of a stored value: shown value = stored value × scale."""
    parts = result_name(name)
    quantity = QUANTITIES[parts.quantity] if parts is not None else Quantity(name)
    return quantity.scale, UNITS.get(quantity.unit or unit, quantity.unit or unit)


def result_value(name: str, value: float, unit: str) -> str:
    """A stored value as it reads, in its quantity's display unit (a share in %)."""
    scale, shown = display(name, unit)
    return value_text(value * scale, shown)


def shown_order(name: str) -> tuple[int, str, str, float, int]:
    """Sort key of a stored name: by its quantity in QUANTITIES' (clinical) order, then
    joint, direction, test angle or speed, and stretch speed; unknown names last."""
    parts = result_name(name)
    if parts is None:
        return (len(QUANTITIES), name, "", 0.0, 0)
    return (list(QUANTITIES).index(parts.quantity), parts.joint or "", parts.direction or "",
            parts.at or 0.0, LEVELS.index(parts.level) if parts.level else -1)


def is_session_metric(name: str) -> bool:
    """Whether `name` is one of every session's metrics (sessions/metrics.py), not a
    protocol's own result."""
    parts = result_name(name)
    return parts is not None and parts.quantity in SESSION_METRICS and parts.direction is None


def result_text(name: str, value: float, unit: str) -> str:
    """A result's value as it reads: 'at least 3.9 N·m (device limit)' for a lower
    bound."""
    text = result_value(name, value, unit)
    return f"at least {text} (device limit)" if name.startswith(LOWER_BOUND) else text
