"""Session and repetition metrics, computed from the stored telemetry.

Every number comes from what was recorded, so it can be recomputed and
checked independently. The patient's torque is the twin's model-corrected
estimate (sessions/human_torque.py: inverse dynamics minus the device's
torque), because a real device does not measure it; where the telemetry has
the true value (a simulated patient) the estimate's RMS error is reported
too. Angles are reported in degrees, torques in N·m, work in J, power in W.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from sessions.human_torque import estimate_human_torque
from sessions.lifecycle import held_mask
from sessions.reported_parameters import parameter_set
from sessions.simulated_patient import HEALTHY_MAX_TORQUE

Metrics = dict[str, tuple[float, str]]


# the metrics of a joint made from the patient's torque estimate (per joint: NAME_joint)
HUMAN_METRICS = ("peak_human_torque", "mean_human_torque", "effort_share", "human_work",
                 "human_power", "angle_at_peak_human_torque", "time_of_peak_human_torque")


def _human_metrics(name: str, angle: np.ndarray, velocity: np.ndarray,
                   device_tau: np.ndarray, human_tau: np.ndarray, duration: float,
                   dt: float) -> Metrics:
    """The patient's share, over the samples where the device did not hold."""
    if human_tau.size == 0:
        return {}
    peak = int(np.argmax(np.abs(human_tau)))
    total_h, total_d = np.abs(human_tau).sum(), np.abs(device_tau).sum()
    human_work = float(np.sum(human_tau * velocity) * dt)
    return {
        f"peak_human_torque_{name}": (float(np.abs(human_tau).max()), "N.m"),
        f"mean_human_torque_{name}": (float(np.abs(human_tau).mean()), "N.m"),
        f"effort_share_{name}": (float(total_h / (total_h + total_d))
                                 if total_h + total_d > 0 else 0.0, "1"),
        f"human_work_{name}": (human_work, "J"),
        f"human_power_{name}": (human_work / duration, "W"),
        f"angle_at_peak_human_torque_{name}": (float(np.degrees(angle[peak])), "deg"),
        f"time_of_peak_human_torque_{name}": (peak * dt, "s"),
    }


def _window_metrics(joints: Sequence[str], ch: Mapping[str, np.ndarray], human: np.ndarray,
                    sl: slice, dt: float, active: np.ndarray) -> Metrics:
    """`active`: the samples not held; human-torque metrics use only those (a
    holding device's brake torque is not the patient's)."""
    out: Metrics = {}
    for j, name in enumerate(joints):
        angle = ch[f"{name}_angle"][sl]
        if angle.size == 0:
            continue
        velocity = ch[f"{name}_velocity"][sl]
        device_tau = ch[f"{name}_device_torque"][sl]
        duration = angle.size * dt
        device_work = float(np.sum(device_tau * velocity) * dt)
        error = angle - ch[f"{name}_setpoint"][sl]
        keep = active[sl]
        human_part = _human_metrics(name, angle[keep], velocity[keep], device_tau[keep],
                                    human[sl, j][keep], float(keep.sum()) * dt, dt)
        out |= {
            f"rom_{name}": (float(np.degrees(angle.max() - angle.min())), "deg"),
            f"peak_device_torque_{name}": (float(np.abs(device_tau).max()), "N.m"),
            f"mean_device_torque_{name}": (float(np.abs(device_tau).mean()), "N.m"),
            f"device_work_{name}": (device_work, "J"),
            f"device_power_{name}": (device_work / duration, "W"),
            f"tracking_error_rms_{name}": (float(np.degrees(np.sqrt(np.mean(error**2)))),
                                           "deg"),
        } | human_part
    out["duration"] = (duration, "s")
    return out


def repetition_windows(events: Sequence[Any], n: int) -> dict[int, slice]:
    """Sample ranges of the repetitions done, from the protocol's start/end events.
    A repetition without its end (interrupted, given up) is not one: no metrics."""
    starts: dict[int, int] = {}
    windows: dict[int, slice] = {}
    for e in events:
        rep = (e.details or {}).get("repetition")
        if e.kind == "repetition_start" and rep:
            starts[rep] = e.tick
        elif e.kind == "repetition_end" and rep in starts:
            windows[rep] = slice(starts[rep], min(e.tick, n))
    return {k: v for k, v in windows.items() if v.stop > v.start}


# A human torque beyond this many times a healthy adult's maximum at the joint,
# scaled to the patient's mass, is an artefact (a seat or a brake carrying the body,
# a model that does not match the patient), not a result.
PLAUSIBLE_MARGIN = 1.5
REFERENCE_MASS_KG = 75.0  # the adult HEALTHY_MAX_TORQUE describes


def plausible_human_torque_nm(joint: str, body_mass_kg: float) -> float:
    return PLAUSIBLE_MARGIN * HEALTHY_MAX_TORQUE[joint] * body_mass_kg / REFERENCE_MASS_KG


def refuse_implausible(metrics: dict[int | None, Metrics], joints: Sequence[str],
                       body_mass_kg: float) -> list[tuple[int | None, str, float, float]]:
    """Take out of `metrics` every human-torque metric of a window whose peak human
    torque is implausible for the patient; (repetition, metric, value, bound) of each
    peak refused, so the session's events can say so."""
    refused = []
    for repetition, values in metrics.items():
        for joint in joints:
            peak = values.get(f"peak_human_torque_{joint}")
            bound = plausible_human_torque_nm(joint, body_mass_kg)
            if peak is None or peak[0] <= bound:
                continue
            refused.append((repetition, f"peak_human_torque_{joint}", peak[0], bound))
            for key in HUMAN_METRICS:
                values.pop(f"{key}_{joint}", None)
    return refused


def _cov(values: list[float]) -> float:
    mean = float(np.mean(values))
    return float(np.std(values) / mean) if mean else 0.0


def _human_torque(kind: str, joints: Sequence[str], channels: Mapping[str, np.ndarray],
                  dt: float, model_parameters: Mapping[str, float]) -> np.ndarray:
    parameters = parameter_set(kind, model_parameters)
    angle = np.column_stack([channels[f"{j}_angle"] for j in joints])
    velocity = np.column_stack([channels[f"{j}_velocity"] for j in joints])
    device_tau = np.column_stack([channels[f"{j}_device_torque"] for j in joints])
    return estimate_human_torque(kind, parameters, angle, velocity, device_tau, dt)


def _active(events: Sequence[Any], channels: Mapping[str, np.ndarray], offset: int
            ) -> np.ndarray:
    """Of the samples in `channels` (the session's from sample `offset`), those whose
    human torque is the patient's: not held, and off the seat (the estimate books the
    seat's reaction to the patient, human_torque.py)."""
    n = len(channels["t"])
    active = ~held_mask(list(events), offset + n)[offset:]
    if "seated" in channels:
        active &= channels["seated"] == 0
    return active


def window_metrics(kind: str, joints: Sequence[str], channels: Mapping[str, np.ndarray],
                   dt: float, events: Sequence[Any], model_parameters: Mapping[str, float],
                   window: slice, offset: int) -> Metrics:
    """The metrics of one window of samples (a repetition just done) while the session
    runs, bit for bit those session_metrics stores for it at the end. `channels`: the
    session's samples from sample `offset`, which is one before the window where there
    is one (a sample's torque estimate takes the sample before it)."""
    human = _human_torque(kind, joints, channels, dt, model_parameters)
    return _window_metrics(joints, channels, human,
                           slice(window.start - offset, window.stop - offset), dt,
                           _active(events, channels, offset))


def session_metrics(kind: str, joints: Sequence[str], channels: Mapping[str, np.ndarray],
                    dt: float, events: Sequence[Any], model_parameters: Mapping[str, float]
                    ) -> dict[int | None, Metrics]:
    """{None: whole-session metrics, repetition: its metrics}."""
    n = len(channels["t"]) if "t" in channels else 0
    if n == 0:  # a session that ended before its first sample
        return {None: {"duration": (0.0, "s")}}
    human = _human_torque(kind, joints, channels, dt, model_parameters)
    active = _active(events, channels, 0)
    result: dict[int | None, Metrics] = {None: _window_metrics(joints, channels, human,
                                                               slice(0, n), dt, active)}
    whole = result[None]
    recorded = np.column_stack([channels[f"{j}_human_torque"] for j in joints])
    for j, name in enumerate(joints):
        if np.all(np.isfinite(recorded[:, j])):
            err = human[1:, j] - recorded[1:, j]
            whole[f"human_torque_estimate_error_rms_{name}"] = (
                float(np.sqrt(np.mean(err**2))), "N.m")
    windows = repetition_windows(events, n)
    for rep, sl in sorted(windows.items()):
        result[rep] = _window_metrics(joints, channels, human, sl, dt, active)
    whole["repetitions"] = (float(len(windows)), "1")
    if len(windows) > 1:
        for name in joints:
            for metric in ("peak_human_torque", "rom"):
                values = [result[r][f"{metric}_{name}"][0] for r in windows]
                whole[f"cov_{metric}_{name}"] = (_cov(values), "1")
    whole |= _protocol_specific(kind, channels, events, dt, n)
    return result


def _last_completed(phases: Sequence[tuple[int, str, str]], begin: str, end: str
                    ) -> int | None:
    """Ticks from a `begin` phase to the next `end` phase, the last such pair: a
    stand-up that stalled before standing has no duration. None without one."""
    since: int | None = None
    last = None
    for tick, _, msg in phases:
        name = msg.removeprefix("phase ")
        if name == begin:
            since = tick
        elif name == end and since is not None:
            last, since = tick - since, None
    return last


def _protocol_specific(kind: str, ch: Mapping[str, np.ndarray], events: Sequence[Any],
                       dt: float, n: int) -> Metrics:
    out: Metrics = {}
    phases = [(e.tick, (e.details or {}).get("phase", ""), e.message) for e in events
              if e.kind == "phase"]
    if "seated" in ch:  # a device with a seat: the sit-to-stand's phases
        seated = ch["seated"]
        off = np.flatnonzero(np.diff(seated) < 0)
        if off.size:
            out["seat_off_time"] = (float(ch["t"][off[0] + 1]), "s")
        starts = {msg.removeprefix("phase "): tick for tick, _, msg in phases}
        for metric, begin, end in (("stand_up_duration", "legs", "erect"),
                                   ("sit_down_duration", "sit", "seated")):
            ticks = _last_completed(phases, begin, end)
            if ticks is not None:
                out[metric] = (ticks * dt, "s")
        timeouts = [e for e in events if e.kind == "timeout"]
        out["success"] = (1.0 if "erect" in starts and not timeouts else 0.0, "1")
    holds = [(tick, msg) for tick, _, msg in phases]
    hold_ticks = 0
    hold_torque: list[float] = []
    for (tick, msg), nxt in zip(holds, holds[1:] + [(n, "")], strict=True):
        if msg == "phase hold":
            hold_ticks += nxt[0] - tick
            for key in ch:
                if key.endswith("_human_torque"):
                    hold_torque.append(float(np.abs(ch[key][tick:nxt[0]]).mean()))
    if hold_ticks:
        out["hold_time"] = (hold_ticks * dt, "s")
        out["hold_mean_human_torque"] = (float(np.mean(hold_torque)), "N.m")
    return out
