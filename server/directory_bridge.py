"""The Zenoh devices a DeviceDirectory finds, as live devices of the SessionManager; and
for each real (not simulated) device its shadow twin. Session events also go out on the
network here, for clients other than this console."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from server.backend import Notice
from server.live_devices import RemoteLiveDevice
from server.session_manager import SessionManager
from sessions import store

log = logging.getLogger(__name__)


class DirectoryBridge:
    """Every device a DeviceDirectory finds becomes a RemoteLiveDevice of the manager.

    `relaunch(device_id, patient, seed, options)`, when given, restarts a simulated device this
    server launched, for the patient, and returns its new RemoteDevice; while it runs the
    device's disappearance is expected and not reported as a lost device.
    """

    def __init__(self, manager: SessionManager,
                 relaunch: Callable[[str, store.Patient, int, dict[str, Any]], Any] | None = None
                 ) -> None:
        self.manager = manager
        self.relaunch = relaunch
        self.directory: Any = None
        self.restarting: set[str] = set()
        self._devices: dict[str, RemoteLiveDevice] = {}
        self._shadows: dict[str, Any] = {}  # device id -> ShadowService, real devices only
        self._transport: Any = None
        self._lock = threading.Lock()

    def open(self, transport: Any, **options: Any) -> Any:
        from server.directory import DeviceDirectory

        options.setdefault("check_period_s", 0.02)
        self._transport = transport
        self.manager.shadow_source = self.predicted
        self.manager.on_notice(self._publish_session_event)
        self.manager.on_notice(self._shadow_patient)
        self.directory = DeviceDirectory(transport, on_change=self.on_change,
                                         on_samples=self.on_samples, on_event=self.on_event,
                                         **options)
        return self.directory

    def close(self) -> None:
        if self.directory is not None:
            self.directory.close()
        for shadow in self._shadows.values():
            shadow.close()

    def _publish_session_event(self, notice: Notice) -> None:
        """Every session's events also go out on exotwin/session/<id>/events, for any
        other client (a second console, a logger at another site)."""
        if notice.session_id is None or self._transport is None:
            return
        from server.protocol import encode_event, session_events_key

        event = {"type": notice.kind, "t": notice.time_s or 0.0, "message": notice.message,
                 "device": notice.device_id}
        try:
            self._transport.publish(session_events_key(str(notice.session_id)),
                                    encode_event(event))
        except Exception:  # a publishing failure must never disturb the session
            log.exception("session %s: event not published", notice.session_id)

    def _shadow_patient(self, notice: Notice) -> None:
        """A session starting on a shadowed device: its twin takes the patient's latest
        fitted model on the device's kind (sessions/identification/), or the device's own
        model when they have none."""
        shadow = self._shadows.get(notice.device_id or "")
        if notice.kind != "started" or notice.session_id is None or shadow is None:
            return
        from sessions.identification.models import latest_model

        try:
            with self.manager.reading() as conn:
                patient = store.get_session(conn, notice.session_id).patient_id
                fitted = latest_model(conn, patient, shadow.twin.kind)
        except Exception:  # the twin keeps its model; the session must not notice
            log.exception("session %s: no fitted model for the shadow", notice.session_id)
            return
        shadow.use_fitted(None if fitted is None else fitted.model)

    def predicted(self, device_id: str) -> np.ndarray | None:
        shadow = self._shadows.get(device_id)
        return None if shadow is None else shadow.predicted_angles

    def _shadow_for(self, info: Any) -> None:
        """Shadow mode: a device not simulated here gets its twin, which publishes what
        the hardware cannot measure (human torque share, model mismatch)."""
        if info.simulated or self._transport is None:
            return
        old = self._shadows.pop(info.device_id, None)
        if old is not None:  # a new token: its info may differ (another model, sensors)
            old.close()
        from server.shadow import ShadowService

        def flagged(event: Any) -> None:
            self.manager.notify_device(info.device_id, event.message, kind="shadow")

        try:
            self._shadows[info.device_id] = ShadowService(self._transport, info,
                                                          on_event=flagged)
        except (ValueError, RuntimeError) as exc:
            log.warning("%s: no shadow twin: %s", info.device_id, exc)

    def on_change(self, status: Any) -> None:
        device_id = status.device_id
        if status.state == "gone":
            if device_id not in self.restarting:
                self.manager.device_gone(device_id, f"device {device_id} left the network")
            return
        if status.state != "live":
            return
        remote = self.directory.device(device_id)
        if remote is None:
            return
        with self._lock:
            live = self._devices.get(device_id)
            adopted = live is None or live.remote is not remote
            if live is None:
                live = self._devices[device_id] = RemoteLiveDevice(
                    remote, remote.info, lambda: self.directory.status(device_id),
                    self.relaunch if remote.info.simulated else None)
            elif adopted:
                live.replace_remote(remote, remote.info)
            if adopted:
                self._shadow_for(remote.info)
        self.manager.add_device(live)
        if adopted:
            for notice in live.notices():
                self.manager.notify_device(device_id, f"{device_id}: {notice}")

    def on_samples(self, device_id: str, samples: np.ndarray) -> None:
        live = self._devices.get(device_id)
        if live is not None and live.remote is self.directory.device(device_id):
            live.on_samples(samples)
        shadow = self._shadows.get(device_id)
        if shadow is not None:
            shadow.feed(samples)

    def on_event(self, event: Any) -> None:
        if event.kind in ("appeared", "disappeared") and event.device_id in self.restarting:
            return
        if event.kind in ("appeared", "disappeared", "info_failed"):
            self.manager.notify_device(event.device_id, event.message)
        else:
            rx = event.receiver_event
            # 'resumed' is the therapist's word for a session; the stream's is its own
            kind = "state_resumed" if event.kind == "resumed" else event.kind
            details = {} if rx is None else {
                k: v for k, v in (("first_seq", rx.first_seq), ("last_seq", rx.last_seq),
                                  ("count", rx.count)) if v}
            # a restarted stream's seqs start afresh: they do not place it in the session
            at_seq = None if rx is None or kind == "restart" else rx.first_seq
            self.manager.connection_event(event.device_id, kind, event.message, at_seq,
                                          details)
            # a lost device's session is held (the device holds by its own watchdog if
            # it cannot hear us either) until the therapist resumes it (sessions/lifecycle)
            if event.kind == "lost":
                self.manager.device_lost(event.device_id, event.message)
            elif event.kind == "resumed":
                self.manager.device_back(event.device_id)
