"""What the console may ask of the running system: the backend interface and its views.

The console (twin/) is written against `ConsoleBackend`, the SessionManager implements it.
States are enums; their `label` is the therapist's wording, for display only.
"""

from __future__ import annotations

import contextlib
import sqlite3
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any, Protocol

import numpy as np

from server.recent_telemetry import RecentTelemetry
from sessions import store
from sessions.assist_as_needed import AdaptationSettings
from sessions.device_interface import Ack


class SessionError(RuntimeError):
    """A session action that cannot be done; the message says why, in the therapist's words."""


class DeviceState(Enum):
    """A device as the therapist sees it (the value is its label)."""

    CONNECTING = "connecting"  # no sample yet
    OFFLINE = "offline"
    PREPARING = "preparing a session"
    IDLE = "idle"
    IDLE_HOLDING = "idle (holding)"  # no session: the watchdog hold is its rest
    RUNNING = "running"
    PAUSED = "paused"
    STOPPED = "stopped"
    EMERGENCY_STOP = "emergency stop"
    SAFE_STOP = "safe stop"
    WATCHDOG_HOLD = "watchdog hold"
    UNKNOWN = "unknown"

    @property
    def label(self) -> str:
        return self.value

    @property
    def held(self) -> bool:
        """Held by an e-stop or a safe stop: it must be cleared before it moves again."""
        return self in (DeviceState.EMERGENCY_STOP, DeviceState.SAFE_STOP)


class SessionState(Enum):
    """A session's state (the value is its label; an ended session's is also its status
    in the store)."""

    RUNNING = "running"
    PAUSED = "paused"
    # held for want of data (the device's watchdog or a lost device): resumed only when
    # the data flow again and by the therapist, or ended after SIGNAL_LOSS_LIMIT_S
    NO_DATA = "held: no data"
    EMERGENCY_STOP = "emergency stop"
    SAFE_STOP = "safe stop"
    COMPLETED = "completed"
    INCOMPLETE = "incomplete"
    STOPPED = "stopped"
    ABORTED = "aborted"

    @property
    def label(self) -> str:
        return self.value

    @property
    def ended(self) -> bool:
        return self in (SessionState.COMPLETED, SessionState.INCOMPLETE, SessionState.STOPPED,
                        SessionState.ABORTED)

    @property
    def held(self) -> bool:
        return self in (SessionState.EMERGENCY_STOP, SessionState.SAFE_STOP)


# The kinds of a device's connection irregularities (the receiver's and the missing ack):
# events of the running session's record, and a 'connection' notice when no session runs.
CONNECTION_EVENTS = ("gap", "duplicate", "out_of_order", "malformed", "restart", "lost",
                     "state_resumed", "ack_timeout")


@dataclass(frozen=True)
class Notice:
    """Something every console should show: what happened and what the system did."""

    kind: str  # runner/safety/protocol event kind, or 'device' / 'connection'
    message: str
    device_id: str | None = None
    session_id: int | None = None
    time_s: float | None = None  # session time of the event (device clock)


@dataclass(frozen=True)
class DeviceView:
    device_id: str  # opaque: never derived from patient data
    kind: str
    joints: tuple[str, ...]
    channels: tuple[str, ...]
    simulated: bool
    source: str  # 'in-process' or 'zenoh'
    state: DeviceState
    connection: str  # how well its telemetry arrives, in words
    mechanical_range: tuple[tuple[float, float], ...]  # rad per joint
    control_rate_hz: float
    session_id: int | None
    patient_id: int | None  # of the session it runs, if any


@dataclass(frozen=True)
class AdaptationView:
    """Assist-as-needed in a running session: switched on with these settings, and
    whether a therapist's change of k_g paused it."""

    settings: AdaptationSettings
    paused: bool


@dataclass(frozen=True)
class SessionView:
    session_id: int
    device_id: str
    kind: str
    patient_id: int
    patient_code: str
    protocol: str
    title: str
    parameters: dict[str, float | str]
    seed: int
    assist: dict[str, float]  # joint → k_g (0–1), as the device confirmed it
    range_of_motion: dict[str, tuple[float, float]]  # rad, as the device confirmed it
    state: SessionState
    phase: str
    repetition: int
    time_s: float  # session time of the last recorded sample
    samples: int
    completed: int = 0  # repetitions done
    outcome_reason: str = ""  # once ended: what happened and why, as stored
    assist_as_needed: AdaptationView | None = None  # None: off


class ConsoleBackend(Protocol):
    """Devices, patients and sessions, as the console drives them. Every method may be
    called from any thread; actions on a session block until the device acknowledged and
    raise SessionError (in the therapist's words) when they cannot be done."""

    def on_notice(self, listener: Callable[[Notice], None]) -> None: ...
    def on_state(self, listener: Callable[[], None]) -> None: ...

    def devices(self) -> list[DeviceView]: ...
    def recent(self, device_id: str) -> RecentTelemetry: ...
    def predicted_pose(self, device_id: str) -> np.ndarray | None: ...
    def has_session(self, device_id: str) -> bool: ...

    def reading(self) -> contextlib.AbstractContextManager[sqlite3.Connection]: ...
    def patients(self) -> list[store.Patient]: ...
    def add_patient(self, code: str, *, body_mass_kg: float, height_m: float, sex: str,
                    affected_side: str = ..., display_name: str | None = ...,
                    notes: str = ...) -> store.Patient: ...
    def update_patient(self, patient_id: int, changed_by: str, **changes: Any
                       ) -> store.Patient: ...
    def archive_patient(self, patient_id: int, changed_by: str, archived: bool = ...
                        ) -> store.Patient: ...
    def patient_changes(self, patient_id: int) -> list[store.PatientChange]: ...
    def save_plan(self, patient_id: int, kind: str, protocol: str,
                  settings: Mapping[str, Any]) -> store.Plan: ...

    def session(self, device_id: str) -> SessionView | None: ...
    def start_session(self, device_id: str, patient: int | str, protocol: str,
                      settings: Mapping[str, Any], *, started_by: str,
                      seed: int | None = ...) -> SessionView: ...
    def set_assist_gain(self, device_id: str, joint: str, gain: float,
                        changed_by: str, *, dragging: bool = ...) -> Ack: ...
    def set_range_of_motion(self, device_id: str, joint: str, low: float, high: float,
                            changed_by: str, *, dragging: bool = ...) -> Ack: ...
    def set_assist_as_needed(self, device_id: str, settings: AdaptationSettings | None,
                             changed_by: str) -> None: ...
    def pause(self, device_id: str, changed_by: str) -> Ack: ...
    def resume(self, device_id: str, changed_by: str) -> Ack: ...
    def stop(self, device_id: str, changed_by: str) -> SessionView: ...
    def emergency_stop(self, source: str, device_id: str | None = ...) -> dict[str, Ack]: ...
    def clear_emergency_stop(self, device_id: str, source: str) -> Ack: ...
