"""Assist-as-needed: k_g adapted after each repetition toward the therapist's target,
within the therapist's bounds.

The therapist switches it on for a session with a target (the share of the range the
repetitions reach, the patient's effort share, or the tracking error), the lowest and
highest k_g of each joint, and the largest change of k_g per repetition. After each
repetition the runner measures the last `window` repetitions from their recorded
telemetry (the very values the session's per-repetition metrics store at its end) and
moves each joint's k_g toward the target: more assistance when the repetitions fall
short of the range, when the patient works harder than the target share, or tracks
worse than the target error; less when the reverse. Every change is logged with its
reason in words, and the numbers in it are the recorded repetitions'.

Decisions are made at repetition boundaries from recorded data only, in device time,
and sent as ordinary k_g commands: a replay, which re-applies the device's command log,
reproduces them bit for bit (sessions/replay.py). A therapist's own change of k_g always
wins: it pauses the adaptation until the therapist switches it on again.
"""

from __future__ import annotations

import functools
import math
import sqlite3
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from fmus.devices import device
from sessions import store
from sessions.metrics import Metrics, refuse_implausible, repetition_windows, window_metrics
from sessions.telemetry import read_telemetry

BY = "assist-as-needed"  # the changed_by of its changes in the parameter-change log
SWITCH_EVENT = "assist_as_needed"  # switched on, off, or paused by the therapist
CHANGE_EVENT = "assist_adapted"  # one automatic change of k_g, with its reason

# what the target measures: its unit as shown, the change of k_g per unit of error, and
# the error within which k_g is left alone (so it does not dither about the target)
TARGETS = {
    "range": ("fraction of the range", 1.0, 0.02),
    "effort_share": ("effort share", 1.0, 0.02),
    "tracking_error": ("deg RMS", 0.02, 0.5),
}
TARGET_LIMITS = {"range": (0.05, 1.0), "effort_share": (0.0, 1.0),
                 "tracking_error": (0.1, 90.0)}


class AdaptationRefused(ValueError):
    """Assist-as-needed cannot be switched on as asked: the one line says why."""


def check_adaptable(protocol: Any) -> None:
    """AdaptationRefused unless `protocol` (a running TherapyProtocol) has k_g to adapt:
    an assessment's procedure is fixed."""
    if not protocol.assist_gains() or protocol.category == "assessment":
        raise AdaptationRefused(f"{protocol.title} has no k_g to adapt")


@functools.cache
def gain_limits(kind: str) -> tuple[float, float]:
    """The k_g (0-1) a device of `kind` takes: the declared range of its device
    definition's assist_gain input, beyond which its firmware and the wire refuse one."""
    gain = next(v for v in device(kind).device_definition().variables
                if v.name == "assist_gain")
    assert gain.min is not None and gain.max is not None
    return float(gain.min), float(gain.max)


@dataclass(frozen=True)
class AdaptationSettings:
    """The therapist's switch: the target, the bounds of k_g per joint (0-1), the largest
    change of k_g per repetition (0-1) and how many repetitions are averaged."""

    target: str
    target_value: float  # a fraction of the range, an effort share, or deg RMS
    min_gain: dict[str, float]
    max_gain: dict[str, float]
    max_step: float = 0.05
    window: int = 3

    def check(self, kind: str, gains: Mapping[str, float]) -> AdaptationSettings:
        """These settings for a device of `kind` whose k_g in force are `gains`, or a
        one-line AdaptationRefused saying what is wrong: bounds the device would refuse (its
        gain_limits), a k_g outside its new bounds (the adaptation never leaves them, nor
        jumps into them)."""
        joints = device(kind).joints
        lowest, highest = gain_limits(kind)
        if self.target not in TARGETS:
            raise AdaptationRefused(f"assist-as-needed target {self.target!r} is not one of "
                             f"{', '.join(TARGETS)}")
        low, high = TARGET_LIMITS[self.target]
        if not low <= self.target_value <= high:
            raise AdaptationRefused(f"the {self.target.replace('_', ' ')} target "
                             f"{self.target_value:g} is outside [{low:g}, {high:g}]")
        if set(self.min_gain) != set(joints) or set(self.max_gain) != set(joints):
            raise AdaptationRefused(f"assist-as-needed needs the bounds of k_g of "
                             f"{', '.join(joints)}")
        for j in joints:
            if not lowest <= self.min_gain[j] <= self.max_gain[j] <= highest:
                raise AdaptationRefused(f"the bounds of k_g of {j} must satisfy "
                                 f"{percent(lowest)} <= minimum <= maximum <= "
                                 f"{percent(highest)} % (the {kind} device's), not "
                                 f"{percent(self.min_gain[j])}-{percent(self.max_gain[j])} %")
        if not 0.01 <= self.max_step <= 1.0:
            raise AdaptationRefused(f"the largest change of k_g per repetition must be 1-100 %, "
                             f"not {percent(self.max_step)} %")
        if not 1 <= self.window <= 20:
            raise AdaptationRefused(f"assist-as-needed averages 1-20 repetitions, not "
                             f"{self.window}")
        for j in joints:
            if j not in gains:
                raise AdaptationRefused(f"the protocol sets no k_g of {j}: nothing to adapt")
            if not self.min_gain[j] <= gains[j] <= self.max_gain[j]:
                raise AdaptationRefused(f"k_g of {j} is {percent(gains[j])} %, outside the bounds "
                                 f"{percent(self.min_gain[j])}-{percent(self.max_gain[j])} "
                                 "%: set it within them first")
        return self

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> AdaptationSettings:
        return cls(str(values["target"]), float(values["target_value"]),
                   {j: float(v) for j, v in values["min_gain"].items()},
                   {j: float(v) for j, v in values["max_gain"].items()},
                   float(values.get("max_step", 0.05)), int(values.get("window", 3)))

    def describe(self) -> str:
        bounds = ", ".join(f"{j} {percent(self.min_gain[j])}-{percent(self.max_gain[j])} %"
                           for j in self.min_gain)
        return (f"target {target_text(self.target, self.target_value)}, k_g within "
                f"{bounds}, at most {percent(self.max_step)} % per repetition, over the "
                f"last {self.window} repetition{'s' if self.window > 1 else ''}")


@dataclass(frozen=True)
class Measure:
    """One joint in one repetition: the share of the asked range it reached (its range
    of motion over the setpoint's), the patient's effort share and the RMS tracking
    error (deg); None where the repetition's human torque was refused as implausible."""

    range_reached: float
    effort_share: float | None
    tracking_error_deg: float

    def value(self, target: str) -> float | None:
        return {"range": self.range_reached, "effort_share": self.effort_share,
                "tracking_error": self.tracking_error_deg}[target]


@dataclass(frozen=True)
class Adaptation:
    """One automatic change of one joint's k_g (0-1), and why."""

    joint: str
    before: float
    after: float
    repetitions: tuple[int, ...]
    measured: dict[str, float | None]
    reason: str

    def details(self) -> dict[str, Any]:
        return {"joint": self.joint, "before": self.before, "after": self.after,
                "repetitions": list(self.repetitions), "measured": self.measured}


def percent(gain: float) -> str:
    """k_g (0-1) as the percent it is shown in: whole, or to a tenth."""
    return f"{100 * gain:.1f}".removesuffix(".0")


def target_text(target: str, value: float) -> str:
    if target == "range":
        return f"{100 * value:.0f} % of the range"
    if target == "effort_share":
        return f"effort share {value:.2f}"
    return f"tracking error {value:.1f} deg RMS"


def _window(conn: sqlite3.Connection, session_id: int, kind: str, joints: Sequence[str],
            dt: float, model_parameters: Mapping[str, float], body_mass_kg: float,
            window: slice) -> tuple[Metrics, dict[str, np.ndarray], slice]:
    """The metrics of the samples `window` of a session from its committed telemetry
    (less a human torque implausible for the patient, as the stored ones), with the
    channels read (from the sample before the window) and the window in them."""
    offset = max(window.start - 1, 0)  # the sample before: its torque estimate needs it
    telemetry = read_telemetry(conn, session_id, since_tick=offset + 1)  # sample i: tick i+1
    keep = telemetry.ticks <= window.stop
    channels = {name: values[keep] for name, values in telemetry.channels.items()}
    events = store.list_events(conn, session_id)
    metrics = window_metrics(kind, joints, channels, dt, events, model_parameters, window,
                             offset)
    refuse_implausible({0: metrics}, joints, body_mass_kg)
    return metrics, channels, slice(window.start - offset, window.stop - offset)


def measure_repetition(conn: sqlite3.Connection, session_id: int, kind: str,
                       joints: Sequence[str], dt: float, model_parameters: Mapping[str, float],
                       body_mass_kg: float, window: slice) -> dict[str, Measure]:
    """The measures of the repetition of samples `window` from the committed telemetry."""
    metrics, channels, local = _window(conn, session_id, kind, joints, dt, model_parameters,
                                       body_mass_kg, window)
    return measures_of(metrics, channels, joints, local)


def repetitions_since(conn: sqlite3.Connection, session_id: int, since_tick: int
                      ) -> dict[int, dict[str, float]]:
    """The metrics (name → value) of each repetition of a session, running or not, that
    began at or after `since_tick` and whose samples are all committed: what a change
    applied at that tick gave."""
    session = store.get_session(conn, session_id)
    model = session.model
    committed = conn.execute("SELECT coalesce(max(first_tick + n_samples - 1), 0) FROM "
                             "telemetry_chunks WHERE session_id = ?", (session.id,)
                             ).fetchone()[0]
    # every repetition with its end, then those wholly committed
    windows = repetition_windows(store.list_events(conn, session.id), 2**62)
    body_mass_kg = store.get_patient(conn, session.patient_id).body_mass_kg
    out = {}
    for rep, window in sorted(windows.items()):
        if window.start >= since_tick and window.stop <= committed:
            metrics, _, _ = _window(conn, session.id, model["kind"], model["joints"],
                                    1.0 / session.control_rate_hz, model["parameters"],
                                    body_mass_kg, window)
            out[rep] = {name: value for name, (value, _unit) in metrics.items()}
    return out


def measures_of(metrics: Mapping[str, Any], channels: Mapping[str, np.ndarray],
                joints: Sequence[str], window: slice) -> dict[str, Measure]:
    """Per joint, the measures of one repetition from its metrics (name → (value, unit)
    or value) and its channels' samples `window` (for the range the setpoint asked)."""
    def value(name: str) -> float | None:
        v = metrics.get(name)
        return None if v is None else float(v[0] if isinstance(v, tuple) else v)

    out = {}
    for j in joints:
        asked = math.degrees(float(np.ptp(channels[f"{j}_setpoint"][window])))
        rom = value(f"rom_{j}")
        error = value(f"tracking_error_rms_{j}")
        if rom is None or error is None or asked <= 0:
            continue
        out[j] = Measure(rom / asked, value(f"effort_share_{j}"), error)
    return out


@dataclass
class AssistAsNeeded:
    """The adaptation of one session, switched on: what it has measured since, and
    whether a therapist's change paused it."""

    settings: AdaptationSettings
    history: list[tuple[int, dict[str, Measure]]] = field(default_factory=list)
    paused: bool = False

    def after_repetition(self, repetition: int, measures: Mapping[str, Measure],
                         gains: Mapping[str, float]) -> list[Adaptation]:
        """The changes of k_g (`gains`: those in force) after `repetition`; none while
        paused."""
        if self.paused:
            return []
        self.history.append((repetition, dict(measures)))
        recent = self.history[-self.settings.window:]
        changes = []
        for joint in self.settings.min_gain:
            seen = [(rep, m[joint]) for rep, m in recent if joint in m]
            change = self._decide(joint, seen, gains[joint])
            if change is not None:
                changes.append(change)
        return changes

    def _decide(self, joint: str, seen: list[tuple[int, Measure]], gain: float
                ) -> Adaptation | None:
        s = self.settings
        values = [m.value(s.target) for _, m in seen]
        if not seen or any(v is None for v in values):
            return None
        measured = float(np.mean(values))
        error = measured - s.target_value
        _, per_unit, dead_band = TARGETS[s.target]
        if abs(error) <= dead_band:
            return None
        # more help when the repetitions fall short of the range, the patient works
        # harder than the target share, or tracks worse than the target error
        help_needed = -error if s.target == "range" else error
        # in whole percent, as k_g is shown and set (so 60 - 5 is 55 %, not 54.999…)
        step = math.floor(min(abs(help_needed) * per_unit, s.max_step) * 100 + 1e-9)
        moved = (round(100 * gain, 6) + math.copysign(step, help_needed)) / 100
        after = min(max(moved, s.min_gain[joint]), s.max_gain[joint])
        if step == 0 or after == gain:
            return None
        reps = tuple(rep for rep, _ in seen)
        summary = self._summary(seen)
        side = "below" if error < 0 else "above"
        reason = (f"{joint} k_g {percent(gain)} -> {percent(after)} %: the last "
                  f"{_count(len(reps))} {summary}, {side} the "
                  f"{target_text(s.target, s.target_value)} target")
        return Adaptation(joint, gain, after, reps,
                          {"range_reached": _mean([m.range_reached for _, m in seen]),
                           "effort_share": _mean([m.effort_share for _, m in seen]),
                           "tracking_error_deg": _mean([m.tracking_error_deg
                                                        for _, m in seen])}, reason)

    @staticmethod
    def _summary(seen: list[tuple[int, Measure]]) -> str:
        reached = _mean([m.range_reached for _, m in seen])
        share = _mean([m.effort_share for _, m in seen])
        error = _mean([m.tracking_error_deg for _, m in seen])
        assert reached is not None and error is not None
        effort = "" if share is None else f" at effort share {share:.2f}"
        return (f"reached {100 * reached:.0f} % of the range{effort} with "
                f"{error:.1f} deg RMS tracking error")


def _count(n: int) -> str:
    return "repetition" if n == 1 else f"{n} repetitions"


def _mean(values: Sequence[float | None]) -> float | None:
    if any(v is None for v in values):
        return None
    return float(np.mean([float(v) for v in values if v is not None]))


def rerun(events: Sequence[Any], metrics: Mapping[int | None, Mapping[str, Any]],
          channels: Mapping[str, np.ndarray], joints: Sequence[str],
          planned_repetitions: float) -> list[tuple[str, dict[str, Any]]]:
    """The adaptation made again from a session's record alone: its switch events (the
    settings and the k_g in force when switched on, the therapist's pauses), the
    repetitions' metrics (`metrics`: by repetition, a human torque implausible for the
    patient already taken out) and the channels' setpoints; (reason, details) of each
    change, in order, to compare with the logged ones (replay does)."""
    windows = repetition_windows(events, 2**62)
    adaptation: AssistAsNeeded | None = None
    gains: dict[str, float] = {}
    made = []
    for e in events:
        if e.kind == SWITCH_EVENT:
            if e.details.get("paused") and adaptation is not None:
                adaptation.paused = True
            elif e.details.get("on"):
                adaptation = AssistAsNeeded(AdaptationSettings.from_dict(
                    e.details["settings"]))
                gains = {j: float(g) for j, g in e.details["gains"].items()}
            else:
                adaptation = None
        rep = (e.details or {}).get("repetition")
        if e.kind != "repetition_end" or adaptation is None or rep not in windows \
                or rep >= planned_repetitions or rep not in metrics:
            continue
        measures = measures_of(metrics[rep], channels, joints, windows[rep])
        for change in adaptation.after_repetition(rep, measures, gains):
            gains[change.joint] = change.after
            made.append((change.reason, change.details()))
    return made


def replay_differences(conn: sqlite3.Connection, session: store.Session,
                       metrics: Mapping[int | None, Mapping[str, Any]],
                       channels: Mapping[str, np.ndarray]) -> dict[str, tuple[float, float]]:
    """Replay's check: each logged automatic change against the adaptation rerun on the
    replayed record (`metrics`: recomputed from it), as (logged k_g, rerun k_g) by
    'assist_as_needed[N]' where they differ (NaN: a change only one of them made)."""
    events = store.list_events(conn, session.id)
    logged = [(e.message, e.details) for e in events if e.kind == CHANGE_EVENT]
    if not logged and not any(e.kind == SWITCH_EVENT for e in events):
        return {}
    joints = session.model["joints"]
    per_repetition = {r: dict(v) for r, v in metrics.items() if r is not None}
    refuse_implausible(per_repetition, joints,  # as the runner measured them
                       store.get_patient(conn, session.patient_id).body_mass_kg)
    reps = store.get_protocol_parameters(conn, session.id).get("reps")
    made = rerun(events, per_repetition, channels, joints,
                 math.inf if reps is None else float(reps.value))
    out = {}
    for i in range(max(len(made), len(logged))):
        a = logged[i] if i < len(logged) else None
        b = made[i] if i < len(made) else None
        if a != b:
            out[f"assist_as_needed[{i + 1}]"] = (
                math.nan if a is None else float(a[1]["after"]),
                math.nan if b is None else float(b[1]["after"]))
    return out
