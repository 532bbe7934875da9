"""Headless replay of a stored session, and its comparison with the record.

A simulated session is a pure function of its parameters, its patient's
profile (with the seed) and the timeline of commands its device accepted —
the protocol's setpoints and cues and every therapist change, each at the
control tick it took effect (sessions/runner.py logs them from the device's
acknowledgements). Replay rebuilds the simulated device from the stored
parameters, re-applies that timeline at the same ticks, runs as fast as the
CPU allows, and compares every channel of every sample bit for bit; the
first difference is reported with its time, channel and both values. The
metrics are recomputed from the replayed telemetry and compared too.

A session recorded from a real device has nothing to re-simulate: its
metrics are recomputed from the recorded motion (the twin's human-torque
estimate) and compared with the stored ones.
"""

from __future__ import annotations

import dataclasses
import sqlite3
from collections import defaultdict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fmus.devices import device as device_spec
from fmus.virtual_device import BATCH
from sessions import assist_as_needed, store
from sessions.metrics import session_metrics
from sessions.protocols import PROTOCOLS, protocol_class
from sessions.reported_parameters import parameter_set
from sessions.simulated.virtual import simulated_device
from sessions.simulated_patient import PatientProfile
from sessions.telemetry import read_telemetry

# The event that says where a session began on its device's own tick counter (a device
# process that ran before the session): its details' TICK_OFFSET, 0 without the event.
DEVICE_CLOCK_EVENT = "device_clock"
TICK_OFFSET = "tick_offset"


def tick_offset(events: list[store.Event]) -> int:
    return next((int(e.details[TICK_OFFSET]) for e in events
                 if e.kind == DEVICE_CLOCK_EVENT), 0)


@dataclass
class Divergence:
    tick: int
    time_s: float
    channel: str
    stored: float
    replayed: float


@dataclass
class ReplayReport:
    session_id: int
    samples: int
    divergence: Divergence | None
    metric_differences: dict[str, tuple[float, float]] = field(default_factory=dict)
    simulated: bool = True

    @property
    def identical(self) -> bool:
        return self.divergence is None and not self.metric_differences

    def summary(self) -> str:
        if self.identical:
            what = "every channel of" if self.simulated else "the metrics of"
            return (f"session {self.session_id}: replay identical ({what} {self.samples} "
                    "samples)")
        lines = [f"session {self.session_id}: replay DIFFERS"]
        d = self.divergence
        if d is not None:
            lines.append(f"  first divergence at tick {d.tick} (t = {d.time_s:.3f} s), "
                         f"channel {d.channel}: stored {d.stored!r}, replayed {d.replayed!r}")
        for name, (old, new) in sorted(self.metric_differences.items()):
            lines.append(f"  metric {name}: stored {old!r}, recomputed {new!r}")
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        return {"session": self.session_id, "identical": self.identical,
                "samples": self.samples, "simulated": self.simulated,
                "first_divergence": dataclasses.asdict(self.divergence)
                if self.divergence else None,
                "metric_differences": {k: {"stored": a, "recomputed": b}
                                       for k, (a, b) in self.metric_differences.items()}}


def rebuild_device(model: Mapping[str, Any], device_options: Mapping[str, Any] | None = None,
                   parameter_overrides: Mapping[str, float] | None = None) -> Any:
    """The simulated device of a stored session, built with the options it was built
    with (optionally altered, to ask 'what if'; an altered replay is expected to
    diverge)."""
    kind = model["kind"]
    parameters = dataclasses.replace(device_spec(kind).default_parameters(),
                                     **model["parameters"], **(parameter_overrides or {}))
    profile = PatientProfile(**model["patient_profile"])
    options = dict(model.get("device_options") or {}) | dict(device_options or {})
    return simulated_device(kind, parameters, profile, options)


def on_device_clock(command: store.DeviceCommand, offset: int) -> store.DeviceCommand:
    """A logged command on a device whose tick counter was `offset` at session tick 0:
    its tick, and a late setpoint's stamp (the sample it was valid for), shifted."""
    args = command.arguments
    if command.command == "set_setpoint" and len(args) > 2:
        args = [*args[:2], args[2] + offset]
    return dataclasses.replace(command, tick=command.tick + offset, arguments=args)


def replay_commands(dev: Any, commands: list[store.DeviceCommand], n: int,
                    on_sample: Callable[[int, np.ndarray], bool],
                    progress: Callable[[float, float], None] | None = None) -> None:
    """Tick the device n times, applying each command before the tick it
    took effect at; `on_sample(tick, row)` returns False to stop early.
    Stepped a state batch at a time where no command falls inside the batch
    (a device stepped whole or tick by tick gives the same samples)."""
    by_tick: dict[int, list[store.DeviceCommand]] = defaultdict(list)
    for c in commands:
        by_tick[c.tick].append(c)
    inside = {t - k for t in by_tick for k in range(1, BATCH)}  # batch starts to split
    done = 0
    while done < n:
        start = dev.tick_count
        for c in by_tick.get(start, ()):
            getattr(dev, c.command)(*c.arguments)
        whole = n - done >= BATCH and start not in inside and hasattr(dev, "step_batch")
        rows = dev.step_batch() if whole else dev.tick()[None]
        for i, row in enumerate(rows):
            if not on_sample(start + i + 1, row):
                return
        done += len(rows)
        if progress and done % 1000 < len(rows):
            progress(done * dev.dt, n * dev.dt)


def _protocol_results(conn: sqlite3.Connection, session: store.Session,
                      channels: Mapping[str, np.ndarray], events: list[store.Event]
                      ) -> dict[str, tuple[float, str]]:
    """The protocol's own findings (an assessment's results, a training mode's measures)
    from the record, as the session's end found them: its protocol rebuilt with the stored
    settings on the device's mechanical range, as a session starts. A recording of no
    protocol of ours (a real device's session run elsewhere) has none."""
    if session.protocol not in PROTOCOLS:
        return {}
    model = session.model
    kind, joints = model["kind"], tuple(model["joints"])
    settings = {name: p.value
                for name, p in store.get_protocol_parameters(conn, session.id).items()}
    mechanical = device_spec(kind).mechanical_ranges(parameter_set(kind, model["parameters"]))
    protocol = protocol_class(session.protocol)(kind, joints, settings, mechanical)
    body_mass_kg = store.get_patient(conn, session.patient_id).body_mass_kg
    return protocol.results(channels, events, 1.0 / session.control_rate_hz,
                            model["parameters"], body_mass_kg)


def _metric_differences(conn: sqlite3.Connection, session: store.Session,
                        channels: Mapping[str, np.ndarray]) -> dict[str, tuple[float, float]]:
    model = session.model
    events = store.list_events(conn, session.id)
    recomputed = session_metrics(model["kind"], tuple(model["joints"]), channels,
                                 1.0 / session.control_rate_hz, events, model["parameters"])
    recomputed.setdefault(None, {}).update(_protocol_results(conn, session, channels, events))
    stored = store.list_metrics(conn, session.id)
    diffs = assist_as_needed.replay_differences(conn, session, recomputed, channels)
    for m in stored:
        values = recomputed.get(m.repetition, {})
        if m.name not in values:
            diffs[f"{m.name}[{m.repetition}]"] = (m.value, float("nan"))
        elif values[m.name][0] != m.value:
            diffs[f"{m.name}[{m.repetition}]"] = (m.value, values[m.name][0])
    return diffs


def replay_session(conn: sqlite3.Connection, session_id: int,
                   progress: Callable[[float, float], None] | None = None,
                   device_options: Mapping[str, Any] | None = None,
                   parameter_overrides: Mapping[str, float] | None = None) -> ReplayReport:
    session = store.get_session(conn, session_id)
    recorded = read_telemetry(conn, session_id)
    device_record = store.get_device(conn, session.device_id)
    n = len(recorded.ticks)
    if not device_record.simulated:
        return ReplayReport(session_id, n, None,
                            _metric_differences(conn, session, recorded.channels), False)
    model = session.model
    names = list(model["channels"])
    stored = np.column_stack([recorded.channels[c] for c in names]) if n else np.zeros((0, 0))
    replayed = np.empty_like(stored)
    first: list[Divergence] = []
    dev = rebuild_device(model, device_options, parameter_overrides)

    def compare(tick: int, row: np.ndarray) -> bool:
        i = tick - 1
        if i >= n:
            return False
        if int(recorded.ticks[i]) != tick:
            raise store.StoreError(f"session {session_id}: telemetry tick {recorded.ticks[i]} "
                                   f"where {tick} was expected (a gap in the record)")
        replayed[i] = row
        same = row.view(np.uint64) == stored[i].view(np.uint64)
        if not same.all():
            c = int(np.flatnonzero(~same)[0])
            first.append(Divergence(tick, tick / session.control_rate_hz, names[c],
                                    float(stored[i, c]), float(row[c])))
            return False
        return True

    # a device that ran before the session: the same idle ticks first, then the commands
    # at their ticks on the device's counter
    offset = tick_offset(store.list_events(conn, session_id))
    commands = [on_device_clock(c, offset) for c in store.list_device_commands(conn, session_id)]
    try:
        if offset:
            replay_commands(dev, [], offset, lambda _tick, _row: True)
        replay_commands(dev, commands, n, lambda tick, row: compare(tick - offset, row),
                        progress)
    finally:
        dev.close()
    if first:
        return ReplayReport(session_id, n, first[0])
    channels = {c: replayed[:, k].copy() for k, c in enumerate(names)}
    return ReplayReport(session_id, n, None, _metric_differences(conn, session, channels))
