"""The history view: a patient's sessions reviewed full width, in one browser's own panel.

    store (on the worker) ─▶ patient_history + session_settings ─▶ sessions table (filtered)
                              ─▶ review_trend (stated baseline rule) ─▶ trend over date (Plotly)
                              ─▶ repetition_curves of two sessions ─▶ angle | torque overlay

Each browser opens its own (viser's client scope): what one therapist filters or compares
does not move another's view. Dates and times are the console's local time.
"""

from __future__ import annotations

import functools
import math
import sqlite3
from collections.abc import Sequence
from datetime import datetime

import plotly.graph_objects as go
import viser
from plotly.subplots import make_subplots

from sessions import store
from sessions.history import PatientHistory, SessionSummary, patient_history
from sessions.review import (
    RepetitionCurve,
    ReviewTrend,
    Settings,
    repetition_curves,
    review_trend,
    session_settings,
)
from twin import i18n
from twin.labels import kind_label, protocol_title
from twin.local_time import local_time
from twin.metric_names import MetricName, base_label, metric_label
from twin.page import Page
from twin.plots import empty_figure

OUTCOMES = ("completed", "stopped", "incomplete", "aborted")
NONE = "–"
COLOURS = ("#286edc", "#eb781e")  # session A, session B
PANEL_WIDTH_PX = 1500
PANEL_HEIGHT_PX = 900


def local(moment: datetime) -> datetime:
    """For the trend's date axis, which Plotly draws as given: the server's zone (the
    tables' times are the browser's, twin/local_time.py)."""
    return moment.astimezone()


def read_history(conn: sqlite3.Connection, patient_id: int
                 ) -> tuple[PatientHistory, dict[int, Settings]]:
    """The patient's sessions and each one's settings, which the baseline rule compares."""
    history = patient_history(conn, patient_id)
    return history, {s.session.id: session_settings(conn, s.session)
                     for s in history.sessions}


def settings_text(settings: Settings, lang: str = i18n.DEFAULT_LANGUAGE) -> tuple[str, str]:
    """'elbow 50 → 100 %' (k_g per joint, changed live when two values) and '20–110°'."""
    gains = []
    for joint, (start, end) in settings.assist.items():
        values = f"{100 * start:.0f}" if abs(end - start) < 5e-3 else \
            f"{100 * start:.0f} → {100 * end:.0f}"
        gains.append(f"{i18n.text(lang, f'joint.{joint}')} {values} %")
    rom = NONE if settings.range_deg is None else \
        f"{settings.range_deg[0]:.0f}–{settings.range_deg[1]:.0f}°"
    return ", ".join(gains) or NONE, rom


def sessions_table(rows: Sequence[SessionSummary], settings: dict[int, Settings],
                   lang: str = i18n.DEFAULT_LANGUAGE) -> str:
    """The sessions, newest first (markdown)."""
    t = functools.partial(i18n.text, lang)
    if not rows:
        return t("review.no_match")
    lines = [t("review.header"), "|---|---|---|---|---|---|---|---|"]
    for summary in reversed(rows):
        s = summary.session
        label = kind_label(str(s.model.get("kind", "")), lang)
        gains, rom = settings_text(settings[s.id], lang)
        reps = summary.metrics.get("repetitions")
        reason = i18n.server_text(lang, s.outcome_reason) if s.outcome_reason else ""
        outcome = f"**{t(f'state.{s.status}')}**" + (f": {reason}" if reason else "")
        lines.append(f"| {s.id} | {local_time(s.started_at)} | "
                     f"{protocol_title(s.protocol, lang)} | {label} ({s.device_id}) | {gains} "
                     f"| {rom} | {outcome} | {NONE if reps is None else f'{reps.value:.0f}'} |")
    return "\n".join(lines)


def trend_text(trend: ReviewTrend, name: MetricName, label: str,
               lang: str = i18n.DEFAULT_LANGUAGE) -> str:
    """The baseline, the latest and the change, in words (markdown)."""
    rule = i18n.text(lang, "review.baseline_rule")
    if trend.baseline is None or trend.latest is None:
        return i18n.text(lang, "review.nothing_counted", label=label) + " " + rule
    unit = f" {name.unit}" if name.unit else ""
    change = (trend.change or 0.0) * name.scale
    pct = "" if trend.change_pct is None else f" ({trend.change_pct:+.0f} %)"
    counted = sum(p.counted for p in trend.points)
    day = local_time(trend.baseline.started_at, "date")
    return i18n.text(lang, "review.trend", label=label,
                     baseline=f"{trend.baseline.value * name.scale:.3g}{unit}",
                     id=trend.baseline.session_id, day=day,
                     latest=f"{trend.latest.value * name.scale:.3g}{unit}",
                     change=f"{change:+.3g}{unit}{pct}", counted=counted,
                     total=len(trend.points)) + " " + rule


def trend_figure(trend: ReviewTrend, name: MetricName, label: str,
                 lang: str = i18n.DEFAULT_LANGUAGE) -> go.Figure:
    """The metric over date: counted sessions joined, the others as hollow grey marks."""
    t = functools.partial(i18n.text, lang)
    fig = go.Figure()
    for counted in (True, False):
        points = [p for p in trend.points if p.counted == counted]
        if not points:
            continue
        fig.add_trace(go.Scatter(
            x=[local(p.started_at) for p in points], y=[p.value * name.scale for p in points],
            mode="lines+markers" if counted else "markers",
            name=t("review.counted") if counted else t("review.not_counted"),
            marker=dict(size=9, color=COLOURS[0] if counted else "#999999",
                        symbol="circle" if counted else "circle-open"),
            hovertext=[t("review.point", id=p.session_id, status=t(f"state.{p.status}"))
                       + (f" ({i18n.server_text(lang, p.why_not)})" if p.why_not else "")
                       for p in points],
            hoverinfo="text+x+y"))
    if trend.baseline is not None:
        fig.add_hline(y=trend.baseline.value * name.scale, line_dash="dash",
                      line_color="grey",
                      annotation_text=t("review.baseline", id=trend.baseline.session_id),
                      annotation_position="bottom right")
    fig.update_layout(title=dict(text=f"{label} — {protocol_title(trend.protocol, lang)}",
                                 font=dict(size=13)),
                      xaxis_title=t("review.date_axis"), yaxis_title=label,
                      margin=dict(l=60, r=20, t=40, b=50), legend=dict(orientation="h"))
    return fig


def overlay_figure(curves: Sequence[tuple[str, Sequence[RepetitionCurve]]],
                   lang: str = i18n.DEFAULT_LANGUAGE) -> go.Figure:
    """Angle and torque per repetition, side by side, each session in its colour (the
    patient's torque solid, the device's dotted)."""
    t = functools.partial(i18n.text, lang)
    fig = make_subplots(rows=1, cols=2, subplot_titles=(t("review.angle"), t("review.torque")))
    for (title, reps), colour in zip(curves, COLOURS, strict=False):
        for k, rep in enumerate(reps):
            x = 100 * rep.progress
            first = k == 0
            fig.add_trace(go.Scatter(x=x, y=rep.angle_deg, mode="lines", legendgroup=title,
                                     name=title, showlegend=first, opacity=0.8,
                                     line=dict(color=colour, width=1.5)), row=1, col=1)
            fig.add_trace(go.Scatter(x=x, y=rep.human_torque_nm, mode="lines",
                                     legendgroup=title, name=t("review.patient", title=title),
                                     showlegend=first, line=dict(color=colour, width=1.5)),
                          row=1, col=2)
            if not all(math.isnan(v) for v in rep.device_torque_nm):
                fig.add_trace(go.Scatter(x=x, y=rep.device_torque_nm, mode="lines",
                                         legendgroup=title,
                                         name=t("review.device", title=title),
                                         showlegend=first,
                                         line=dict(color=colour, width=1.0, dash="dot")),
                              row=1, col=2)
    fig.update_xaxes(title_text=t("review.progress"))
    fig.update_layout(margin=dict(l=60, r=20, t=40, b=50),
                      legend=dict(orientation="h"))
    return fig


class HistoryView:
    """One browser's history panel; `open(patient_id)` builds or refreshes it."""

    def __init__(self, page: Page) -> None:
        """Its GUI changes on the view thread; its store reads on the worker (Page)."""
        self.page, self.client, self.lang = page, page.client, page.sel.language
        self.t = functools.partial(i18n.text, self.lang)
        self._all_protocols, self._all_outcomes = self.t("review.all_protocols"), \
            self.t("review.all_outcomes")
        # an outcome as the filter shows it → the stored status
        self._outcomes = {self.t(f"state.{o}"): o for o in OUTCOMES}
        self.panel: viser.PanelHandle | None = None
        self.patient_id: int | None = None
        self._history: PatientHistory | None = None
        self._settings: dict[int, Settings] = {}
        self._metrics: dict[str, str] = {}  # label → stored metric name
        self._sessions: dict[str, int] = {}  # dropdown label → session id

    @property
    def is_open(self) -> bool:
        return self.panel is not None and self.panel.visible

    def open(self, patient_id: int) -> None:
        self.patient_id = patient_id
        if self.panel is None:
            self._build()
        elif not self.panel.visible:
            self.panel.visible = True
        self.refresh()

    def close(self) -> None:
        """Hidden, never removed: an update still on its way to a removed element would
        be an error in the browser (twin/console.py, Console._rebuild_later)."""
        if self.panel is not None and self.panel.visible:
            self.panel.visible = False

    def _build(self) -> None:
        gui, t = self.client.gui, self.t
        self.panel = gui.add_panel()
        width = PANEL_WIDTH_PX
        self.panel.float(x=20, y=20, width=width, height=PANEL_HEIGHT_PX)
        with self.panel.add_tab(t("tab.history"), viser.Icon.HISTORY):
            self.close_button = gui.add_button(t("review.close"), icon=viser.Icon.X)
            self.title = gui.add_markdown("")
            self.protocol_filter = gui.add_dropdown(t("review.show_protocol"),
                                                    (self._all_protocols,))
            self.outcome_filter = gui.add_dropdown(t("review.show_outcome"),
                                                   (self._all_outcomes, *self._outcomes))
            self.table = gui.add_markdown("")
            self.metric = gui.add_dropdown(t("review.trend_of"), (NONE,))
            self.trend_md = gui.add_markdown("")
            self.trend_plot = gui.add_plotly(empty_figure(t("history.no_sessions")), aspect=4.0)
            self.session_a = gui.add_dropdown(t("review.compare"), (NONE,))
            self.session_b = gui.add_dropdown(t("review.with"), (NONE,))
            self.overlay = gui.add_plotly(empty_figure(t("review.pick_two")), aspect=3.5)
        on_gui = self.page.on_gui
        self.close_button.on_click(on_gui(lambda _e: self.close()))
        for handle in (self.protocol_filter, self.outcome_filter):
            handle.on_update(on_gui(lambda _e: self._show()))
        self.metric.on_update(on_gui(lambda _e: self._show_trend()))
        for handle in (self.session_a, self.session_b):
            handle.on_update(on_gui(lambda _e: self._show_overlay()))

    # ------------------------------------------------------------------ reading the store

    def refresh(self) -> None:
        """Read the patient's sessions again (a session ended, another patient), on the
        worker; shown on the view thread."""
        patient_id = self.patient_id
        if patient_id is None or self.panel is None:
            return
        self.page.read_then_show(lambda: self._read(patient_id), self._show_read)

    def _read(self, patient_id: int) -> tuple[PatientHistory, dict[int, Settings]]:
        with self.page.manager.reading() as conn:
            return read_history(conn, patient_id)

    def _show_read(self, read: tuple[PatientHistory, dict[int, Settings]]) -> None:
        history, self._settings = read
        self._history = history
        protocols = (self._all_protocols, *sorted({protocol_title(s.session.protocol, self.lang)
                                                   for s in history.sessions}))
        if tuple(self.protocol_filter.options) != protocols:
            keep = self.protocol_filter.value
            self.protocol_filter.options = protocols
            self.protocol_filter.value = keep if keep in protocols else self._all_protocols
        self.title.content = self.t("review.title", code=history.patient.code,
                                    n=len(history.sessions))
        self._show()

    def _filtered(self) -> list[SessionSummary]:
        history = self._history
        if history is None:
            return []
        protocol = self.protocol_filter.value
        outcome = self._outcomes.get(self.outcome_filter.value)  # None: all outcomes
        return [s for s in history.sessions
                if protocol in (self._all_protocols, protocol_title(s.session.protocol,
                                                                    self.lang))
                and outcome in (None, s.session.status)]

    def _trend_protocol(self, rows: Sequence[SessionSummary]) -> str | None:
        """The protocol the trend is of: the one filtered for, else the latest session's."""
        chosen = self.protocol_filter.value
        return next((s.session.protocol for s in reversed(rows)
                     if chosen in (self._all_protocols,
                                   protocol_title(s.session.protocol, self.lang))), None)

    def _show(self) -> None:
        rows = self._filtered()
        self.table.content = sessions_table(rows, self._settings, self.lang)
        protocol = self._trend_protocol(rows)
        mine = [s for s in rows if s.session.protocol == protocol]
        kind = str(mine[-1].session.model.get("kind")) if mine else None
        labels: dict[str, str] = {}
        for summary in mine:
            for metric in summary.metrics:
                named = metric_label(metric, kind, self.lang)
                if named is not None:
                    labels.setdefault(named[0], metric)
        self._metrics = dict(sorted(labels.items()))
        options = tuple(self._metrics) or (NONE,)
        if tuple(self.metric.options) != options:
            keep = self.metric.value
            self.metric.options = options
            share = base_label("effort_share", self.lang)  # what a therapist looks at first
            preferred = next((o for o in options if o.startswith(share)), options[0])
            self.metric.value = keep if keep in options else preferred
        # no time in a choice's text: the browser's time zone is the table's (local_time)
        sessions = {f"{s.session.id} · {protocol_title(s.session.protocol, self.lang)} · "
                    f"{self.t(f'state.{s.session.status}')}": s.session.id
                    for s in reversed(rows)}
        self._sessions = sessions
        choices = (NONE, *sessions)
        for k, handle in enumerate((self.session_a, self.session_b)):
            if tuple(handle.options) != choices:
                keep = handle.value
                handle.options = choices
                default = choices[k + 1] if len(choices) > k + 1 else NONE
                handle.value = keep if keep in choices and keep != NONE else default
        self._show_trend()
        self._show_overlay()

    def _show_trend(self) -> None:
        rows = self._filtered()
        metric = self._metrics.get(self.metric.value)
        protocol = self._trend_protocol(rows)
        if metric is None or protocol is None:
            self.trend_md.content = self.t("review.baseline_rule")
            self.trend_plot.figure = empty_figure(self.t("review.no_metric"))
            return
        kind = next(str(s.session.model.get("kind")) for s in reversed(rows)
                    if s.session.protocol == protocol)
        named = metric_label(metric, kind, self.lang)
        assert named is not None
        label, name = named
        trend = review_trend(rows, self._settings, metric, protocol)
        self.trend_md.content = trend_text(trend, name, label, self.lang)
        self.trend_plot.figure = trend_figure(trend, name, label, self.lang)

    def _show_overlay(self) -> None:
        chosen = [(label, self._sessions.get(label)) for label in
                  (self.session_a.value, self.session_b.value)]
        picked = [(label, sid) for label, sid in chosen if sid is not None]
        if not picked:
            self.overlay.figure = empty_figure(self.t("review.pick_two"))
            return
        self.page.read_then_show(lambda: self._read_curves(picked), self._show_curves)

    def _read_curves(self, picked: Sequence[tuple[str, int]]
                     ) -> list[tuple[str, Sequence[RepetitionCurve]]]:
        curves: list[tuple[str, Sequence[RepetitionCurve]]] = []
        with self.page.manager.reading() as conn:
            for label, session_id in picked:
                try:
                    session = store.get_session(conn, session_id)
                    curves.append((self.t("review.session", id=session_id),
                                   repetition_curves(conn, session)))
                except store.StoreError as exc:
                    curves.append((f"{label}: {i18n.server_text(self.lang, str(exc))}", []))
        return curves

    def _show_curves(self, curves: list[tuple[str, Sequence[RepetitionCurve]]]) -> None:
        self.overlay.figure = overlay_figure(curves, self.lang)
