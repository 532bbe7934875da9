"""Seed 000 (knee–ankle SEA exoskeleton), design side: the human intent read from the
SEA springs (eq. 37–41).

The device's law (PD with gravity compensation split by the assist gain, eq. 36, 39,
42–47, through each SEA's quasi-steady ratio) runs in the firmware
(fmus/c/firmware/knee_ankle.c); its gains are the FMU's parameters (fmus/knee_ankle.py,
PD_GAINS).
"""

from __future__ import annotations

import math

# ---------------------------------------------------------------- human intent (eq. 37–41)


def spring_force(stiffness: float, rest_length: float, compressed_length: float) -> float:
    """f_h = k_s (x0 − x_c): the human's push read from the spring (N)."""
    return stiffness * (rest_length - compressed_length)


def ankle_intent(lever: float, rest_length: float, human_force: float, stiffness: float) -> float:
    """θ_d1 = asin(l5 / (x01 − f_h1/k_s1)) (eq. 38): the ankle angle whose
    actuator geometry matches the compressed spring length (rad)."""
    length = rest_length - human_force / stiffness
    ratio = lever / length
    if not -1.0 <= ratio <= 1.0:
        raise ValueError(f"ankle intent undefined: l5 / x_c = {ratio:.3f} is outside [-1, 1]")
    return math.asin(ratio)


def knee_intent(
    shank_length: float,
    thigh_length: float,
    rest_length: float,
    human_force: float,
    stiffness: float,
) -> float:
    """θ_d2 = acos(((x02 − f_h2/k_s2)² − l2² − l1²) / (−2 l1 l2)) − π/2
    (eq. 41): the law of cosines on the knee triangle (rad)."""
    length = rest_length - human_force / stiffness
    c = (length**2 - thigh_length**2 - shank_length**2) / (-2 * shank_length * thigh_length)
    if not -1.0 <= c <= 1.0:
        raise ValueError(f"knee intent undefined: cos = {c:.3f} is outside [-1, 1]")
    return math.acos(c) - math.pi / 2
