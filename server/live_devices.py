"""The devices a session can run on: one in this process, or one on the Zenoh network.

Both deliver their samples and safety events to a `DeviceSink` (the SessionManager) from
their own threads, and give the session a `DeviceLink` for commands.
"""

from __future__ import annotations

import sqlite3
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any, Protocol

import numpy as np

from fmus.devices import device as device_spec
from server.derived_channels import DerivedChannels
from server.protocol import DeviceInfo, channel_names, samples_to_rows
from server.recent_telemetry import RecentTelemetry
from sessions import store
from sessions.device_interface import Ack
from sessions.headless import patient_profile, simulated_device_for
from sessions.reported_parameters import check_model_parameters
from sessions.runner import DeviceLink, model_parameters, profile_dict
from sessions.safety import SafetyEvent
from sessions.simulated.virtual import VirtualDevice, simulated_device

BATCH_TICKS = 10  # a paced local device delivers 10 ticks (10 ms) at a time, like device_host
MAX_BACKLOG_S = 0.5  # a local device further behind than this re-anchors its clock


class DeviceSink(Protocol):
    """Where a live device delivers: the SessionManager."""

    def feed(self, device_id: str, generation: int, first_seq: int, rows: np.ndarray,
             seqs: np.ndarray | None = None) -> None: ...
    def device_event(self, device_id: str, generation: int, tick: int,
                     event: SafetyEvent) -> None: ...
    def has_session(self, device_id: str) -> bool: ...
    def recent(self, device_id: str) -> RecentTelemetry: ...


class LiveDevice(Protocol):
    """A device the manager can run sessions on: an in-process VirtualDevice or a Zenoh
    device. It pushes samples into its sink's `feed(device_id, generation, first_seq, rows)`."""

    device_id: str
    kind: str
    joints: tuple[str, ...]
    channels: tuple[str, ...]
    simulated: bool
    source: str
    dt: float
    mechanical_range: np.ndarray
    has_patient_cue: bool  # a simulated patient that can be told what to do
    reports_events: bool  # safety events with their reasons (else read from the flags)
    # Sample seq k is the sample that ends control period k (1-based), as the runner counts.
    # An ack's tick is the device's tick counter when it applied the command (the command
    # acts on sample tick + 1) plus `ack_lead`: 0 for VirtualDevice, 1 over the wire,
    # whose acks name the first sample that reflects the command.
    ack_lead: int

    def link(self) -> DeviceLink: ...
    def model_parameters(self) -> dict[str, float]: ...
    def patient_profile(self) -> dict[str, Any] | None: ...
    # what a simulated device was built with for the session (the side it is worn on),
    # for the session's record; None when not known
    def device_options(self) -> dict[str, Any] | None: ...
    def notices(self) -> tuple[str, ...]: ...  # for each session's record, at its start
    def prepare(self, conn: sqlite3.Connection, patient: store.Patient, seed: int,
                plant: Mapping[str, float], options: Mapping[str, Any] | None = None
                ) -> None: ...
    def release(self) -> None: ...
    def connection(self) -> str: ...
    def attach(self, sink: DeviceSink) -> None: ...
    def close(self) -> None: ...


class LockedLink:
    """VirtualDevice's command methods, serialised with its control ticks. Nothing else
    touches the device during a session, so its command timeline replays it exactly. The
    device is looked up under the lock: `prepare` may have swapped it for a fresh one."""

    def __init__(self, owner: LocalDevice) -> None:
        self._owner = owner

    def _locked(self, command: Callable[[VirtualDevice], Ack]) -> Ack:
        with self._owner.lock:
            return command(self._owner.device)

    def set_setpoint(self, target: Any, velocity: Any = None, valid_from: int | None = None
                     ) -> Ack:
        return self._locked(lambda d: d.set_setpoint(target, velocity, valid_from))

    def set_mode(self, mode: Any, load_torque: Any = None) -> Ack:
        return self._locked(lambda d: d.set_mode(mode, load_torque))

    def set_patient_cue(self, target: Any, velocity: Any = None, push: Any = None,
                        completed: int | None = None, relaxed: bool = False,
                        maximal: bool = False) -> Ack:
        return self._locked(lambda d: d.set_patient_cue(target, velocity, push, completed,
                                                        relaxed, maximal))

    def set_assist_gain(self, joint: int | str, gain: float) -> Ack:
        return self._locked(lambda d: d.set_assist_gain(joint, gain))

    def set_range_of_motion(self, joint: int | str, low: float, high: float) -> Ack:
        return self._locked(lambda d: d.set_range_of_motion(joint, low, high))

    def start(self) -> Ack:
        return self._locked(lambda d: d.start())

    def pause(self) -> Ack:
        return self._locked(lambda d: d.pause())

    def stop(self) -> Ack:
        return self._locked(lambda d: d.stop())

    def emergency_stop(self, source: str = "console") -> Ack:
        return self._locked(lambda d: d.emergency_stop(source))

    def clear_emergency_stop(self, source: str = "console") -> Ack:
        return self._locked(lambda d: d.clear_emergency_stop(source))


class LocalDevice:
    """A VirtualDevice in this process, paced to real time by its own thread.

    It ticks in batches of 10 control periods against absolute deadlines and hands each
    batch to the manager; commands take the device lock, so they land between two ticks
    (≤ one control period late). Before a session it is rebuilt for the patient (body
    measures, affected side, seed), so every simulated session starts from a fresh device,
    as a replay does.
    """

    source = "in-process"
    simulated = True
    has_patient_cue = True
    reports_events = True
    ack_lead = 0

    def __init__(self, kind: str, device_id: str, device: VirtualDevice | None = None
                 ) -> None:
        self.kind = kind
        self.device_id = device_id
        self.lock = threading.RLock()
        self.device = device or simulated_device(kind, device_spec(kind).default_parameters())
        self.joints = self.device.joints
        self.channels = self.device.channels
        self.dt = self.device.dt
        self.mechanical_range = np.array(self.device.limits.mechanical_range)
        self.generation = 0
        self.resyncs = 0
        self._held = False
        self._sink: DeviceSink | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wire(self.device)

    def _wire(self, device: VirtualDevice) -> None:
        device.on_event = lambda tick, event: self._on_event(tick, event)

    def _on_event(self, tick: int, event: SafetyEvent) -> None:
        if self._sink is not None:
            self._sink.device_event(self.device_id, self.generation, tick, event)

    def attach(self, sink: DeviceSink) -> None:
        self._sink = sink
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=f"device-{self.device_id}",
                                            daemon=True)
            self._thread.start()

    def link(self) -> LockedLink:
        return LockedLink(self)

    def model_parameters(self) -> dict[str, float]:
        return model_parameters(self.device.parameters)

    def patient_profile(self) -> dict[str, Any] | None:
        return profile_dict(self.device.profile)

    def notices(self) -> tuple[str, ...]:
        return ()

    def connection(self) -> str:
        late = f", {self.resyncs} clock re-anchors" if self.resyncs else ""
        return f"in-process{late}"

    def device_options(self) -> dict[str, Any] | None:
        return dict(self.device.options) or None

    def prepare(self, conn: sqlite3.Connection, patient: store.Patient, seed: int,
                plant: Mapping[str, float], options: Mapping[str, Any] | None = None
                ) -> None:
        """A fresh device for this patient (and the protocol's plant parameters, e.g. the
        chair height, and its options, e.g. the side an assessment tests); it does not
        tick until `release()`."""
        fresh = simulated_device_for(conn, self.kind, patient.id, seed, plant=dict(plant),
                                     options=options)
        with self.lock:
            self._held = True
            old, self.device = self.device, fresh
            self.generation += 1
            self._wire(fresh)
        old.close()
        if self._sink is not None:
            self._sink.recent(self.device_id).clear()

    def release(self) -> None:
        with self.lock:
            self._held = False

    def _run(self) -> None:
        rows = np.empty((BATCH_TICKS, len(self.channels)))
        deadline = time.monotonic()
        while not self._stop.is_set():
            with self.lock:
                held, device, generation = self._held, self.device, self.generation
                first_seq = device.tick_count + 1
            n = 0
            if not held:
                for n in range(1, BATCH_TICKS + 1):
                    with self.lock:
                        if self.device is not device:
                            n -= 1
                            break
                        if self._sink is not None and not self._sink.has_session(
                                self.device_id):
                            device.keep_alive()  # idle: no session to fall silent
                        rows[n - 1] = device.tick()
                if n and self._sink is not None:
                    self._sink.feed(self.device_id, generation, first_seq, rows[:n])
            deadline += BATCH_TICKS * self.dt
            wait = deadline - time.monotonic()
            if wait > 0:
                self._stop.wait(wait)
            elif wait < -MAX_BACKLOG_S or held:
                deadline = time.monotonic()
                self.resyncs += 0 if held else 1

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        with self.lock:
            self.device.close()


class RemoteLiveDevice:
    """A device on the Zenoh network, through the DeviceDirectory's RemoteDevice proxy.

    Samples arrive from the directory (`on_samples`); seq is the device's sample counter,
    and the RemoteDevice's acks name the seq of the first sample that reflects a command.
    A simulated device that this server launched can be relaunched for the patient before a
    session (`relaunch(device_id, patient, seed, options)` returns the new proxy); any other device
    runs as it is.
    """

    source = "zenoh"
    reports_events = False  # protocol v1 carries the safety word, not the reasons
    ack_lead = 1

    def __init__(self, remote: Any, info: DeviceInfo, status: Callable[[], Any],
                 relaunch: Callable[[str, store.Patient, int, dict[str, Any]], Any] | None = None
                 ) -> None:
        self.remote = remote
        self.device_id = info.device_id
        self.generation = 0
        self._status = status
        self._relaunch = relaunch
        self._sink: DeviceSink | None = None
        self._profile: dict[str, Any] | None = None  # the simulated patient it was launched for
        self._options: dict[str, Any] | None = None  # and the options it was launched with
        self._adopt(info)

    def _adopt(self, info: DeviceInfo) -> None:
        """Everything that follows from the info document (it may change on a restart)."""
        self.info = info
        self.kind = info.kind.label
        self.joints = tuple(j.name for j in info.joints)
        self.simulated = info.simulated
        # PATIENT_CUE reaches a simulated device's patient; a real patient hears the therapist
        self.has_patient_cue = info.simulated
        self.dt = 1.0 / info.control_rate_hz
        self.mechanical_range = np.array([(j.min_rad, j.max_rad) for j in info.joints])
        self.parameter_report = check_model_parameters(self.kind, info.model_parameters)
        self._derived = DerivedChannels(self.kind, self.parameter_report.parameters(),
                                        self.joints, info.sensors, self.dt)
        self.channels = channel_names(self.joints, tuple(info.sensors)) + self._derived.names

    def attach(self, sink: DeviceSink) -> None:
        self._sink = sink

    def link(self) -> DeviceLink:
        return self.remote

    def model_parameters(self) -> dict[str, float]:
        # the complete set the twin uses: what fits the kind's set, defaults for the rest
        return model_parameters(self.parameter_report.parameters())

    def patient_profile(self) -> dict[str, Any] | None:
        return self._profile

    def notices(self) -> tuple[str, ...]:
        notice = self.parameter_report.notice()
        return () if notice is None else (notice,)

    def connection(self) -> str:
        st = self._status()
        if st is None:
            return "gone"
        age = ("" if st.last_rx_age_s is None
               else f", last state {st.last_rx_age_s * 1e3:.0f} ms ago")
        share = 100.0 * st.delivered_fraction
        return f"{st.state}, {share:.1f} % of samples delivered, {st.gaps} gaps{age}"

    def replace_remote(self, remote: Any, info: DeviceInfo) -> None:
        self.remote = remote
        self._adopt(info)
        self.generation += 1

    def device_options(self) -> dict[str, Any] | None:
        return self._options

    def prepare(self, conn: sqlite3.Connection, patient: store.Patient, seed: int,
                plant: Mapping[str, float], options: Mapping[str, Any] | None = None
                ) -> None:
        # A device over the wire is built as it is; protocol v1 cannot set plant parameters
        # (a simulated chair height stays the device's own). One this server launched is
        # relaunched with the options (the side it is worn on) and the patient.
        self._options = None
        if self._relaunch is None:
            return
        remote = self._relaunch(self.device_id, patient, seed, dict(options or {}))
        self._options = dict(options or {}) or None
        if remote is not self.remote:
            self.replace_remote(remote, remote.info)
        self._profile = profile_dict(patient_profile(patient, seed))
        if self._sink is not None:
            self._sink.recent(self.device_id).clear()

    def release(self) -> None:
        pass

    def on_samples(self, samples: np.ndarray) -> None:
        if self._sink is None or not len(samples):
            return
        if self._sink.recent(self.device_id).channels != self.channels:
            return  # a restart's new info is adopted, the manager's buffers not yet
        first_seq = int(samples["seq"][0])
        rows = self._derived.append(samples_to_rows(samples), first_seq)
        self._sink.feed(self.device_id, self.generation, first_seq, rows,
                        seqs=samples["seq"].astype(np.int64))

    def close(self) -> None:
        pass
