"""Fit a patient's wearer model to their recorded sessions: maximal voluntary torque per
joint and direction, passive stiffness and damping, the stretch reflex's threshold (and
gain), the neuromuscular delay and the strength lost per repetition (fatigue; negative: a
patient who grows stronger over the session, warming up or learning the task).

The model is the simulated wearer's law itself (sessions/identification/wearer_model.py),
driven open loop by what each session recorded, so the residual is the wearer's torque
the model does not explain. scipy's least_squares fits everything but the delay, which
moves the model by whole control ticks: it is profiled (a fit per candidate delay, coarse
then to the tick) and its error read from the profile's curvature. What the sessions do
not determine is flagged, not reported as a number (sessions/identification/uncertainty.py):
a strength the patient never reached in them, say, is given only as the least it is.

Assumed, not fitted: the passive tissue's neutral at the joint's zero, no end-range rise
(ordinary sessions stay inside the passive range), the reflex stretched by `stretch`
(extension by default) over the whole range, its delay of 30 ms, no force–velocity fall.

Known limits, measured on simulated patients (tests/test_identification.py): a reflex over
a threshold within the sessions' speeds is not told apart from damping (it is flagged), so
the damping, which shares the stretch's speed with it, comes out some 15 % low (within its
stated error); the dedicated passive-stretch assessment (sessions/assessments/
passive_stiffness.py) measures both. The strength and stiffness come out 2-5 % low, beyond
their stated errors, which count the motor noise only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from fmus.devices import device as device_spec
from sessions.identification.recording import WearerRecording
from sessions.identification.uncertainty import correlation_time, uncertainty
from sessions.identification.wearer_model import WearerModel, misfit

# per joint: (name, unit, lower bound, upper bound, resolution: an error this small
# determines it whatever its value)
JOINT_PARAMETERS = (
    ("max_torque_positive", "N·m", 0.0, 1e3, 0.5),
    ("max_torque_negative", "N·m", 0.0, 1e3, 0.5),
    ("passive_stiffness", "N·m/rad", 0.0, 1e3, 0.2),
    ("passive_damping", "N·m·s/rad", 0.0, 1e2, 0.05),
    ("reflex_threshold", "rad/s", 0.0, 10.0, 0.05),
    ("reflex_gain", "N·m·s/rad", 0.0, 1e2, 0.05),
)
# the share of their starting strength the patient loses with each repetition done, signed:
# negative, they gain it. Bounded as the simulated patient's is (sessions/simulated_patient.py):
# at most half of it per repetition either way.
FATIGUE = ("strength_loss_per_repetition", "1/repetition", -0.5, 0.5, 0.002)
DELAY_RANGE_S = (0.02, 0.25)
DAMPING_CAUTION = ("may be some 15 % low: a stretch reflex takes part of it; the passive "
                   "stretch assessment measures it")
GROWING = "negative: the patient grew stronger with each repetition"
_COARSE_S = 0.04
SEARCH_STRIDE = 8  # ticks between the innovations the delay's search compares
MIN_AT_STRENGTH_S = 0.5  # s at a strength, over the sessions, that determine it
_STRENGTH_STEP = 1e-3  # N·m
NOISE_AR = (0.0, 0.999)  # bounds of the motor noise's AR(1) coefficient per control tick
TOLERANCE = 1e-6  # relative, of the cost and the parameters: well inside their errors
COARSE_TOLERANCE = 1e-3  # where the delay's profile is only searched
_FAR = 10.0  # rad: a catch angle beyond any joint's range


@dataclass(frozen=True)
class Estimate:
    name: str
    joint: str | None
    value: float
    standard_error: float
    unit: str
    identifiable: bool
    note: str = ""  # why not identifiable, or what it is at least

    def as_dict(self) -> dict[str, object]:
        # an error the data do not bound is null (JSON has no infinity)
        error = self.standard_error if np.isfinite(self.standard_error) else None
        return {"name": self.name, "joint": self.joint, "value": self.value,
                "standard_error": error, "unit": self.unit,
                "identifiable": self.identifiable, "note": self.note}


@dataclass(frozen=True)
class WearerFit:
    estimates: tuple[Estimate, ...]
    model: WearerModel  # the fitted values, identifiable or not
    residual_std: float  # N·m
    explained: float  # share of the recorded torque's variance explained
    samples: int

    def estimate(self, name: str, joint: str | None = None) -> Estimate:
        return next(e for e in self.estimates if e.name == name and e.joint == joint)


def _model(theta: np.ndarray, n: int, delay: float, stretch_sign: np.ndarray) -> WearerModel:
    per = theta[:6 * n].reshape(6, n)
    return WearerModel(capacity_positive=per[0], capacity_negative=per[1],
                       passive_stiffness=per[2], passive_damping=per[3],
                       stretch_sign=stretch_sign, reflex_threshold_velocity=per[4],
                       reflex_gain=per[5], reaction_delay=delay,
                       fatigue_per_repetition=float(theta[6 * n]),
                       reflex_catch_angle=-stretch_sign * _FAR)


def _innovations(error: np.ndarray, a: float) -> np.ndarray:
    """What an AR(1) noise of coefficient `a` does not predict of `error` (ticks × joints)
    from its previous tick (ticks − 1 × joints)."""
    return error[1:] - a * error[:-1]


def _ticks_at_strength(model: WearerModel, recordings: Sequence[WearerRecording],
                       name: str, joint: int) -> int:
    """Ticks over the recordings in which the model's wearer is held at joint `joint`'s
    strength `name` (max_torque_positive or _negative): where raising it raises their
    torque by as much."""
    field = "capacity_positive" if name.endswith("positive") else "capacity_negative"
    step = np.zeros(len(getattr(model, field)))
    step[joint] = _STRENGTH_STEP
    raised = dataclasses.replace(model, **{field: getattr(model, field) + step})
    sign = 1.0 if name.endswith("positive") else -1.0
    # at the strength the torque rises by the step times what fatigue leaves of it (well
    # above a quarter in any session), elsewhere only through the integral's anti-windup
    return sum(int(np.count_nonzero(
        sign * (misfit(raised, r) - misfit(model, r))[:, joint]
        > 0.25 * _STRENGTH_STEP)) for r in recordings)


def stretch_signs(kind: str, n: int, stretch: str) -> np.ndarray:
    """Per joint, the sign of the motion that stretches the muscle under suspicion."""
    flexion = device_spec(kind).flexion_sign
    return np.full(n, flexion if stretch == "flexion" else -flexion)


def fit_wearer(recordings: Sequence[WearerRecording], stretch: str = "extension") -> WearerFit:
    """The wearer model that best explains the recorded human torque of `recordings`
    (sessions of one patient on one device kind)."""
    if not recordings:
        raise ValueError("no sessions to identify the patient from")
    first = recordings[0]
    joints, n = first.joints, len(first.joints)
    if any(r.joints != joints for r in recordings):
        raise ValueError("the sessions are of different devices' joints")
    sign = stretch_signs(first.kind, n, stretch)
    measured = np.concatenate([r.human_torque.ravel() for r in recordings])
    torque = np.vstack([r.human_torque for r in recordings])
    speed = np.vstack([r.velocity for r in recordings])
    start = np.concatenate([
        1.2 * np.maximum(torque, 0).max(axis=0) + 1.0,
        1.2 * np.maximum(-torque, 0).max(axis=0) + 1.0,
        np.full(n, 0.5), np.full(n, 0.1),
        0.3 * np.maximum(sign * speed, 0).max(axis=0) + 0.05, np.full(n, 0.1), [0.005]])
    lower = np.concatenate([np.full(n, p[2]) for p in JOINT_PARAMETERS] + [[FATIGUE[2]]])
    upper = np.concatenate([np.full(n, p[3]) for p in JOINT_PARAMETERS] + [[FATIGUE[3]]])
    start = np.clip(start, lower, upper - 1e-9)

    n_model = len(start)
    bounds = [lower, upper]
    cache: dict[tuple[bytes, float], list[np.ndarray]] = {}

    def errors(theta: np.ndarray, delay: float) -> list[np.ndarray]:
        """Per recording, what the model misses (ticks × joints); the last one kept, as
        least_squares asks for the Jacobian where it has just evaluated the residuals."""
        key = (theta[:n_model].tobytes(), delay)
        if key not in cache:
            cache.clear()
            model = _model(theta[:n_model], n, delay, sign)
            cache[key] = [misfit(model, r) for r in recordings]
        return cache[key]

    def noise_ar(theta: np.ndarray) -> float:
        # beyond the model's parameters, the motor noise's AR(1) coefficient (none: plain
        # least squares)
        return float(theta[n_model]) if len(theta) > n_model else 0.0

    def residuals(theta: np.ndarray, delay: float, stride: int) -> np.ndarray:
        a = noise_ar(theta)
        return np.concatenate([_innovations(e, a)[::stride].ravel()
                               for e in errors(theta, delay)])

    def grouped_jacobian(theta: np.ndarray, delay: float, stride: int) -> np.ndarray:
        """Forward differences, one replay per kind of parameter for all joints at once:
        a joint's torque depends on its own parameters only (wearer.c), so the change at
        each joint is its own parameter's column."""
        a = noise_ar(theta)
        base = errors(theta, delay)
        lengths = [len(_innovations(e, a)[::stride]) for e in base]
        out = np.zeros((sum(lengths) * n, len(theta)))
        at = np.cumsum([0] + lengths) * n
        for group in [np.arange(k * n, (k + 1) * n) for k in range(len(JOINT_PARAMETERS))] \
                + [np.array([len(JOINT_PARAMETERS) * n])]:
            h = 1e-4 * np.maximum(1.0, np.abs(theta[group]))
            h = np.where(theta[group] + h > bounds[1][group], -h, h)
            moved = theta.copy()
            moved[group] += h
            for i, (now, was) in enumerate(zip(errors(moved, delay), base, strict=True)):
                change = _innovations((now - was) / (h if len(group) == n else h[0]), a)
                rows = change[::stride]
                if len(group) == n:
                    for j, column in enumerate(group):
                        out[at[i] + j:at[i + 1]:n, column] = rows[:, j]
                else:
                    out[at[i]:at[i + 1], group[0]] = rows.ravel()
        if len(theta) > n_model:
            out[:, n_model] = -np.concatenate([e[:-1][::stride].ravel() for e in base])
        return out

    fits: dict[int, tuple[float, np.ndarray, object]] = {}

    def profile(ticks: int, warm: np.ndarray, tolerance: float = TOLERANCE,
                stride: int = SEARCH_STRIDE) -> float:
        if ticks not in fits:
            result = least_squares(residuals, warm, jac=grouped_jacobian, bounds=tuple(bounds),
                                   x_scale="jac", args=(ticks * first.dt, stride),
                                   ftol=tolerance, xtol=tolerance)
            fits[ticks] = (float(2 * result.cost), result.x, result)
        return fits[ticks][0]

    tick = first.dt
    lowest, highest = round(DELAY_RANGE_S[0] / tick), round(DELAY_RANGE_S[1] / tick)
    warm = start
    for ticks in range(lowest, highest + 1, round(_COARSE_S / tick)):
        profile(ticks, warm, COARSE_TOLERANCE)
        warm = fits[ticks][1]
    best = min(fits, key=lambda k: fits[k][0])
    # The wearer's noise moves the limb it then senses: plain least squares books part
    # of it to the intrinsic stiffness and damping. What the noise's AR(1) model does
    # not predict from the previous tick is independent of everything sensed before, so
    # the fit of those innovations (the prediction-error method) is not biased. The AR(1)
    # coefficient is fitted with the rest: estimated once from the plain fit's residuals,
    # which carry that fit's bias, it came out low, and left the damping a third low.
    plain = residuals(fits[best][1], best * tick, 1)
    first_guess = float(np.clip(plain[n:] @ plain[:-n] / (plain @ plain), 0.0, NOISE_AR[1]))
    warm = np.append(fits[best][1], first_guess)
    bounds[:] = [np.append(lower, NOISE_AR[0]), np.append(upper, NOISE_AR[1])]
    fits.clear()
    profile(best, warm)
    step = round(_COARSE_S / tick) // 2
    while step >= 1:
        for candidate in (best - step, best + step):
            if lowest <= candidate <= highest:
                profile(candidate, fits[best][1])
        best = min(fits, key=lambda k: fits[k][0])
        step //= 2
    # The search compares every SEARCH_STRIDE-th tick; the estimate and its errors are of
    # every tick, refined from there (its innovations are white: the stride's keep the
    # optimum, with errors √stride as wide). Its neighbours by a tick give the delay's
    # curvature, and are the best if the full data say so.
    searched = fits.copy()
    fits.clear()
    profile(best, searched[best][1], stride=1)
    while True:
        for candidate in (best - 1, best + 1):
            if lowest <= candidate <= highest:
                profile(candidate, fits[best][1], stride=1)
        if min(fits, key=lambda k: fits[k][0]) == best:
            break
        best = min(fits, key=lambda k: fits[k][0])
    cost, theta, result = fits[best]
    jacobian = result.jac  # type: ignore[attr-defined]
    r = result.fun  # type: ignore[attr-defined]
    names = tuple(f"{p[0]}.{j}" for p in JOINT_PARAMETERS for j in joints) + (FATIGUE[0],)
    resolution = np.concatenate([np.full(n, p[4]) for p in JOINT_PARAMETERS] + [[FATIGUE[4]]])
    tau = max(correlation_time(r[k::n]) for k in range(n))  # ~1: the innovations are white
    u = uncertainty(np.asarray(jacobian), r, theta, names + ("noise_ar1",),
                    np.append(resolution, 1.0), tau)
    # the delay's error from the profile's curvature: Σr² / σ² rises by 1 per (error)²
    sigma2 = u.residual_std**2 * tau
    left, right = fits.get(best - 1, fits[best])[0], fits.get(best + 1, fits[best])[0]
    curvature = (left - 2 * cost + right) / tick**2
    delay_se = float(np.sqrt(2 * sigma2 / curvature)) if curvature > 0 else np.inf
    fitted = _model(theta, n, best * tick, sign)
    estimates = []
    for i, name in enumerate(names):
        base, _, joint = name.partition(".")
        spec = next(p for p in (*JOINT_PARAMETERS, FATIGUE) if p[0] == base)
        note = u.reasons[i]
        identifiable = bool(u.identifiable[i])
        if base.startswith("max_torque"):
            k = joints.index(joint)
            side = torque[:, k] if base.endswith("positive") else -torque[:, k]
            # a strength is what the patient held at it, not a peak the model clips: a
            # fit can trade a few clipped ticks against its other parameters
            held = _ticks_at_strength(fitted, recordings, base, k)
            if identifiable and held * tick < MIN_AT_STRENGTH_S:
                identifiable = False
                note = f"the fit clips only {held * tick * 1e3:.0f} ms at it"
            if not identifiable:
                note = (f"not reached in these sessions ({note}); it is at least "
                        f"{max(float(side.max()), 0.0):.1f} N·m")
        if base == "passive_damping" and not note:
            note = DAMPING_CAUTION
        if base == FATIGUE[0] and identifiable and theta[i] < 0:
            note = GROWING
        estimates.append(Estimate(base, joint or None, float(theta[i]),
                                  float(u.standard_error[i]), spec[1], identifiable, note))
    gains = {e.joint: e for e in estimates if e.name == "reflex_gain"}
    estimates = [dataclasses.replace(e, identifiable=False, note="no stretch reflex is "
                                     "determined in these sessions")
                 if e.name == "reflex_threshold" and not gains[e.joint].identifiable else e
                 for e in estimates]
    delay = fitted.reaction_delay
    delay_ok = bool(np.isfinite(delay_se) and delay_se <= 0.25 * delay)
    estimates.append(Estimate("reaction_delay", None, delay, delay_se, "s", delay_ok,
                              "" if delay_ok else "the fit is as good over a wide range "
                              "of delays"))
    error = np.concatenate([misfit(fitted, r).ravel() for r in recordings])
    return WearerFit(estimates=tuple(estimates), model=fitted,
                     residual_std=float(error.std()),
                     explained=float(1 - error.var() / max(float(measured.var()), 1e-300)),
                     samples=len(measured))
