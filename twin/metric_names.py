"""Metrics by their clinical names and display units, for the history view's chooser.

A stored metric is `<base>_<joint>` or `<base>` in the store's unit (sessions/metrics.py);
the therapist picks "Range of motion, elbow (°)". Only the metrics named here are offered:
the others stay in the CSV exports.
"""

from __future__ import annotations

from dataclasses import dataclass

from sessions.assessments.result_text import QUANTITIES
from twin import i18n
from twin.labels import joint_label


@dataclass(frozen=True)
class MetricName:
    label: str
    unit: str  # as shown
    scale: float = 1.0  # stored value × scale = shown value


def _named(base: str, unit: str, scale: float = 1.0) -> MetricName:
    """The metric's clinical name as the reports have it (sessions/assessments/
    result_text.py's QUANTITIES: one English name per metric)."""
    return MetricName(QUANTITIES[base].label, unit, scale)


# base name → how it is shown (stored units: deg, N.m, J, s, 1)
NAMES: dict[str, MetricName] = {
    "effort_share": _named("effort_share", "%", 100.0),
    "rom": _named("rom", "°"),
    "peak_human_torque": _named("peak_human_torque", "N·m"),
    "mean_human_torque": _named("mean_human_torque", "N·m"),
    "human_work": _named("human_work", "J"),
    "angle_at_peak_human_torque": _named("angle_at_peak_human_torque", "°"),
    "tracking_error_rms": _named("tracking_error_rms", "°"),
    "cov_rom": _named("cov_rom", "%", 100.0),
    "peak_device_torque": _named("peak_device_torque", "N·m"),
    "repetitions": _named("repetitions", ""),
    "duration": _named("duration", "s"),
}


def metric_label(metric: str, kind: str | None = None, lang: str = i18n.DEFAULT_LANGUAGE
                 ) -> tuple[str, MetricName] | None:
    """'Range of motion, elbow (°)' and its display rule, or None for a metric not offered
    (in `lang`: the Spanish names are twin/i18n.py's METRIC_NAMES_ES)."""
    for base, name in NAMES.items():
        joint = metric.removeprefix(f"{base}_") if metric.startswith(f"{base}_") else None
        if metric == base or (joint and "_" not in joint):
            where = ""
            if joint:
                where = ", " + (joint_label(kind, joint, lang) if kind is not None else joint)
            unit = f" ({name.unit})" if name.unit else ""
            return f"{base_label(base, lang)}{where}{unit}", name
    return None


def base_label(base: str, lang: str = i18n.DEFAULT_LANGUAGE) -> str:
    """A metric's clinical name without its joint and unit ('Range of motion')."""
    return NAMES[base].label if lang == i18n.DEFAULT_LANGUAGE else i18n.METRIC_NAMES_ES[base]
