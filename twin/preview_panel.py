"""The Preview tab: what a change of k_g, range, speed or protocol would do, before it is
made, and assist-as-needed.

    Preview ─▶ sessions/preview.py simulates the next repetitions with the patient's
               latest fitted model, at the settings in force and at the changed ones
               (another protocol: at the patient's plan of it, or its defaults)
    Apply   ─▶ the change goes to the running session (k_g and range; a speed is a
               protocol setting, and so is a protocol: the next session's)
    then    ─▶ the repetitions done since, measured from their recorded telemetry,
               shown beside what was predicted

Assist-as-needed (sessions/assist_as_needed.py) is switched on here, with its target and
the bounds of k_g of each joint of the device (fields per kind, the device's own limits
as theirs); what the device would refuse is refused by AdaptationSettings.check, its
words shown. Its changes, each with its reason, are listed from the session's log.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from fmus.devices import DEVICES
from server.backend import DeviceView, SessionError, SessionView
from sessions import assist_as_needed as aan
from sessions import store
from sessions.identification.changes import FittedValue, changes_since_last_fit
from sessions.preview import (
    GAIN_ALIAS,
    Preview,
    Source,
    gain_settings,
    metric_names,
    preview,
    protocol_source,
    session_source,
)
from sessions.protocols import PROTOCOLS, protocols_for
from twin.labels import joint_label, protocol_title
from twin.live_controls import _follow
from twin.page import Page, who

log = logging.getLogger(__name__)

SHOWN_EVENTS = 12  # assist-as-needed log lines shown, the latest first
TARGET_KEYS = tuple(aan.TARGETS)  # the dropdown's order
# the target's number box: in % of the range, an effort share, or deg RMS
TARGET_DEFAULTS = {"range": 90.0, "effort_share": 0.6, "tracking_error": 5.0}
GAIN_BOUNDS = (0.2, 0.8)  # the bounds fields' first values (0-1)


@dataclass
class _Applied:
    """A previewed change the therapist applied: from which tick, what was predicted."""

    session_id: int
    tick: int
    result: Preview


class PreviewPanel:
    def __init__(self, page: Page, tabs: viser.GuiTabGroupHandle) -> None:
        self.page = page
        gui, t = page.gui, page.t
        self._result: Preview | None = None
        self._applied: _Applied | None = None
        self._seen: tuple[Any, ...] = ()  # (session, repetitions done, adaptation) shown
        self._session_id: int | None = None
        self._kind: str | None = None  # the device kind the protocols and bounds are for
        self._protocols: dict[str, str] = {}  # a protocol's title as shown → its name
        with tabs.add_tab(t("tab.preview"), viser.Icon.CRYSTAL_BALL):
            self.note = gui.add_markdown(t("preview.idle"))
            self.protocol = gui.add_dropdown(t("preview.protocol"),
                                             (t("preview.protocol.same"),),
                                             hint=t("preview.protocol.hint"))
            self.gain = gui.add_number(t("preview.kg"), 50, min=0, max=100, step=1)
            self.low = gui.add_number(t("preview.low"), 20, step=1)
            self.high = gui.add_number(t("preview.high"), 110, step=1)
            self.period = gui.add_number(t("preview.period"), 4.0, min=1.0, step=0.5)
            self.reps = gui.add_number(t("preview.reps"), 3, min=1, max=20, step=1)
            self.preview_button = gui.add_button(t("preview.run"), icon=viser.Icon.EYE)
            self.apply_button = gui.add_button(t("preview.apply"), icon=viser.Icon.CHECK,
                                               disabled=True)
            self.table = gui.add_markdown("")
            with gui.add_folder(t("aan")):
                self.aan_on = gui.add_checkbox(t("aan.on"), False, disabled=True,
                                               hint=t("aan.on.hint"))
                self.aan_target = gui.add_dropdown(
                    t("aan.target"), tuple(t(f"aan.target.{k}") for k in TARGET_KEYS))
                self.aan_value = gui.add_number(t("aan.value"), TARGET_DEFAULTS["range"],
                                                step=0.01, hint=t("aan.value.hint"))
                # kind → joint → (lowest, highest) k_g fields; only the device's shown
                self.bounds: dict[str, tuple[Any, dict[str, tuple[Any, Any]]]] = {
                    kind: self._bounds_fields(kind) for kind in DEVICES}
                self.aan_step = gui.add_number(t("aan.step"), 5, min=1, max=100, step=1)
                self.aan_window = gui.add_number(t("aan.window"), 3, min=1, max=20, step=1)
                self.aan_state = gui.add_markdown(t("aan.off"))
                self.aan_log = gui.add_markdown("")
            self.fit_md = gui.add_markdown("")
        self.preview_button.on_click(self._on_preview)
        self.apply_button.on_click(self._on_apply)
        self.aan_on.on_update(self._on_switch)
        self.aan_target.on_update(self._on_target)
        self.protocol.on_update(self._on_protocol)

    def _bounds_fields(self, kind: str) -> tuple[Any, dict[str, tuple[Any, Any]]]:
        """The folder of a kind's bounds of k_g, a lowest and a highest per joint (%), as
        far as the device takes them; hidden until its device is chosen."""
        gui, t, lang = self.page.gui, self.page.t, self.page.sel.language
        low, high = (100 * g for g in aan.gain_limits(kind))
        folder = gui.add_folder(t("aan.bounds", low=f"{low:g}", high=f"{high:g}"),
                                visible=False)
        fields = {}
        with folder:
            for joint in DEVICES[kind].joints:
                label = joint_label(kind, joint, lang)
                fields[joint] = tuple(
                    gui.add_number(t(key, joint=label), 100 * value, min=low, max=high,
                                   step=1)
                    for key, value in (("aan.min", GAIN_BOUNDS[0]),
                                       ("aan.max", GAIN_BOUNDS[1])))
        return folder, fields  # type: ignore[return-value]

    # ------------------------------------------------------------ sync (view thread)

    def sync(self, device: DeviceView | None, live: SessionView | None) -> None:
        """The settings in force shown when a session starts; the actual values and the
        assist-as-needed log read anew after each repetition (on the worker)."""
        kind = device.kind if device is not None else None
        if kind != self._kind:
            self._show_kind(kind)
        if live is not None and live.session_id != self._session_id:
            self._session_id = live.session_id  # kept once it ends: its log stays shown
            self._show_in_force(live)
        if self.aan_on.disabled != (live is None):
            self.aan_on.disabled = live is None
        adaptation = None if live is None else live.assist_as_needed
        _follow(self.aan_on, adaptation is not None and not adaptation.paused)
        self.page.set_text(self.aan_state, self._adaptation_text(adaptation))
        seen = (self._session_id, None if live is None else live.completed,
                adaptation is not None and adaptation.paused, device and device.device_id,
                self.page.sel.patient_id)
        if seen != self._seen:
            self._seen = seen
            self.page.submit(self._read_record)

    def _show_kind(self, kind: str | None) -> None:
        """The protocols to preview and the bounds fields of the chosen device's kind."""
        self._kind = kind
        lang = self.page.sel.language
        names = [n for n in protocols_for(kind) if PROTOCOLS[n].category == "training"] \
            if kind is not None else []
        self._protocols = {protocol_title(n, lang): n for n in names}
        same = self.page.t("preview.protocol.same")
        self.protocol.options = (same, *self._protocols)
        self.protocol.value = same
        for other, (folder, _fields) in self.bounds.items():
            if folder.visible != (other == kind):
                folder.visible = other == kind

    def _chosen_protocol(self) -> str | None:
        """The protocol chosen to preview; None: the session's own."""
        return self._protocols.get(self.protocol.value)

    def _show_in_force(self, live: SessionView) -> None:
        gains = list(live.assist.values())
        low, high = (math.degrees(v) for v in next(iter(live.range_of_motion.values())))
        for handle, value in ((self.gain, round(100 * float(np.mean(gains)))),
                              (self.low, round(low)), (self.high, round(high)),
                              (self.period, live.parameters.get("period_s",
                                                                self.period.value))):
            handle.value = value

    def _adaptation_text(self, adaptation: Any) -> str:
        t = self.page.t
        if adaptation is None:
            return t("aan.off")
        if adaptation.paused:
            return t("aan.paused")
        return t("aan.running", settings=adaptation.settings.describe())

    # ------------------------------------------------------------ preview and apply

    def _source(self) -> Source | None:
        """The settings in force of the running session, or the patient's last session
        on this device's kind; None without either."""
        page = self.page
        live, device = page.live_session(), page.device()
        if device is None:
            return None
        with page.manager.reading() as conn:
            if live is not None:
                # both runs of the preview as long as asked, not the session's length
                return Source(live.patient_id, live.kind, live.protocol,
                              _in_force(live) | {"reps": int(self.reps.value)})
            if page.sel.patient_id is None:
                return None
            last = [s for s in store.list_sessions(conn, patient=page.sel.patient_id)
                    if s.model.get("kind") == device.kind and s.status != "running"]
            return session_source(conn, last[-1].id) if last else None

    def _previewed(self, conn: Any, source: Source) -> Source:
        """What is previewed: the source, or the chosen protocol (protocol_source)."""
        protocol = self._chosen_protocol()
        return source if protocol in (None, source.protocol) else \
            protocol_source(conn, source, str(protocol))

    def _changes(self, settings: dict[str, Any]) -> dict[str, Any]:
        """The settings on the form that differ from `settings` (of those it has)."""
        wanted = {GAIN_ALIAS: float(self.gain.value) / 100, "low_deg": float(self.low.value),
                  "high_deg": float(self.high.value), "period_s": float(self.period.value)}
        out = {}
        for name, value in wanted.items():
            now = _form_value(settings, name)
            if now is not None and not math.isclose(now, value, abs_tol=1e-9):
                out[name] = value
        return out

    def _on_protocol(self, event: viser.GuiEvent) -> None:
        if event.client is not None:  # the form shows the chosen protocol's settings
            self.page.submit_work(self._fill_form)

    def _fill_form(self) -> None:
        """The form's fields at the settings of what is to be previewed (worker)."""
        page = self.page
        try:
            source = self._source()
            if source is None:
                return
            with page.manager.reading() as conn:
                settings = self._previewed(conn, source).settings
        except (ValueError, store.StoreError):
            log.exception("reading the protocol to preview failed")
            return

        def show() -> None:
            for handle, name, scale in ((self.gain, GAIN_ALIAS, 100), (self.low, "low_deg", 1),
                                        (self.high, "high_deg", 1),
                                        (self.period, "period_s", 1)):
                value = _form_value(settings, name)
                if value is not None:
                    handle.value = round(scale * value, 6)
        page.submit(show)

    def _on_preview(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        self.page.submit(lambda: self.page.set_text(self.table, self.page.t("preview.running")))
        self.page.submit_work(lambda: self._run_preview(event))  # seconds: off the view thread

    def _run_preview(self, event: viser.GuiEvent) -> None:
        page, t = self.page, self.page.t
        try:
            source = self._source()
            if source is None:
                page.submit(lambda: page.set_text(self.table, t("preview.no_source")))
                return
            with page.manager.reading() as conn:
                target = self._previewed(conn, source)
                result = preview(conn, source, self._changes(target.settings),
                                 int(self.reps.value), target.protocol)
        except (ValueError, store.StoreError) as exc:
            page.submit(lambda: page.set_text(self.table, ""))
            page.tell(event, t("preview.failed"), page.server_text(str(exc)), "yellow")
            return
        self._result = result
        self._applied = None
        # a change of protocol is the next session's: nothing to apply to this one
        blocked = not result.changed or page.live_session() is None or \
            result.predicted.protocol != source.protocol

        def show() -> None:
            self.apply_button.disabled = blocked
            page.set_text(self.table, self._table())
        page.submit(show)

    def _on_apply(self, event: viser.GuiEvent) -> None:
        page, t = self.page, self.page.t
        live, result = page.live_session(), self._result
        if event.client is None or live is None or result is None:
            return
        changed = result.changed
        if result.predicted.protocol != result.source.protocol:
            page.tell(event, t("preview.not_applied"), t("preview.protocol_next"), "yellow")
            return
        if "period_s" in changed or "reps" in changed:
            page.tell(event, t("preview.not_applied"), t("preview.speed_next"), "yellow")
        acks = []
        if GAIN_ALIAS in changed:
            acks += [page.manager.set_assist_gain(live.device_id, joint,
                                                  float(changed[GAIN_ALIAS]), who(event))
                     for joint in live.assist]
        if "low_deg" in changed or "high_deg" in changed:
            low = math.radians(float(changed.get("low_deg", self.low.value)))
            high = math.radians(float(changed.get("high_deg", self.high.value)))
            acks += [page.manager.set_range_of_motion(live.device_id, joint, low, high,
                                                      who(event))
                     for joint in live.range_of_motion]
        refused = [a.message for a in acks if not a.accepted]
        if refused:
            page.tell(event, t("preview.not_applied"), "; ".join(refused), "yellow")
            return
        if acks:
            self._applied = _Applied(live.session_id, max(a.tick for a in acks), result)

            def show() -> None:
                self.apply_button.disabled = True
                page.set_text(self.table, self._table())
            page.submit(show)
            page.dirty.set()

    # ------------------------------------------------------------ the record (worker)

    def _read_record(self) -> None:
        """The actual values since the change applied, the assist-as-needed log, what
        changed since the last fit."""
        page = self.page
        try:
            with page.manager.reading() as conn:
                actual = None
                applied = self._applied
                if applied is not None:
                    actual = aan.repetitions_since(conn, applied.session_id, applied.tick)
                lines = []
                if self._session_id is not None:
                    events = store.list_events(conn, self._session_id)
                    lines = [f"- t = {e.time_s:.1f} s: {e.message}" for e in events
                             if e.kind in (aan.SWITCH_EVENT, aan.CHANGE_EVENT)]
                fit = self._fit_text(conn)
        except store.StoreError:
            log.exception("reading the session for the preview panel failed")
            return
        self._actual = actual
        page.set_text(self.aan_log, "\n".join(reversed(lines[-SHOWN_EVENTS:])))
        page.set_text(self.fit_md, fit)
        if self._result is not None:
            page.set_text(self.table, self._table())

    _actual: dict[int, dict[str, float]] | None = None

    def _fit_text(self, conn: Any) -> str:
        """What changed since the last fit: each parameter before and now, ± its standard
        error, marked where the change is beyond the two fits' uncertainty."""
        device, patient_id, t = self.page.device(), self.page.sel.patient_id, self.page.t
        if device is None or patient_id is None:
            return ""
        fit = changes_since_last_fit(conn, patient_id, device.kind)
        if fit is None:
            return t("preview.no_fit")
        if fit.old_version is None:
            head = t("preview.fit.first", version=fit.new_version)
        else:
            head = t("preview.fit.since", old=fit.old_version, new=fit.new_version)
        rows = [head, "", f"| | {t('preview.fit.before')} | {t('preview.fit.now')} | |",
                "|---|---:|---:|---|"]
        for c in fit.changes:
            mark = t("preview.fit.changed") if c.significant else ""
            rows.append(f"| {c.label} ({c.unit}) | {_fitted(c.old)} | {_fitted(c.new)} | "
                        f"{mark} |")
        return "\n".join(rows)

    def _table(self) -> str:
        """Per joint: at the settings in force, predicted with the change, and (once
        applied) the repetitions done since; then the predicted safety events."""
        result, t = self._result, self.page.t
        if result is None:
            return ""
        applied = self._applied is not None and self._applied.result is result
        actual = self._actual if applied else None
        head = f"| | {t('preview.current')} | {t('preview.predicted')} |"
        rule = "|---|---:|---:|"
        if applied:
            n = len(actual or {})
            head += f" {t('preview.actual', n=n)} |"
            rule += "---:|"
        rows = [head, rule]
        for name in metric_names(result.source.kind):
            current = None if result.current is None else \
                result.current.repetition_means.get(name)
            row = f"| {self._metric_label(name)} | {_fmt(name, current)} | " \
                  f"{_fmt(name, result.predicted.repetition_means.get(name))} |"
            if applied:
                values = [m[name] for m in (actual or {}).values() if name in m]
                row += f" {_fmt(name, float(np.mean(values)) if values else None)} |"
            rows.append(row)
        changed = ", ".join(f"{k} = {v:g}" for k, v in result.changed.items()) or \
            t("preview.nothing_changed")
        events = "; ".join(result.predicted.safety_events) or t("preview.no_events")
        previewed = result.previewed
        if previewed is None or previewed.protocol == result.source.protocol:
            header = t("preview.header", changed=changed, version=result.model_version)
        else:
            origin = t("preview.origin.plan" if previewed.from_plan
                       else "preview.origin.defaults")
            header = t("preview.header.protocol", changed=changed, origin=origin,
                       protocol=protocol_title(previewed.protocol, self.page.sel.language),
                       version=result.model_version)
        lines = [header, "", *rows, "", t("preview.events", events=events)]
        predicted = result.predicted
        if predicted.outcome != "completed":  # why a column has no repetitions to show
            lines += ["", t("preview.outcome", outcome=t(f"state.{predicted.outcome}"),
                            reason=self.page.server_text(predicted.outcome_reason))]
        return "\n".join(lines)

    def _metric_label(self, name: str) -> str:
        kind = self._result.source.kind if self._result else ""
        metric, _, joint = name.rpartition("_")
        return f"{self.page.t('preview.metric.' + metric)} " \
               f"({joint_label(kind, joint, self.page.sel.language)})"

    # ------------------------------------------------------------ assist-as-needed

    def _on_target(self, event: viser.GuiEvent) -> None:
        if event.client is not None:
            self.page.submit(lambda: setattr(self.aan_value, "value",
                                             TARGET_DEFAULTS[self._target()]))

    def _target(self) -> str:
        labels = [self.page.t(f"aan.target.{k}") for k in TARGET_KEYS]
        return TARGET_KEYS[labels.index(self.aan_target.value)] \
            if self.aan_target.value in labels else TARGET_KEYS[0]

    def _on_switch(self, event: viser.GuiEvent) -> None:
        page = self.page
        live = page.live_session()
        if event.client is None or live is None:
            return
        on = bool(self.aan_on.value)
        current = live.assist_as_needed
        if on == (current is not None and not current.paused):
            return  # the sync's own update
        settings = None
        if on:
            target = self._target()
            value = float(self.aan_value.value)
            _folder, fields = self.bounds[live.kind]
            settings = aan.AdaptationSettings(
                target, value / 100 if target == "range" else value,
                {j: float(low.value) / 100 for j, (low, _high) in fields.items()},
                {j: float(high.value) / 100 for j, (_low, high) in fields.items()},
                float(self.aan_step.value) / 100, int(self.aan_window.value))
        try:
            page.manager.set_assist_as_needed(live.device_id, settings, who(event))
        except SessionError as exc:
            page.submit(lambda: setattr(self.aan_on, "value", not on))
            page.tell(event, page.t("aan.refused"), page.server_text(str(exc)), "yellow")
        page.dirty.set()


def _in_force(live: SessionView) -> dict[str, Any]:
    """A running session's protocol settings with the k_g and range in force."""
    settings = dict(live.parameters)
    for name in gain_settings(settings):
        joint = name.removeprefix("assist_gain").lstrip("_")
        # one setting for every joint (assist_gain of one joint, assist_level of all):
        # their mean
        settings[name] = live.assist[joint] if joint in live.assist else \
            float(np.mean(list(live.assist.values())))
    low, high = next(iter(live.range_of_motion.values()))
    if "low_deg" in settings:
        settings["low_deg"], settings["high_deg"] = math.degrees(low), math.degrees(high)
    return settings


def _form_value(settings: dict[str, Any], name: str) -> float | None:
    """A form field's value in `settings`: k_g the mean of the assist gains; None for a
    setting they do not have."""
    if name == GAIN_ALIAS:
        gains = [float(settings[k]) for k in gain_settings(settings)]
        return float(np.mean(gains)) if gains else None
    value = settings.get(name)
    return None if value is None else float(value)


def _fitted(value: FittedValue | None) -> str:
    if value is None:
        return "–"
    if not value.identifiable:
        return f"{value.value:.3g} (?)"
    error = "" if value.standard_error is None else f" ± {value.standard_error:.2g}"
    return f"{value.value:.3g}{error}"


def _fmt(name: str, value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "–"
    if name.startswith("effort_share"):
        return f"{value:.2f}"
    unit = "°" if name.startswith("rom") else " N·m"
    return f"{value:.1f}{unit}"
