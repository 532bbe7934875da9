"""A device's parameter set with what a fitted model determined of it: the joints' viscous
friction and the drives' dead band. The preview's virtual device and the shadow twin both
run on it, so the twin of a patient's device is the one their sessions showed, not only
the one its record states.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from fmus.devices import device as device_spec
from sessions.identification.backlash import detected


def friction_parameters(kind: str, parameters: Any, friction: Mapping[str, float]
                        ) -> dict[str, float]:
    """The parameter that gives the device's joints the fitted viscous friction (N·m·s/rad
    per joint; one shared parameter: their mean), found by perturbing each numeric
    parameter of `parameters`, so no kind is named here."""
    spec = device_spec(kind)
    ones = np.ones(len(spec.joints))

    def joint_friction(p: Any) -> float:
        return float(np.mean(np.asarray(spec.viscous_torque(p, ones), float)))

    for f in dataclasses.fields(parameters):
        value = getattr(parameters, f.name)
        if not isinstance(value, float):
            continue
        unit = joint_friction(dataclasses.replace(parameters, **{f.name: value + 1.0})) \
            - joint_friction(parameters)
        if unit > 0:
            wanted = float(np.mean(list(friction.values())))
            return {f.name: max(0.0, value + (wanted - joint_friction(parameters)) / unit)}
    return {}


def _estimates(model: Mapping[str, Any]) -> dict[tuple[str, str | None], Mapping[str, Any]]:
    return {(e["name"], e["joint"]): e for e in model.get("device", ())
            if e["identifiable"]}


def fitted_friction(kind: str, parameters: Any, model: Mapping[str, Any]
                    ) -> dict[str, float]:
    """The parameter that gives `parameters` a fitted model's joint friction; none when
    the fit did not determine it at every joint."""
    estimates = _estimates(model)
    joints = device_spec(kind).joints
    if not all(("friction", j) in estimates for j in joints):
        return {}
    return friction_parameters(kind, parameters,
                               {j: estimates[("friction", j)]["value"] for j in joints})


def fitted_backlash(kind: str, model: Mapping[str, Any]) -> dict[str, float]:
    """The dead-band parameter a fitted model determined (0 where it found none); none
    when the kind has no dead band or the fit did not determine it."""
    name = device_spec(kind).backlash_parameter
    backlash = _estimates(model).get(("backlash", None))
    if name is None or backlash is None:
        return {}
    value, error = backlash["value"], backlash["standard_error"]
    # not detected: below what the sessions resolve, taken as none
    return {name: value if detected(value, error) else 0.0}


def fitted_device(kind: str, parameters: Any, model: Mapping[str, Any]
                  ) -> tuple[dict[str, float], list[str]]:
    """(the device parameters a fitted model's JSON (sessions/identification/identify.py)
    sets, by name; what it left as recorded)."""
    friction = fitted_friction(kind, parameters, model)
    backlash = fitted_backlash(kind, model)
    assumed = [] if friction else ["the device's friction"]
    if device_spec(kind).backlash_parameter is not None and not backlash:
        assumed.append("the drives' backlash")
    return friction | backlash, assumed
