"""Plots of the console: live telemetry (uPlot) and a patient's progress (Plotly, tables).

    recent telemetry (block means) ─▶ LivePlots.update ─▶ three uPlot charts:
        angle and setpoint per joint (°) · human and device torque (N·m) · human effort share (%)
    PatientHistory ─▶ sessions_table (markdown); a metric's trend is twin/history_view.py's

Each browser has its own live plots (its client GUI), one set per device it looked at;
the console updates them about ten times a second from its view thread, never from the
control path.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import numpy as np
import plotly.graph_objects as go
import viser
import viser.uplot as uplot

from sessions.history import PatientHistory
from twin import i18n
from twin.labels import protocol_title
from twin.local_time import local_time
from twin.metric_names import NAMES

JOINT_COLOURS = ("#1f77b4", "#d62728", "#2ca02c")
HUMAN_COLOUR, DEVICE_COLOUR = "#eb781e", "#286edc"
PLOT_HEIGHT_PX = 170


def _series(label: str, colour: str, dashed: bool = False, width: float = 1.5
            ) -> uplot.Series:
    s: uplot.Series = {"label": label, "stroke": colour, "width": width}
    if dashed:
        s["dash"] = (6.0, 4.0)
    return s


class LivePlots:
    """Three uPlot charts over the last seconds of one device's telemetry."""

    def __init__(self, gui: viser.GuiApi, joints: Sequence[str], t: Callable[..., str]
                 ) -> None:
        """`t`: the page's words (the charts' titles)."""
        self.joints = tuple(joints)
        empty = np.zeros(2)
        x: uplot.Series = {"label": "t (s)"}
        scales: dict[str, uplot.Scale] = {"x": {"time": False}}
        angle_series = [x]
        torque_series = [x]
        share_series = [x]
        for j, joint in enumerate(self.joints):
            colour = JOINT_COLOURS[j % len(JOINT_COLOURS)]
            name = t(f"joint.{joint}")
            angle_series += [_series(t("plots.series.angle", joint=name), colour),
                             _series(t("plots.series.setpoint", joint=name), colour,
                                     dashed=True)]
            torque_series += [_series(t("plots.series.human", joint=name),
                                      HUMAN_COLOUR if len(self.joints) == 1 else colour),
                              _series(t("plots.series.device", joint=name),
                                      DEVICE_COLOUR if len(self.joints) == 1 else colour,
                                      dashed=True)]
            share_series += [_series(t("plots.series.share", joint=name), colour, width=2.0)]
        self.angle = gui.add_uplot((empty,) * len(angle_series), tuple(angle_series),
                                   title=t("plots.angle"), scales=scales,
                                   height=PLOT_HEIGHT_PX)
        self.torque = gui.add_uplot((empty,) * len(torque_series), tuple(torque_series),
                                    title=t("plots.torque"), scales=scales,
                                    height=PLOT_HEIGHT_PX)
        share_scales: dict[str, uplot.Scale] = {"x": {"time": False},
                                                "y": {"auto": False, "range": (0.0, 100.0)}}
        self.share = gui.add_uplot((empty,) * len(share_series), tuple(share_series),
                                   title=t("plots.share"), scales=share_scales,
                                   height=PLOT_HEIGHT_PX)

    def update(self, rows: np.ndarray, index: dict[str, int]) -> None:
        """Redraw from telemetry rows (time order; block means are best)."""
        if len(rows) < 2:
            return
        t = rows[:, index["t"]]
        angle, torque, share = [t], [t], [t]
        for name in self.joints:
            angle += [np.degrees(rows[:, index[f"{name}_angle"]]),
                      np.degrees(rows[:, index[f"{name}_setpoint"]])]
            torque += [rows[:, index[f"{name}_human_torque"]],
                       rows[:, index[f"{name}_device_torque"]]]
            share += [100.0 * rows[:, index[f"{name}_effort_share"]]]
        self.angle.data = tuple(angle)
        self.torque.data = tuple(torque)
        self.share.data = tuple(share)

    def show(self, visible: bool) -> None:
        """Shown or hidden, never removed: viser's client applies a batch's element
        updates after its removals, so an update still on its way to a removed plot is
        an error in the browser ("Tried to update non-existent component")."""
        for handle in (self.angle, self.torque, self.share):
            if handle.visible != visible:
                handle.visible = visible


# --------------------------------------------------------------------------- history

# The metrics the session table shows, when a session has them (per joint: the first
# joint), in their display units (twin/metric_names.py); the Metric chooser below the
# table shows any named metric's trend.
TABLE_METRICS = ("repetitions", "rom", "effort_share")  # their headers: "history.short.*"


def _metric_value(metrics: dict, base: str) -> str:
    """The session's metric `base` (its first joint's, per joint) in its display unit."""
    key = base if base in metrics else next(
        (k for k in sorted(metrics) if k.startswith(f"{base}_")), None)
    return "–" if key is None else f"{metrics[key].value * NAMES[base].scale:.3g}"


def sessions_table(history: PatientHistory, lang: str = i18n.DEFAULT_LANGUAGE) -> str:
    """Every session of the patient, one row each (markdown), in `lang`."""
    t = functools.partial(i18n.text, lang)
    if not history.sessions:
        return f"_{t('history.no_sessions')}._"
    header = ["#", t("history.started"), t("history.protocol"), t("history.status")]
    header += [t(f"history.short.{n}") + (f" ({NAMES[n].unit})" if NAMES[n].unit else "")
               for n in TABLE_METRICS]
    rows = []
    for summary in history.sessions:
        s = summary.session
        rows.append([str(s.id), local_time(s.started_at), protocol_title(s.protocol, lang),
                     t(f"state.{s.status}"),
                     *(_metric_value(summary.metrics, n) for n in TABLE_METRICS)])
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def empty_figure(text: str) -> go.Figure:
    fig = go.Figure()
    fig.update_layout(title=dict(text=text, font=dict(size=12)), height=200,
                      margin=dict(l=20, r=10, t=40, b=20),
                      xaxis=dict(visible=False), yaxis=dict(visible=False))
    return fig
