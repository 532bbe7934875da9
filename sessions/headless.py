"""Run a protocol on an in-process simulated device as fast as the CPU allows."""

from __future__ import annotations

import dataclasses
import json
import sqlite3
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from fmus.anthropometry import Patient
from fmus.devices import device
from sessions import store
from sessions.assist_as_needed import AdaptationSettings, check_adaptable
from sessions.protocols import protocol_class
from sessions.runner import SessionInfo, SessionRunner, model_parameters, profile_dict
from sessions.simulated.virtual import simulated_device
from sessions.simulated_patient import PatientProfile

SETTLE_S = 0.5  # recorded after the protocol finishes, so the last motion is complete


def patient_profile(record: store.Patient, seed: int, strength: float = 1.0
                    ) -> PatientProfile:
    """The simulated patient of a stored patient's session (the same in-process and in a
    device process)."""
    return PatientProfile(strength=strength, affected_side=record.affected_side,  # type: ignore[arg-type]
                          seed=seed)


def _plain(options: Mapping[str, Any]) -> dict[str, Any]:
    """Device options as JSON values (a speed cap may be an array)."""
    return json.loads(json.dumps(dict(options), default=lambda v: np.asarray(v).tolist()))


def simulated_device_for(conn: sqlite3.Connection, kind: str, patient: int | str, seed: int,
                         strength: float = 1.0, plant: Mapping[str, float] | None = None,
                         options: Mapping[str, Any] | None = None,
                         wearer: Mapping[str, Any] | None = None) -> Any:
    """A simulated device scaled to a stored patient, with that patient's
    affected side and a seeded simulated patient; `plant` overrides model
    parameters the session sets (the chair height of a sit-to-stand), `wearer`
    fields of the simulated patient's profile (a known patient for an assessment)."""
    record = store.get_patient(conn, patient)
    body = Patient(body_mass=record.body_mass_kg, height=record.height_m,
                   sex=record.sex)  # type: ignore[arg-type]
    profile = dataclasses.replace(patient_profile(record, seed, strength), **(wearer or {}))
    parameters = dataclasses.replace(device(kind).for_patient(body), **(plant or {}))
    return simulated_device(kind, parameters, profile, dict(options or {}))


def run_headless(conn: sqlite3.Connection, kind: str, protocol_name: str, patient: int | str,
                 settings: Mapping[str, Any], seed: int = 0, max_duration_s: float = 600.0,
                 progress: Callable[[float, float], None] | None = None,
                 on_runner: Callable[[SessionRunner, Any], None] | None = None,
                 strength: float = 1.0, device_options: Mapping[str, Any] | None = None,
                 wearer: Mapping[str, Any] | None = None,
                 adaptation: AdaptationSettings | None = None) -> SessionRunner:
    """Validate everything first (nothing is written on a bad request), then run.
    `strength` scales the simulated patient's (fraction of a healthy person's);
    `device_options` go to the simulated device (a virtual device: values of its
    firmware parameters, e.g. a lower speed cap); `wearer`: fields of the simulated
    patient's profile (sessions/simulated_patient.py) beyond the stored patient's;
    `adaptation`: assist-as-needed switched on from the start."""
    cls = protocol_class(protocol_name)
    if kind not in cls.kinds:
        raise ValueError(f"protocol {protocol_name} does not run on {kind}; it runs on "
                         f"{', '.join(cls.kinds)}")
    store.get_patient(conn, patient)
    dev = simulated_device_for(conn, kind, patient, seed, strength,
                               plant=cls.plant_parameters(settings),
                               options=cls.simulated_options(settings) | dict(device_options or {}),
                               wearer=wearer)
    protocol = cls(kind, dev.joints, settings, dev.range_of_motion)
    if adaptation is not None:  # refused before anything is written
        check_adaptable(protocol)
        adaptation.check(kind, protocol.assist_gains())
    info = SessionInfo(kind=kind, joints=dev.joints, channels=dev.channels,
                       device_id=f"sim-{kind}", simulated=True,
                       control_rate_hz=1.0 / dev.dt,
                       model_parameters=model_parameters(dev.parameters),
                       patient_profile=profile_dict(dev.profile),
                       device_options=_plain(dev.options) or None)
    runner = SessionRunner(conn, dev, info, protocol, patient, seed, simulated_patient=True)
    dev.on_event = runner.device_event
    if on_runner:
        on_runner(runner, dev)
    try:
        runner.begin()
        if adaptation is not None:
            runner.switch_adaptation(adaptation, "the session's settings")
        settle = round(SETTLE_S / dev.dt)
        max_ticks = round(max_duration_s / dev.dt)
        # A virtual device steps a state batch at a time: the protocol steps on the
        # batch's last sample, so its commands take effect at the next batch's first
        # tick. The record ends exactly SETTLE_S after the protocol (samples the last
        # batch computed beyond that are not recorded). The Python device loop, until
        # every kind has firmware, steps tick by tick.
        advance = getattr(dev, "step_batch", None) or (lambda: dev.tick()[None])
        with store.commits_synced_at_exit(conn):  # finish's commits sync the run's
            while runner.tick < max_ticks and settle > 0:
                rows = advance()
                settling = protocol.done  # a safety event of this batch may have ended it
                rows = rows[:min(settle if settling else len(rows), max_ticks - runner.tick)]
                before = runner.tick
                runner.on_batch(rows)
                if settling:
                    settle -= len(rows)
                elif protocol.done:  # it ended at this batch's last sample
                    settle -= 1
                if progress and runner.tick // 1000 > before // 1000:
                    progress(runner.tick * dev.dt, max_duration_s)
        runner.finish(stopped_by=f"the {max_duration_s:g} s limit of a headless run")
    except BaseException as exc:
        if not runner.finished:
            runner.fail("the headless run", exc)
        raise
    finally:
        dev.close()
    return runner
