"""The console in a real browser: headless Debian Chromium driven by Playwright against
`python -m server.cli serve` on a loopback port, with the elbow device as a device_host process
over Zenoh (the real path). The tests run in file order on one server and one session:

    page loads, 3D canvas drawn → create a patient, start an elbow-assist session (SQLite)
    → k_g slider changes the human effort share (parameter-change log)
    → narrowing the range stops the joint at the new limit
    → a second page shows the same state; the e-stop halts the joint within 100 ms
    → the history lists the session, with its trend; names only when asked; CSV export

A stall of the loaded machine beyond the device's watchdog time holds the session for real
("held: no data" on the page); the tests resume it there as a therapist would
(`resume_holds`) and leave held samples out of what they measure.

Timings are measured on the device's clock from the stored telemetry (1 kHz), not on the
test's wall clock. Needs /usr/bin/chromium (apt-get install chromium).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TypeVar

import numpy as np
import pytest

from sessions import store
from sessions.device_interface import SafetyFlag
from sessions.lifecycle import held_mask
from sessions.telemetry import Telemetry, read_telemetry
from tests import support
from tests.browser_support import (
    CHROMIUM,
    LAUNCH_FLAGS,
    PAGE_LOAD_MS,
    VIEWPORT,
    SentValues,
    folder,
    row,
    status_text,
)

DEG = math.pi / 180
CODE = "P-BROWSER"

pytestmark = pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="needs Debian chromium")
sync_api = pytest.importorskip("playwright.sync_api")

T = TypeVar("T")

# Measured numbers, printed at the end of the module (pytest -s shows them).
MEASURED: dict[str, float] = {}


# The console whose page the tests' therapist watches (resume_holds), once it is open.
ATTENDED: list[Console] = []


def wait_until(condition: Callable[[], T], timeout_s: float, what: str) -> T:
    """support.wait_until, polling at 20 Hz (page and store reads are heavy); meanwhile a
    hold for want of data shown on the console's page is resumed there (resume_holds)."""
    def check() -> T:
        for console in ATTENDED:
            resume_holds(console)
        return condition()
    return support.wait_until(check, timeout_s, what, poll_s=0.05)


# --------------------------------------------------------------------------- fixtures


class Console:
    """The server process, its store and the first browser page."""

    def __init__(self, proc: subprocess.Popen[str], url: str, db: Path, page: object,
                 context: object, sent: SentValues) -> None:
        self.proc, self.url, self.db, self.page, self.context = proc, url, db, page, context
        self.sent = sent  # what the page sent the server, to click after it
        self.session_id: int | None = None
        self.resumed_at = 0.0  # when the test last pressed Resume (monotonic s)

    def read(self, fn: Callable[..., object]) -> object:
        conn = store.open_store(self.db, recover=False)
        try:
            return fn(conn)
        finally:
            conn.close()

    def telemetry(self) -> Telemetry:
        return self.read(lambda c: read_telemetry(c, self.session_id))  # type: ignore

    def changes(self) -> list[store.ParameterChange]:
        return self.read(lambda c: store.list_parameter_changes(c, self.session_id))  # type: ignore


@pytest.fixture(scope="module")
def console(built_fmus, browser_watch) -> Iterator[Console]:
    tmp = Path(tempfile.mkdtemp(prefix="exotwin-browser-"))
    serve = support.ServeProcess(tmp, ["elbow"])
    browser_watch.watch_server(serve.log)
    try:
        url = serve.wait_ready()
        assert url.startswith("http://127.0.0.1:")  # loopback by default
        bare, _, token = url.partition("/?token=")
        assert len(token) >= 32  # a fresh random access token in the printed URL
        with sync_api.sync_playwright() as pw:
            context = pw.chromium.launch_persistent_context(
                str(tmp / "chromium-profile"), executable_path=CHROMIUM, headless=True,
                args=LAUNCH_FLAGS, viewport=VIEWPORT)
            context.set_default_timeout(PAGE_LOAD_MS)  # screenshots and clicks too
            browser_watch.watch_context(context)
            page = context.new_page()
            sent = SentValues(page)
            refused = page.goto(bare)  # without the token: no console
            assert refused.status == 403 and "EMERGENCY STOP" not in page.content()
            started = time.monotonic()
            page.goto(url)
            page.get_by_role("button", name="EMERGENCY STOP").wait_for(timeout=PAGE_LOAD_MS)
            MEASURED["page_load_s"] = time.monotonic() - started
            assert "token" not in page.url  # kept as a cookie, not in the address bar
            console = Console(serve.proc, url, serve.db, page, context, sent)
            ATTENDED.append(console)
            yield console
            ATTENDED.clear()
            context.close()
    finally:
        code = serve.stop()
        print("\nmeasured:", json.dumps({k: round(v, 4) for k, v in MEASURED.items()}))
    log = serve.log.read_text()
    assert code == 0, log[-3000:]  # a clean shutdown ...
    assert "Traceback" not in log, log[-3000:]  # ... without errors


# --------------------------------------------------------------------------- page helpers


def canvas_pixels(page: object) -> np.ndarray:
    import io

    from PIL import Image

    png = page.locator("canvas").first.screenshot()  # type: ignore[attr-defined]
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)


def drag_range_thumb(page: object, label: str, thumb: int, value: float, lo: float,
                     hi: float) -> None:
    """Drag one handle of a two-handled range slider to `value` with the mouse."""
    control = row(page, label)
    track = control.locator(".multi-slider-track-container")
    track.scroll_into_view_if_needed()  # a mouse outside the page's window moves nothing
    box = track.bounding_box()
    handle = control.locator(".multi-slider-thumb").nth(thumb).bounding_box()
    x0, y = handle["x"] + handle["width"] / 2, handle["y"] + handle["height"] / 2
    x1 = box["x"] + (value - lo) / (hi - lo) * box["width"]
    page.mouse.move(x0, y)  # type: ignore[attr-defined]
    page.mouse.down()  # type: ignore[attr-defined]
    page.mouse.move(x1, y, steps=8)  # type: ignore[attr-defined]
    page.mouse.up()  # type: ignore[attr-defined]


def resume_holds(console: Console) -> None:
    """What a therapist does when the page announces a hold for want of data ('held: no
    data', with a Resume button): a stall of this loaded machine beyond the device's
    watchdog time makes the device hold for real. Resume, at most once a second (the
    server refuses it until the data flow again, and says so). The hold, its release
    and who released it stay in the session's record."""
    page = console.page
    if "held: no data" not in status_text(page):
        return
    button = page.get_by_role("button", name="Resume")
    if button.is_visible() and time.monotonic() - console.resumed_at > 1.0:
        console.resumed_at = time.monotonic()
        # the hold may end by itself (the data flow again) and hide the button before
        # the click lands: then there is nothing to resume, and the caller's next check
        # looks again (a click waiting for a button that went would wait its 120 s)
        try:
            button.click(timeout=2_000)
        except sync_api.TimeoutError:
            return
        MEASURED["holds_resumed_on_the_page"] = MEASURED.get("holds_resumed_on_the_page",
                                                             0) + 1


def unheld(console: Console, telemetry: Telemetry) -> np.ndarray:
    """Which samples were recorded while the session was not held (from its events)."""
    if telemetry.ticks.size == 0:  # nothing stored yet: the session has only just started
        return np.zeros(0, dtype=bool)
    events = console.read(lambda c: store.list_events(c, console.session_id))
    return ~held_mask(events, int(telemetry.ticks[-1]) + 1)[telemetry.ticks]  # type: ignore


def window_mean(telemetry: Telemetry, active: np.ndarray, channel: str, start: int,
                stop: int) -> float:
    """The mean over the samples in (start, stop] the session was not held for."""
    keep = (telemetry.ticks > start) & (telemetry.ticks <= stop) & active
    return float(telemetry.channels[channel][keep].mean())


def active_ticks_after(console: Console, tick: int) -> int:
    """Samples recorded after `tick` while the session was not held."""
    telemetry = console.telemetry()
    return int((unheld(console, telemetry) & (telemetry.ticks > tick)).sum())


# --------------------------------------------------------------------------- the tests


def test_page_loads_and_the_twin_is_drawn(console):
    page = console.page
    wait_until(lambda: "idle" in status_text(page), 20, "the elbow device to be listed")
    pixels = canvas_pixels(page)
    assert pixels.shape[0] > 300 and pixels.shape[1] > 300
    # not blank: the twin's colours are there, not one background shade
    MEASURED["canvas_pixel_std"] = float(pixels.std())
    colours = len(np.unique(pixels.reshape(-1, 3)[::7], axis=0))
    MEASURED["canvas_colours"] = colours
    assert pixels.std() > 5.0 and colours > 50
    assert "DEMO-01" in page.content()  # the demo patient, under its code


def test_create_patient_and_start_a_session_records_it(console):
    page = console.page
    form = folder(page, "New patient")
    row(form, "Code (pseudonym)").locator("input").fill(CODE)
    row(form, "Display name (optional)").locator("input").fill("Test Person")
    row(form, "Body mass (kg)").locator("input").fill("82")
    row(form, "Height (m)").locator("input").fill("1.81")
    form.get_by_role("combobox", name="Affected side").click()
    page.get_by_role("option", name="right").click()
    for value in (CODE, "Test Person", 82, 1.81, "right"):  # each at the server before
        console.sent.wait_for(value)  # the click that saves them
    page.get_by_role("button", name="Create patient").click()
    patient = wait_until(lambda: console.read(lambda c: next(
        (p for p in store.list_patients(c) if p.code == CODE), None)), 60, "the patient")
    assert (patient.body_mass_kg, patient.height_m, patient.affected_side) == (82.0, 1.81,
                                                                               "right")
    wait_until(lambda: page.get_by_role("combobox", name="Patient").input_value() == CODE, 5,
               "the new patient to be selected")

    # the protocol's parameters on the page: enough repetitions (5 s each) to outlast these
    # tests on a loaded machine, whose page may take minutes over them
    page.get_by_role("tab", name="Protocol").click()
    assert page.get_by_role("combobox", name="Protocol").input_value() == "Elbow assist"
    reps = page.get_by_role("textbox", name="repetitions", exact=True)
    since = console.sent.mark()
    reps.fill("60")
    console.sent.wait_for(60, "the repetitions", since)
    page.get_by_role("button", name="Start session").click()
    wait_until(lambda: "running" in status_text(page) and CODE in status_text(page), 30,
               "the session to run")
    sessions = console.read(lambda c: store.list_sessions(c, patient=CODE))
    assert len(sessions) == 1 and sessions[0].protocol == "elbow_assist"
    assert sessions[0].status == "running"
    console.session_id = sessions[0].id
    parameters = console.read(lambda c: store.get_protocol_parameters(c, console.session_id))
    assert parameters["reps"].value == 60 and parameters["period_s"].unit == "s"
    # the device is opaque, never the patient: no patient data in its id (the Zenoh keys)
    assert CODE not in sessions[0].device_id and sessions[0].device_id.startswith("el-")
    wait_until(lambda: active_ticks_after(console, 0) >= 2000, 60,
               "2 s of stored telemetry")
    telemetry = console.telemetry()
    assert np.all(np.diff(telemetry.ticks) == 1)
    angle = telemetry.channels["elbow_angle"][unheld(console, telemetry)]
    assert np.ptp(angle) > 10 * DEG  # the forearm moves


def test_moving_the_assist_slider_changes_the_effort_share(console):
    page = console.page
    page.get_by_role("tab", name="Assist & range").click()
    slider = row(page, "k_g elbow (%)").locator("[role=slider]")
    slider.wait_for()
    assert slider.get_attribute("aria-valuenow") == "50"  # the protocol's k_g
    # a stretch at 50 % to compare with: 1.5 s the session was not held for (a loaded
    # machine may hold it meanwhile, and then longer passes)
    wait_until(lambda: active_ticks_after(console, -1) >= 1500, 60, "1.5 s at 50 %")
    slider.focus()
    slider.press("End")  # → 100 %: the device carries all the static torque
    # a key press is a slider change like a drag's: logged once the control is quiet
    change = wait_until(lambda: next((c for c in console.changes()
                                      if c.name == "assist_gain.elbow"), None), 60,
                        "the change in the log")
    assert (change.old_value, change.new_value) == (0.5, 1.0)
    assert change.changed_by.startswith("console browser")
    wait_until(lambda: active_ticks_after(console, change.tick + 500) >= 2000, 60,
               "2 s of telemetry from 0.5 s after the change")
    telemetry = console.telemetry()
    active = unheld(console, telemetry)
    unheld_before = telemetry.ticks[active & (telemetry.ticks <= change.tick)]
    before = window_mean(telemetry, active, "elbow_effort_share", unheld_before[-1500] - 1,
                         change.tick)
    after = window_mean(telemetry, active, "elbow_effort_share", change.tick + 500,
                        int(telemetry.ticks[-1]))
    MEASURED["effort_share_at_kg_50"] = before
    MEASURED["effort_share_at_kg_100"] = after
    assert after < before - 0.1, (before, after)


def assist_commands(console: Console) -> list[float]:
    """The k_g values sent to the device, in order (the device command log)."""
    commands = console.read(lambda c: store.list_device_commands(c, console.session_id))
    return [float(c.arguments[1]) for c in commands if c.command == "set_assist_gain"]  # type: ignore


def test_a_k_g_drag_is_one_logged_change_and_a_typed_k_g_is_sent_once(console):
    page = console.page
    slider = row(page, "k_g elbow (%)")
    # the slider's own number box (which would send every keystroke) is not shown
    assert slider.locator(".mantine-NumberInput-input").is_hidden()
    logged = len([c for c in console.changes() if c.name == "assist_gain.elbow"])
    sent = len(assist_commands(console))
    # drag the real slider with the mouse from 100 % down to about 60 %
    slider.locator(".mantine-Slider-track").scroll_into_view_if_needed()
    track = slider.locator(".mantine-Slider-track").bounding_box()
    thumb = slider.locator("[role=slider]").bounding_box()
    y = thumb["y"] + thumb["height"] / 2
    page.mouse.move(thumb["x"] + thumb["width"] / 2, y)
    page.mouse.down()
    page.mouse.move(track["x"] + 0.6 * track["width"], y, steps=12)
    page.mouse.up()
    dropped = wait_until(lambda: [c for c in console.changes()
                                  if c.name == "assist_gain.elbow"][logged:], 60,
                         "the drag in the log")  # once 2 s of the session's time passed
    # after its last value: a bound only, as long as a loaded server's session thread lags
    values = wait_until(lambda: (v := assist_commands(console)[sent:]) and
                        v[-1] == dropped[0].new_value and v, 60, "the drag's commands stored")
    MEASURED["kg_values_sent_for_one_drag"] = len(values)
    assert len(dropped) == 1, [(c.old_value, c.new_value) for c in dropped]
    assert dropped[0].old_value == 1.0 and 0.5 < float(dropped[0].new_value) < 0.7
    assert len(values) >= 2  # the drag's values were sent for feel, not only its end
    # typing "70" sends nothing until it is committed, then 70 % once (never 7 %)
    box = row(page, "k_g elbow, typed (%)").locator("input")
    box.fill("")
    since = console.sent.mark()
    box.press_sequentially("70")
    console.sent.wait_for(70, "the typed k_g", since)  # the keystrokes at the server
    assert assist_commands(console)[sent + len(values):] == []
    page.get_by_role("button", name="Set typed k_g").click()
    typed = wait_until(lambda: [c for c in console.changes()
                                if c.name == "assist_gain.elbow"][logged + 1:], 10,
                       "the typed k_g in the log")
    assert [(c.old_value, c.new_value) for c in typed] == [(dropped[0].new_value, 0.7)]
    assert wait_until(lambda: assist_commands(console)[sent + len(values):], 60,
                      "the typed k_g's command stored") == [0.7]
    # back to 100 % for the tests that follow
    since = console.sent.mark()
    box.fill("100")
    console.sent.wait_for(100, "the typed k_g", since)
    page.get_by_role("button", name="Set typed k_g").click()
    wait_until(lambda: row(page, "k_g elbow (%)").locator("[role=slider]").get_attribute(
        "aria-valuenow") == "100", 60, "the slider at the confirmed 100 %")


def test_narrowing_the_range_stops_the_joint_at_the_new_limit(console):
    page = console.page
    wait_until(lambda: "phase rest" in status_text(page), 60,
               "the rest between sweeps")
    drag_range_thumb(page, "Range elbow (°)", thumb=1, value=70, lo=0, hi=150)
    # a drag sends the values it passes through, each applied at once; the log has one
    # change for it, from the range before to the last value
    def highs() -> list[store.ParameterChange]:
        return [c for c in console.changes() if c.name == "range_of_motion.elbow.high"]

    change = wait_until(lambda: highs() and highs()[-1], 60, "the range change in the log")
    new_high = float(change.new_value)
    assert len(highs()) == 1, [(c.old_value, c.new_value) for c in highs()]
    assert 60 * DEG < new_high < 80 * DEG, math.degrees(new_high)
    wait_until(lambda: active_ticks_after(console, change.tick + 300) >= 5000, 60,
               "a whole sweep at the new range")
    telemetry = console.telemetry()
    ticks, angle = telemetry.ticks, telemetry.channels["elbow_angle"]
    earlier = angle[ticks <= change.tick].max()
    later = angle[(ticks > change.tick + 300) & unheld(console, telemetry)].max()
    MEASURED["range_high_deg"] = math.degrees(new_high)
    MEASURED["max_angle_before_deg"] = math.degrees(earlier)
    MEASURED["max_angle_after_deg"] = math.degrees(later)
    assert earlier > new_high + 15 * DEG  # it used to go well past the new limit
    assert later < new_high + 2 * DEG  # and now stops at it
    assert later > new_high - 10 * DEG  # still moving up to it, not stuck low
    events = console.read(lambda c: [e.kind for e in store.list_events(c, console.session_id)])
    assert "safe_stop" not in events


def test_two_pages_agree_and_the_emergency_stop_halts_within_100_ms(console):
    page = console.page
    other = console.context.new_page()
    other.goto(console.url)
    other.get_by_role("button", name="EMERGENCY STOP").wait_for(timeout=PAGE_LOAD_MS)
    wait_until(lambda: f"session {console.session_id} ({CODE})" in status_text(other), 60,
               "the second page to show the running session")
    # a change on one page shows on the other
    other.get_by_role("tab", name="Assist & range").click()
    mirrored = row(other, "k_g elbow (%)").locator("[role=slider]")
    assert mirrored.get_attribute("aria-valuenow") == "100"
    slider = row(page, "k_g elbow (%)").locator("[role=slider]")
    slider.focus()
    for _ in range(3):
        slider.press("ArrowLeft")
    wait_until(lambda: mirrored.get_attribute("aria-valuenow") == "97", 5,
               "the other page's slider to follow")

    # e-stop mid-sweep, while the forearm moves fast: the test before narrowed the range
    # to about 65°, which the flexion reaches 1.3 s into the 4 s sweep, so the press is
    # sent 0.1 s into the sweep as the stored telemetry shows it (its ack came ~0.9 s
    # later on a quiet machine, in the middle of the flexion). It uses the page's
    # shortcut, Escape, which the page handles as the button: a click first waits for
    # the button to be stable, which on a loaded software-rendered page took 1-3 s and
    # landed the press where the joint stood at the limit (the button's click is tested
    # in test_console_views and test_console_panels_browser)
    def repetition_starts() -> list[int]:
        return [e.tick for e in console.read(lambda c: store.list_events(
            c, console.session_id, kind="repetition_start"))]

    page.evaluate("document.activeElement && document.activeElement.blur()")
    page.evaluate("document.addEventListener('keydown', () => "
                  "{ window.exotwinPressedAt = Date.now(); }, {capture: true, once: true})")
    seen = len(repetition_starts())
    start = wait_until(lambda: (ticks := repetition_starts()[seen:]) and ticks[0], 60,
                       "the next repetition to start")
    wait_until(lambda: active_ticks_after(console, start) >= 100, 60,
               "0.1 s of the sweep recorded")
    clicked, clicked_at = time.monotonic(), time.time()
    page.keyboard.press("Escape")
    pressed_at = page.evaluate("window.exotwinPressedAt") / 1000.0
    notice = other.get_by_text("confirmed in").first
    notice.wait_for(timeout=30_000)  # a bound: the loaded page may take seconds
    MEASURED["estop_click_to_other_page_notice_s"] = time.monotonic() - clicked
    # the server's own measure: button callback to every device's ack
    server_ms = float(notice.inner_text().split("confirmed in ")[1].split(" ms")[0])
    MEASURED["estop_callback_to_acks_ms"] = server_ms
    change = wait_until(lambda: next((c for c in console.changes()
                                      if c.name == "emergency_stop"), None), 5,
                        "the e-stop in the log")
    # the exercise gives up, the last half second is recorded and the session ends stopped
    MEASURED["estop_playwright_click_to_recorded_s"] = change.changed_at.timestamp() - clicked_at
    press_to_recorded = change.changed_at.timestamp() - pressed_at
    MEASURED["estop_browser_press_to_recorded_s"] = press_to_recorded
    wait_until(lambda: console.read(lambda c: store.get_session(
        c, console.session_id).status) == "stopped", 60, "the stored session to stop")
    telemetry = console.telemetry()
    ticks = telemetry.ticks
    flags = telemetry.channels["safety"].astype(int)
    velocity = telemetry.channels["elbow_velocity"]
    angle = telemetry.channels["elbow_angle"]
    after = ticks > change.tick
    assert not (flags[ticks <= change.tick] & SafetyFlag.ESTOP).any()
    assert (flags[after] & SafetyFlag.ESTOP).all()  # from the ack tick on, every sample
    moving = abs(velocity[ticks == change.tick][0])
    stopped = np.flatnonzero(after & (np.abs(velocity) < 0.05))
    halt_ms = float(ticks[stopped[0]] - change.tick)  # 1 tick = 1 ms
    MEASURED["estop_velocity_at_ack_rad_s"] = moving
    MEASURED["estop_halt_ms"] = halt_ms
    held = after & (ticks > change.tick + 100)
    MEASURED["estop_max_velocity_after_100ms_rad_s"] = float(np.abs(velocity[held]).max())
    MEASURED["estop_drift_after_100ms_deg"] = float(np.ptp(angle[held]) / DEG)
    # it was moving when the device acknowledged (faster than 0.1 rad/s from 0.25 s to
    # 1.35 s into the sweep)
    assert moving > 0.1
    assert halt_ms <= 100
    assert np.ptp(angle[held]) < 2 * DEG  # and it is held there
    assert ticks[-1] - change.tick >= 400

    # both pages show the device held; clearing it on the second shows on the first
    for p in (page, other):
        wait_until(lambda p=p: "emergency stop" in status_text(p) and "last session" in
                   status_text(p), 60, "the held device on both pages")
    other.get_by_role("button", name="Clear emergency stop").click()
    wait_until(lambda: "emergency stop" not in status_text(page).split("\n")[0], 60,
               "the first page to show the device released")
    events = console.read(lambda c: store.list_events(c, console.session_id))
    assert {"estop", "stopped", "finished"} <= {e.kind for e in events}
    # nothing held unannounced: every hold for want of data was shown on the page and
    # resumed there (resume_holds), and the record says so
    in_force = None  # the hold in force when the e-stop came
    for e in events:
        if e.kind == "held" and e.details["cause"] == "estop":
            break
        in_force = e.details["cause"] if e.kind == "held" else (
            None if e.kind == "released" else in_force)
    assert in_force is None, [(e.kind, e.tick, e.message) for e in events]
    released = [e for e in events if e.kind == "released"]
    MEASURED["holds_released"] = len(released)
    assert all(e.details["by"].startswith("console browser") for e in released)
    other.close()


def test_history_shows_the_session_with_its_trend_and_exports_csv(console):
    page = console.page
    assert "Test Person" not in page.content()  # names stay hidden ...
    page.get_by_role("tab", name="Patient").click()
    page.get_by_text("Show names").click()
    wait_until(lambda: "Test Person" in page.content(), 5, "the name, once asked for")
    assert page.get_by_role("combobox", name="Patient").input_value() == CODE
    other = console.context.new_page()  # another browser tab: its own console, no names
    other.goto(console.url)
    other.get_by_role("tab", name="Patient").click()
    other.get_by_text("Show names").wait_for(timeout=PAGE_LOAD_MS)
    assert "Test Person" not in other.content()
    other.close()
    page.get_by_text("Show names").click()
    wait_until(lambda: "Test Person" not in page.content(), 5, "the name to hide again")

    page.get_by_role("tab", name="History").click()
    table = page.locator("table").filter(has_text="elbow assist")
    wait_until(lambda: table.count() == 1 and "stopped" in table.inner_text(), 60,
               "the session in the history table")
    assert str(console.session_id) in table.inner_text()
    assert page.locator(".js-plotly-plot").count() >= 1  # the metric's trend
    # each metric by its clinical name and unit, as the full history names it
    metric = page.get_by_role("combobox", name="Metric")
    assert metric.input_value() == "Patient's share of the effort, elbow (%)"
    metric.click()
    options = page.get_by_role("option").all_inner_texts()
    page.keyboard.press("Escape")
    assert "Range of motion, elbow (°)" in options, options
    assert not [o for o in options if "_" in o], options  # no stored name
    # the trend under the full view's stated rule: this module's one session was stopped,
    # so it is shown but no baseline is claimed from it
    summary = page.locator("p").filter(has_text="Baseline: the first completed session").first
    summary.wait_for(timeout=60_000)
    assert "Patient's share of the effort, elbow (%)" in summary.inner_text()
    assert "no completed session to count yet" in summary.inner_text()
    with page.expect_download(timeout=20_000) as download:
        page.get_by_role("button", name="Telemetry CSV").click()
    lines = Path(download.value.path()).read_text().splitlines()
    assert download.value.suggested_filename == (
        f"{CODE}_session{console.session_id}_telemetry.csv")
    assert lines[0].startswith("tick,time_s,t,safety,run_state,elbow_angle")
    assert len(lines) - 1 == len(console.telemetry())  # every stored sample
