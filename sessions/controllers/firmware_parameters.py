"""The controllers' designed gains as the firmware's parameters.

The laws run in C (fmus/c/firmware/); their gains are designed here and reach the
virtual-device FMU as parameters under the names its firmware declares. A kind gets the
design of each parameter its FMU has (the sit-to-stand's GPI and PID tracking, its
holding PD and J_e; the elbow's dead-beat regulator), so no kind is named here.
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from typing import Any

import numpy as np

from sessions.controllers.elbow import (
    ELBOW_MODEL,
    ELBOW_SAMPLE_TIME,
    deadbeat_state_feedback,
    disturbance_observer_gain,
)
from sessions.controllers.gpi import THESIS_GPI_GAINS
from sessions.controllers.joint_pid import PD_REGULATION_GAINS, TRACKING_GAINS_NO_PATIENT


def designed_parameters(declared: Collection[str], inertia: np.ndarray) -> dict[str, Any]:
    """Values of the designed firmware parameters among `declared` (the FMU's variable
    names), for joints that move `inertia` (kg·m², one per joint)."""
    n = len(inertia)
    track, hold = TRACKING_GAINS_NO_PATIENT, PD_REGULATION_GAINS
    # the regulator measures the motor speed, from which the gravity voltage is observable
    observed = ELBOW_MODEL.augmented("speed")
    designs: dict[str, Callable[[], Any]] = {
        "gpi_gains": lambda: np.tile(THESIS_GPI_GAINS.k, n),
        "pid_kp": lambda: track.kp, "pid_ki": lambda: track.ki, "pid_kd": lambda: track.kd,
        "hold_kp": lambda: hold.kp, "hold_ki": lambda: hold.ki, "hold_kd": lambda: hold.kd,
        "effective_inertia": lambda: np.asarray(inertia, float),
        "deadbeat_order": lambda: 3.0,
        "deadbeat_sample_time": lambda: ELBOW_SAMPLE_TIME,
        "deadbeat_phi": lambda: observed[0].ravel(),
        "deadbeat_gamma": lambda: observed[1],
        "deadbeat_c": lambda: observed[2],
        "deadbeat_l": lambda: deadbeat_state_feedback(ELBOW_MODEL),
        "deadbeat_k": lambda: disturbance_observer_gain(ELBOW_MODEL, "speed"),
    }
    return {name: design() for name, design in designs.items() if name in declared}
