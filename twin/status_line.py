"""The status under the e-stop: the selected device, its session and what the twin shows."""

from __future__ import annotations

from server.backend import DeviceView, SessionView
from twin.labels import kind_label, phase_label, protocol_title, state_label
from twin.page import Page
from twin.scene import TwinPose


def status_text(page: Page, device: DeviceView | None, view: SessionView | None,
                live: SessionView | None, also_held: str | None, pose: TwinPose | None,
                fps: float) -> str:
    """`fps`: the twin's poses this browser was sent per second (twin/pose_stream.py)."""
    t = page.t
    if device is None:
        starting = [f"{launch.device_id} ({kind_label(launch.kind, page.sel.language)}): "
                    f"{t('launch.' + launch.state.value)}" for launch in page.launches()]
        return "  \n".join([t("status.no_device"), *starting])
    parts = [f"**{device.device_id}** · {kind_label(device.kind, page.sel.language)} · "
             f"**{state_label(page, device.state.label)}**"]
    if live is not None:
        reps = live.parameters.get("reps")
        parts.append(t("status.session", id=live.session_id, code=live.patient_code,
                       title=protocol_title(live.protocol, page.sel.language),
                       state=state_label(page, live.state.label),
                       rep=live.repetition, of=f"/{reps}" if reps is not None else "",
                       phase=phase_label(page, live.phase), time=f"{live.time_s:.1f}"))
    else:
        patient = page.patient()
        if patient is not None:
            parts.append(t("status.patient", code=patient.code))
        if view is not None:
            reason = f" — {page.server_text(view.outcome_reason)}" if view.outcome_reason \
                else ""
            parts.append(t("status.last", id=view.session_id,
                           state=state_label(page, view.state.label), reason=reason))
    if also_held:
        parts.append(also_held)
    if pose is not None and pose.com is not None:  # a device that reports its CoM
        x, y = pose.com
        parts.append(t("status.com", x=f"{100 * x:+.0f}", y=f"{100 * y:.0f}"))
    parts.append(t("status.rate", fps=f"{fps:.0f}"))
    return "  \n".join(parts)
