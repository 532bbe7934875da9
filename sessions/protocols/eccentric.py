"""Reactive eccentric exercise: the device drives, the patient resists (a training mode).

The strokes, speeds and phases of the isokinetic exercise (sessions/protocols/
isokinetic.py), but the patient pushes against the motion with `push_nm` in the working
strokes, so the muscles lengthen while they work. The device must overpower the push,
so the push is limited to PUSH_SHARE of its actuator.

Beyond the common metrics, the eccentric work and power: in the working strokes, the
patient's torque (the twin's estimate) against the motion, ∫ max(0, −τ θ̇) dt (J), and
that per second of working stroke (W).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from sessions.assessments.record import Results, human_torque, not_held, phase_windows
from sessions.protocols.isokinetic import Isokinetic


class ReactiveEccentric(Isokinetic):
    name = "eccentric"
    title = "Reactive eccentric exercise"

    def _advance(self, t: float) -> tuple[float, float, float]:
        angle, rate, push = super()._advance(t)
        return angle, rate, -push  # against the motion

    def results(self, channels: Mapping[str, np.ndarray], events: Sequence[Any], dt: float,
                model_parameters: Mapping[str, float], body_mass_kg: float) -> Results:
        n = len(channels["t"])
        tau = human_torque(self.kind, self.joints, channels, dt, model_parameters)[:, self.j]
        velocity = channels[f"{self.joint}_velocity"]
        keep = not_held(events, n)
        working = {phase for phase, works in self.strokes if works}
        work, seconds = 0.0, 0.0
        for phase, _, sl in phase_windows(events, n):
            if phase in working:
                power = np.maximum(0.0, -tau[sl] * velocity[sl])[keep[sl]]
                work += float(power.sum() * dt)
                seconds += power.size * dt
        if seconds == 0:
            return {}
        return {f"eccentric_work_{self.joint}": (work, "J"),
                f"eccentric_power_{self.joint}": (work / seconds, "W")}
