"""Independent-joint PD / PID control of the sit-to-stand exoskeleton, with saturation.

One law covers the thesis' three controllers, per joint and vectorized over joints::

    τ = J_e [q̈_d − k_d (q̇ − q̇_d) − k_p (q − q_d) − k_i ∫(q − q_d) dt]

- PD regulation (eq. 18 of the annexed paper): ``k_i = 0``, ``q̇_d = q̈_d = 0``;
- PID regulation (eq. 19): ``q̇_d = q̈_d = 0``;
- PID trajectory tracking (eq. 6.7 / 21): Bézier ``q_d, q̇_d, q̈_d``.

``J_e`` (kg·m²) is each joint's effective inertia; with the default ``J_e = 1`` the gains
read directly as N·m/rad, N·m·s/rad and N·m/(rad·s). The coupling between links is left
to the feedback as a disturbance, as in the thesis (the coupled model is strongly
nonlinear).

Anti-windup is **conditional integration** (clamping): the integral is frozen while the
torque is saturated *and* the error would drive it further into saturation. It was
chosen over back-calculation because it needs no extra tracking time constant — the
thesis' gains were tuned by trial and error, and there is no principled value for one —
and because it leaves the unsaturated law exactly as published.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fmus.sit_to_stand import SitToStandParameters
from sessions.controllers.bezier import SIT_TO_STAND_JOINTS
from sessions.controllers.validation import (
    FloatArray,
    float_tuple,
    nonnegative_vector,
    positive_scalar,
    positive_vector,
    vector,
)

# Thesis §6.4: actuator spec recommended after the GPI + Bézier simulation with a 70 kg
# patient (with margin), N·m. Presets here follow SIT_TO_STAND_JOINTS (ankle, knee, hip).
JOINT_ORDER: tuple[str, ...] = SIT_TO_STAND_JOINTS
ACTUATOR_TORQUE_LIMITS_NM: tuple[float, float, float] = tuple(
    float(t) for t in SitToStandParameters().torque_limits())  # type: ignore[assignment]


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

    def as_arrays(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(kp, ki, kd)`` as float arrays."""
        return np.array(self.kp), np.array(self.ki), np.array(self.kd)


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


def saturate(value: ArrayLike, limit: ArrayLike) -> FloatArray:
    """Clip ``value`` to ``[−limit, limit]`` elementwise (same units as ``value``)."""
    limit = np.asarray(limit, dtype=float)
    return np.clip(np.asarray(value, dtype=float), -limit, limit)


def integration_allowed(unsaturated: ArrayLike, limit: ArrayLike, error: ArrayLike) -> NDArray:
    """Conditional-integration test: may the error integrals grow this step?

    All controllers here feed their error integrals back with a *negative* sign
    (``−k_i ∫e``), so a positive error lowers the output. Integration is refused only when
    the unsaturated output exceeds the limit and the error pushes it further out.
    """
    u = np.asarray(unsaturated, dtype=float)
    limit = np.asarray(limit, dtype=float)
    e = np.asarray(error, dtype=float)
    winding_up = ((u > limit) & (e < 0.0)) | ((u < -limit) & (e > 0.0))
    return ~winding_up


def check_dt(dt: float) -> float:
    """Return the sample time (s), which must be finite and > 0."""
    return positive_scalar(dt, "dt")


class JointPID:
    """Discrete PID per joint: ``step(q, qd, q_des, qd_des, qdd_des, dt) -> tau`` (N·m).

    The integral is a rectangle rule including the current sample, so the first step
    already carries ``k_i e dt``. Angles in rad, velocities in rad/s, accelerations in
    rad/s², dt in s. State is only the error integral; :meth:`reset` clears it.
    """

    def __init__(
        self,
        gains: PIDGains,
        *,
        effective_inertia: ArrayLike = 1.0,
        torque_limit: ArrayLike = ACTUATOR_TORQUE_LIMITS_NM,
        anti_windup: bool = True,
    ) -> None:
        self.gains = gains
        n = gains.n_joints
        self._kp, self._ki, self._kd = gains.as_arrays()
        self.effective_inertia = positive_vector(effective_inertia, "effective_inertia", n)
        self.torque_limit = positive_vector(torque_limit, "torque_limit", n, allow_inf=True)
        self.anti_windup = bool(anti_windup)
        self._integral = np.zeros(n)
        self._saturated = np.zeros(n, dtype=bool)

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return self.gains.n_joints

    @property
    def integral(self) -> FloatArray:
        """Current ``∫(q − q_d) dt`` per joint (rad·s), a copy."""
        return self._integral.copy()

    @property
    def saturated(self) -> NDArray:
        """Which joints were torque-limited at the last step."""
        return self._saturated.copy()

    def reset(self) -> None:
        """Clear the integral (start of a new exercise)."""
        self._integral[:] = 0.0
        self._saturated[:] = False

    def step(
        self,
        q: ArrayLike,
        qd: ArrayLike,
        q_des: ArrayLike,
        qd_des: ArrayLike,
        qdd_des: ArrayLike,
        dt: float,
    ) -> FloatArray:
        """Joint torques (N·m) for measured ``q, qd`` and desired ``q_des, qd_des, qdd_des``."""
        n = self.n_joints
        dt = check_dt(dt)
        e = vector(q, "q", n) - vector(q_des, "q_des", n)
        e_dot = vector(qd, "qd", n) - vector(qd_des, "qd_des", n)
        feedforward = vector(qdd_des, "qdd_des", n)

        def torque(integral: FloatArray) -> FloatArray:
            accel = feedforward - self._kd * e_dot - self._kp * e - self._ki * integral
            return self.effective_inertia * accel

        candidate = self._integral + e * dt
        if self.anti_windup:
            allowed = integration_allowed(torque(candidate), self.torque_limit, e)
            candidate = np.where(allowed, candidate, self._integral)
        self._integral = candidate
        tau = torque(self._integral)
        self._saturated = np.abs(tau) > self.torque_limit
        return saturate(tau, self.torque_limit)
