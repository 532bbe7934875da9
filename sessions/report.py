"""Printable reports (issue 15), as PDF drawn with matplotlib: one session or assessment,
or a patient's progress.

A session's report: the patient's code, the date, the device, the settings, the outcome,
the results, their comparison with the norms (sessions/assessments/norms.py) and, for
an assessment of one side, the bilateral deficit; then the trend of its results over the
patient's sessions of the same protocol. A patient's report: the training sessions and
the assessments apart, the trends of the assessments' results, and the deficits.

Every figure printed is read from the store: the report says what the record says.
The text is real PDF text in an embedded TrueType font, so it can be searched and copied.
"""

from __future__ import annotations

import io
import sqlite3
from collections.abc import Sequence
from pathlib import Path

import matplotlib
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from sessions import store
from sessions.assessments.bilateral import bilateral_deficits
from sessions.assessments.norms import compare_to_norms
from sessions.assessments.result_text import result_text, value_text
from sessions.history import MetricTrend, patient_history
from sessions.output_file import PathLike, write_file
from sessions.protocols import PROTOCOLS

A4 = (8.27, 11.69)  # in
LINES_PER_PAGE = 62
TRENDS_PER_PAGE = 4
MAX_TRENDS = 8  # results whose trend a report plots


def _title(protocol: str) -> str:
    cls = PROTOCOLS.get(protocol)
    return cls.title if cls else protocol


def _patient_lines(patient: store.Patient) -> list[str]:
    return [f"Patient {store.printable(patient.code)}: {patient.sex}, "
            f"{patient.body_mass_kg:g} kg, {patient.height_m:g} m, affected side "
            f"{patient.affected_side}"]


def session_lines(conn: sqlite3.Connection, session_id: int) -> list[str]:
    """The report's text of one session, line by line."""
    session = store.get_session(conn, session_id)
    patient = store.get_patient(conn, session.patient_id)
    device = store.get_device(conn, session.device_id)
    lines = [f"exotwin report: {_title(session.protocol)} ({session.category})", ""]
    lines += _patient_lines(patient)
    lines += [f"Session {session.id}, {session.started_at:%Y-%m-%d %H:%M} UTC",
              f"Device {store.printable(device.device_id)} ({device.kind}"
              + (", simulated)" if device.simulated else ")"),
              f"Outcome: {session.status}"
              + (f": {session.outcome_reason}" if session.outcome_reason else ""), "",
              "Settings"]
    parameters = store.get_protocol_parameters(conn, session.id)
    for p in parameters.values():
        value = p.value if isinstance(p.value, str) else value_text(float(p.value), p.unit)
        lines.append(f"  {p.name} = {value}")
    metrics = store.list_metrics(conn, session.id, whole_session_only=True)
    results = {m.name: m.value for m in metrics}
    lines += ["", "Results"] + [f"  {m.name}: {result_text(m.name, m.value, m.unit)}"
                                for m in metrics]
    lines += ["", "Normative comparison"]
    compared = compare_to_norms(session.protocol, results, patient.sex,
                                {p.name: p.value for p in parameters.values()})
    for c in compared:
        spread = "no SD published" if c.z_score is None else f"z = {c.z_score:+.1f}"
        sd = "" if c.sd is None else f" ± {c.sd:g}"
        lines += [f"  {c.name}: {value_text(c.value, c.unit)} is {c.percent_of_norm:.0f} % of the "
                  f"norm {c.mean:g}{sd} {c.unit} ({spread}; {c.band})",
                  f"    source: {c.citation}"]
    if not compared:
        lines.append("  no norm covers these results")
    if session.category == "assessment":
        deficits = [d for d in bilateral_deficits(conn, patient.id, session.protocol)
                    if session.id in (d.affected_session, d.unaffected_session)]
        lines += ["", "Bilateral deficit (unaffected − affected) / unaffected"]
        lines += [f"  {d.name}: affected {value_text(d.affected, d.unit)}, unaffected "
                  f"{value_text(d.unaffected, d.unit)}: {100 * d.deficit:.1f} %" for d in deficits]
        if not deficits:
            lines.append("  needs a completed assessment of each side and an affected side")
    return lines


def patient_lines(conn: sqlite3.Connection, patient: int | str) -> list[str]:
    """The progress report's text, line by line."""
    record = store.get_patient(conn, patient)
    lines = ["exotwin report: progress", ""] + _patient_lines(record)
    for category, heading in (("training", "Training sessions"), ("assessment", "Assessments")):
        history = patient_history(conn, record.id, category=category)
        lines += ["", f"{heading}: {len(history.sessions)}"]
        lines += [f"  {s.session.id:4d} {s.session.started_at:%Y-%m-%d %H:%M} "
                  f"{_title(s.session.protocol)}: {s.session.status}" for s in history.sessions]
    protocols = sorted({s.protocol for s in store.list_sessions(conn, patient=record.id,
                                                                category="assessment")})
    lines += ["", "Bilateral deficit (unaffected − affected) / unaffected"]
    deficits = [(p, d) for p in protocols for d in bilateral_deficits(conn, record.id, p)]
    lines += [f"  {_title(p)}, {d.name}: {100 * d.deficit:.1f} %" for p, d in deficits]
    if not deficits:
        lines.append("  needs a completed assessment of each side and an affected side")
    return lines


def _trends(conn: sqlite3.Connection, patient: int, protocol: str | None,
            names: Sequence[str] | None) -> list[MetricTrend]:
    """Trends of assessment results (or of one protocol's), the ones with 2 sessions or
    more first."""
    history = patient_history(conn, patient, statuses=("completed",), protocol=protocol,
                              category=None if protocol else "assessment")
    trends = [t for name, t in history.trends.items() if names is None or name in names]
    trends.sort(key=lambda t: -len(t.points))
    return trends[:MAX_TRENDS]


def _text_pages(pdf: PdfPages, lines: list[str]) -> None:
    for start in range(0, max(len(lines), 1), LINES_PER_PAGE):
        fig = Figure(figsize=A4)
        for k, line in enumerate(lines[start:start + LINES_PER_PAGE]):
            fig.text(0.06, 0.96 - k * 0.0148, line, family="DejaVu Sans Mono", fontsize=7.2,
                     va="top")
        pdf.savefig(fig)


def _trend_pages(pdf: PdfPages, trends: list[MetricTrend]) -> None:
    for start in range(0, len(trends), TRENDS_PER_PAGE):
        fig = Figure(figsize=A4)
        fig.suptitle("Trends", fontsize=11)
        for k, trend in enumerate(trends[start:start + TRENDS_PER_PAGE]):
            ax = fig.add_subplot(TRENDS_PER_PAGE, 1, k + 1)
            days = [p.started_at for p in trend.points]
            ax.plot(days, [p.value for p in trend.points], "o-")
            unit = "" if trend.unit in ("", "1") else f" ({trend.unit})"
            ax.set_title(f"{trend.name}{unit}", fontsize=8)
            ax.tick_params(labelsize=7)
        fig.tight_layout()
        pdf.savefig(fig)


def _pdf(lines: list[str], trends: list[MetricTrend]) -> bytes:
    buffer = io.BytesIO()
    # TrueType in the PDF: its text can be searched and extracted
    with matplotlib.rc_context({"pdf.fonttype": 42}), PdfPages(buffer) as pdf:
        _text_pages(pdf, lines)
        _trend_pages(pdf, trends)
    return buffer.getvalue()


def session_report_pdf(conn: sqlite3.Connection, session_id: int) -> bytes:
    """One session's or assessment's report as PDF bytes (also the console's download)."""
    session = store.get_session(conn, session_id)
    names = [m.name for m in store.list_metrics(conn, session.id, whole_session_only=True)]
    trends = _trends(conn, session.patient_id, session.protocol, names)
    return _pdf(session_lines(conn, session_id), trends)


def patient_report_pdf(conn: sqlite3.Connection, patient: int | str) -> bytes:
    """A patient's progress report as PDF bytes (also the console's download)."""
    record = store.get_patient(conn, patient)
    return _pdf(patient_lines(conn, record.id), _trends(conn, record.id, None, None))


def write_session_report(conn: sqlite3.Connection, session_id: int, out: PathLike, *,
                         replace: bool = False, protect: Sequence[PathLike] = ()) -> Path:
    """One session's or assessment's report as a PDF at `out` (whole, 0600)."""
    pdf = session_report_pdf(conn, session_id)
    return write_file(out, lambda handle: handle.write(pdf), replace=replace, protect=protect)


def write_patient_report(conn: sqlite3.Connection, patient: int | str, out: PathLike, *,
                         replace: bool = False, protect: Sequence[PathLike] = ()) -> Path:
    """A patient's progress report as a PDF at `out` (whole, 0600)."""
    pdf = patient_report_pdf(conn, patient)
    return write_file(out, lambda handle: handle.write(pdf), replace=replace, protect=protect)
