"""An assessment run from the console in a real browser (headless Chromium), on the demo
elbow (an `exotwin device` process over Zenoh), and its reports downloaded as PDF and
read back with pypdf: every figure in them is the store's (issue 15)."""

from __future__ import annotations

import io
import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from sessions import store
from sessions.assessments import result_text
from sessions.protocols import protocols_for
from tests.browser_support import (
    ResumeWhenHeld,
    Served,
    choose,
    row,
    served_console,
    wait_until,
)

pytestmark = pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"),
                                reason="needs Debian chromium")
pytest.importorskip("playwright.sync_api")
pypdf = pytest.importorskip("pypdf")

CODE = "P-ASSESS"
# Short: one stretch per speed, no rest (about 12 s of device time). Gentle: at the
# default 180°/s the loaded machine's late setpoints let the relaxed demo patient's
# elbow overshoot its speed cap (a safe stop), which is not what this test is about.
SETTINGS = {"slow stretch (°/s)": "30", "medium stretch (°/s)": "45",
            "fast stretch (°/s)": "90", "stretches at each speed": "1",
            "rest at the start between stretches (s)": "0"}


def _patient(conn: object) -> None:
    store.add_patient(conn, CODE, body_mass_kg=61.0, height_m=1.64,  # type: ignore[arg-type]
                      sex="female", affected_side="left")


@pytest.fixture(scope="module")
def served(built_fmus, browser_watch) -> Iterator[Served]:
    with served_console(["elbow"], browser_watch, prepare=_patient) as s:
        yield s


def _pdf_text(path: str) -> str:
    reader = pypdf.PdfReader(io.BytesIO(Path(path).read_bytes()))
    return "\n".join(page.extract_text() for page in reader.pages)


def _open_assessment(served: Served) -> tuple[object, object]:
    """A new page on the patient's Assessments tab with the passive stiffness test chosen;
    (the page, its "Start runs …" line)."""
    page = served.open_page()
    page.get_by_role("tab", name="Patient").click()
    choose(page, "Patient", CODE)
    page.get_by_role("tab", name="Assessments").click()
    wait_until(lambda: page.get_by_role("combobox", name="Assessment", exact=True)
               .input_value() != "–", 60, "the elbow's assessments")
    choose(page, "Assessment", "Passive stiffness and spasticity")
    return page, page.get_by_text("Start runs").first


def test_an_assessment_runs_from_the_console_and_its_reports_download(served):
    """Typed settings saved as the patient's plan; a new page starts from the plan and
    runs the assessment; its results by name, and both reports as PDF."""
    planner, next_run = _open_assessment(served)

    def arrived(line: object, what: str) -> None:
        """Wait until the server has it: viser's page sends one GUI update per 50 ms and
        keeps only the latest of those that come faster, so each value is sent alone."""
        wait_until(lambda: what in line.inner_text(), 30,  # type: ignore[attr-defined]
                   f"the server to have {what}")

    arrived(next_run, f"Passive stiffness and spasticity for {CODE}")
    choose(planner, "the side tested", "left")
    arrived(next_run, "the side tested = left")
    for label, value in SETTINGS.items():
        row(planner, label).locator("input").fill(value)
        arrived(next_run, f"{label} = {value}")
    planner.get_by_role("button", name="Save as the patient's plan").click()

    def saved() -> store.Plan | None:
        return served.read(lambda c: store.get_plan(c, CODE, "elbow", "passive_stiffness"))

    plan = wait_until(saved, 30, "the plan in the store", poll_s=0.1)
    assert plan.settings["side"] == "left" and plan.settings["slow_dps"] == 30.0
    assert plan.settings["stretches"] == 1 and plan.settings["rest_s"] == 0.0
    planner.get_by_text("The settings of the patient's plan of").first.wait_for(timeout=30_000)
    planner.context.close()

    # the next session starts from the plan: a new page shows its values, not the defaults
    page, next_run = _open_assessment(served)
    arrived(next_run, "the side tested = left")
    for label, value in SETTINGS.items():
        arrived(next_run, f"{label} = {value}")
    page.get_by_text(f"The settings of the patient's plan of {plan.saved_at:%Y-%m-%d %H:%M}") \
        .first.wait_for(timeout=30_000)
    page.get_by_role("button", name="Start assessment").click()

    resume = ResumeWhenHeld(page)

    def ended() -> store.Session | None:
        resume()
        sessions = served.read(lambda c: store.list_sessions(c, category="assessment"))
        return sessions[0] if sessions and sessions[0].ended_at is not None else None

    session = wait_until(ended, 240, "the assessment to end")
    assert (session.protocol, session.status) == ("passive_stiffness", "completed"), session
    settings = served.read(lambda c: store.get_protocol_parameters(c, session.id))
    assert settings["side"].value == "left" and settings["stretches"].value == 1
    assert settings["slow_dps"].value == 30.0
    metrics = served.read(lambda c: store.list_metrics(c, session.id, whole_session_only=True))
    # the demo patient has no passive tissue, so their stiffness may come out not determined
    # (a negative fit is never stored); the stretch speeds they reached always are
    speed = next(m for m in metrics if m.name == "stretch_speed_slow_elbow")
    speed_text = result_text.result_text(speed.name, speed.value, speed.unit)

    # its results on the page, as stored
    results = page.locator("table").filter(has_text="Stretch speed, slow stretch, elbow")
    wait_until(lambda: results.count() == 1, 60, "the assessment's results on the page")
    shown = results.inner_text()
    assert speed_text in shown
    assert "stretch_speed_slow_elbow" not in shown  # by its name, not its stored key
    assert page.get_by_role("combobox", name="Assessment session", exact=True) \
        .input_value().startswith(f"{session.id} ·")

    with page.expect_download(timeout=60_000) as download:
        page.get_by_role("button", name="Session report (PDF)").click()
    assert download.value.suggested_filename == f"{CODE}_session{session.id}_report.pdf"
    text = _pdf_text(download.value.path())
    assert f"Patient {CODE}: female, 61 kg, 1.64 m, affected side left" in text
    assert f"Session {session.id}, {session.started_at:%Y-%m-%d %H:%M} UTC" in text
    assert "Passive stiffness and spasticity (assessment)" in text
    assert "Outcome: completed" in text
    assert "side = left" in text
    assert f"Stretch speed, slow stretch, elbow: {speed_text}" in text
    assert "stretch_speed_slow_elbow" not in text  # by its name, not its stored key
    # a completed assessment of the affected side only: no deficit claimed
    assert "needs a completed assessment of each side" in text

    with page.expect_download(timeout=60_000) as download:
        page.get_by_role("button", name="Progress report (PDF)").click()
    assert download.value.suggested_filename == f"{CODE}_progress.pdf"
    text = _pdf_text(download.value.path())
    assert "exotwin report: progress" in text and f"Patient {CODE}" in text
    assert "Training sessions: 0" in text and "Assessments: 1" in text
    assert f"{session.id} {session.started_at:%Y-%m-%d %H:%M} Passive stiffness" in text
    page.context.close()


def test_a_training_protocol_s_plan_is_saved_and_the_next_page_starts_from_it(served):
    """The Protocol tab's settings saved as the patient's plan of a training protocol; a
    new page's form shows the plan's value, not the protocol's default."""
    protocol = protocols_for("elbow")[0]

    def protocol_tab() -> tuple[object, object]:
        page = served.open_page()
        page.get_by_role("tab", name="Patient").click()
        choose(page, "Patient", CODE)
        page.get_by_role("tab", name="Protocol").click()
        reps = page.get_by_role("textbox", name="repetitions", exact=True)
        wait_until(lambda: reps.input_value() != "", 60, "the protocol's repetitions")
        return page, reps

    planner, reps = protocol_tab()
    assert reps.input_value() != "7"  # the default, as no plan exists yet
    since = served.sent[id(planner)].mark()
    reps.fill("7")
    served.wait_sent(planner, 7, "the repetitions typed", since)
    planner.get_by_role("button", name="Save as the patient's plan").click()
    plan = wait_until(lambda: served.read(lambda c: store.get_plan(c, CODE, "elbow", protocol)),
                      30, "the plan in the store", poll_s=0.1)
    assert plan.settings["reps"] == 7
    planner.context.close()

    page, reps = protocol_tab()
    wait_until(lambda: reps.input_value() == "7", 30, "the plan's repetitions on a new page")
    page.get_by_text(f"The settings of the patient's plan of {plan.saved_at:%Y-%m-%d %H:%M}") \
        .first.wait_for(timeout=30_000)
    page.context.close()
