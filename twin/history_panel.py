"""The History tab: the selected patient's sessions, a metric's trend and CSV exports.

The trend is the full view's (twin/history_view.py): the latest session's protocol, under
the stated baseline rule (sessions/review.py), so the two never disagree on a change."""

from __future__ import annotations

import viser

from sessions import export, store
from sessions.history import PatientHistory
from sessions.review import Settings, review_trend
from twin.history_view import HistoryView, read_history, trend_figure, trend_text
from twin.labels import protocol_title
from twin.metric_names import MetricName, base_label, metric_label
from twin.page import Page
from twin.plots import empty_figure, sessions_table

NONE = "–"


class HistoryPanel:
    def __init__(self, page: Page, tabs: viser.GuiTabGroupHandle) -> None:
        self.page = page
        gui = page.gui
        self._sessions: dict[str, int] = {}
        # a metric as the chooser shows it → its stored name and display rule
        self._metrics: dict[str, tuple[str, MetricName]] = {}
        self._history: PatientHistory | None = None
        self._settings: dict[int, Settings] = {}
        self.full = HistoryView(page)
        with tabs.add_tab(page.t("tab.history"), viser.Icon.HISTORY):
            self.open_full = gui.add_button(page.t("history.open"), icon=viser.Icon.HISTORY,
                                            hint=page.t("history.open.hint"))
            self.table_md = gui.add_markdown(page.t("history.pick"))
            self.metric_dropdown = gui.add_dropdown(page.t("history.metric"), (NONE,))
            self.trend_md = gui.add_markdown("")
            self.trend_plot = gui.add_plotly(empty_figure(page.t("history.no_sessions")),
                                            aspect=1.6)
            self.export_session = gui.add_dropdown(page.t("history.export_session"), (NONE,))
            self.export_telemetry = gui.add_button(page.t("history.telemetry_csv"),
                                                   icon=viser.Icon.DOWNLOAD)
            self.export_metrics = gui.add_button(page.t("history.metrics_csv"),
                                                 icon=viser.Icon.DOWNLOAD)
            self.export_history = gui.add_button(page.t("history.patient_csv"),
                                                 icon=viser.Icon.DOWNLOAD)
        self.open_full.on_click(lambda _e: self.page.submit(self._open_full))
        self.metric_dropdown.on_update(page.on_gui(lambda _e: self._show_trend()))
        self.export_telemetry.on_click(lambda e: self._export(e, "telemetry"))
        self.export_metrics.on_click(lambda e: self._export(e, "metrics"))
        self.export_history.on_click(lambda e: self._export(e, "history"))

    def _open_full(self) -> None:
        if self.page.sel.patient_id is not None:
            self.full.open(self.page.sel.patient_id)

    def refresh(self) -> None:
        """Reads the store on the worker and shows what it read on the view thread."""
        page = self.page
        patient_id = page.sel.patient_id
        if patient_id is None:
            return
        if self.full.is_open:  # the full view follows the patient and the sessions ended
            self.full.open(patient_id)

        def read() -> tuple[PatientHistory, dict[int, Settings]]:
            with page.manager.reading() as conn:
                return read_history(conn, patient_id)
        page.read_then_show(read, self._show_history)

    def _show_history(self, read: tuple[PatientHistory, dict[int, Settings]]) -> None:
        history, self._settings = read
        self._history = history
        page, lang = self.page, self.page.sel.language
        title = page.t("history.sessions_of", code=history.patient.code)
        page.set_text(self.table_md, f"**{title}**\n\n" + sessions_table(history, lang))
        # each metric of the latest session's protocol by its clinical name and unit (the
        # full view's, twin/metric_names.py)
        protocol = self._protocol()
        mine = [s for s in history.sessions if s.session.protocol == protocol]
        kind = str(mine[-1].session.model.get("kind")) if mine else None
        self._metrics = {}
        for summary in mine:
            for metric in summary.metrics:
                named = metric_label(metric, kind, lang)
                if named is not None:
                    self._metrics.setdefault(named[0], (metric, named[1]))
        metrics = tuple(sorted(self._metrics)) or (NONE,)
        if tuple(self.metric_dropdown.options) != metrics:
            keep = self.metric_dropdown.value
            self.metric_dropdown.options = metrics
            share = base_label("effort_share", lang)  # what a therapist looks at first
            preferred = next((m for m in metrics if m.startswith(share)), metrics[0])
            self.metric_dropdown.value = keep if keep in metrics else preferred
        # no time in a choice's text: the browser's time zone is the table's
        sessions = {f"{s.session.id} · {protocol_title(s.session.protocol, lang)} · "
                    f"{page.t(f'state.{s.session.status}')}": s.session.id
                    for s in reversed(history.sessions)}
        self._sessions = sessions
        options = tuple(sessions) or (NONE,)
        if tuple(self.export_session.options) != options:
            self.export_session.options = options
            self.export_session.value = options[0]
        self._show_trend()

    def _protocol(self) -> str | None:
        """The protocol the trend is of: the latest session's."""
        sessions = self._history.sessions if self._history is not None else ()
        return sessions[-1].session.protocol if sessions else None

    def _show_trend(self) -> None:
        label = self.metric_dropdown.value
        shown, protocol = self._metrics.get(label), self._protocol()
        lang = self.page.sel.language
        if shown is None or protocol is None or self._history is None:
            self.page.set_text(self.trend_md, "")
            self.trend_plot.figure = empty_figure(self.page.t("history.no_metrics"))
            return
        metric, name = shown
        trend = review_trend(self._history.sessions, self._settings, metric, protocol)
        self.page.set_text(self.trend_md, trend_text(trend, name, label, lang))
        self.trend_plot.figure = trend_figure(trend, name, label, lang)

    def _export(self, event: viser.GuiEvent, what: str) -> None:
        client = event.client
        patient = self.page.patient()
        if client is None or patient is None:
            return
        session_id = self._sessions.get(self.export_session.value)
        try:
            with self.page.manager.reading() as conn:
                if what == "history":
                    text = export.patient_history_csv(conn, patient.id)
                    name = f"{patient.code}_history.csv"
                elif session_id is None:
                    self.page.tell(event, self.page.t("history.nothing"),
                                   self.page.t("history.nothing.body"), "yellow")
                    return
                elif what == "telemetry":
                    text = export.telemetry_csv(conn, session_id)
                    name = f"{patient.code}_session{session_id}_telemetry.csv"
                else:
                    text = export.metrics_csv(conn, session_id)
                    name = f"{patient.code}_session{session_id}_metrics.csv"
        except store.StoreError as exc:
            self.page.tell(event, self.page.t("history.export_failed"),
                           self.page.server_text(str(exc)), "red")
            return
        client.send_file_download(name, (text or "").encode("utf-8"), save_immediately=True)
