"""What every assessment reads from its record: the phases' sample windows (from the
protocol's phase events), the twin's estimate of the patient's torque, smoothing."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from sessions.human_torque import estimate_human_torque
from sessions.lifecycle import held_mask
from sessions.reported_parameters import parameter_set

Results = dict[str, tuple[float, str]]


def phase_windows(events: Sequence[Any], n: int) -> list[tuple[str, int, slice]]:
    """(phase, repetition, samples) of every phase, in order, from the phase events; a
    phase ends where the next begins (the last at the record's end)."""
    phases = [(e.tick, (e.details or {}).get("phase") or e.message.removeprefix("phase "),
               int((e.details or {}).get("repetition") or 0))
              for e in events if e.kind == "phase" and e.tick is not None]
    out = []
    for (tick, name, rep), nxt in zip(phases, phases[1:] + [(n, "", 0)], strict=True):
        if nxt[0] > tick:
            out.append((name, rep, slice(tick, min(nxt[0], n))))
    return out


def human_torque(kind: str, joints: Sequence[str], channels: Mapping[str, np.ndarray],
                 dt: float, model_parameters: Mapping[str, float]) -> np.ndarray:
    """The twin's estimate of the patient's torque (N·m), samples × joints: inverse
    dynamics of the patient's limb and the device, gravity included, minus the device's
    torque (sessions/human_torque.py)."""
    angle = np.column_stack([channels[f"{j}_angle"] for j in joints])
    velocity = np.column_stack([channels[f"{j}_velocity"] for j in joints])
    device = np.column_stack([channels[f"{j}_device_torque"] for j in joints])
    return estimate_human_torque(kind, parameter_set(kind, model_parameters), angle, velocity,
                                 device, dt)


def not_held(events: Sequence[Any], n: int) -> np.ndarray:
    """Samples recorded while the session was not held (a holding device's brake torque
    is not the patient's)."""
    return ~held_mask(list(events), n)


def moving_mean(x: np.ndarray, samples: int) -> np.ndarray:
    """Centred running mean over `samples` samples (shorter at the ends)."""
    samples = min(samples, x.size)  # np.convolve's "same" is as long as the longer input
    if samples <= 1:
        return x.astype(float)
    kernel = np.ones(samples)
    return np.convolve(x, kernel, "same") / np.convolve(np.ones_like(x, dtype=float), kernel,
                                                        "same")


def coefficient_of_variation(values: Sequence[float]) -> float:
    """Standard deviation over mean (population), 0 for a mean of 0."""
    mean = float(np.mean(values))
    return float(np.std(values) / abs(mean)) if mean else 0.0
