"""Simulated patients: the human half of a simulated session, designed here and run
in C (the wearer of fmus/c/firmware/wearer.c, inside each virtual-device FMU).

A patient tries to follow the exercise the therapist set (the protocol's
target) with their own muscles: an internal model of their limb's weight
plus a neuromuscular PID on the target, acting on what they sensed one
reaction delay ago, limited by their strength, with seeded motor noise and
fatigue that grows with each repetition. The integral term stands for the
adaptation by which a person learns how much of the load the device takes;
it is what makes their torque settle at the share the device does not
carry, (1 − k_g) g(θ), as in seed 000 eq. 23–24. Here: the profile, the strength
norms and the neuromuscular gains, which reach the FMU as parameters
(sessions/simulated/virtual.py).

Also here: the seed-000 mass–spring–damper human model (eq. 33), used as in
the paper to turn the desired flexion–extension into the reference the
exoskeleton follows.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from scipy.linalg import expm

Side = Literal["left", "right", "none"]

# Peak voluntary joint torques of a healthy adult (N·m), one side: ankle
# plantarflexion, knee extension, hip extension, elbow flexion (isometric
# strength norms, rounded).
HEALTHY_MAX_TORQUE = {"ankle": 150.0, "knee": 200.0, "hip": 180.0, "elbow": 70.0}
# Share of the muscles' stiffness and damping that acts without neural delay
# (intrinsic visco-elasticity); standing balance needs it.
INTRINSIC_SHARE = 0.6


@dataclass(frozen=True)
class PatientProfile:
    """How strong, fast and steady a simulated patient is."""

    strength: float = 1.0  # fraction of a healthy person's peak torque
    affected_side: Side = "none"
    affected_strength: float = 0.4  # fraction of `strength` left on the affected side
    reaction_delay: float = 0.08  # s, sensing to muscle torque
    noise_torque: float = 0.3  # N·m, standard deviation of the motor noise
    noise_time_constant: float = 0.05  # s, the noise is low-pass (Ornstein–Uhlenbeck)
    # fraction of strength lost per repetition; negative: gained (a patient who warms up
    # or learns the task over the session)
    fatigue_per_repetition: float = 0.01
    seed: int = 0
    # What the assessments measure (the defaults add nothing: a wearer as before).
    # Maximal voluntary torque by direction, as fractions of the joint's healthy peak
    # (× strength, × affected_strength on the affected side).
    flexion_strength: float = 1.0
    extension_strength: float = 1.0
    # and by joint, as fractions of `strength`: "knee=0.06" (a weak knee above a
    # standing patient's strong ankle); joints not named keep all of it
    joint_strength: str = ""
    # and falling with the speed of shortening by Hill's hyperbola (0: it does not)
    max_shortening_velocity_dps: float = 0.0
    hill_curvature: float = 0.25
    # Passive tissue of every joint, in the device's joint angles: elastic about the
    # neutral angle, viscous, and rising exponentially (e-fold per end_range_width_deg)
    # to end_range_torque at either end of the passive range.
    passive_stiffness: float = 0.0  # N·m/rad
    passive_neutral_deg: float = 0.0
    passive_damping: float = 0.0  # N·m·s/rad
    passive_low_deg: float = -360.0
    passive_high_deg: float = 360.0
    end_range_torque: float = 0.0  # N·m
    end_range_width_deg: float = 5.0
    # Spasticity of one joint's muscle (on the affected side if there is one): stretched
    # by `spastic_stretch` faster than the threshold past the catch angle, it resists
    # with reflex_gain per rad/s above the threshold, reflex_delay after the stretch.
    spastic_joint: str = ""
    spastic_stretch: Literal["flexion", "extension"] = "extension"
    reflex_catch_deg: float = 0.0
    reflex_threshold_dps: float = 0.0
    reflex_gain: float = 0.0  # N·m·s/rad
    reflex_delay: float = 0.03  # s

    def __post_init__(self) -> None:
        checks = {
            "strength": (self.strength, 0.0, 2.0),
            "affected_strength": (self.affected_strength, 0.0, 1.0),
            "reaction_delay": (self.reaction_delay, 0.0, 1.0),
            "noise_torque": (self.noise_torque, 0.0, 50.0),
            "noise_time_constant": (self.noise_time_constant, 1e-4, 10.0),
            "fatigue_per_repetition": (self.fatigue_per_repetition, -0.5, 0.5),
            "flexion_strength": (self.flexion_strength, 0.0, 2.0),
            "extension_strength": (self.extension_strength, 0.0, 2.0),
            "max_shortening_velocity_dps": (self.max_shortening_velocity_dps, 0.0, 5000.0),
            "hill_curvature": (self.hill_curvature, 0.01, 10.0),
            "passive_stiffness": (self.passive_stiffness, 0.0, 1e4),
            "passive_damping": (self.passive_damping, 0.0, 1e4),
            "end_range_torque": (self.end_range_torque, 0.0, 1e4),
            "end_range_width_deg": (self.end_range_width_deg, 0.1, 500.0),
            "reflex_threshold_dps": (self.reflex_threshold_dps, 0.0, 5000.0),
            "reflex_gain": (self.reflex_gain, 0.0, 1e4),
            "reflex_delay": (self.reflex_delay, 0.0, 1.0),
        }
        for name, (value, lo, hi) in checks.items():
            if not lo <= value <= hi:
                raise ValueError(f"{name} = {value} is outside [{lo}, {hi}]")
        if self.affected_side not in ("left", "right", "none"):
            raise ValueError(f"affected_side must be left, right or none, "
                             f"not {self.affected_side!r}")
        if not self.passive_low_deg < self.passive_high_deg:
            raise ValueError(f"passive_low_deg = {self.passive_low_deg} must be below "
                             f"passive_high_deg = {self.passive_high_deg}")
        for joint, share in self.joint_shares().items():
            if joint not in HEALTHY_MAX_TORQUE or not 0.0 <= share <= 2.0:
                raise ValueError(f"joint_strength {joint}={share}: a joint of "
                                 f"{', '.join(HEALTHY_MAX_TORQUE)} and a share in [0, 2]")
        if self.spastic_stretch not in ("flexion", "extension"):
            raise ValueError(f"spastic_stretch must be flexion or extension, "
                             f"not {self.spastic_stretch!r}")


    def joint_shares(self) -> dict[str, float]:
        """joint_strength as {joint: share of `strength`}; ValueError if it does not parse."""
        shares = {}
        for item in filter(None, (x.strip() for x in self.joint_strength.split(","))):
            joint, _, share = item.partition("=")
            try:
                shares[joint.strip()] = float(share)
            except ValueError:
                raise ValueError(f"joint_strength {item!r}: give JOINT=SHARE, e.g. "
                                 "knee=0.06") from None
        return shares


def with_wearer(profile: PatientProfile, values: Mapping[str, str]) -> PatientProfile:
    """`profile` with some of its fields set from text (a command line's NAME=VALUE);
    ValueError naming an unknown field or a value out of its range."""
    known = {f.name: f for f in dataclasses.fields(PatientProfile)}
    typed: dict[str, Any] = {}
    for name, text in values.items():
        if name not in known or name == "seed":
            raise ValueError(f"no wearer field {name!r}; known: "
                             f"{', '.join(n for n in known if n != 'seed')}")
        kind = type(getattr(profile, name))  # the field's type, from its value
        try:
            typed[name] = kind(text)
        except ValueError:
            raise ValueError(f"{name} takes a {kind.__name__}, not {text!r}") from None
    return dataclasses.replace(profile, **typed)


def joint_capacity(profile: PatientProfile, joint: str, sides: tuple[str, ...]) -> float:
    """Peak torque (N·m) the patient can put on a joint spanning `sides`."""
    total = 0.0
    for side in sides:
        share = profile.affected_strength if side == profile.affected_side else 1.0
        total += HEALTHY_MAX_TORQUE[joint] * profile.strength * share
    return total * profile.joint_shares().get(joint, 1.0)


def maximal_voluntary_torque(profile: PatientProfile, joint: str, sides: tuple[str, ...],
                             direction: str) -> float:
    """The patient's maximal voluntary torque (N·m) at a joint spanning `sides`, in
    'flexion' or 'extension'."""
    share = profile.flexion_strength if direction == "flexion" else profile.extension_strength
    return joint_capacity(profile, joint, sides) * share


def tissue_parameters(profile: PatientProfile, joints: tuple[str, ...],
                      sides: tuple[tuple[str, ...], ...], flexion_sign: float
                      ) -> dict[str, list[float] | float]:
    """The virtual device's wearer parameters for strength by direction, passive tissue
    and spasticity (fmus/virtual_device.py), from the profile. `flexion_sign`: the sign
    of a joint angle's change in flexion on the device."""
    flexion = [maximal_voluntary_torque(profile, j, s, "flexion")
               for j, s in zip(joints, sides, strict=True)]
    extension = [maximal_voluntary_torque(profile, j, s, "extension")
                 for j, s in zip(joints, sides, strict=True)]
    n = len(joints)
    stretch = flexion_sign if profile.spastic_stretch == "flexion" else -flexion_sign
    spastic = [float(j == profile.spastic_joint and (profile.affected_side == "none"
                                                     or profile.affected_side in s))
               for j, s in zip(joints, sides, strict=True)]
    return {
        "wearer_capacity_positive": flexion if flexion_sign > 0 else extension,
        "wearer_capacity_negative": extension if flexion_sign > 0 else flexion,
        "wearer_passive_stiffness": [profile.passive_stiffness] * n,
        "wearer_passive_neutral": [np.radians(profile.passive_neutral_deg)] * n,
        "wearer_passive_damping": [profile.passive_damping] * n,
        "wearer_end_range_low": [np.radians(profile.passive_low_deg)] * n,
        "wearer_end_range_high": [np.radians(profile.passive_high_deg)] * n,
        "wearer_end_range_torque": [profile.end_range_torque] * n,
        "wearer_end_range_width": float(np.radians(profile.end_range_width_deg)),
        "wearer_max_shortening_velocity": float(np.radians(profile.max_shortening_velocity_dps)),
        "wearer_hill_curvature": profile.hill_curvature,
        "wearer_stretch_sign": [stretch * k for k in spastic],
        "wearer_reflex_catch_angle": [np.radians(profile.reflex_catch_deg)] * n,
        "wearer_reflex_threshold_velocity": [np.radians(profile.reflex_threshold_dps)] * n,
        "wearer_reflex_gain": [profile.reflex_gain * k for k in spastic],
        "wearer_reflex_delay": profile.reflex_delay,
    }


@dataclass
class MuscleGains:
    """Neuromuscular PID per joint (N·m/rad, N·m·s/rad, N·m/(rad·s))."""

    kp: np.ndarray
    kd: np.ndarray
    ki: np.ndarray

    @classmethod
    def for_limb(cls, inertia: np.ndarray, reaction_delay: float) -> MuscleGains:
        """Gains a person can use stably with their own sensing delay.

        A loop with a delay τ stays stable when its bandwidth is well below
        1/τ; people track slow targets at about ω = 1/(2τ) (≈ 6 rad/s for
        80 ms), near-critically damped, with a slower integral."""
        omega = 1.0 / (2.0 * max(reaction_delay, 0.02))
        kp = inertia * omega**2
        return cls(kp=kp, kd=1.4 * inertia * omega, ki=0.3 * kp * omega)


# ---------------------------------------------------------------- seed 000, eq. 33


@dataclass
class HumanMSD:
    """I φ'' + B φ' + K φ = W u with a PD nervous system u = k_p e + k_v e'.

    The paper's 76 kg person: m_h = (15, 61) kg, k_h = (78.4, 34.1) kN/m,
    b_h1 = 0.76 kN·s/m. The nervous-system gains are "per person" and not
    given; the defaults make the closed loop well damped, and the command is
    pre-scaled to unit static gain so that the filtered flexion-extension
    keeps the exercise's range (the paper feeds it to the exoskeleton as its
    reference)."""

    k_p: float = 2000.0
    k_v: float = 150.0
    dt: float = 1e-3
    mass: tuple[float, float] = (15.0, 61.0)
    stiffness: tuple[float, float] = (78.4e3, 34.1e3)
    damping: float = 0.76e3
    gravity: float = 9.81

    def __post_init__(self) -> None:
        m1, m2 = self.mass
        k1, k2 = self.stiffness
        inertia = np.diag([m1, m2])
        damping = np.array([[self.damping, 0.0], [0.0, 0.0]])
        stiffness = np.array([[k1 + k2, -k2], [-k2, k2]])
        weight = np.diag([m1 * self.gravity, m2 * self.gravity])
        # Static response φ = S φ_d with S = (K + W k_p)⁻¹ W k_p; the command is
        # pre-scaled by S⁻¹ so that the filtered motion keeps the exercise's range.
        static = np.linalg.solve(stiffness + weight * self.k_p, weight * self.k_p)
        prescale = np.linalg.inv(static)
        inv = np.linalg.inv(inertia)
        a = np.block([
            [np.zeros((2, 2)), np.eye(2)],
            [-inv @ (stiffness + weight * self.k_p), -inv @ (damping + weight * self.k_v)],
        ])
        b = np.block([[np.zeros((2, 4))],
                      [inv @ weight @ prescale * self.k_p, inv @ weight @ prescale * self.k_v]])
        augmented = np.zeros((8, 8))
        augmented[:4, :4], augmented[:4, 4:] = a, b
        discrete = expm(augmented * self.dt)
        self._ad, self._bd = discrete[:4, :4], discrete[:4, 4:]
        self.reset(np.zeros(2))

    def reset(self, reference: np.ndarray) -> None:
        self._x = np.concatenate([np.asarray(reference, float), np.zeros(2)])

    def step(self, desired: np.ndarray, desired_rate: np.ndarray) -> np.ndarray:
        """Advance one step; returns the reference for the exoskeleton (rad)."""
        self._x = self._ad @ self._x + self._bd @ np.concatenate([desired, desired_rate])
        return self._x[:2].copy()
