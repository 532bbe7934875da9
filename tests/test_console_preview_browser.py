"""The Preview tab in a real headless Chromium on the real console: a change of k_g
previewed with the patient's fitted model, applied to the running session, then the
actual values of the repetitions since shown beside the predicted; another protocol
previewed; assist-as-needed refused with bounds the device would refuse, then switched
on from the page with the bounds of the device's joint."""

from __future__ import annotations

import re
import sqlite3
from collections.abc import Iterator
from copy import deepcopy as copy_of

import pytest

from sessions import assist_as_needed as aan
from sessions import store
from sessions.identification.models import latest_model, save_model
from tests.browser_support import (
    ResumeWhenHeld,
    Served,
    choose,
    folder,
    served_console,
    wait_until,
)
from tests.identified_patient import fitted, recorded

__all__ = ["fitted", "recorded"]  # the fixtures
NUMBER = r"\d+\.\d+"
PLAN = {"low_deg": 30.0, "high_deg": 100.0, "speed_dps": 20.0}  # the patient's isokinetic


@pytest.fixture(scope="module")
def served(built_fmus, browser_watch, fitted) -> Iterator[Served]:
    source, _ids = fitted

    def copy(conn: sqlite3.Connection) -> None:
        """The patient, their sessions and fit; and a second fit, made up from the first
        with a stronger elbow (its error as the first's), to show what changed."""
        source.backup(conn)
        first = latest_model(conn, "ID-1", "elbow")
        model = copy_of(first.model)
        for e in model["wearer"]:
            if e["name"] == "max_torque_positive":
                e["value"] *= 1.5
        save_model(conn, "ID-1", "elbow", first.sessions, model)
        store.save_plan(conn, "ID-1", "elbow", "isokinetic", PLAN)

    with served_console(["elbow"], browser_watch, prepare=copy) as s:
        yield s


def test_preview_then_apply_shows_predicted_and_actual(served: Served) -> None:
    page = served.open_page()
    choose(page, "Patient", "ID-1")
    page.get_by_role("tab", name="Protocol").click()
    reps = page.get_by_role("textbox", name="repetitions", exact=True)
    # enough repetitions (5 s each) that some follow the change on a loaded machine
    since = served.sent[id(page)].mark()
    reps.fill("40")
    # viser sends a typed value on its own, not with the click: at the server first
    served.wait_sent(page, 40, "the repetitions", since)
    page.get_by_role("button", name="Start session").click()
    session = wait_until(lambda: served.read(lambda c: next(
        (s for s in store.list_sessions(c, patient="ID-1") if s.status == "running"),
        None)), 60, "the session to run")

    page.get_by_role("tab", name="Preview").click()
    fit = page.locator("table", has_text="before")
    wait_until(lambda: fit.count() and "since the last fit" in page.content(), 120,
               "what changed since the last fit")
    assert "(v1 → v2" in page.content()
    changed = [r for r in fit.inner_text().splitlines() if "changed" in r]
    assert len(changed) == 1 and "max_torque_positive (elbow)" in changed[0], changed
    gain = page.get_by_role("textbox", name="k_g (%)", exact=True)
    wait_until(lambda: gain.input_value() == "50", 120, "the k_g in force")
    since = served.sent[id(page)].mark()
    gain.fill("70")
    served.wait_sent(page, 70, "k_g 70 %", since)  # as above
    page.get_by_role("button", name="Preview", exact=True).click()
    table = page.locator("table", has_text="predicted")
    # bounds only: a loaded machine's console may take minutes over the two simulations
    wait_until(lambda: table.count() and "k_g = 0.7" in page.content(), 240,
               "the preview")
    text = table.inner_text()
    assert re.search(rf"effort share \(elbow\)\s+{NUMBER}\s+{NUMBER}", text), text
    assert re.search(rf"range reached \(elbow\)\s+{NUMBER}°\s+{NUMBER}°", text), text

    page.get_by_role("button", name="Apply", exact=True).click()
    change = wait_until(lambda: next((c for c in served.read(
        lambda c: store.list_parameter_changes(c, session.id))
        if c.name == "assist_gain.elbow"), None), 60, "k_g applied")
    assert (change.old_value, change.new_value) == (0.5, 0.7)
    assert change.changed_by.startswith("console browser")
    actual = page.locator("table", has_text="actual")
    resume = ResumeWhenHeld(page)

    def shown() -> bool:
        resume()
        return bool(actual.count() and re.search(
            rf"effort share \(elbow\)\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}", actual.inner_text()))

    wait_until(shown, 240, "the actual values of a repetition since the change")
    assert re.search(r"actual \([1-9]\d* rep\.\)", actual.inner_text())

    # another protocol, at the patient's plan of it: the form shows its range
    low = page.get_by_role("textbox", name="Range low (°)", exact=True)
    choose(page, "Protocol to preview", "Isokinetic exercise")
    wait_until(lambda: low.input_value() == "30", 60, "the plan's range in the form")
    page.get_by_role("button", name="Preview", exact=True).click()
    other = page.locator("table", has_text="predicted")
    wait_until(lambda: "of Isokinetic exercise at the patient's plan" in page.content(), 240,
               "the preview of the isokinetic exercise")
    assert re.search(rf"range reached \(elbow\)\s+{NUMBER}°\s+{NUMBER}°",
                     other.inner_text()), other.inner_text()

    box = folder(page, "Assist-as-needed")
    assert "the device takes 0–100 %" in box.inner_text()
    switch = box.get_by_role("checkbox", name="Assist-as-needed on")
    lowest = box.get_by_role("textbox", name="Lowest k_g, elbow (%)", exact=True)
    since = served.sent[id(page)].mark()
    lowest.fill("90")  # above the highest (80 %): the bounds are refused, in words
    served.wait_sent(page, 90, "the lowest k_g", since)
    box.get_by_text("Assist-as-needed on").click()
    wait_until(lambda: "the bounds of k_g of elbow must satisfy 0 <= minimum <= maximum "
               "<= 100 % (the elbow device's), not 90-80 %"
               in page.locator("body").inner_text(), 60, "the refusal of the bounds")
    wait_until(lambda: not switch.is_checked(), 60, "the switch back off")
    assert not served.read(lambda c: store.list_events(c, session.id, kind=aan.SWITCH_EVENT))
    since = served.sent[id(page)].mark()
    lowest.fill("30")
    served.wait_sent(page, 30, "the lowest k_g", since)
    box.get_by_text("Assist-as-needed on").click()
    switched = wait_until(lambda: next((e for e in served.read(
        lambda c: store.list_events(c, session.id, kind=aan.SWITCH_EVENT))
        if e.details.get("on")), None), 60, "assist-as-needed switched on")
    assert switched.details["by"].startswith("console browser")
    assert switched.details["settings"]["min_gain"] == {"elbow": 0.3}
    assert switched.details["settings"]["max_gain"] == {"elbow": 0.8}
    wait_until(lambda: "switched on by console browser" in page.content(), 60,
               "the switch in the panel's log")
    assert page.get_by_text(re.compile(r"On: target 90 % of the range")).count()
