"""What `exotwin model` prints: a device's parameter set for a patient, its
URDF (written to the build folder) and the gravity torques at the seed's
reference postures, from Pinocchio on that URDF."""

from __future__ import annotations

import dataclasses
import hashlib
from typing import Any

import numpy as np

from fmus.anthropometry import Patient
from fmus.build import REPO_ROOT
from fmus.devices import device


def body(mass: float | None, height: float | None, sex: str = "male") -> Patient | None:
    """The body `exotwin model` scales for: None when neither mass (kg) nor height (m) is
    given, else the reference body with what was given. ValueError outside the tables."""
    if mass is None and height is None:
        return None
    given = {"body_mass": mass, "height": height}
    return Patient(**{k: v for k, v in given.items() if v is not None}, sex=sex)  # type: ignore[arg-type]


def parameters_for(kind: str, mass: float | None, height: float | None, sex: str = "male"
                   ) -> Any:
    """Seed defaults, or the patient's scaled set when mass or height is given."""
    d = device(kind)
    patient = body(mass, height, sex)
    return d.default_parameters() if patient is None else d.for_patient(patient)


def write_urdf(kind: str, parameters: Any) -> str:
    """Write the URDF under build/urdf, named by its content; returns the path."""
    text = device(kind).urdf(parameters)
    digest = hashlib.sha256(text.encode()).hexdigest()[:10]
    folder = REPO_ROOT / "build" / "urdf"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{kind}-{digest}.urdf"
    if not path.exists():
        path.write_text(text)
    return str(path)


def model_report(kind: str, mass: float | None, height: float | None, sex: str = "male"
                 ) -> dict[str, Any]:
    d = device(kind)
    p = parameters_for(kind, mass, height, sex)
    rigid = d.rigid_body(p)
    return {
        "device": kind,
        "fmu": d.model_name,
        "joints": list(d.joints),
        "patient": None if mass is None and height is None else
        {"body_mass_kg": mass, "height_m": height, "sex": sex},
        "parameters": {k: float(v) for k, v in dataclasses.asdict(p).items()},
        "urdf": write_urdf(kind, p),
        "gravity_torques": {
            name: [float(t) for t in rigid.gravity_torques(np.array(q))]
            for name, q in d.reference_postures.items()
        },
        "gravity_torques_unit": "N.m, joint coordinates of the URDF",
    }
