"""The patient's joint torque, estimated from measured motion with the twin.

A real exoskeleton measures its own torque (or motor command) and the joint
motion, not the patient's effort. The twin supplies the rest: by inverse
dynamics on the patient's rigid-body model (Pinocchio RNEA, with the
gear-reflected rotor inertia where there is one),
    τ_human = M(q) q̈ + C(q, q̇) q̇ + G(q) − τ_device,
evaluated per control period: a sample holds the state at the end of its
period and the torques applied during it, so q̈ is the period's change of
velocity and q, q̇ and the device torque are taken at the period's middle.
This removes the device's dynamics and gravity from what is left to the
patient.
Not modelled: the seat's reaction in the sit-to-stand, so that estimate is
meaningful only after seat-off (while seated the seat carries weight the
formula would book to the patient).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fmus.devices import device


def _midpoints(x: np.ndarray) -> np.ndarray:
    """Values at the middle of each period; the first period is its end value."""
    mid = np.empty_like(x)
    mid[0] = x[0]
    mid[1:] = 0.5 * (x[1:] + x[:-1])
    return mid


def effort_share(human: np.ndarray, device: np.ndarray) -> np.ndarray:
    """|τ_h| / (|τ_h| + |τ_device|), 0 where both are 0, NaN where either is unknown."""
    human, device = np.abs(human), np.abs(device)
    total = human + device
    share = np.divide(human, total, out=np.zeros(np.shape(total)), where=total > 0)
    share[~np.isfinite(total)] = np.nan
    return share


class HumanTorqueModel:
    """The twin's inverse dynamics of one device with one parameter set, built once
    (a Pinocchio model takes milliseconds to build: a live stream estimates per batch)."""

    def __init__(self, kind: str, parameters: Any) -> None:
        self.parameters = parameters
        self.spec = device(kind)
        self.rigid = self.spec.rigid_body(parameters)

    def estimate(self, angle: np.ndarray, velocity: np.ndarray, device_torque: np.ndarray,
                 dt: float) -> np.ndarray:
        """Per sample and joint (N·m), in the device's own joint convention:
        rows are samples (consecutive control periods of dt s), columns joints."""
        spec = self.spec
        angle, velocity = np.atleast_2d(angle), np.atleast_2d(velocity)
        accel = np.zeros_like(velocity)
        accel[1:] = np.diff(velocity, axis=0) / dt
        angle, velocity = _midpoints(angle), _midpoints(velocity)
        # every sample at once, joints × samples (the joint conventions index joints first)
        q, v, a = (np.asarray(x, dtype=float)
                   for x in spec.to_rigid(angle.T, velocity.T, accel.T))
        tau = (self.rigid.inverse_dynamics_columns(q, v, a)
               + spec.viscous_torque(self.parameters, v.T).T)
        out = np.ascontiguousarray(np.asarray(spec.from_rigid(tau)).T)
        device_torque = np.atleast_2d(device_torque)
        if not spec.torque_held:
            # the elbow's back-EMF and the knee–ankle's springs change the delivered
            # torque within a period; the sit-to-stand's rigid drives hold it constant
            device_torque = _midpoints(device_torque)
        return out - device_torque


def estimate_human_torque(kind: str, parameters: Any, angle: np.ndarray, velocity: np.ndarray,
                          device_torque: np.ndarray, dt: float) -> np.ndarray:
    """Per sample and joint (N·m), in the device's own joint convention:
    rows are samples, columns joints, as in the telemetry."""
    return HumanTorqueModel(kind, parameters).estimate(angle, velocity, device_torque, dt)
