"""Elbow assist exoskeleton (seed 002): ARX identification and the dead-beat torque
regulator's design; the law itself runs in the firmware (fmus/c/firmware/deadbeat.c),
which gets these gains as parameters (controllers/firmware_parameters.py).

Units: voltage in V, motor speed in rad/s, torque in N·m, sample time ``h`` in s.

**Motor.** Armature voltage → shaft speed is first order, ``H(z) = b/(z + a)``, identified
by least squares on an ARX model (eq. 1–5): ``a = −0.684190``, ``b = 2.639179`` at
``h = 62.5 ms``.

**Torque.** The accelerating torque at the load is ``τ = J (N1/N2) dω/dt`` with a
backward difference, so ``G(z) = τ/U = R (z − 1)/(z (z + a))``, ``R = J b (N1/N2)/h``.
Eq. 9 of the paper drops the ``z`` of the difference quotient; its numeric ``G(z)`` and
its state space (eq. 10) keep it, and so does this module::

    x(k+1) = Φ x(k) + Γ (u(k) + v(k)),  τ(k) = C x(k),
    Φ = [[−a, −R], [0, 0]],  Γ = [R, 1]ᵀ,  C = [1, 0],

``x₁ = τ`` and ``x₂(k) = u(k−1) + v(k−1)``; ``v`` is a constant input disturbance, the
voltage that produces the gravity torque.

**Control.** ``u = −L x`` (eq. 12), so the closed loop is ``Φ − Γ L``; Ackermann with
``P(z) = z²`` gives ``L = [−a²/(R(a+1)), −a/(a+1)] = [−26.3269, 2.1665]``. The
prediction observer ``x̂⁺ = Φ x̂ + Γ u + K (y − C x̂)`` has error dynamics ``Φ − K C``; dead
beat gives ``K = [−a, 0]ᵀ = [0.6842, 0]ᵀ``.

**Correction to the paper: the disturbance observer needs the speed.** ``G(z)`` has a
zero at ``z = 1``: a constant voltage gives a constant speed and no accelerating torque,
so a constant ``v`` is *unobservable* from ``τ`` and the augmented observer of the paper
(``[x; v]``, ``Φ_v = 1``, output ``τ``) cannot be built. The sensor actually measures the
speed, ``ω(k) = b (a x₁ + R x₂) / (R (1 + a))`` in the same state, from which ``v`` is
observable; :func:`disturbance_observer_gain` uses it. With ``L_v = 1`` the control
``u = −L x̂ − L_v v̂`` then cancels ``v`` exactly, as the paper intends. (From the speed
the ``z = 0`` mode of the difference quotient is unobservable instead; it is already
dead-beat, so all observer poles still sit at 0 — see :func:`place_poles_siso`.)

**Assist share.** ``L_v = 1`` makes the actuator carry the whole disturbance. For a
share ``k`` of it, ``L_v = k (1 + L₂) − L₂``, not ``k``, because ``L₂`` also feeds back
``x₂``, which contains ``v`` (:func:`disturbance_gain`). :func:`regulator_closed_loop` is
the design's prediction of the whole loop, against which the firmware is tested.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from fmus import elbow as _elbow_device
from sessions.controllers.validation import (
    FloatArray,
    finite_scalar,
    float_tuple,
    fraction,
    nonnegative_int,
    positive_scalar,
    vector,
)

# the paper's identification, stated once with the device's parameter set
ELBOW_A = _elbow_device.IDENTIFIED_A  # motor pole: H(z) = b/(z + a), dimensionless
ELBOW_B = _elbow_device.IDENTIFIED_B  # motor gain, (rad/s)/V (the paper's speed unit is unstated)
ELBOW_SAMPLE_TIME = _elbow_device.IDENTIFICATION_STEP  # s
# J·(N1/N2) in kg·m². The paper gives neither J nor N1/N2, only R = 0.0563 to three
# figures; its L₁ = −26.3269 needs R = 0.056302..., which is exactly b/(750 h). The
# rounded R = 0.0563 would give L₁ = −26.3281. 1/750 kg·m² reproduces both printed values.
ELBOW_INERTIA_GEAR = 1.0 / 750.0

Measurement = Literal["torque", "speed"]


def torque_gain(b: float, sample_time: float, inertia_gear: float) -> float:
    """``R = J (N1/N2) b / h`` (N·m/V) of ``G(z)``; ``inertia_gear = J N1/N2`` (kg·m²)."""
    b = finite_scalar(b, "b")
    sample_time = positive_scalar(sample_time, "sample_time")
    inertia_gear = positive_scalar(inertia_gear, "inertia_gear")
    return inertia_gear * b / sample_time


ELBOW_R = torque_gain(ELBOW_B, ELBOW_SAMPLE_TIME, ELBOW_INERTIA_GEAR)


# ---------------------------------------------------------------------------------------
# ARX identification (eq. 1–5)
# ---------------------------------------------------------------------------------------


def _arx_start(na: int, nb: int, delay: int) -> int:
    """First sample index whose regressor is fully inside the record."""
    return max(na, delay + nb - 1, 0)


def arx_regressors(
    u: ArrayLike, y: ArrayLike, na: int, nb: int, delay: int = 1
) -> tuple[FloatArray, FloatArray]:
    """Rows ``γ(k)ᵀ = [−y(k−1) … −y(k−na), u(k−d) … u(k−d−nb+1)]`` and targets ``y(k)``.

    ``d = delay`` samples of dead time; the paper's model is ``d = 1``. Rows run over every
    ``k`` whose lags fall inside the record.
    """
    na = nonnegative_int(na, "na")
    nb = nonnegative_int(nb, "nb")
    delay = nonnegative_int(delay, "delay")
    if na + nb == 0:
        raise ValueError("na: na + nb must be >= 1")
    y = vector(y, "y")
    u = vector(u, "u", y.size)
    start = _arx_start(na, nb, delay)
    if y.size <= start:
        raise ValueError(f"y: need more than {start} samples for na={na}, nb={nb}, delay={delay}")
    k = np.arange(start, y.size)
    columns = [-y[k - i] for i in range(1, na + 1)]
    columns += [u[k - delay - j] for j in range(nb)]
    return np.column_stack(columns), y[start:]


@dataclass(frozen=True)
class ArxModel:
    """``y(k) = −Σ aᵢ y(k−i) + Σ bⱼ u(k−d−j+1)``, i.e. ``A(z⁻¹) y = z⁻ᵈ B(z⁻¹) u``."""

    a: tuple[float, ...]
    b: tuple[float, ...]
    delay: int = 1
    sample_time: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", float_tuple(self.a, "a"))
        object.__setattr__(self, "b", float_tuple(self.b, "b"))
        nonnegative_int(self.delay, "delay")
        if self.sample_time is not None:
            positive_scalar(self.sample_time, "sample_time")

    @property
    def theta(self) -> FloatArray:
        """Parameter vector ``[a₁ … a_na, b₁ … b_nb]`` of eq. 2."""
        return np.array(self.a + self.b)

    @property
    def start(self) -> int:
        """Samples needed as initial conditions before the model can predict."""
        return _arx_start(len(self.a), len(self.b), self.delay)

    def predict_one_step(self, u: ArrayLike, y: ArrayLike) -> FloatArray:
        """One-step-ahead prediction from measured past outputs; the first ``start`` = ``y``."""
        y = vector(y, "y")
        rows, _ = arx_regressors(u, y, len(self.a), len(self.b), self.delay)
        return np.concatenate([y[: self.start], rows @ self.theta])

    def simulate(self, u: ArrayLike, y_initial: ArrayLike) -> FloatArray:
        """Free-run output for input ``u``, seeded by the first ``start`` values of ``y_initial``.

        Unlike :meth:`predict_one_step` the model feeds back its own outputs, so errors
        accumulate — the honest test of a model meant for simulation and control design.
        """
        u = vector(u, "u")
        seed = vector(y_initial, "y_initial")
        if seed.size < self.start:
            raise ValueError(f"y_initial: need at least {self.start} samples, got {seed.size}")
        a, b, d = np.array(self.a), np.array(self.b), self.delay
        y = np.zeros(u.size)
        y[: self.start] = seed[: self.start]
        for k in range(self.start, u.size):
            past_y = y[k - len(a) : k][::-1]
            past_u = u[k - d - len(b) + 1 : k - d + 1][::-1]
            y[k] = -a @ past_y + b @ past_u
        return y


def identify_arx(
    u: ArrayLike,
    y: ArrayLike,
    na: int,
    nb: int,
    delay: int = 1,
    *,
    sample_time: float | None = None,
    max_condition: float = 1e8,
) -> ArxModel:
    """Least-squares ARX fit, ``θ̂ = [Σ γγᵀ]⁻¹ Σ γ y`` (eq. 4), from input and output records.

    Solved by orthogonal decomposition (same minimizer, without squaring the condition
    number as the normal equations do). Raises ``ValueError`` when the regressor is
    singular or its condition number — with columns scaled to unit norm, so volts and
    rad/s do not count as ill-conditioning — exceeds ``max_condition``: the input is not
    exciting enough for ``na + nb`` parameters (use a frequency-rich input, e.g. :func:`prbs`).
    """
    max_condition = positive_scalar(max_condition, "max_condition")
    rows, target = arx_regressors(u, y, na, nb, delay)
    if rows.shape[0] < rows.shape[1]:
        raise ValueError(
            f"y: {rows.shape[0]} usable samples for {rows.shape[1]} parameters; record longer data"
        )
    norms = np.linalg.norm(rows, axis=0)
    condition = np.inf if np.any(norms == 0.0) else float(np.linalg.cond(rows / norms))
    if not condition <= max_condition:
        raise ValueError(
            f"u: the ARX regressor is singular or ill-conditioned (condition number "
            f"{condition:.3g} > max_condition = {max_condition:.3g}); the records u, y do not "
            f"determine na={na}, nb={nb} parameters — poor excitation (use a frequency-rich "
            "input such as a PRBS) or a model order above the system's"
        )
    theta, *_ = np.linalg.lstsq(rows, target, rcond=None)
    return ArxModel(tuple(theta[:na]), tuple(theta[na:]), delay, sample_time)


@dataclass(frozen=True)
class ArxValidation:
    """Fit of a model on held-out data.

    ``fit_percent = 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖)`` with ``ŷ`` the *simulated* output (100 is
    perfect, 0 is no better than the mean); RMS errors in the output's units.
    """

    fit_percent: float
    simulation_rms: float
    one_step_rms: float


def validate_arx(model: ArxModel, u: ArrayLike, y: ArrayLike) -> ArxValidation:
    """Score ``model`` on records it was not fitted to (over the samples it can predict)."""
    y = vector(y, "y")
    u = vector(u, "u", y.size)
    s = model.start
    measured = y[s:]
    simulated = model.simulate(u, y)[s:]
    one_step = model.predict_one_step(u, y)[s:]
    spread = np.linalg.norm(measured - measured.mean())
    if spread == 0.0:
        raise ValueError("y: constant validation output; the fit percentage is undefined")
    fit = 100.0 * (1.0 - np.linalg.norm(measured - simulated) / spread)
    rms_sim = float(np.sqrt(np.mean((measured - simulated) ** 2)))
    rms_one = float(np.sqrt(np.mean((measured - one_step) ** 2)))
    return ArxValidation(float(fit), rms_sim, rms_one)


# Feedback taps of maximal-length Fibonacci LFSRs (primitive polynomials), by order.
_PRBS_TAPS: dict[int, tuple[int, ...]] = {
    2: (2, 1),
    3: (3, 2),
    4: (4, 3),
    5: (5, 3),
    6: (6, 5),
    7: (7, 6),
    8: (8, 6, 5, 4),
    9: (9, 5),
    10: (10, 7),
    11: (11, 9),
    12: (12, 11, 10, 4),
    13: (13, 12, 11, 8),
    14: (14, 13, 12, 2),
    15: (15, 14),
    16: (16, 15, 13, 4),
}


def prbs(
    n_samples: int,
    order: int = 7,
    amplitude: float = 1.0,
    *,
    offset: float = 0.0,
    hold: int = 1,
) -> FloatArray:
    """Maximal-length pseudo-random binary sequence, ``offset ± amplitude``.

    Period ``2^order − 1`` bits; each bit lasts ``hold`` samples, which puts most of the
    power below ``1/(hold h)`` Hz. Deterministic (the register starts at 1).
    """
    n_samples = nonnegative_int(n_samples, "n_samples")
    order = nonnegative_int(order, "order")
    if order not in _PRBS_TAPS:
        raise ValueError(f"order: must be in {min(_PRBS_TAPS)}..{max(_PRBS_TAPS)}, got {order}")
    hold = nonnegative_int(hold, "hold")
    if hold == 0:
        raise ValueError("hold: must be >= 1")
    amplitude = finite_scalar(amplitude, "amplitude")
    offset = finite_scalar(offset, "offset")
    taps = _PRBS_TAPS[order]
    n_bits = -(-n_samples // hold)
    bits = np.empty(n_bits)
    state = 1
    for i in range(n_bits):
        bits[i] = state & 1
        feedback = 0
        for t in taps:
            feedback ^= (state >> (order - t)) & 1
        state = (state >> 1) | (feedback << (order - 1))
    return offset + amplitude * (2.0 * np.repeat(bits, hold)[:n_samples] - 1.0)


# ---------------------------------------------------------------------------------------
# Torque model, pole placement and observers (eq. 6–13)
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ElbowTorqueModel:
    """Voltage → accelerating-torque model ``G(z) = R (z − 1)/(z (z + a))`` (eq. 9–11).

    ``a`` motor pole parameter, ``R`` torque gain (N·m/V), ``b`` motor speed gain
    ((rad/s)/V), used only for the speed output.
    """

    a: float = ELBOW_A
    R: float = ELBOW_R
    b: float = ELBOW_B

    def __post_init__(self) -> None:
        a = finite_scalar(self.a, "a")
        if a == -1.0:
            # z = 1 motor pole: Φ, Γ lose controllability (W_c has det R (a + 1)).
            raise ValueError("a: must differ from -1 (integrating motor; not controllable)")
        positive_scalar(self.R, "R")
        positive_scalar(self.b, "b")

    @property
    def phi(self) -> FloatArray:
        """State matrix ``Φ``."""
        return np.array([[-self.a, -self.R], [0.0, 0.0]])

    @property
    def gamma(self) -> FloatArray:
        """Input vector ``Γ`` (input is ``u + v``, V)."""
        return np.array([self.R, 1.0])

    @property
    def c_torque(self) -> FloatArray:
        """Output row ``C`` giving the accelerating torque (N·m)."""
        return np.array([1.0, 0.0])

    @property
    def c_speed(self) -> FloatArray:
        """Output row giving the motor speed ``ω(k)`` (rad/s) from the same state."""
        return self.b / (self.R * (1.0 + self.a)) * np.array([self.a, self.R])

    def output_row(self, measurement: Measurement) -> FloatArray:
        """``c_torque`` or ``c_speed``."""
        if measurement == "torque":
            return self.c_torque
        if measurement == "speed":
            return self.c_speed
        raise ValueError(f"measurement: expected 'torque' or 'speed', got {measurement!r}")

    def augmented(self, measurement: Measurement) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(Φ_a, Γ_a, C_a)`` of the state ``[x; v]`` with a constant disturbance (Φ_v = 1)."""
        phi_a = np.zeros((3, 3))
        phi_a[:2, :2] = self.phi
        phi_a[:2, 2] = self.gamma
        phi_a[2, 2] = 1.0
        gamma_a = np.append(self.gamma, 0.0)
        c_a = np.append(self.output_row(measurement), 0.0)
        return phi_a, gamma_a, c_a


ELBOW_MODEL = ElbowTorqueModel()


def _characteristic(poles: Sequence[complex], n: int) -> FloatArray:
    p = np.asarray(poles, dtype=complex)
    if p.shape != (n,):
        raise ValueError(f"poles: expected {n} poles, got {np.shape(poles)}")
    if np.any(np.abs(p) >= 1.0):
        raise ValueError(f"poles: discrete poles must lie inside the unit circle, got {tuple(p)}")
    c = np.poly(p)
    if np.max(np.abs(c.imag)) > 1e-12:
        raise ValueError("poles: complex poles must come in conjugate pairs")
    return c.real


def ackermann(
    phi: ArrayLike, gamma: ArrayLike, poles: Sequence[complex], *, name: str = "gamma"
) -> FloatArray:
    """Ackermann's formula ``L = [0 … 0 1] W_c⁻¹ P(Φ)``: ``Φ − Γ L`` has the given poles.

    Sign convention: the control is ``u = −L x`` (eq. 12). ``name`` labels the input
    matrix in the uncontrollability error (``'C'`` when used for an observer by duality).
    """
    phi = np.asarray(phi, dtype=float)
    n = phi.shape[0]
    if phi.shape != (n, n):
        raise ValueError(f"phi: expected a square matrix, got shape {phi.shape}")
    gamma = vector(gamma, name, n)
    coeffs = _characteristic(poles, n)
    columns = [gamma]
    for _ in range(n - 1):
        columns.append(phi @ columns[-1])
    w_c = np.column_stack(columns)
    if np.linalg.cond(w_c) > 1e12:
        raise ValueError(f"{name}: the pair is not controllable/observable (W singular)")
    p_of_phi = sum(c * np.linalg.matrix_power(phi, n - i) for i, c in enumerate(coeffs))
    last = np.zeros(n)
    last[-1] = 1.0
    return np.linalg.solve(w_c.T, last) @ p_of_phi


def _format_poles(poles: Sequence[complex]) -> str:
    values = np.asarray(poles, dtype=complex)
    return ", ".join(f"{p.real:.6g}" if p.imag == 0 else f"{p:.6g}" for p in values)


def characteristic_polynomial(matrix: ArrayLike) -> FloatArray:
    """``det(zI − A)`` coefficients, highest power first, by Faddeev–LeVerrier.

    Exact recursion on traces, so nilpotent matrices give exact zeros (eigenvalue-based
    ``np.poly`` scatters repeated roots).
    """
    a = np.asarray(matrix, dtype=float)
    n = a.shape[0]
    coeffs = np.zeros(n + 1)
    coeffs[0] = 1.0
    m = np.zeros_like(a)
    for k in range(1, n + 1):
        m = a @ m + coeffs[k - 1] * np.eye(n)
        coeffs[k] = -np.trace(a @ m) / k
    return coeffs


def place_poles_siso(
    phi: ArrayLike, gamma: ArrayLike, poles: Sequence[complex], *, name: str = "gamma"
) -> FloatArray:
    """``L`` with ``Φ − Γ L`` having the given poles, also for uncontrollable pairs.

    ``det(zI − Φ + Γ L) = det(zI − Φ) + L adj(zI − Φ) Γ`` is affine in ``L``; solving it
    (least squares, minimum norm) agrees with :func:`ackermann` when the pair is
    controllable, and otherwise succeeds when the uncontrollable modes are already among
    the requested poles — as for the speed-measured observers here, whose unobservable
    mode is the ``z = 0`` of the torque's difference quotient. Raises ``ValueError``
    naming ``name`` when a requested pole cannot be reached.
    """
    phi = np.asarray(phi, dtype=float)
    n = phi.shape[0]
    if phi.shape != (n, n):
        raise ValueError(f"phi: expected a square matrix, got shape {phi.shape}")
    gamma = vector(gamma, name, n)
    target = _characteristic(poles, n)
    open_loop = characteristic_polynomial(phi)
    krylov = [gamma]
    for _ in range(n - 1):
        krylov.append(phi @ krylov[-1])
    # Row j: coefficient of z^(n-1-j) in adj(zI − Φ) Γ, i.e. Σ_i a_i Φ^(j−i) Γ.
    rows = np.array([sum(open_loop[i] * krylov[j - i] for i in range(j + 1)) for j in range(n)])
    gain, *_ = np.linalg.lstsq(rows, target[1:] - open_loop[1:], rcond=None)
    achieved = open_loop[1:] + rows @ gain
    scale = max(1.0, float(np.max(np.abs(open_loop))), float(np.max(np.abs(target))))
    if np.max(np.abs(achieved - target[1:])) > 1e-9 * scale:
        reached = np.roots(np.concatenate([[1.0], achieved]))
        raise ValueError(
            f"{name}: poles [{_format_poles(poles)}] cannot be placed; a mode is "
            f"uncontrollable/unobservable (best achievable: [{_format_poles(reached)}])"
        )
    return gain


def observer_gain(phi: ArrayLike, c: ArrayLike, poles: Sequence[complex]) -> FloatArray:
    """Prediction-observer gain ``K`` with ``Φ − K C`` having the given poles (duality)."""
    return place_poles_siso(np.asarray(phi, dtype=float).T, c, poles, name="C")


def deadbeat_state_feedback(model: ElbowTorqueModel = ELBOW_MODEL) -> FloatArray:
    """``L`` with ``P(z) = z²`` (eq. 13); equals ``[−a²/(R(a+1)), −a/(a+1)]``."""
    return ackermann(model.phi, model.gamma, (0.0, 0.0))


def deadbeat_observer_gain(
    model: ElbowTorqueModel = ELBOW_MODEL, measurement: Measurement = "torque"
) -> FloatArray:
    """Dead-beat observer gain; from the torque (the paper's) it is ``[−a, 0]``."""
    return observer_gain(model.phi, model.output_row(measurement), (0.0, 0.0))


def disturbance_observer_gain(
    model: ElbowTorqueModel = ELBOW_MODEL, measurement: Measurement = "speed"
) -> FloatArray:
    """Gain ``[K; K_v]`` placing all three poles of the ``[x; v]`` observer at 0.

    Raises ``ValueError`` for ``measurement='torque'``: ``v`` is unobservable from ``τ``.
    """
    phi_a, _, c_a = model.augmented(measurement)
    try:
        return observer_gain(phi_a, c_a, (0.0, 0.0, 0.0))
    except ValueError as exc:
        raise ValueError(
            f"measurement: a constant input disturbance is unobservable from the {measurement} "
            "(the accelerating torque's G(z) has a zero at z = 1); observe it from the speed"
        ) from exc


def disturbance_gain(feedback_gain: ArrayLike, share: float) -> float:
    """``L_v`` of ``u = −L x̂ − L_v v̂`` for an actuator that cancels ``share`` of the
    disturbance: ``share (1 + L₂) − L₂`` (1 for share 1, the paper's ``L_v``).

    The firmware's law (fmus/c/firmware/deadbeat.c) regulates the deviation from the
    equilibrium with steady voltage ``u_ss = −share · v̂`` (``τ = 0``, ``x₂ = u_ss + v``),
    ``u = u_ss − L (x̂ − [0, u_ss + v̂])``, which is this gain: not ``share`` itself,
    because ``L₂`` also acts on ``x₂``, which carries ``v``."""
    share = fraction(share, "share")
    l2 = float(np.asarray(feedback_gain, float)[1])
    return share * (1.0 + l2) - l2


def regulator_closed_loop(model: ElbowTorqueModel = ELBOW_MODEL, *,
                          measurement: Measurement = "speed",
                          estimate_disturbance: bool = True,
                          share: float = 1.0) -> FloatArray:
    """Transition matrix ``A`` of the dead-beat regulator's loop on the discrete model,
    ``z(k+1) = A z(k)``, ``z = [τ, x₂, v, x̂]`` (x̂ of 3 states with ``estimate_disturbance``,
    else the paper's 2), without saturation or feedforward: what the design predicts the
    firmware's law does (the plant ``x⁺ = Φ x + Γ (u + v)`` with a constant ``v``, the
    observer ``x̂⁺ = Φ x̂ + Γ u + K (y − C x̂)``, ``u = −[L, L_v] x̂``)."""
    phi_a, gamma_a, c_a = model.augmented(measurement)
    feedback = deadbeat_state_feedback(model)
    if estimate_disturbance:
        phi_o, gamma_o, c_o = phi_a, gamma_a, c_a
        gain = disturbance_observer_gain(model, measurement)
        f = np.append(feedback, disturbance_gain(feedback, share))
    else:
        phi_o, gamma_o, c_o = model.phi, model.gamma, model.output_row(measurement)
        gain = deadbeat_observer_gain(model, measurement)
        f = feedback
    return np.block([[phi_a, -np.outer(gamma_a, f)],
                     [np.outer(gain, c_a), phi_o - np.outer(gamma_o, f) - np.outer(gain, c_o)]])
