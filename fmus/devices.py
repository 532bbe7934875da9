"""The three devices, by kind: one place to find each one's model pieces."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from fmus import elbow, knee_ankle, sit_to_stand
from fmus.anthropometry import Patient
from fmus.rigid_body import RigidBody, load
from fmus.variables import FmuDefinition


@dataclass(frozen=True)
class Device:
    kind: str
    model_name: str  # FMU model identifier
    joints: tuple[str, ...]
    default_parameters: Callable[[], Any]
    for_patient: Callable[[Patient], Any]
    fmu_definition: Callable[[Any], FmuDefinition]
    urdf: Callable[[Any], str]
    armature: Callable[[Any], Any]
    reference_postures: dict[str, tuple[float, ...]]

    def rigid_body(self, parameters: Any) -> RigidBody:
        """Pinocchio model of this device with these parameters."""
        return load(self.urdf(parameters), parameters.gravity, self.armature(parameters))


DEVICES: dict[str, Device] = {
    knee_ankle.KIND: Device(knee_ankle.KIND, knee_ankle.MODEL_NAME, ("ankle", "knee"),
                            knee_ankle.default_parameters, knee_ankle.for_patient,
                            knee_ankle.fmu_definition, knee_ankle.urdf, knee_ankle.armature,
                            knee_ankle.REFERENCE_POSTURES),
    sit_to_stand.KIND: Device(sit_to_stand.KIND, sit_to_stand.MODEL_NAME, sit_to_stand.JOINTS,
                              sit_to_stand.default_parameters, sit_to_stand.for_patient,
                              sit_to_stand.fmu_definition, sit_to_stand.urdf,
                              sit_to_stand.armature, sit_to_stand.REFERENCE_POSTURES),
    elbow.KIND: Device(elbow.KIND, elbow.MODEL_NAME, ("elbow",), elbow.default_parameters,
                       elbow.for_patient, elbow.fmu_definition, elbow.urdf, elbow.armature,
                       elbow.REFERENCE_POSTURES),
}


def device(kind: str) -> Device:
    if kind not in DEVICES:
        raise ValueError(f"unknown device kind {kind!r}; known: {', '.join(DEVICES)}")
    return DEVICES[kind]
