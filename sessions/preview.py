"""What-if preview: the next repetitions of a session or plan with changed settings,
simulated with the patient's latest fitted model (sessions/identification/) on their
device's virtual-device FMU, before the therapist applies the change.

The run is a headless session like any other, but on a scratch store of its own: a
prediction is not a session and never enters the patient's file. Its wearer is the fitted
one where the fit determined a parameter (strength per direction, passive stiffness and
damping, reflex, delay, fatigue, the motor noise as the fit's residual); where it did not,
the simulated patient's default stands, and the preview lists those as assumed. Its device
has the fitted friction and backlash (sessions/identification/fitted_device.py), where the
fit determined them.
"""

from __future__ import annotations

import sqlite3
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fmus.devices import device as device_spec
from sessions import store
from sessions.headless import run_headless
from sessions.identification.fitted_device import fitted_device
from sessions.identification.models import FittedModel, latest_model
from sessions.identification.wearer_fit import stretch_signs
from sessions.protocols import protocol_class

GAIN_ALIAS = "k_g"  # sets every setting of the protocol's k_g at once (gain_settings)
# the settings that are a protocol's k_g: per joint (assist_gain, assist_gain_knee, ...),
# or one for every joint (the sit-to-stand's assist_level)
GAIN_SETTINGS = ("assist_gain", "assist_level")
# a protocol's count of repetitions, by the name it has (a CPM counts cycles)
REPETITION_SETTINGS = ("reps", "cycles")
SAFETY_EVENTS = ("safe_stop", "estop", "watchdog", "refused", "implausible")
# per-joint fitted estimates → the virtual device's wearer parameters
_FMU_NAMES = {"max_torque_positive": "wearer_capacity_positive",
              "max_torque_negative": "wearer_capacity_negative",
              "passive_stiffness": "wearer_passive_stiffness",
              "passive_damping": "wearer_passive_damping",
              "reflex_threshold": "wearer_reflex_threshold_velocity",
              "reflex_gain": "wearer_reflex_gain"}
_FAR = 10.0  # rad, the fit's reflex catch angle: the whole range
# fitted scalars → the simulated patient's profile fields (others share the name); a model
# fitted before the strength change was signed named it as the profile does
_PROFILE_NAMES = {"strength_loss_per_repetition": "fatigue_per_repetition"}


@dataclass(frozen=True)
class Source:
    """What is previewed: the settings of a stored session or of a patient's plan."""

    patient_id: int
    kind: str
    protocol: str
    settings: dict[str, Any]
    session_id: int | None = None
    from_plan: bool = False  # the settings are the patient's saved plan's


@dataclass
class Prediction:
    settings: dict[str, Any]
    # whole-session metrics by name (sessions/metrics.py), and each metric's mean over the
    # repetitions ("range reached" is the mean repetition's range, not the session's
    # widest swing, which one lucky repetition sets)
    metrics: dict[str, float]
    repetition_means: dict[str, float]
    safety_events: list[str]  # their messages
    outcome: str
    protocol: str
    outcome_reason: str = ""  # why it ended so, in the session record's words


def recorded_metrics(conn: sqlite3.Connection, session_id: int
                     ) -> tuple[dict[str, float], dict[str, float]]:
    """A session's whole-session metrics and their means over its repetitions."""
    whole: dict[str, float] = {}
    per: dict[str, list[float]] = {}
    for m in store.list_metrics(conn, session_id):
        if m.repetition is None:
            whole[m.name] = m.value
        else:
            per.setdefault(m.name, []).append(m.value)
    return whole, {name: float(sum(v) / len(v)) for name, v in per.items()}


@dataclass
class Preview:
    source: Source
    model_version: int
    changed: dict[str, Any]
    predicted: Prediction
    current: Prediction | None  # the source session as recorded, or the plan predicted
    assumed: list[str] = field(default_factory=list)
    previewed: Source | None = None  # what was predicted: the source, or another protocol

    def as_dict(self) -> dict[str, Any]:
        return {"patient_id": self.source.patient_id, "kind": self.source.kind,
                "protocol": self.source.protocol, "session": self.source.session_id,
                "predicted_protocol": self.predicted.protocol,
                "predicted_from_plan": None if self.previewed is None
                else self.previewed.from_plan,
                "model_version": self.model_version, "changed": self.changed,
                "settings": self.predicted.settings, "predicted": self.predicted.metrics,
                "predicted_repetition_means": self.predicted.repetition_means,
                "predicted_outcome": self.predicted.outcome,
                "predicted_outcome_reason": self.predicted.outcome_reason,
                "safety_events": self.predicted.safety_events,
                "current": None if self.current is None else {
                    "protocol": self.current.protocol,
                    "settings": self.current.settings, "metrics": self.current.metrics,
                    "repetition_means": self.current.repetition_means,
                    "outcome": self.current.outcome},
                "assumed": self.assumed}


def session_source(conn: sqlite3.Connection, session_id: int) -> Source:
    session = store.get_session(conn, session_id)
    settings = {name: p.value for name, p in
                store.get_protocol_parameters(conn, session_id).items()}
    return Source(session.patient_id, session.model["kind"], session.protocol, settings,
                  session_id)


def plan_source(conn: sqlite3.Connection, patient: int | str, protocol: str) -> Source:
    plans = [p for p in store.list_plans(conn, patient) if p.protocol == protocol]
    if not plans:
        raise ValueError(f"patient {patient} has no plan for {protocol}")
    plan = plans[0]
    return Source(store.get_patient(conn, patient).id, plan.kind, plan.protocol,
                  dict(plan.settings), from_plan=True)


def protocol_source(conn: sqlite3.Connection, source: Source, protocol: str) -> Source:
    """The same patient on the same kind of device with another `protocol`, at the
    settings of their saved plan of it, or else its defaults on the kind; a one-line
    ValueError for a protocol that does not run there."""
    cls = protocol_class(protocol)
    if source.kind not in cls.kinds:
        raise ValueError(f"protocol {protocol} does not run on {source.kind}; it runs on "
                         f"{', '.join(cls.kinds)}")
    plan = store.get_plan(conn, source.patient_id, source.kind, protocol)
    chosen = {} if plan is None else dict(plan.settings)
    # every setting, so that a change is made against the value it would run at
    settings = dict(cls.defaults_for(source.kind, chosen)) | chosen
    return Source(source.patient_id, source.kind, protocol, settings,
                  from_plan=plan is not None)


def repetition_setting(protocol: str) -> str | None:
    """The name of `protocol`'s count of repetitions; None if it has none."""
    known = {s.name for s in protocol_class(protocol).PARAMETERS}
    return next((name for name in REPETITION_SETTINGS if name in known), None)


def gain_settings(names: Iterable[str]) -> list[str]:
    """Those of a protocol's setting `names` that set its k_g, in order."""
    return sorted(n for n in names if n.startswith(GAIN_SETTINGS))


def changed_settings(source: Source, changes: Mapping[str, Any]) -> dict[str, Any]:
    """The source's settings with `changes` (k_g for every assist gain); a one-line
    ValueError for a setting the protocol does not have."""
    known = {s.name for s in protocol_class(source.protocol).PARAMETERS}
    out = dict(source.settings)
    for name, value in changes.items():
        targets = gain_settings(known) if name == GAIN_ALIAS else [name]
        for target in targets:
            if target not in known:
                raise ValueError(f"{source.protocol} has no setting {name!r}; it has "
                                 f"{', '.join(sorted(known))}")
            out[target] = value
        if not targets:
            raise ValueError(f"{source.protocol} has no assist gain to set")
    return out


def fitted_wearer(fitted: FittedModel, joints: tuple[str, ...], kind: str
                  ) -> tuple[dict[str, Any], dict[str, Any], list[str]]:
    """(profile fields, virtual-device options, what stayed assumed) of a fitted model."""
    estimates = fitted.model["wearer"]
    profile: dict[str, Any] = {}
    options: dict[str, Any] = {}
    assumed = []
    by_name: dict[str, dict[str, float]] = {}
    for e in estimates:
        if not e["identifiable"]:
            assumed.append(e["name"] + (f" ({e['joint']})" if e["joint"] else ""))
            continue
        if e["joint"] is None:
            profile[_PROFILE_NAMES.get(e["name"], e["name"])] = e["value"]
        else:
            by_name.setdefault(e["name"], {})[e["joint"]] = e["value"]
    for name, values in by_name.items():
        if len(values) == len(joints):  # a per-joint option is set whole or not at all
            options[_FMU_NAMES[name]] = [values[j] for j in joints]
        else:
            assumed.extend(f"{name} ({j})" for j in joints if j not in values)
    if "wearer_reflex_gain" in options:
        sign = stretch_signs(kind, len(joints), "extension")
        options["wearer_stretch_sign"] = sign.tolist()
        options["wearer_reflex_catch_angle"] = (-sign * _FAR).tolist()
    profile["noise_torque"] = min(fitted.model["residual_std_nm"], 50.0)
    device, not_fitted = fitted_device(kind, device_spec(kind).default_parameters(),
                                       fitted.model)
    return profile, options | device, assumed + not_fitted


def _predict(conn: sqlite3.Connection, source: Source, settings: dict[str, Any],
             profile: dict[str, Any], options: dict[str, Any]) -> Prediction:
    record = store.get_patient(conn, source.patient_id)
    with tempfile.TemporaryDirectory(prefix="exotwin-preview-") as scratch:
        sandbox = store.open_store(Path(scratch) / "preview.db")
        try:
            store.add_patient(sandbox, "PREVIEW", body_mass_kg=record.body_mass_kg,
                              height_m=record.height_m, sex=record.sex,
                              affected_side=record.affected_side)
            runner = run_headless(sandbox, source.kind, source.protocol, "PREVIEW", settings,
                                  seed=0, wearer=profile, device_options=options)
            sid = runner.session_id
            metrics, means = recorded_metrics(sandbox, sid)
            events = store.list_events(sandbox, sid)
            # the device's watchdog holding once the protocol is over (done, or ended
            # short) is its rest
            end = next((e.tick for e in events if e.kind in ("finished", *store.END_STATUSES)),
                       None)
            safety = [e.message for e in events if e.kind in SAFETY_EVENTS
                      and not (e.kind == "watchdog" and end is not None and e.tick >= end)]
            session = store.get_session(sandbox, sid)
        finally:
            sandbox.close()
    return Prediction(settings, metrics, means, safety, session.status, source.protocol,
                      session.outcome_reason)


def _with_repetitions(protocol: str, changes: Mapping[str, Any], repetitions: int | None
                      ) -> dict[str, Any]:
    if not repetitions:
        return dict(changes)
    name = repetition_setting(protocol)
    if name is None:
        raise ValueError(f"{protocol} has no count of repetitions to preview")
    return dict(changes) | {name: repetitions}


def preview(conn: sqlite3.Connection, source: Source, changes: Mapping[str, Any],
            repetitions: int | None = None, protocol: str | None = None) -> Preview:
    """Predict the next `repetitions` (default: the source's) with `changes`, of the
    source's protocol or of another `protocol` (protocol_source: the patient's plan of it,
    or its defaults, with `changes` on top); a one-line ValueError when the patient has
    no fitted model on the device."""
    fitted = latest_model(conn, source.patient_id, source.kind)
    if fitted is None:
        raise ValueError(f"no fitted model of this patient on {source.kind}: run "
                         "`exotwin identify` first")
    target = source if protocol in (None, source.protocol) else \
        protocol_source(conn, source, str(protocol))
    settings = changed_settings(target, _with_repetitions(target.protocol, changes,
                                                          repetitions))
    joints = device_spec(source.kind).joints
    profile, options, assumed = fitted_wearer(fitted, joints, source.kind)
    predicted = _predict(conn, target, settings, profile, options)
    if source.session_id is not None:
        whole, means = recorded_metrics(conn, source.session_id)
        current = Prediction(changed_settings(source, {}), whole, means, [],
                             store.get_session(conn, source.session_id).status,
                             source.protocol)
    else:
        current = _predict(conn, source, changed_settings(
            source, _with_repetitions(source.protocol, {}, repetitions)), profile, options)
    return Preview(source, fitted.version, dict(changes), predicted, current, assumed,
                   target)


def metric_names(kind: str) -> list[str]:
    """The predicted values a preview shows first, per joint of `kind`."""
    return [f"{m}_{j}" for j in device_spec(kind).joints
            for m in ("effort_share", "rom", "peak_human_torque", "peak_device_torque")]
