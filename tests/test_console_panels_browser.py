"""The console's panels in real browsers (headless Chromium): what each browser has of its
own, what every browser shares. One server with an elbow and a knee–ankle device; each
page is a browser context of its own, as another computer would be."""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from datetime import UTC, datetime

import pytest

from sessions import store
from tests.browser_support import (
    CHROMIUM,
    PAGE_LOAD_MS,
    Served,
    choose,
    folder,
    row,
    served_console,
    status_text,
    wait_until,
)
from twin import i18n

pytestmark = pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="needs Debian chromium")
pytest.importorskip("playwright.sync_api")

NAMED = "P-NAMED"
NAME, NOTES = "Secret Person", "lives by the river"


# a past session of the named patient, started at 18:30 UTC: 12:30 in Mexico City (UTC-6)
PAST_SESSION_AT = datetime(2026, 1, 15, 18, 30, tzinfo=UTC)


def _named_patient(conn: object) -> None:
    patient = store.add_patient(conn, NAMED, body_mass_kg=64.0,  # type: ignore[arg-type]
                                height_m=1.62, sex="female", display_name=NAME, notes=NOTES)
    store.register_device(conn, "el-past", "elbow", simulated=True)  # type: ignore[arg-type]
    past = store.start_session(conn, patient.id, "el-past", "elbow_assist",  # type: ignore
                               seed=1, control_rate_hz=1000.0, started_at=PAST_SESSION_AT)
    store.end_session(conn, past.id, "completed")  # type: ignore[arg-type]
    # a stored knee assessment of hers that a norm covers (isometric extension at 80°, as
    # tests/test_norms.py stores one): its result, its % of the norm and whom the norm is
    # for are on the Assessments tab of the Spanish walk
    store.register_device(conn, "kn-past", "knee_ankle", simulated=True)  # type: ignore
    test = store.start_session(conn, patient.id, "kn-past", "isometric_strength",  # type: ignore
                               seed=1, control_rate_hz=1000.0, category="assessment",
                               started_at=PAST_SESSION_AT)
    store.record_metrics(conn, test.id, {  # type: ignore[arg-type]
        "peak_torque_per_kg_extension_80_knee": (1.1, "N.m/kg")})
    store.end_session(conn, test.id, "completed")  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def served(built_fmus, browser_watch) -> Iterator[Served]:
    with served_console(["elbow", "knee_ankle"], browser_watch, prepare=_named_patient) as s:
        yield s


def test_each_browser_has_its_own_selection_and_only_the_one_that_asks_gets_names(served):
    first = served.open_page()
    second = served.open_page(record_frames=True)
    knee, elbow = served.device_id("knee_ankle"), served.device_id("elbow")
    for page in (first, second):  # both open on the first device, the demo patient
        wait_until(lambda p=page: elbow in status_text(p), 60, "the elbow device")

    # the first browser chooses the knee device and the named patient, on its own tabs
    first.get_by_role("tab", name="Device").click()
    choose(first, "Device", knee)
    wait_until(lambda: knee in status_text(first), 30, "the first browser on the knee")
    first.get_by_role("tab", name="Patient").click()
    choose(first, "Patient", NAMED)
    wait_until(lambda: f"**{NAMED}**" in first.content() or NAMED in status_text(first), 30,
               "the first browser's patient")
    first.get_by_text("Show names").click()
    wait_until(lambda: NAME in first.content() and NOTES in first.content(), 30,
               "the names, once asked for")
    first.get_by_role("tab", name="Device").click()
    assert first.get_by_role("combobox", name="Device", exact=True).input_value() \
        .startswith(knee)
    # the knee's protocol form: the knee protocol's own defaults, labels that tell the
    # two ends apart, each with its unit
    first.get_by_role("tab", name="Protocol").click()
    assert first.get_by_role("combobox", name="Protocol", exact=True).input_value() \
        == "Knee–ankle assist"
    assert row(first, "flexed end (°)").locator("input").input_value() == "45"
    assert row(first, "upright end (°)").locator("input").input_value() == "88"
    assert first.get_by_role("textbox", name="repetitions", exact=True).input_value() == "3"
    # values the knee would refuse are refused on the page, in words, and nothing starts
    for value, refusal in ((20, "flexed end (°): 20 is outside what this device accepts"),
                           (95, "flexed end (°) must be smaller than upright end (°)")):
        since = served.sent[id(first)].mark()
        row(first, "flexed end (°)").locator("input").fill(str(value))
        served.wait_sent(first, value, "the flexed end", since)
        first.get_by_role("button", name="Start session").click()
        shows(first, refusal)
    assert not served.read(lambda c: store.list_sessions(c, patient=NAMED,
                                                         statuses=("running",)))
    row(first, "flexed end (°)").locator("input").fill("45")

    # the second browser still shows what it chose: the elbow, the demo patient, its tab
    second.get_by_role("tab", name="Patient").click()
    wait_until(lambda: elbow in status_text(second), 10, "the second browser's device")
    assert knee not in status_text(second)
    assert second.get_by_role("combobox", name="Patient", exact=True).input_value() \
        == "DEMO-01"
    assert second.get_by_role("tab", name="Patient").get_attribute("aria-selected") == "true"
    second.get_by_role("tab", name="Device").click()
    assert second.get_by_role("combobox", name="Device", exact=True).input_value() \
        .startswith(elbow)
    # ... and never received a name: not in its page, not in any websocket frame
    assert NAME not in second.content() and NOTES not in second.content()
    received = served.received_text(second)
    assert NAMED in received  # it does know the patient, by code
    assert NAME not in received and NOTES not in received
    for page in (first, second):
        page.context.close()


def test_a_height_in_centimetres_is_refused_with_a_message_and_nothing_is_saved(served):
    page = served.open_page()
    page.get_by_role("tab", name="Patient").click()
    form = folder(page, "New patient")
    row(form, "Code (pseudonym)").locator("input").fill("P-TALL")
    row(form, "Height (m)").locator("input").fill("168")
    for value in ("P-TALL", 168):  # at the server before the click
        served.wait_sent(page, value)
    page.get_by_role("button", name="Create patient").click()
    refusal = page.get_by_text("168 m is not possible")
    refusal.wait_for(timeout=30_000)
    assert "for 168 cm type 1.68" in refusal.inner_text()
    codes = served.read(lambda c: [p.code for p in store.list_patients(c)])
    assert "P-TALL" not in codes
    # the value typed stays as typed, to be corrected; nothing was changed silently
    assert row(form, "Height (m)").locator("input").input_value() == "168"
    # a display name another patient has is refused too (the message names the code)
    row(form, "Height (m)").locator("input").fill("1.68")
    row(form, "Display name (optional)").locator("input").fill(NAME.upper())
    for value in (1.68, NAME.upper()):
        served.wait_sent(page, value)
    page.get_by_role("button", name="Create patient").click()
    page.get_by_text(f"patient {NAMED} already has this name").wait_for(timeout=30_000)
    assert "P-TALL" not in served.read(lambda c: [p.code for p in store.list_patients(c)])
    page.context.close()


def test_a_patient_is_edited_and_archived_audited_and_their_sessions_stay(served):
    page = served.open_page()
    page.get_by_role("tab", name="Patient").click()
    choose(page, "Patient", NAMED)
    form = folder(page, "Edit this patient")
    height = row(form, "Height (m)").locator("input")
    wait_until(lambda: height.input_value() == "1.62", 30, "the stored height in the form")
    # the name is not put into the form of a browser that did not ask for names
    assert row(form, "Display name (optional)").locator("input").input_value() == ""
    before = served.read(lambda c: store.get_patient(c, NAMED))
    since = served.sent[id(page)].mark()
    height.fill("175")
    served.wait_sent(page, 175, "the typed height", since)  # at the server before the click
    page.get_by_role("button", name="Save changes").click()
    page.get_by_text("175 m is not possible").wait_for(timeout=30_000)
    assert served.read(lambda c: store.get_patient(c, NAMED)) == before  # nothing saved
    since = served.sent[id(page)].mark()
    height.fill("1.75")
    row(form, "Body mass (kg)").locator("input").fill("66.5")
    for value in (1.75, 66.5):
        served.wait_sent(page, value, since=since)
    page.get_by_role("button", name="Save changes").click()
    saved = wait_until(lambda: (p := served.read(lambda c: store.get_patient(c, NAMED)))
                       .height_m == 1.75 and p, 30, "the edit saved")
    assert (saved.body_mass_kg, saved.display_name, saved.notes) == (66.5, NAME, NOTES)
    audit = served.read(lambda c: store.list_patient_changes(c, NAMED))
    assert [(c.field, c.old_value, c.new_value) for c in audit] == [
        ("body_mass_kg", "64.0", "66.5"), ("height_m", "1.62", "1.75")]
    assert all(c.changed_by.startswith("console browser") for c in audit)
    page.get_by_text("Height (m): 1.62 → 1.75").wait_for(timeout=30_000)  # who/when/what
    # archived: kept, with its sessions, not offered to a new session
    page.get_by_role("button", name="Archive patient").click()
    wait_until(lambda: served.read(lambda c: store.get_patient(c, NAMED)).archived, 30,
               "the patient archived")
    page.get_by_role("button", name="Restore patient").wait_for(timeout=30_000)
    other = served.open_page()
    other.get_by_role("tab", name="Patient").click()
    other.get_by_role("combobox", name="Patient", exact=True).click()
    assert other.get_by_role("option", name=NAMED).count() == 0  # not listed ...
    other.keyboard.press("Escape")
    other.get_by_text("Show archived patients").click()  # ... unless asked for
    choose(other, "Patient", f"{NAMED} (archived)")
    other.get_by_text("Archived since").wait_for(timeout=30_000)
    other.get_by_role("tab", name="History").click()  # their history stays reachable
    other.get_by_text(f"Sessions of {NAMED}").wait_for(timeout=30_000)
    other.get_by_role("tab", name="Protocol").click()
    other.get_by_role("button", name="Start session").click()
    other.get_by_text(f"patient {NAMED} is archived").first.wait_for(timeout=30_000)
    assert len(served.read(lambda c: store.list_sessions(c, patient=NAMED))) == 2  # the past
    page.get_by_role("button", name="Restore patient").click()
    wait_until(lambda: not served.read(lambda c: store.get_patient(c, NAMED)).archived, 30,
               "the patient restored")
    assert [c.field for c in served.read(lambda c: store.list_patient_changes(c, NAMED))
            ][-2:] == ["archived", "archived"]
    for p in (page, other):
        p.context.close()


def test_times_are_shown_in_the_browsers_own_time_zone(served):
    page = served.open_page(timezone_id="America/Mexico_City")
    page.get_by_role("tab", name="Patient").click()
    choose(page, "Patient", NAMED)
    page.get_by_role("tab", name="History").click()
    table = page.locator("table").filter(has_text="elbow assist")
    # 18:30 UTC is 12:30 in Mexico City: the time as this browser's clock shows it
    wait_until(lambda: table.count() == 1 and "2026-01-15 12:30" in table.inner_text(), 30,
               "the session's start in the browser's local time")
    text = table.inner_text()
    assert "18:30" not in text and "UTC" not in text, text
    page.context.close()


# The words a Spanish page shows as they are written in English too, stated: the units,
# abbreviations and file formats (k_g, fps, RMS, CSV, PDF, stderr), the time zone's
# abbreviation (UTC: the browsers of the tests are in it), the product's name (exotwin),
# the knee–ankle device's SEA (series elastic actuator) and the Tardieu scale (proper
# names), and the language chooser's own label (it says both, so either reader finds it).
ALLOWED_WORDS = {"k_g", "k_g1", "k_g2", "fps", "rms", "csv", "pdf", "stderr", "utc",
                 "exotwin", "sea", "tardieu", "language", "english", "idioma"}
WORD = re.compile(r"[a-záéíóúñü_][a-záéíóúñü_0-9]{2,}")
# (Spanish tab, its English) as the walk opens them
TABS = (("Paciente", "Patient"), ("Dispositivo", "Device"), ("Protocolo", "Protocol"),
        ("Asistencia y rango", "Assist & range"), ("Evaluaciones", "Assessments"),
        ("Historial", "History"), ("Eventos", "Events"))


def words(text: str) -> set[str]:
    return set(WORD.findall(re.sub(r"\{[^}]*\}", " ", text.lower())))


class Walk:
    """The text a Spanish page and an English one show of the same console, side by side:
    every word the English one shows, or the English catalogue has, that no Spanish
    message has, must not be on the Spanish page."""

    def __init__(self, names: list[str]) -> None:
        self.names = sorted(names, key=len, reverse=True)  # device ids, patient codes
        self.spanish_text: dict[str, str] = {}  # where → what the Spanish page showed
        self.english_words = set().union(*(words(m["en"]) for m in i18n.CATALOGUE.values()))
        self.spanish_words = set().union(*(words(m["es"]) for m in i18n.CATALOGUE.values()))

    def text(self, page: object) -> str:
        """What the page shows, without viser's own notices (it warns of this machine's
        software WebGL: the console's messages are in its own area) and without names."""
        visible = page.locator("body").inner_text()  # type: ignore[attr-defined]
        for notice in page.locator(  # type: ignore[attr-defined]
                ".mantine-Notification-root").all_inner_texts():
            visible = visible.replace(notice, "")
        for name in self.names:
            visible = visible.replace(name, " ")
        return visible

    def look(self, where: str, spanish: object | None, english: object | None) -> None:
        """What the pages show now (either may be None: a message that closes by itself
        is read on each page as soon as it shows there)."""
        if spanish is not None:
            self.spanish_text[where] = self.text(spanish)
        if english is not None:
            self.english_words |= words(self.text(english))

    def english_on_spanish_pages(self) -> dict[str, list[str]]:
        """Where → each English word found there, in its line."""
        english = self.english_words - self.spanish_words - ALLOWED_WORDS
        found: dict[str, list[str]] = {}
        for where, text in self.spanish_text.items():
            for word in sorted(words(text) & english):
                line = next(x for x in text.splitlines() if word in words(x))
                found.setdefault(where, []).append(f"{word}: {line.strip()[:120]}")
        return found


def shows(page: object, text: str) -> None:
    """Until the page shows `text`; what it shows instead, if it never does."""
    try:
        wait_until(lambda: text in page.locator("body").inner_text(),  # type: ignore
                   PAGE_LOAD_MS / 1000, repr(text))
    except AssertionError as exc:
        body = page.locator("body").inner_text()  # type: ignore[attr-defined]
        raise AssertionError(f"{exc}; the page shows:\n{body[:3000]}") from None


REMOVALS = ("GuiRemoveMessage", "GuiPanelRemoveMessage")


def rebuild_order(messages: list[tuple[str, dict]]) -> tuple[list[dict], list[dict], set[str]]:
    """A language switch's rebuild, from the page's websocket: (updates of the old page's
    elements sent after the server's fence, a local-storage read; removals sent before the
    page answered it; the old elements removed after the answer). viser's browser applies
    a batch's updates after its removals: an update of an element removed in the same
    batch is a "non-existent component" error, so the first two must be empty."""
    kinds = [(d, m.get("type")) for d, m in messages]
    fence = kinds.index(("in", "LocalStorageGetItemRequestMessage"))
    answer = kinds.index(("out", "LocalStorageGetItemResponseMessage"), fence)
    old = {m["uuid"] for d, m in messages[:fence] if d == "in" and "uuid" in m
           and m.get("type") not in ("GuiUpdateMessage", *REMOVALS)}
    late = [m for d, m in messages[fence:] if d == "in"
            and m.get("type") == "GuiUpdateMessage" and m["uuid"] in old]
    early = [m for d, m in messages[:answer] if d == "in" and m.get("type") in REMOVALS]
    removed = {m["uuid"] for d, m in messages[answer:] if d == "in"
               and m.get("type") in REMOVALS} & old
    return late, early, removed


def test_a_browser_that_chooses_spanish_gets_every_tab_and_view_in_spanish(served):
    """Every tab of the console, the server's messages on it (a refused start, the
    emergency stop's banner and answers, the clearing, the events), the full-width
    history and the patient screen, walked in Spanish beside an English page."""
    page, english = served.open_page(record_frames=True), served.open_page()
    knee, elbow = served.device_id("knee_ankle"), served.device_id("elbow")
    codes = served.read(lambda c: [p.code for p in store.list_patients(c)])
    walk = Walk([knee, elbow, "el-past", "kn-past", *codes])  # the past sessions' devices
    choose(page, "Language / Idioma", "Español")
    page.get_by_role("button", name="PARO DE EMERGENCIA").wait_for(timeout=60_000)
    # the page was built anew only once it had applied all it had been sent
    late, early, removed = rebuild_order(served.wire_messages(page))
    assert not late, late[:3]
    assert not early, early[:3]
    assert len(removed) > 20, removed
    wait_until(lambda: page.locator("text=/vista \\d+ fps/").count() >= 1, 60,
               "the Spanish status line")
    assert page.get_by_role("button", name="EMERGENCY STOP", exact=True).count() == 0
    # the choice is that browser's: the other stays in English
    assert english.get_by_role("button", name="EMERGENCY STOP", exact=True).count() == 1
    assert english.get_by_role("tab", name="Paciente").count() == 0
    for p, tab in ((page, "Paciente"), (english, "Patient")):  # a patient with a history
        p.get_by_role("tab", name=tab, exact=True).click()
        choose(p, tab, NAMED)
    for spanish_tab, english_tab in TABS:
        for p, tab in ((page, spanish_tab), (english, english_tab)):
            p.get_by_role("tab", name=tab, exact=True).click()
        if spanish_tab == "Dispositivo":  # the connection column, in words
            wait_until(lambda: "muestras recibidas" in page.content()
                       and "samples delivered" in english.content(), 60, "the connections")
        if spanish_tab == "Historial":
            page.get_by_text(f"Sesiones de {NAMED}").first.wait_for(timeout=60_000)
            english.get_by_text(f"Sessions of {NAMED}").first.wait_for(timeout=60_000)
        if spanish_tab == "Evaluaciones":
            wait_until(lambda: page.get_by_role("combobox", name="Evaluación", exact=True)
                       .input_value() != "–", 60, "the elbow's assessments")
            for p in (page, english):  # her knee's result against its norm (18–41 years)
                p.get_by_text("18–41").first.wait_for(timeout=60_000)
        walk.look(spanish_tab, page, english)
    assert "en espera" in page.locator("body").inner_text()  # the device's state
    # the protocol form's labels, and a value it refuses, in Spanish
    for p, tab, field, start, refusal in (
            (page, "Protocolo", "repeticiones", "Iniciar sesión", "Corrija por favor"),
            (english, "Protocol", "repetitions", "Start session", "Please correct")):
        p.get_by_role("tab", name=tab, exact=True).click()
        since = served.sent[id(p)].mark()
        p.get_by_role("textbox", name=field, exact=True).fill("0")
        served.wait_sent(p, 0, field, since)
        p.get_by_role("button", name=start).click()
        shows(p, refusal)  # (the message closes by itself after a while: read it now)
        walk.look("protocol refused", *((p, None) if p is page else (None, p)))

    # the emergency stop: its banner and each device's answer, then each cleared
    page.evaluate("document.activeElement && document.activeElement.blur()")
    page.keyboard.press("Escape")
    shows(page, "confirmado en")  # each device's answer (a message: read it as it shows)
    walk.look("emergency stop", page, None)
    shows(english, "confirmed in")
    walk.look("emergency stop", None, english)
    page.get_by_text("Dispositivos detenidos").wait_for(timeout=PAGE_LOAD_MS)
    english.get_by_text("Devices held").wait_for(timeout=PAGE_LOAD_MS)
    walk.look("held", page, english)
    for device_id in (elbow, knee):
        page.get_by_role("tab", name="Dispositivo", exact=True).click()
        choose(page, "Dispositivo", device_id)
        clear = page.get_by_role("button", name="Liberar paro de emergencia")
        clear.wait_for(timeout=60_000)
        clear.click()
        wait_until(lambda d=device_id: d not in (page.get_by_text("Dispositivos detenidos")
                                                 .locator("xpath=..").inner_text()
                                                 if page.get_by_text("Dispositivos detenidos")
                                                 .count() else ""), 60, f"{device_id} released")
        walk.look(f"cleared {device_id}", page, english)
    wait_until(lambda: page.get_by_text("Dispositivos detenidos").count() == 0, 60,
               "the banner to go")
    for p, tab in ((page, "Eventos"), (english, "Events")):  # the server's news
        p.get_by_role("tab", name=tab, exact=True).click()
    wait_until(lambda: "paro de emergencia" in page.content(), 60, "the e-stop's events")
    walk.look("events", page, english)

    # the full-width history
    for p, tab, button in ((page, "Historial", "Abrir el historial completo"),
                           (english, "History", "Open the full history")):
        p.get_by_role("tab", name=tab, exact=True).click()
        p.get_by_role("button", name=button).click()
    for p, words_of_it in ((page, "línea base"), (english, "baseline")):
        p.locator("table").filter(has_text="k_g").first.wait_for(timeout=60_000)
        p.get_by_text(words_of_it).first.wait_for(timeout=60_000)
    walk.look("full history", page, english)

    # the patient screen
    base = served.url.split("/?")[0]
    for p, lang in ((page, "es"), (english, "en")):
        p.goto(f"{base}/?view=patient&lang={lang}")
        wait_until(lambda p=p: p.evaluate("window.feedStats && window.feedStats.count") > 0,
                   60, "the patient screen's first update")
    walk.look("patient screen", page, english)
    for p in (page, english):
        p.context.close()
    found = walk.english_on_spanish_pages()
    assert not found, "\n".join(f"{where}: {line}" for where, lines in found.items()
                                for line in lines)


def _buttons(page: object) -> list[tuple[str, float, float]]:
    """(name, width, height) of every visible button on the page."""
    return page.evaluate("""() => [...document.querySelectorAll('button')]
        .filter(b => b.offsetParent !== null)
        .map(b => { const r = b.getBoundingClientRect();
                    return [b.innerText.trim(), r.width, r.height]; })""")  # type: ignore


def banner_text(page: object) -> str:
    """The safety banner's text ('' when there is none)."""
    heading = page.get_by_text("Devices held")  # type: ignore[attr-defined]
    return heading.locator("xpath=..").inner_text() if heading.count() else ""


def test_the_estop_is_the_largest_control_and_one_banner_holds_until_cleared(served):
    page = served.open_page()
    elbow, knee = served.device_id("elbow"), served.device_id("knee_ankle")
    wait_until(lambda: elbow in status_text(page), 60, "the elbow device")

    def largest() -> tuple[tuple[str, float, float], list[tuple[str, float, float]]] | None:
        """(e-stop, other buttons) once the e-stop is drawn the largest (its style rule
        comes in the page's own element, possibly a frame after the button)."""
        buttons = _buttons(page)
        (estop,) = [b for b in buttons if b[0] == "EMERGENCY STOP"]
        others = [b for b in buttons if b[0] != "EMERGENCY STOP" and b[1] * b[2] > 0]
        assert others
        tallest = all(estop[2] >= 3 * b[2] for b in others)  # three times any other
        return (estop, others) if tallest else None

    estop, others = wait_until(largest, 30, "the e-stop to be drawn the largest control")
    biggest = max(others, key=lambda b: b[1] * b[2])
    print(f"e-stop {estop[1]:.0f}x{estop[2]:.0f} px; largest other button {biggest}")
    assert all(estop[1] * estop[2] > 2 * b[1] * b[2] for b in others)

    # the keyboard shortcut: Escape (outside a text field) holds every device
    page.evaluate("document.activeElement && document.activeElement.blur()")
    page.keyboard.press("Escape")
    # (bounded generously: on a loaded machine the devices' acks and the page's refresh
    # take long; the banner's presence is what is tested)
    page.get_by_text("Devices held").wait_for(timeout=PAGE_LOAD_MS)
    wait_until(lambda: knee in banner_text(page) and elbow in banner_text(page), 10,
               "both devices held")
    # pressed twice more: still one banner, and one message for the presses (grouped:
    # it counts them while it is shown), not a pile
    for _ in range(2):
        page.get_by_role("button", name="EMERGENCY STOP", exact=True).click()
    page.get_by_text("EMERGENCY STOP pressed").wait_for(timeout=PAGE_LOAD_MS)
    assert page.get_by_text("EMERGENCY STOP pressed").count() == 1
    assert page.get_by_text("Devices held").count() == 1
    # nothing over the twin: no pop-up of ours (viser's own warning about this machine's
    # software WebGL is the only one there may be)
    popups = page.locator(".mantine-Notification-root").filter(has_not_text="WebGL")
    assert popups.count() == 0, popups.all_inner_texts()
    # the message closes by itself; the banner stays until every device is cleared
    wait_until(lambda: "EMERGENCY STOP pressed" not in page.content(), 60,
               "the message to close by itself")
    assert page.get_by_text("Devices held").count() == 1
    for device_id in (elbow, knee):
        page.get_by_role("tab", name="Device").click()
        choose(page, "Device", device_id)
        clear = page.get_by_role("button", name="Clear emergency stop")
        clear.wait_for(timeout=30_000)
        clear.click()
        wait_until(lambda d=device_id: d not in banner_text(page), 30, f"{device_id} released")
    wait_until(lambda: page.get_by_text("Devices held").count() == 0, 30, "the banner to go")
    page.context.close()
