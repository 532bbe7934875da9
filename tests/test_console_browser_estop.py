"""One emergency stop in a real browser holds the three demo devices of `exotwin serve`
(each an `exotwin device` process over Zenoh); clearing shows each latched device and
releases only the one the therapist cleared, until none is held. What the page shows is
checked, and each device's state as the Device tab lists it: read from the safety word
the device itself reports."""

from __future__ import annotations

import functools
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests import support
from tests.test_console_browser import CHROMIUM, LAUNCH_FLAGS, PAGE_LOAD_MS, VIEWPORT, status_text

KINDS = ["elbow", "knee_ankle", "sit_to_stand"]

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs Debian chromium")
sync_api = pytest.importorskip("playwright.sync_api")

wait_until = functools.partial(support.wait_until, poll_s=0.05)


@pytest.fixture(scope="module")
def console(built_fmus) -> Iterator[tuple[object, list[str]]]:
    """The first page of a console with the three demo devices, and their ids."""
    tmp = Path(tempfile.mkdtemp(prefix="exotwin-browser-estop-"))
    serve = support.ServeProcess(tmp, KINDS)
    try:
        url = serve.wait_ready()
        with sync_api.sync_playwright() as pw:
            context = pw.chromium.launch_persistent_context(
                str(tmp / "chromium-profile"), executable_path=CHROMIUM, headless=True,
                args=LAUNCH_FLAGS, viewport=VIEWPORT)
            context.set_default_timeout(PAGE_LOAD_MS)
            page = context.new_page()
            page.goto(url)
            page.get_by_role("button", name="EMERGENCY STOP").wait_for(timeout=PAGE_LOAD_MS)
            yield page, sorted(serve.device_states())
            context.close()
    finally:
        code = serve.stop()
    log = serve.log.read_text()
    assert code == 0, log[-3000:]
    assert "Traceback" not in log, log[-3000:]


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
    wait_until(lambda: status_text_head(page).startswith(device_id), 30,
               f"{device_id} to be selected")


def status_text_head(page: object) -> str:
    """The status line's first part: '<id> · <kind> · <state>'."""
    return status_text(page).split("\n")[0]


def test_one_press_holds_all_three_and_each_is_released_by_its_own_clear(console):
    page, ids = console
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
        head = status_text(page)
        assert "emergency stop" in status_text_head(page)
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
    wait_until(lambda: "also held" not in status_text(page), 30, "nothing held elsewhere")
    assert not page.get_by_role("button", name="Clear emergency stop").is_visible()
    assert "emergency stop" not in listed_states(page).values()
