"""The status under the e-stop: the selected device, its session and what the twin shows."""

from __future__ import annotations

from server.backend import DeviceView, SessionView
from twin.labels import kind_label
from twin.page import Page
from twin.scene import TwinPose


def status_text(page: Page, device: DeviceView | None, view: SessionView | None,
                live: SessionView | None, also_held: str | None, pose: TwinPose | None,
                fps: float) -> str:
    """`fps`: the twin's poses this browser was sent per second (twin/pose_stream.py)."""
    if device is None:
        starting = [f"{launch.device_id} ({kind_label(launch.kind)}): "
                    f"{launch.state.value}" for launch in page.launches()]
        return "  \n".join(["**No device yet.** Waiting for devices on the network…",
                            *starting])
    parts = [f"**{device.device_id}** · {kind_label(device.kind)} · "
             f"**{device.state.label}**"]
    if live is not None:
        reps = live.parameters.get("reps")
        of = f"/{reps}" if reps is not None else ""
        parts.append(f"session **{live.session_id}** ({live.patient_code}) · {live.title} · "
                     f"{live.state.label} · repetition {live.repetition}{of} · phase "
                     f"**{live.phase}** · {live.time_s:.1f} s")
    else:
        patient = page.patient()
        if patient is not None:
            parts.append(f"patient **{patient.code}**")
        if view is not None:
            reason = f" — {view.outcome_reason}" if view.outcome_reason else ""
            parts.append(f"last session {view.session_id}: **{view.state.label}**{reason}")
    if also_held:
        parts.append(also_held)
    if pose is not None and pose.com is not None:  # a device that reports its CoM
        x, y = pose.com
        parts.append(f"CoM {100 * x:+.0f} cm forward of the ankle, {100 * y:.0f} cm up")
    parts.append(f"view {fps:.0f} fps (poses sent to this browser per second, measured)")
    return "  \n".join(parts)
