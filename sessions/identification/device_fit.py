"""Fit the device's side of a patient's sessions: the joints' viscous friction, and where
the telemetry has the motor's voltage and speed (the elbow), its first-order ARX model as
the design side identifies it (sessions/controllers/elbow.py).

Friction: the joint's equation of motion, M q̈ + C q̇ + G = τ_device + τ_human − b q̇, holds
in every recorded sample; with the human torque known (a simulated wearer's, or a
device with a human-side torque sensor) the twin's human-torque estimate
(sessions/human_torque.py, which assumes the model's b) misses exactly (b − b_model) q̇, a
linear least squares in b per joint. A real device's recorded human torque is that estimate
itself, so its friction is not identifiable this way (flagged: the sessions do not move it).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fmus.devices import device as device_spec
from fmus.elbow import IDENTIFICATION_STEP, discretize
from sessions.controllers.elbow import arx_regressors, identify_arx
from sessions.human_torque import estimate_human_torque
from sessions.identification.recording import WearerRecording
from sessions.identification.uncertainty import uncertainty
from sessions.identification.wearer_fit import Estimate

FRICTION_RESOLUTION = 0.01  # N·m·s/rad: an error this small determines the friction
VOLTAGE, SPEED = "applied_voltage", "motor_speed"  # the motor's sensor channels


def _linear(regressor: np.ndarray, target: np.ndarray, name: str, joint: str | None,
            unit: str, resolution: float, offset: float = 0.0) -> Estimate:
    coefficient, *_ = np.linalg.lstsq(regressor[:, None], target, rcond=None)
    residual = target - regressor * coefficient[0]
    value = float(coefficient[0]) + offset
    u = uncertainty(regressor[:, None], residual, np.array([value]), (name,),
                    np.array([resolution]))
    return Estimate(name, joint, value, float(u.standard_error[0]), unit,
                    bool(u.identifiable[0]), u.reasons[0])


def fit_friction(recordings: Sequence[WearerRecording]) -> list[Estimate]:
    """Per joint, the viscous friction b (N·m·s/rad) that the sessions' motion shows."""
    joints = recordings[0].joints
    misses, speeds = [], []
    for r in recordings:
        estimate = estimate_human_torque(r.kind, r.parameters, r.measured_angle,
                                         r.measured_velocity, r.device_torque, r.dt)
        misses.append((r.human_torque - estimate)[1:])
        speeds.append(0.5 * (r.measured_velocity[1:] + r.measured_velocity[:-1]))
    miss, speed = np.vstack(misses), np.vstack(speeds)
    spec = device_spec(recordings[0].kind)
    model = np.asarray(spec.viscous_torque(recordings[0].parameters,
                                           np.ones(len(joints))), float)
    return [_linear(speed[:, k], miss[:, k], "friction", j, "N·m·s/rad",
                    FRICTION_RESOLUTION, float(np.broadcast_to(model, (len(joints),))[k]))
            for k, j in enumerate(joints)]


def fit_motor_arx(recordings: Sequence[WearerRecording]) -> list[Estimate]:
    """The drive's H(z) = b / (z + a) from its voltage (V) and motor speed (rad/s),
    resampled at the design's identification step, as seed 002 identifies the motor;
    none when the telemetry has no such channels. In a session the patient's limb and
    torque act on the drive, so this is the drive as the patient loads it (noted beside
    the model's motor alone, fmus.elbow.discretize)."""
    first = recordings[0]
    if not all(VOLTAGE in r.sensors and SPEED in r.sensors for r in recordings):
        return []
    every = max(1, round(IDENTIFICATION_STEP / first.dt))
    u = np.concatenate([r.sensors[VOLTAGE][::every] for r in recordings])
    y = np.concatenate([r.sensors[SPEED][::every] for r in recordings])
    dt = first.dt
    model = identify_arx(u, y, na=1, nb=1, delay=1, sample_time=every * dt)
    rows, target = arx_regressors(u, y, 1, 1, 1)
    residual = target - rows @ model.theta
    u_ = uncertainty(rows, residual, model.theta, ("arx_a", "arx_b"))
    alone = discretize(first.parameters, every * dt)[:2]
    return [Estimate(name, None, float(value), float(se), unit, bool(ok),
                     why or f"loaded by the patient (the motor alone: {bare:.4g})")
            for name, value, se, unit, ok, why, bare in zip(
                ("motor_arx_a", "motor_arx_b"), model.theta, u_.standard_error,
                ("1", "(rad/s)/V"), u_.identifiable, u_.reasons, alone, strict=True)]
