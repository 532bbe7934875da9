"""Generalized Proportional-Integral (GPI) tracking control, sit-to-stand thesis eq. 6.8–6.18.

Each joint is treated as a double integrator with a lumped perturbation (eq. 6.8–6.10)::

    q̈ = u + P_m(t),   τ = J_e u,

and controlled, without a velocity sensor, by (eq. 6.12, written for ``m`` integrators)::

    u = q̈_d − k_{m+1} (∫u − q̇_d) − k_m e − k_{m−1} ∫e − … − k_0 ∫…∫e   (m-fold),

``e = q − q_d``. ``∫u`` is Sira-Ramírez' *integral reconstructor* of the velocity: it
differs from ``q̇`` by ``q̇(0) + ∫P_m``, and the extra integrals of ``e`` absorb that
difference. Differentiating the closed loop ``m`` times gives the error dynamics
(eq. 6.14, whose ``k_3`` term is misprinted there as ``ë``)::

    e⁽ᵐ⁺²⁾ + k_{m+1} e⁽ᵐ⁺¹⁾ + … + k_1 ė + k_0 e = k_{m+1} d^m/dt^m ∫P_m + d^m/dt^m P_m,

so the gains are the coefficients of any Hurwitz polynomial of degree ``m + 2``. The
thesis uses ``m = 4`` and ``(s² + 90 s + 225)³`` (eq. 6.15–6.18).

**Correction to the thesis.** Because the reconstructor brings in ``∫P_m``, ``m``
integrators reject polynomial perturbations of degree ``m − 2``, not ``m − 1``. The
thesis' four integrators cancel a quadratic ``P_m`` exactly; the cubic term ``a t³``
assumed in eq. 6.11 leaves a constant tracking error ``6 a k_5 / k_0`` (1.4·10⁻⁴ rad per
rad/s⁵ with the thesis' gains). Five integrators (a degree-7 polynomial) cancel it.

**Sampling.** The controller is discrete (rectangle-rule integrals, zero-order-hold
output). The thesis' fast triple pole at −87.4 rad/s makes the sampled loop unstable for
``dt`` above 7.4 ms — the prototype's 10 ms included (:func:`sampled_spectral_radius`).

The law runs in the firmware (fmus/c/firmware/sit_to_stand.c, with the thesis' four
integrators); this module designs its gains, which reach it as parameters.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sessions.controllers.validation import (
    FloatArray,
    finite_scalar,
    float_tuple,
    positive_scalar,
    vector,
)

# Eq. 6.15–6.16: (s² + 2ab s + b²)(s² + 2cd s + d²)(s² + 2ab s + b²) with a = c = 3
# (damping ratio) and b = d = 15 rad/s (natural frequency).
THESIS_GPI_FACTORS: tuple[tuple[float, float], ...] = ((3.0, 15.0), (3.0, 15.0), (3.0, 15.0))


def routh_first_column(coefficients: Sequence[float]) -> FloatArray:
    """First column of the Routh array of ``c_0 sⁿ + c_1 sⁿ⁻¹ + … + c_n``.

    Used instead of root finding because repeated roots (the thesis' triple factors)
    make computed roots scatter, while the Routh array stays exact up to rounding.
    A zero entry ends the array early (the polynomial is then not strictly Hurwitz).
    """
    c = np.asarray(coefficients, dtype=float)
    width = (c.size + 1) // 2
    upper = np.zeros(width)
    lower = np.zeros(width)
    upper[: c[0::2].size] = c[0::2]
    lower[: c[1::2].size] = c[1::2]
    column = [upper[0], lower[0]]
    for _ in range(c.size - 2):
        if lower[0] == 0.0:
            break
        nxt = np.zeros(width)
        nxt[:-1] = (lower[0] * upper[1:] - upper[0] * lower[1:]) / lower[0]
        upper, lower = lower, nxt
        column.append(lower[0])
    return np.array(column[: c.size])


def is_hurwitz(coefficients: Sequence[float]) -> bool:
    """True when every root of the polynomial (highest power first) has Re < 0."""
    c = np.asarray(coefficients, dtype=float)
    if c.size < 2 or not np.all(np.isfinite(c)) or c[0] == 0.0:
        return False
    column = routh_first_column(c / c[0])
    return column.size == c.size and bool(np.all(column > 0.0))


@dataclass(frozen=True)
class GPIGains:
    """GPI gains ``k = (k_0, k_1, …, k_{m+1})`` for ``m = len(k) − 2`` integrators.

    They are the coefficients of the closed-loop polynomial
    ``s^{m+2} + k_{m+1} s^{m+1} + … + k_1 s + k_0``, which must be Hurwitz. Units: ``k_j``
    in 1/s^{m+2−j}.
    """

    k: tuple[float, ...]

    def __post_init__(self) -> None:
        k = float_tuple(self.k, "k")
        object.__setattr__(self, "k", k)
        if len(k) < 2:
            raise ValueError(f"k: need at least k_0 and k_1 (degree-2 polynomial), got {k}")
        if not is_hurwitz(self.characteristic_polynomial):
            raise ValueError(
                f"k: s^{len(k)} + … polynomial with coefficients {self.characteristic_polynomial} "
                "is not Hurwitz; the error dynamics would not converge"
            )

    @property
    def n_integrators(self) -> int:
        """Number ``m`` of integrals of the tracking error."""
        return len(self.k) - 2

    @property
    def characteristic_polynomial(self) -> tuple[float, ...]:
        """Closed-loop polynomial coefficients, highest power first (monic)."""
        return (1.0, *reversed(self.k))

    @classmethod
    def from_polynomial(cls, coefficients: Sequence[float]) -> GPIGains:
        """Gains from polynomial coefficients, highest power first (normalized to monic)."""
        c = vector(coefficients, "coefficients")
        if c.size < 3:
            raise ValueError(f"coefficients: need degree >= 2, got {c.size - 1}")
        if c[0] == 0.0:
            raise ValueError("coefficients: the leading coefficient must be non-zero")
        if not is_hurwitz(c):
            raise ValueError(
                f"coefficients: {tuple(c)} is not a Hurwitz polynomial (some root has Re >= 0)"
            )
        return cls(tuple((c[1:] / c[0])[::-1]))

    @classmethod
    def from_poles(cls, poles: Sequence[complex]) -> GPIGains:
        """Gains placing the closed-loop poles (rad/s); complex poles in conjugate pairs."""
        p = np.asarray(poles, dtype=complex)
        if p.ndim != 1 or p.size < 2:
            raise ValueError(f"poles: expected at least two poles, got {poles!r}")
        if np.any(p.real >= 0.0):
            raise ValueError(f"poles: every pole needs Re < 0, got {tuple(p)}")
        c = np.poly(p)
        if np.max(np.abs(c.imag)) > 1e-9 * np.max(np.abs(c)):
            raise ValueError("poles: complex poles must come in conjugate pairs")
        return cls.from_polynomial(c.real)

    @classmethod
    def from_quadratic_factors(
        cls, factors: Sequence[tuple[float, float]], real_poles: Sequence[float] = ()
    ) -> GPIGains:
        """Gains from ``Π (s² + 2ζω s + ω²) Π (s − p)`` — the thesis' form of eq. 6.15.

        ``factors`` are ``(ζ, ω)`` pairs (ζ > 0, ω > 0 rad/s); ``real_poles`` (rad/s, < 0)
        give odd degrees, e.g. five integrators.
        """
        poly = np.array([1.0])
        for i, pair in enumerate(factors):
            if len(pair) != 2:
                raise ValueError(f"factors[{i}]: expected (zeta, omega), got {pair!r}")
            zeta = finite_scalar(pair[0], f"factors[{i}].zeta")
            omega = finite_scalar(pair[1], f"factors[{i}].omega")
            if zeta <= 0.0:
                raise ValueError(f"factors[{i}].zeta: must be > 0, got {zeta}")
            if omega <= 0.0:
                raise ValueError(f"factors[{i}].omega: must be > 0, got {omega}")
            poly = np.polymul(poly, [1.0, 2.0 * zeta * omega, omega**2])
        for i, pole in enumerate(real_poles):
            pole = finite_scalar(pole, f"real_poles[{i}]")
            if pole >= 0.0:
                raise ValueError(f"real_poles[{i}]: must be < 0, got {pole}")
            poly = np.polymul(poly, [1.0, -pole])
        return cls.from_polynomial(poly)


THESIS_GPI_GAINS = GPIGains.from_quadratic_factors(THESIS_GPI_FACTORS)


def _integrate_chain(chain: FloatArray, error: FloatArray, dt: float) -> FloatArray:
    """One rectangle-rule step of ``∫e, ∬e, …`` (columns), each fed by the updated one below.

    Using the updated lower integral keeps the chain consistent within the step, so the
    sampled loop is the same whatever the number of integrators.
    """
    new = chain.copy()
    feed = error
    for j in range(chain.shape[-1]):
        new[..., j] = chain[..., j] + feed * dt
        feed = new[..., j]
    return new


def _gpi_law(
    k: FloatArray,
    error: FloatArray,
    velocity_error: FloatArray,
    chain: FloatArray,
    qdd_des: FloatArray,
) -> FloatArray:
    """Eq. 6.12: ``u`` from the error, the reconstructed velocity error and the integrals.

    ``k`` has shape ``(n, m + 2)`` ordered ``k_0 … k_{m+1}``; ``chain[:, j-1]`` is the
    j-fold integral of the error, weighted by ``k_{m−j}``.
    """
    m = chain.shape[-1]
    integral_gains = k[:, :m][:, ::-1]
    return (
        qdd_des
        - k[:, m + 1] * velocity_error
        - k[:, m] * error
        - np.einsum("ij,ij->i", integral_gains, chain)
    )


def sampled_spectral_radius(gains: GPIGains, dt: float) -> float:
    """Spectral radius of the sampled GPI loop on the nominal plant ``q̈ = u`` (ZOH).

    Built from the same update as the firmware's law (fmus/c/firmware/sit_to_stand.c,
    tested against this in tests/test_firmware_sit_to_stand.py), so it describes the
    implementation, not an idealization. The integral reconstructor's offset from the
    true velocity is constant (it is what the integrators reject), so it is left out:
    the loop converges iff the result is < 1.
    """
    dt = positive_scalar(dt, "dt")
    m = gains.n_integrators
    size = m + 2
    # Propagate every basis state at once, treating each as one "joint".
    basis = np.eye(size)
    q, v, chain = basis[:, 0], basis[:, 1], basis[:, 2:]
    k = np.tile(np.array(gains.k), (size, 1))
    new_chain = _integrate_chain(chain, q, dt)
    u = _gpi_law(k, q, v, new_chain, np.zeros(size))
    q_next = q + v * dt + 0.5 * u * dt * dt
    v_next = v + u * dt
    transition = np.column_stack([q_next, v_next, new_chain]).T
    return float(np.max(np.abs(np.linalg.eigvals(transition))))
