"""Device-level controller of the knee–ankle SEA exoskeleton (seed 000).

PD with gravity compensation split by the assist gain (eq. 36, 39, 42–47):
    τ_i = kp_i (θ_di − θ_i) − kd_i θ̇_i + k_gi g_i(θ)
is the joint torque the exoskeleton aims for (ankle torque; knee extension
torque), and the motor force that yields it through the SEA's quasi-steady
ratio (eq. 30) is
    f_mi = ((m_mi + m_li) / m_li) τ_i / r_i,  r_1 = l5, r_2 = l2/2.
At rest the motors hold k_g g(θ_d) and the patient the rest, (1 − k_g) g.

Two differences from the printed equations, both from the plant's
formulation (fmus/knee_ankle.py): the knee actuator is a torque between
shank and thigh, so the ankle law needs no "l3 × f_a2" reaction term (the
rigid-body coupling carries it), and the factor printed "(m_m + 1)/m" is
(m_m + m_l)/m_l.

g(θ) comes from Pinocchio on the patient's model by default, or from the
paper's closed form (eq. 19–20, with the model's CoM distances).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from fmus import knee_ankle
from fmus.devices import DEVICES
from fmus.knee_ankle import KneeAnkleParameters
from sessions.controllers.validation import fraction, nonnegative_scalar

GravitySource = Literal["pinocchio", "paper"]


@dataclass(frozen=True)
class KneeAnkleGains:
    """Defaults are the paper's: kp = 502, 495 N·m/rad; kd = 41, 38 N·m·s/rad."""

    kp: tuple[float, float] = (502.0, 495.0)
    kd: tuple[float, float] = (41.0, 38.0)

    def __post_init__(self) -> None:
        for i, (p, d) in enumerate(zip(self.kp, self.kd, strict=True)):
            nonnegative_scalar(p, f"kp[{i}]")
            nonnegative_scalar(d, f"kd[{i}]")


class KneeAnkleController:
    """Joint PD + k_g-split gravity compensation, output as SEA motor forces."""

    def __init__(
        self,
        parameters: KneeAnkleParameters,
        gains: KneeAnkleGains | None = None,
        gravity: GravitySource = "pinocchio",
    ) -> None:
        self.p = parameters
        self.gains = gains or KneeAnkleGains()
        if gravity not in ("pinocchio", "paper"):
            raise ValueError(f"gravity must be 'pinocchio' or 'paper', not {gravity!r}")
        self.gravity_source = gravity
        self._rigid = DEVICES[knee_ankle.KIND].rigid_body(parameters)
        p = parameters
        self._lever = np.array([p.ankle_lever, p.knee_lever])
        self._ratio = np.array(
            [
                (p.ankle_motor_mass + p.ankle_load_mass) / p.ankle_load_mass,
                (p.knee_motor_mass + p.knee_load_mass) / p.knee_load_mass,
            ]
        )
        self._kp = np.array(self.gains.kp)
        self._kd = np.array(self.gains.kd)

    def gravity(self, theta: np.ndarray) -> np.ndarray:
        """g(θ): static ankle torque and knee-extension torque (N·m)."""
        if self.gravity_source == "paper":
            return knee_ankle.gravity_closed_form(self.p, float(theta[0]), float(theta[1]))
        g = self._rigid.gravity_torques(np.array(knee_ankle.to_joint(theta[0], theta[1])))
        return np.array([g[0], -g[1]])  # flexion coordinate → extension torque

    def joint_torque(
        self, theta: np.ndarray, theta_rate: np.ndarray, target: np.ndarray, assist_gain: np.ndarray
    ) -> np.ndarray:
        """The exoskeleton's intended torque τ (N·m), eq. 44–47."""
        for i, k in enumerate(assist_gain):
            fraction(float(k), f"assist_gain[{i}]")
        return (
            self._kp * (target - theta) - self._kd * theta_rate + assist_gain * self.gravity(theta)
        )

    def motor_forces(self, torque: np.ndarray) -> np.ndarray:
        """f_m (N) that delivers τ through each SEA (eq. 36, 39)."""
        return self._ratio * torque / self._lever

    def __call__(
        self, theta: np.ndarray, theta_rate: np.ndarray, target: np.ndarray, assist_gain: np.ndarray
    ) -> np.ndarray:
        return self.motor_forces(self.joint_torque(theta, theta_rate, target, assist_gain))


def human_share_at_rest(gravity: np.ndarray, assist_gain: np.ndarray) -> np.ndarray:
    """Eq. 23–24: at rest the patient supplies (1 − k_g) g(θ)."""
    return (1.0 - assist_gain) * gravity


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
