"""The sit-to-stand's independent-joint PD / PID gains (thesis Tables 4–5), design side.

One law covers the thesis' three controllers, per joint::

    τ = J_e [q̈_d − k_d (q̇ − q̇_d) − k_p (q − q_d) − k_i ∫(q − q_d) dt]

- PD regulation (eq. 18 of the annexed paper): ``k_i = 0``, ``q̇_d = q̈_d = 0``;
- PID regulation (eq. 19): ``q̇_d = q̈_d = 0``;
- PID trajectory tracking (eq. 6.7 / 21): Bézier ``q_d, q̇_d, q̈_d``.

The law runs in the firmware (fmus/c/firmware/sit_to_stand.c, with conditional
integration: the integral is frozen while the torque is saturated and the error would
drive it further, which needs no extra tracking time constant and leaves the
unsaturated law exactly as published); these gains reach it as parameters. ``J_e``
(kg·m²) is each joint's effective inertia; with ``J_e = 1`` the gains read directly as
N·m/rad, N·m·s/rad and N·m/(rad·s).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from sessions.controllers.validation import (
    float_tuple,
    nonnegative_vector,
    positive_vector,
)


@dataclass(frozen=True)
class PIDGains:
    """Per-joint gains (``J_e``-normalized: 1/s², 1/s³, 1/s), one entry per joint."""

    kp: tuple[float, ...]
    ki: tuple[float, ...]
    kd: tuple[float, ...]

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            values = nonnegative_vector(getattr(self, name), name)
            object.__setattr__(self, name, float_tuple(values, name))
        if not len(self.kp) == len(self.ki) == len(self.kd):
            raise ValueError(
                f"ki: kp, ki and kd need one entry per joint, got lengths "
                f"{len(self.kp)}, {len(self.ki)}, {len(self.kd)}"
            )
        if len(self.kp) == 0:
            raise ValueError("kp: at least one joint is required")

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return len(self.kp)

    @classmethod
    def uniform(cls, kp: float, ki: float, kd: float, n_joints: int = 3) -> PIDGains:
        """The same gains on every joint."""
        return cls((kp,) * n_joints, (ki,) * n_joints, (kd,) * n_joints)

    @classmethod
    def from_poles(cls, omega: Sequence[float], zeta: Sequence[float]) -> PIDGains:
        """PID gains placing ``(s + ω)(s² + 2ζω s + ω²)`` on a unit double integrator.

        ``k_d = ω(1 + 2ζ)``, ``k_p = ω²(1 + 2ζ)``, ``k_i = ω³`` (ω in rad/s, ζ ≥ 0). This
        rule reproduces the thesis' hand-tuned PID gains: ω = 10, ζ = 3 gives 700/1000/70;
        ω = 5, ζ = 3 gives the hip's 175/125/35; ω = 12, ζ = 3 gives 1008/1728/84;
        ω = 25, ζ = 8 gives 10625/15625/425.
        """
        w = positive_vector(omega, "omega")
        z = nonnegative_vector(zeta, "zeta", w.size)
        return cls(tuple(w**2 * (1 + 2 * z)), tuple(w**3), tuple(w * (1 + 2 * z)))


# Table 4 of the annexed paper (regulation, seated → standing), ankle, knee, hip.
PD_REGULATION_GAINS = PIDGains.uniform(400.0, 0.0, 50.0)
PID_REGULATION_GAINS = PIDGains((700.0, 700.0, 175.0), (1000.0, 1000.0, 125.0), (70.0, 70.0, 35.0))

# Table 5 (tracking). The ankle row without the patient is printed k_p = 84, k_i = 1728,
# k_d = 1008; on a double integrator that puts a pole pair at −0.04 ± 1.31j (ζ ≈ 0.03),
# while every other PID row of Tables 4–5 follows PIDGains.from_poles with ζ = 3. With
# k_p and k_d swapped the row is exactly ω = 12, ζ = 3, so the columns were transposed
# in print: k_p = 1008, k_d = 84 is used here.
TRACKING_GAINS_NO_PATIENT = PIDGains(
    (1008.0, 700.0, 700.0), (1728.0, 1000.0, 1000.0), (84.0, 70.0, 70.0)
)
# With the patient, printed 10625/15325/425; the same rule (ω = 25, ζ = 8) predicts
# k_i = 15625, so 15325 is probably a typo. Both are stable and close; the printed value
# is kept because it is the only source.
TRACKING_GAINS_WITH_PATIENT = PIDGains.uniform(10625.0, 15325.0, 425.0)
