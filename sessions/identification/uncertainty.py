"""What a least-squares fit's Jacobian says of its parameters: their covariance, standard
errors and correlations, and which of them the data do not determine.

The residuals of a recorded session are not independent (the wearer's motor noise is
low-pass), so the covariance of white-noise theory is inflated by the residuals'
integrated autocorrelation time: n samples carry about n / τ_int independent ones.
A parameter is flagged non-identifiable when the data do not move the fit (its column of
the Jacobian is nil), when its relative standard error exceeds MAX_RELATIVE_ERROR, or
when it is so correlated with another (|ρ| > MAX_CORRELATION) that only a combination of
the two is determined. A parameter whose error is large only relative to a value near
zero, but small against the `resolution` the caller gives (what would matter clinically),
is determined: it is absent, within its error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_RELATIVE_ERROR = 0.25
MAX_CORRELATION = 0.98
_MAX_LAG = 2000  # samples searched for the autocorrelation's first zero


def correlation_time(residuals: np.ndarray) -> float:
    """Integrated autocorrelation time of a residual series (samples, >= 1): 1 + 2 Σ ρ_k,
    summed up to the first lag where ρ falls below zero."""
    r = np.asarray(residuals, float) - np.mean(residuals)
    n = len(r)
    if n < 4 or not np.any(r):
        return 1.0
    spectrum = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(spectrum * np.conj(spectrum))[:min(n, _MAX_LAG)]
    acf /= acf[0]
    negative = np.flatnonzero(acf[1:] <= 0.0)
    stop = negative[0] + 1 if len(negative) else len(acf)
    return float(max(1.0, 1.0 + 2.0 * acf[1:stop].sum()))


@dataclass(frozen=True)
class Uncertainty:
    standard_error: np.ndarray
    correlation: np.ndarray
    identifiable: np.ndarray  # bool per parameter
    reasons: tuple[str, ...]  # why not, "" when identifiable
    residual_std: float  # of the fit's residuals, in their unit
    effective_samples: float


def uncertainty(jacobian: np.ndarray, residuals: np.ndarray, values: np.ndarray,
                names: tuple[str, ...], resolution: np.ndarray | None = None,
                correlation_samples: float | None = None) -> Uncertainty:
    """Covariance of the parameters `values` from the Jacobian of `residuals` at the fit;
    `resolution`: per parameter, a standard error small enough to call it determined
    whatever its value; `correlation_samples`: the residuals' correlation time if known
    (else measured)."""
    n, p = jacobian.shape
    tau = correlation_time(residuals) if correlation_samples is None else correlation_samples
    dof = max(n - p, 1)
    variance = float(residuals @ residuals) / dof * tau
    scale = np.linalg.norm(jacobian, axis=0)
    moved = scale > 1e-12 * max(float(scale.max()), 1e-300)
    cov = np.full((p, p), np.nan)
    if moved.any():
        jm = jacobian[:, moved] / scale[moved]
        inverse = np.linalg.pinv(jm.T @ jm)
        cov[np.ix_(moved, moved)] = inverse / np.outer(scale[moved], scale[moved]) * variance
    se = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    reasons = []
    for i in range(p):
        if not moved[i]:
            reasons.append("these sessions do not depend on it")
            continue
        relative = se[i] / abs(values[i]) if values[i] else np.inf
        others = [(abs(corr[i, k]), names[k]) for k in range(p) if k != i and moved[k]]
        worst = max(others, default=(0.0, ""))
        small = resolution is not None and se[i] <= resolution[i]
        if relative > MAX_RELATIVE_ERROR and not small:
            reasons.append(f"its standard error is {relative:.0%} of its value")
        elif worst[0] > MAX_CORRELATION:
            reasons.append(f"it is {worst[0]:.3f} correlated with {worst[1]}: only their "
                           "combination is determined")
        else:
            reasons.append("")
    return Uncertainty(standard_error=se, correlation=corr,
                       identifiable=np.array([not r for r in reasons]), reasons=tuple(reasons),
                       residual_std=float(np.sqrt(variance / tau)),
                       effective_samples=n / tau)
