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
import textwrap
from collections.abc import Sequence
from pathlib import Path

import matplotlib
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from sessions import store
from sessions.assessments.bilateral import bilateral_deficits
from sessions.assessments.norms import compare_to_norms
from sessions.assessments.result_text import (
    SESSION_MEASURES,
    display,
    is_session_metric,
    result_label,
    result_text,
    shown_order,
    value_text,
)
from sessions.history import MetricTrend, patient_history
from sessions.output_file import PathLike, write_file
from sessions.protocols import PROTOCOLS

A4 = (8.27, 11.69)  # in
LINES_PER_PAGE = 62
LINE_CHARS = 110  # of the 7.2 pt monospaced text across the page's width, with margins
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
    cls = PROTOCOLS.get(session.protocol)
    # each setting by the name --set and plans use, and what it is
    described = {s.name: s.description for s in (cls.PARAMETERS if cls else ())}
    for p in parameters.values():
        value = p.value if isinstance(p.value, str) else value_text(float(p.value), p.unit)
        about = f": {described[p.name]}" if p.name in described else ""
        lines.append(f"  {p.name} = {value}{about}")
    metrics = sorted(store.list_metrics(conn, session.id, whole_session_only=True),
                     key=lambda m: shown_order(m.name))
    results = {m.name: m.value for m in metrics}

    def label(name: str) -> str:
        return result_label(name, session.protocol)

    for heading, shown in (("Results", [m for m in metrics if not is_session_metric(m.name)]),
                           (SESSION_MEASURES, [m for m in metrics
                                                 if is_session_metric(m.name)])):
        if shown:
            lines += ["", heading] + [f"  {label(m.name)}: {result_text(m.name, m.value, m.unit)}"
                                      for m in shown]
    lines += ["", "Normative comparison"]
    compared = compare_to_norms(session.protocol, results, patient.sex,
                                {p.name: p.value for p in parameters.values()})
    for c in compared:
        spread = "no SD published" if c.z_score is None else f"z = {c.z_score:+.1f}"
        sd = "" if c.sd is None else f" ± {c.sd:g}"
        unit = display(c.name, c.unit)[1]
        lines += [f"  {label(c.name)}: {value_text(c.value, c.unit)} is "
                  f"{c.percent_of_norm:.0f} % of the norm {c.mean:g}{sd} {unit} "
                  f"({spread}; {c.band})",
                  f"    source: {c.citation}"]
    if not compared:
        lines.append("  no norm covers these results")
    if session.category == "assessment":
        deficits = [d for d in bilateral_deficits(conn, patient.id, session.protocol)
                    if session.id in (d.affected_session, d.unaffected_session)]
        lines += ["", "Bilateral deficit (unaffected − affected) / unaffected"]
        lines += [f"  {label(d.name)}: affected {value_text(d.affected, d.unit)}, unaffected "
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
    lines += [f"  {_title(p)}, {result_label(d.name, p)}: {100 * d.deficit:.1f} %"
              for p, d in deficits]
    if not deficits:
        lines.append("  needs a completed assessment of each side and an affected side")
    return lines


def _trends(conn: sqlite3.Connection, patient: int, protocol: str | None,
            names: Sequence[str] | None) -> list[MetricTrend]:
    """Trends of assessment results (or of one protocol's): the protocols' own results
    before the measures every session has, each the ones of most sessions first."""
    history = patient_history(conn, patient, statuses=("completed",), protocol=protocol,
                              category=None if protocol else "assessment")
    trends = [t for name, t in history.trends.items() if names is None or name in names]
    trends.sort(key=lambda t: (is_session_metric(t.name), -len(t.points)))
    return trends[:MAX_TRENDS]


def _wrapped(lines: list[str]) -> list[str]:
    """Each line within the page's width; a continuation indented under its start."""
    out = []
    for line in lines:
        indent = " " * (len(line) - len(line.lstrip(" ")) + 4)
        out += textwrap.wrap(line, LINE_CHARS, subsequent_indent=indent,
                             break_long_words=False, break_on_hyphens=False) or [""]
    return out


def _text_pages(pdf: PdfPages, lines: list[str]) -> None:
    lines = _wrapped(lines)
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
            scale, unit = display(trend.name, trend.unit)
            ax.plot(days, [scale * p.value for p in trend.points], "o-")
            protocol = trend.points[0].protocol if trend.points else ""
            ax.set_title(f"{_title(protocol)}: {result_label(trend.name, protocol)}"
                         + (f" ({unit})" if unit else ""), fontsize=8)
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
