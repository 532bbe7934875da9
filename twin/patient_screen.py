"""The patient screen: a second view for the screen the patient faces, large and simple.

    browser /?view=patient[&lang=es][&device=ID] ─▶ web_assets/patient.html (the gate's Routes)
    page ─ websocket /patient-feed?lang=..&device=.. ─▶ PatientFeed.serve (viser's event loop)
    feed thread, every 1/FEED_HZ s: backend.session + RecentTelemetry.latest ─▶ patient_frame
        ─▶ JSON ─▶ each screen's newest frame ─▶ sent by the loop

What it shows: the target band (where the device leads the joint now, ± the tolerance) in
the allowed range, the actual angle, the repetition count, a word of encouragement and the
effort asked for (the share of the static torque the device leaves to the patient). No
names and no controls: the frame carries neither a patient's code nor anything to press.
The words come from twin/i18n.py in the language the page asks for.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, urlsplit

from websockets.asyncio.server import ServerConnection
from websockets.exceptions import ConnectionClosed

from server.backend import ConsoleBackend, DeviceView, SessionState
from sessions.review import exercised_joint
from twin.i18n import DEFAULT_LANGUAGE, LANGUAGES, text
from twin.pacing import PacedThread

log = logging.getLogger(__name__)

FEED_HZ = 50.0  # above the 30 updates/s a patient screen must receive, for a loaded machine
FEED_PATH = "/patient-feed"
VIEW = "patient"
PAGE = Path(__file__).resolve().parents[1] / "web_assets" / "patient.html"
DEFAULT_TOLERANCE_DEG = 5.0  # the band's half width where the protocol states none


def page_html() -> bytes:
    return PAGE.read_bytes()


def followed_device(devices: list[DeviceView], wanted: str | None) -> DeviceView | None:
    """The device asked for, else the one running a session, else the first."""
    if wanted:
        return next((d for d in devices if d.device_id == wanted), None)
    running = [d for d in devices if d.session_id is not None]
    ordered = sorted(running or devices, key=lambda d: (d.kind, d.device_id))
    return ordered[0] if ordered else None


def patient_frame(manager: ConsoleBackend, lang: str, wanted: str | None) -> dict[str, Any]:
    """What the patient screen shows now (degrees, whole numbers of repetitions, words)."""
    device = followed_device(manager.devices(), wanted)
    frame: dict[str, Any] = {"labels": {"target": text(lang, "screen.target"),
                                        "angle": text(lang, "screen.angle")}}
    if device is None:
        return {**frame, "message": text(lang, "screen.waiting")}
    view = manager.session(device.device_id)
    live = view is not None and not view.state.ended
    parameters = view.parameters if view is not None else {}
    joint = exercised_joint(device.kind, device.joints, parameters)
    j = device.joints.index(joint)
    lo, hi = (math.degrees(v) for v in device.mechanical_range[j])
    frame["scale"] = [lo, hi]
    recent = manager.recent(device.device_id)
    row = recent.latest()
    if row is not None:
        frame["angle"] = math.degrees(float(row[recent.index[f"{joint}_angle"]]))
        frame["sample"] = float(row[recent.index["t"]])
    if not live or view is None:
        done = view is not None and view.state is SessionState.COMPLETED
        return {**frame, "message": text(lang, "screen.done" if done else "screen.waiting")}
    frame["allowed"] = [math.degrees(v) for v in view.range_of_motion[joint]]
    tolerance = float(parameters.get("tolerance_deg", DEFAULT_TOLERANCE_DEG))
    setpoint_col = recent.index.get(f"{joint}_setpoint")
    if row is not None and setpoint_col is not None:
        target = math.degrees(float(row[setpoint_col]))
        frame["target"] = [target - tolerance, target + tolerance]
    reps = parameters.get("reps")
    if reps is not None:
        frame["reps"] = text(lang, "screen.reps", done=max(view.repetition, 0), total=reps)
    if joint in view.assist:
        share = round(100 * (1.0 - view.assist[joint]))
        frame["effort"] = text(lang, "screen.effort", share=share)
    frame["message"] = encouragement(lang, view.phase, frame.get("angle"), frame.get("target"),
                                     view.state)
    return frame


def encouragement(lang: str, phase: str, angle: float | None,
                  target: list[float] | None, state: SessionState) -> str:
    if state is not SessionState.RUNNING:
        return text(lang, "screen.waiting")
    if phase == "rest":
        return text(lang, "screen.rest")
    if angle is None or target is None or target[0] <= angle <= target[1]:
        return text(lang, "screen.encourage.good")
    return text(lang, "screen.encourage.push")


@dataclass
class _Screen:
    """One connected patient screen: what it asked for and the newest frame for it."""

    lang: str
    wanted: str | None
    ready: asyncio.Event = field(default_factory=asyncio.Event)
    frame: str = ""


class PatientFeed:
    """The websocket feed of the patient screens (a Routes feed). Frames are built on a
    thread of their own at FEED_HZ, not on viser's event loop (the backend takes locks the
    session thread holds) nor through a thread hop per frame (under load that hop alone
    held a screen below 30 updates/s); the loop only sends the newest one."""

    def __init__(self, manager: ConsoleBackend, loop: asyncio.AbstractEventLoop,
                 hz: float = FEED_HZ) -> None:
        self.manager, self.loop, self.period = manager, loop, 1.0 / hz
        self._screens: dict[int, _Screen] = {}
        self._lock = threading.Lock()
        self._seq = 0
        self._thread = PacedThread("patient-screens", self.period, self._step)

    def start(self) -> PatientFeed:
        self._thread.start()
        return self

    def close(self) -> None:
        self._thread.close()

    async def serve(self, connection: ServerConnection) -> None:
        query = dict(parse_qsl(urlsplit(connection.request.path).query)) \
            if connection.request else {}
        lang = query.get("lang", DEFAULT_LANGUAGE)
        screen = _Screen(lang if lang in LANGUAGES else DEFAULT_LANGUAGE,
                         query.get("device") or None)
        with self._lock:
            self._screens[id(screen)] = screen
        try:
            while True:
                await screen.ready.wait()
                screen.ready.clear()
                await connection.send(screen.frame)
        except ConnectionClosed:
            return
        finally:
            with self._lock:
                self._screens.pop(id(screen), None)

    def _step(self) -> None:
        with self._lock:
            screens = list(self._screens.values())
        if not screens:
            return
        self._seq += 1
        built: dict[tuple[str, str | None], str] = {}
        for screen in screens:
            asked = (screen.lang, screen.wanted)
            try:
                if asked not in built:
                    built[asked] = json.dumps(
                        {"seq": self._seq, **patient_frame(self.manager, *asked)})
            except Exception:  # one screen's failure is logged, the others go on
                log.exception("patient screen frame failed")
                continue
            screen.frame = built[asked]
            try:
                self.loop.call_soon_threadsafe(screen.ready.set)
            except RuntimeError:  # the loop closed: the server is stopping
                return
