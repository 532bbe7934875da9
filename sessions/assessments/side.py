"""The side an assessment tests: a recorded parameter (so that a bilateral comparison
knows which session is which side), and the side a simulated device is worn on."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sessions.protocols.base import ParameterSpec

SIDE_PARAMETER = ParameterSpec("side", "", "right", "the side tested (the device is worn "
                               "on it)", choices=("left", "right"))


class TestedSide:
    """Mixin of the assessments that test one side."""

    @classmethod
    def simulated_options(cls, values: Mapping[str, Any]) -> dict[str, Any]:
        return {"side": str(values.get("side", SIDE_PARAMETER.default))}
