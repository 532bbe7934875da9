"""The console's views in a real browser (headless Debian Chromium, Playwright) against
`python -m server.cli serve` with all three demo devices as device processes over Zenoh:

    the twin of each device (body, exoskeleton, torque arcs, camera presets, measured rate)
    → pose updates a browser receives per second, on the page's own clock
    → the full-width history view over a store with headless sessions
    → the patient screen (?view=patient): large, no names, no controls, its own update rate
    → one emergency stop holds the three devices; each is released by its own clear

Screenshots of every view go to build/screenshots/ (ignored by git) for a person to look at.
Rates are measurements: printed at the end of the module (pytest -s), asserted only where
the margin is wide (see test_the_browser_receives_30_poses_per_second).
"""

from __future__ import annotations

import functools
import io
import json
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from tests import support
from tests.browser_support import CHROMIUM, LAUNCH_FLAGS, PAGE_LOAD_MS, VIEWPORT
from tests.browser_support import status_text as status
from tests.viser_wire import decode_frame

sync_api = pytest.importorskip("playwright.sync_api")
pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs Debian chromium")

SCREENSHOTS = support.REPO / "build" / "screenshots"
KINDS = ("elbow", "knee_ankle", "sit_to_stand")
MEASURED: dict[str, float] = {}
wait_until = functools.partial(support.wait_until, poll_s=0.05)


class Views:
    """The server, its store, the first page and what that page's websocket received."""

    def __init__(self, serve: support.ServeProcess, url: str, context: object,
                 page: object) -> None:
        self.serve, self.url, self.context, self.page = serve, url, context, page
        self.frames: list[tuple[float, list[dict]]] = []  # (monotonic s, messages)

    def listen(self, page: object) -> None:
        def on_socket(ws: object) -> None:
            ws.on("framereceived", lambda payload: self.frames.append(  # type: ignore
                (time.monotonic(), decode_frame(payload) if isinstance(payload, bytes)
                 else [])))
        page.on("websocket", on_socket)  # type: ignore[attr-defined]

    def pump(self) -> None:
        """Playwright's sync API delivers events during its calls: make one."""
        self.page.evaluate("1")  # type: ignore[attr-defined]

    def messages(self, since: int = 0) -> list[dict]:
        """What the first page received from frame `since` on (events delivered first)."""
        self.pump()
        return [m for _, batch in self.frames[since:] for m in batch]

    def received(self, since: int, predicate: Callable[[dict], bool]) -> bool:
        return any(predicate(m) for m in self.messages(since))


def headless_session(db: Path, protocol: str, kind: str, *settings: str, seed: int = 0
                     ) -> None:
    """A real session of the demo patient, run as fast as the CPU allows, into `db`."""
    args = [sys.executable, "-m", "server.cli", "run", protocol, "--device", kind,
            "--demo-patient", "--headless", "--db", str(db), "--seed", str(seed)]
    for setting in settings:
        args += ["--set", setting]
    subprocess.run(args, check=True, cwd=support.REPO, capture_output=True, text=True)


@pytest.fixture(scope="module")
def views(built_fmus, browser_watch) -> Iterator[Views]:
    tmp = Path(tempfile.mkdtemp(prefix="exotwin-views-"))
    db = tmp / "exotwin.sqlite"
    # a history to review: one at less assist, then two at the protocol's k_g, and another
    # protocol on another device
    for seed, gain in enumerate(("0.3", "0.5", "0.5")):
        headless_session(db, "elbow_assist", "elbow", "reps=2", f"assist_gain={gain}",
                         seed=seed)
    headless_session(db, "knee_ankle_assist", "knee_ankle", "reps=1")
    serve = support.ServeProcess(tmp, KINDS)
    browser_watch.watch_server(serve.log)
    try:
        url = serve.wait_ready()
        SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        with sync_api.sync_playwright() as pw:
            context = pw.chromium.launch_persistent_context(
                str(tmp / "chromium-profile"), executable_path=CHROMIUM, headless=True,
                args=LAUNCH_FLAGS, viewport=VIEWPORT)
            context.set_default_timeout(PAGE_LOAD_MS)
            browser_watch.watch_context(context)  # the suite's check: no missing component
            page = context.new_page()
            result = Views(serve, url, context, page)
            result.listen(page)
            page.goto(url)
            page.get_by_role("button", name="EMERGENCY STOP").wait_for(timeout=PAGE_LOAD_MS)
            yield result
            context.close()
    finally:
        code = serve.stop()
        print("\nmeasured:", json.dumps({k: round(v, 3) for k, v in MEASURED.items()}))
    log = serve.log.read_text()
    assert code == 0, log[-3000:]
    assert "Traceback" not in log, log[-3000:]


# --------------------------------------------------------------------------- helpers


def screenshot(page: object, name: str) -> np.ndarray:
    """The page as a person sees it, saved under build/screenshots/; its RGB pixels."""
    from PIL import Image

    png = page.screenshot()  # type: ignore[attr-defined]
    (SCREENSHOTS / f"{name}.png").write_bytes(png)
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)


def canvas(page: object) -> np.ndarray:
    """The 3D view's pixels: the page's largest canvas (the live plots draw on canvases
    too, hidden ones of size 0)."""
    from PIL import Image

    largest = page.evaluate(  # type: ignore[attr-defined]
        "(() => { const c = [...document.querySelectorAll('canvas')];"
        " const a = c.map(e => e.width * e.height); return a.indexOf(Math.max(...a)); })()")
    png = page.locator("canvas").nth(largest).screenshot()  # type: ignore[attr-defined]
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)


def skin_and_cuff_pixels(pixels: np.ndarray) -> tuple[int, int]:
    """Pixels of the patient's skin (warm, light) and of the exoskeleton's blue cuffs."""
    r, g, b = pixels[..., 0], pixels[..., 1], pixels[..., 2]
    skin = (r > 150) & (r - b > 45) & (g > b) & (r - g < 70) & (r - g > 15)
    cuff = (b > 150) & (b - r > 90) & (b - g > 40)
    return int(skin.sum()), int(cuff.sum())


def select_device(page: object, kind_label: str) -> None:
    page.get_by_role("tab", name="Device").click()  # type: ignore[attr-defined]
    page.get_by_role("combobox", name="Device").click()  # type: ignore[attr-defined]
    page.get_by_role("option", name=kind_label).click()  # type: ignore[attr-defined]


def twin_parts(views: Views) -> set[str]:
    """The names of the meshes of the twin built last (after its newest root frame)."""
    messages = views.messages()
    roots = [i for i, m in enumerate(messages)
             if m.get("type") == "FrameMessage" and m.get("name") == "/twin"]
    return {str(m.get("name")) for m in messages[roots[-1]:] if m.get("type") in (
        "CylinderMessage", "BoxMessage")} if roots else set()


def line_names(views: Views) -> set[str]:
    """The names of the line sets (arcs) of the twin built last."""
    messages = views.messages()
    roots = [i for i, m in enumerate(messages)
             if m.get("type") == "FrameMessage" and m.get("name") == "/twin"]
    return {str(m.get("name")) for m in messages[roots[-1]:]
            if m.get("type") == "LineSegmentsMessage"} if roots else set()


def camera_preset(views: Views, preset: str) -> None:
    clicked = len(views.frames)
    views.page.get_by_role("button", name=preset, exact=True).click()  # type: ignore
    wait_until(lambda: views.received(
        clicked, lambda m: m.get("type") == "SetCameraPositionMessage"), 20,
        f"the {preset} camera")


def pose_frames(views: Views, link: str, since: int) -> list[float]:
    """Receipt times of the frames that turned `link`'s frame (one pose each)."""
    name = f"/twin/link/{link}"
    return [t for t, batch in views.frames[since:]
            if any(m.get("type") == "SetOrientationMessage" and m.get("name") == name
                   for m in batch)]


# --------------------------------------------------------------------------- the twin


def test_the_twin_draws_body_and_exoskeleton_for_every_device(views):
    for kind, label, link in (("elbow", "elbow assist", "forearm"),
                              ("knee_ankle", "knee–ankle SEA", "thigh"),
                              ("sit_to_stand", "sit-to-stand", "hat")):
        check_twin(views, kind, label, link)
    select_device(views.page, "elbow assist")


def check_twin(views: Views, kind: str, label: str, link: str) -> None:
    page = views.page
    select_device(page, label)
    wait_until(lambda: label in status(page), 60, f"the {kind} device in the status")
    parts = wait_until(lambda: (lambda names: names if any(
        n.startswith(f"/twin/link/{link}/body") for n in names) else None)(twin_parts(views)),
        60, f"the {kind} twin's body segments")
    for part in ("/exo_cuff_", "/exo_actuator", "/exo_frame"):
        assert any(part in n for n in parts), (part, parts)
    # the torques as arcs at the joints, the patient's and the device's, with a legend
    assert {"/twin/torque/human", "/twin/torque/device"} <= line_names(views), kind
    assert page.get_by_text("the patient's torque").count() >= 1
    # what a person sees: skin and blue cuffs, from the side and from the front
    for preset in ("front", "side"):  # side last: the device's own camera is the side
        camera_preset(views, preset)

        def drawn() -> tuple[int, int] | None:
            skin, cuffs = skin_and_cuff_pixels(canvas(page))
            return (skin, cuffs) if skin > 300 and cuffs > 50 else None

        skin, cuffs = wait_until(drawn, 60, f"skin and cuffs drawn ({kind}, {preset})")
        MEASURED[f"{kind}_{preset}_skin_px"] = skin
        MEASURED[f"{kind}_{preset}_cuff_px"] = cuffs
        assert screenshot(page, f"twin_{kind}_{preset}").std() > 5.0


def test_the_browser_receives_30_poses_per_second(views):
    """Pose updates counted as they reach the page's websocket, over a window timed by the
    page's own clock (performance.now), while a session moves the forearm."""
    page = views.page
    select_device(page, "elbow assist")
    wait_until(lambda: "elbow assist" in status(page), 30, "the elbow twin")
    page.get_by_role("tab", name="Protocol").click()
    page.get_by_role("textbox", name="repetitions", exact=True).fill("40")
    page.get_by_role("button", name="Start session").click()
    wait_until(lambda: "running" in status(page), 60, "the session to run")
    # the session has its settings: the form is locked while it runs
    wait_until(lambda: page.get_by_role("textbox", name="repetitions", exact=True)
               .is_disabled(), 30, "the protocol's fields locked")
    assert page.get_by_role("combobox", name="Protocol", exact=True).is_disabled()
    moving = len(views.frames)
    wait_until(lambda: views.pump() or len(pose_frames(views, "forearm", moving)) > 5, 30,
               "the forearm to move")
    since = len(views.frames)
    start_ms = page.evaluate("performance.now()")
    wait_until(lambda: views.pump() or len(pose_frames(views, "forearm", since)) >= 300,
               60, "300 pose updates")
    end_ms = page.evaluate("performance.now()")
    times = pose_frames(views, "forearm", since)
    rate = len(times) / ((end_ms - start_ms) / 1000.0)
    gaps = np.diff(times)
    MEASURED["poses_per_s_in_browser"] = rate
    MEASURED["pose_gap_max_s"] = float(gaps.max())
    MEASURED["pose_gap_p99_s"] = float(np.percentile(gaps, 99))
    shown = float(status(page).split("view ")[1].split(" fps")[0])
    MEASURED["poses_per_s_shown"] = shown
    assert rate >= 30.0, rate
    assert shown >= 20.0, shown  # the status shows the measured rate, not a constant


# --------------------------------------------------------------------------- patient screen


def test_the_patient_screen_follows_the_session_in_spanish(views):
    """Large and simple, no names, no controls; its updates counted by the page itself."""
    screen = views.context.new_page()
    base = views.url.split("/?")[0]
    screen.goto(f"{base}/?view=patient&lang=es")
    stats = "[window.feedStats.count, performance.now()]"
    wait_until(lambda: screen.evaluate("window.feedStats.count") > 0, 60, "the first update")
    count0, t0 = screen.evaluate(stats)
    angles = set()

    def enough() -> bool:
        angles.add(screen.locator("#angle").text_content())
        return screen.evaluate("window.feedStats.count") >= count0 + 200

    wait_until(enough, 60, "200 updates of the patient screen")
    count1, t1 = screen.evaluate(stats)
    rate = (count1 - count0) / ((t1 - t0) / 1000.0)
    MEASURED["patient_screen_updates_per_s"] = rate
    body = screen.locator("main").text_content() or ""
    assert "Repetición" in body and "de 40" in body, body
    assert "Esfuerzo pedido: 50 %" in body, body  # k_g 50 %: half the effort is the patient's
    assert "Tu ángulo" in body and "Objetivo" in body, body
    assert len(angles) > 3, angles  # the angle moves with the forearm
    # large and simple: the count and the angle in letters a tenth of the screen high,
    # the target band drawn, a word of encouragement
    size = "id => parseFloat(getComputedStyle(document.getElementById(id)).fontSize)"
    height = screen.evaluate("window.innerHeight")
    assert screen.evaluate(f"({size})('reps')") >= 0.08 * height
    assert screen.evaluate(f"({size})('angle')") >= 0.1 * height
    assert float(screen.locator("#target").get_attribute("width") or 0) > 0
    assert (screen.locator("#message").text_content() or "").strip()
    assert screen.locator("button, input, select, textarea, a").count() == 0  # no controls
    html = screen.content()
    assert "DEMO-01" not in html  # no patient's code, let alone a name
    assert rate >= 30.0, rate
    screenshot(screen, "patient_screen_es")
    screen.close()


def test_the_patient_screen_and_its_feed_need_the_token(views):
    """Behind the console's gate like the rest: without the token, no page and no feed."""
    import urllib.error
    import urllib.request

    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    base = views.url.split("/?")[0]
    with pytest.raises(urllib.error.HTTPError) as page_refused:
        urllib.request.urlopen(f"{base}/?view=patient", timeout=30)
    assert page_refused.value.code == 403
    port = int(base.rsplit(":", 1)[1])
    with pytest.raises(InvalidStatus) as refused:
        connect(f"ws://127.0.0.1:{port}/patient-feed", open_timeout=30)
    assert refused.value.response.status_code == 403
    token = views.url.split("token=")[1]
    with connect(f"ws://127.0.0.1:{port}/patient-feed?lang=en&token={token}",
                 open_timeout=30) as feed:
        frame = json.loads(feed.recv(timeout=30))
    assert frame["labels"]["angle"] == "Your angle" and "seq" in frame
    assert "DEMO-01" not in json.dumps(frame)  # no patient's code on the patient's screen


# --------------------------------------------------------------------------- history


# the type of the trend's x axis (the plot with the counted sessions)
TREND_AXIS = """(() => { for (const plot of document.querySelectorAll('.js-plotly-plot'))
    if ((plot.data || []).some(t => t.name === 'counted')) return plot._fullLayout.xaxis.type;
    return null; })()"""
# the overlay figure's sessions: each session's title → the x axes its curves are on
OVERLAY_SESSIONS = """(() => { const out = {};
    for (const plot of document.querySelectorAll('.js-plotly-plot'))
        for (const trace of plot.data || [])
            if (trace.legendgroup && /^session \\d+$/.test(trace.legendgroup))
                (out[trace.legendgroup] = out[trace.legendgroup] || {})[trace.xaxis || 'x'] = 1;
    return out; })()"""


def test_the_history_view_reviews_sessions_full_width(views):
    page = views.page
    page.get_by_role("button", name="Stop session").click()
    wait_until(lambda: "Start session" in page.content(), 60, "the session to stop")
    page.get_by_role("tab", name="History").click()
    page.get_by_role("button", name="Open the full history").click()
    table = page.locator("table").filter(has_text="k_g")
    wait_until(lambda: table.count() == 1 and "stopped" in table.inner_text(), 60,
               "the sessions table with the stopped session")
    text = table.inner_text()
    assert "elbow 30 %" in text and "elbow 50 %" in text and "20–110°" in text, text
    assert "knee" in text.lower(), text  # the other protocol, on the other device
    knee_row = next(line for line in text.splitlines() if "Knee–ankle assist" in line)
    # k_g per joint, in the device's joint order (θ1 ankle, θ2 knee)
    assert re.search(r"\bankle \d+ %, knee \d+ %", knee_row), knee_row
    box = table.bounding_box()
    MEASURED["history_table_width_px"] = box["width"]
    assert box["width"] > 1000  # full width, not the 300 px side panel
    # metrics by name and unit, not raw names
    page.get_by_role("combobox", name="Trend of").click()
    options = page.get_by_role("option").all_inner_texts()
    page.keyboard.press("Escape")
    assert "Patient's share of the effort, elbow (%)" in options, options
    assert not [o for o in options if "_" in o], options
    summary = page.locator("p").filter(has_text="since baseline").filter(has_text="counted")
    wait_until(lambda: summary.count() >= 1, 30, "the change since baseline")
    words = summary.first.inner_text()
    # the 30 % session is at other settings and the stopped one is not completed: shown,
    # not counted; the baseline is the first completed session at 50 %
    assert "over 2 counted of" in words, words
    assert "first completed session of the same protocol at comparable settings" in words
    assert page.locator(".js-plotly-plot").count() >= 2  # the trend and the overlay
    assert page.get_by_text("Torque (N·m)").count() >= 1
    # the trend over the date (not the session's number)
    assert page.evaluate(TREND_AXIS) == "date"
    # two sessions overlaid: each one's angle and torque curves, per repetition
    overlaid = wait_until(lambda: (lambda sessions: sessions if len(sessions) == 2 else None)(
        page.evaluate(OVERLAY_SESSIONS)), 30, "the two sessions' curves overlaid")
    for plots in overlaid.values():
        assert {"x", "x2"} <= set(plots), overlaid  # angle (left) and torque (right)
    screenshot(page, "history")
    # filters: protocol, then outcome
    page.get_by_role("combobox", name="Show protocol").click()
    page.get_by_role("option", name="Knee–ankle assist", exact=True).click()
    wait_until(lambda: table.locator("tbody tr").count() == 1
               and "Knee–ankle assist" in table.inner_text(), 30, "only the knee session")
    page.get_by_role("combobox", name="Show protocol").click()
    page.get_by_role("option", name="all protocols", exact=True).click()
    page.get_by_role("combobox", name="Show outcome").click()
    page.get_by_role("option", name="stopped", exact=True).click()
    wait_until(lambda: table.locator("tbody tr").count() == 1, 30, "only the stopped session")
    assert "stopped" in table.inner_text()


# --------------------------------------------------------------------------- the e-stop


def listed_states(page: object) -> dict[str, str]:
    """Device id → state, from the Device tab's table."""
    table = page.locator("table").filter(has_text="connection").first  # type: ignore
    states = {}
    for line in table.inner_text().splitlines():
        cells = [c.strip() for c in line.split("\t")]
        if len(cells) >= 3 and cells[0] != "device":
            states[cells[0]] = cells[2]
    return states


def select(page: object, device_id: str) -> None:
    page.get_by_role("combobox", name="Device").click()  # type: ignore[attr-defined]
    page.get_by_role("option").filter(has_text=device_id).click()  # type: ignore
    wait_until(lambda: status_head(page).startswith(device_id), 30,
               f"{device_id} to be selected")


def status_head(page: object) -> str:
    """The status line's first part: '<id> · <kind> · <state>'."""
    return status(page).split("\n")[0]


def test_one_press_holds_all_three_and_each_is_released_by_its_own_clear(views):
    """One emergency stop holds the three demo devices (each an `exotwin device` process
    over Zenoh); clearing shows each latched device and releases only the one the
    therapist cleared, until none is held. What the page shows is checked, and each
    device's state as the Device tab lists it: read from the safety word the device
    itself reports."""
    page = views.page
    ids = sorted(views.serve.device_states())
    page.get_by_role("button", name="Close history").click()  # the full view covers tabs
    page.get_by_role("tab", name="Device").click()
    wait_until(lambda: set(listed_states(page)) == set(ids), 60, "the three devices listed")
    assert "emergency stop" not in listed_states(page).values()

    page.get_by_role("button", name="EMERGENCY STOP").click()
    notice = page.get_by_text("confirmed in").first
    notice.wait_for(timeout=60_000)
    text = notice.inner_text()
    for device_id in ids:  # the press reached every device the console commands
        assert f"{device_id}: holding" in text, text
    wait_until(lambda: set(listed_states(page).values()) == {"emergency stop"}, 30,
               "every device to report its e-stop")

    for n, device_id in enumerate(ids):
        select(page, device_id)
        still = ids[n + 1:]
        head = status(page)
        assert "emergency stop" in status_head(page)
        # the others that stay held are named on the page, each with its state
        for other in [*ids[:n], *still]:
            assert (f"{other} (emergency stop)" in head) == (other in still), head
        page.get_by_role("button", name="Clear emergency stop").click()
        wait_until(lambda d=device_id: listed_states(page)[d] != "emergency stop", 30,
                   f"{device_id} to report its release")
        states = listed_states(page)
        # released only by its own clear: the others are still held
        assert [d for d in ids if states[d] == "emergency stop"] == still, states
        if still:  # and the clear's notice says which stay held
            page.get_by_text("still held: " + ", ".join(f"{d} (emergency stop)" for d in still)
                             ).first.wait_for(timeout=30_000)
    wait_until(lambda: "also held" not in status(page), 30, "nothing held elsewhere")
    assert not page.get_by_role("button", name="Clear emergency stop").is_visible()
    assert "emergency stop" not in listed_states(page).values()
