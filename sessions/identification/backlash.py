"""The dead band (backlash) of a drive coupled to its joint through one, from the torque
it recorded at each reversal.

A motor of inertia J driven by the command τ_c moves the joint through a coupling that
passes nothing inside the dead band b and K·e + D·ė beyond it (e: how far past its edge).
Every sample records the command held over the period and the torque τ_d the coupling
delivered at its end, so the motor's acceleration (τ_c − τ_d)/J is known throughout, and
the slip σ = θ_motor − q between motor and joint follows by integrating it less the
joint's measured motion. Where τ_d changes sign the motor crosses the dead band from one
edge to the other: engaged at the last sample before (σ = s·b/2 + e, with e and ė from
τ_d = K·e + D·ė, the coupling's elastic give) and again at the first after (σ = −s·b/2 +
e). Each reversal thus measures b = s·(e_after − e_before − Δσ) without any fitting; the
estimate is their mean. A drive that delivers exactly its command (coupled rigidly, as the
plant is without backlash) reverses within a period, with no dead band to cross: its
estimate is nil and it is reported as not detected, as is one within its error of zero.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fmus.devices import device as device_spec
from sessions.identification.recording import WearerRecording
from sessions.identification.wearer_fit import Estimate

RESOLUTION_RAD = 0.002  # a dead band below this (0.11°) is not told from none
LONGEST_CROSSING_S = 0.5  # a reversal that takes longer is a drive left idle, not judged
DETECTED_SE = 2.0  # an estimate this many standard errors above zero is a dead band
MIN_REVERSALS = 3
# Relative error of the method itself, beyond the reversals' scatter: the coupling's give
# and slip rate where it lets go are read from a torque sampled once a period, and the
# torque's course within the periods where it lets go and takes up again is not recorded
# (each reversal scatters by that; their mean still comes out within 1-3 % on the simulated
# plant at 5-50 mrad, tests/test_backlash.py).
METHOD_ERROR = 0.02


def _give(delivered: np.ndarray, stiffness: float, damping: float, dt: float
          ) -> tuple[np.ndarray, np.ndarray]:
    """The coupling's give e past its edge and its rate ė at every sample (rad, rad/s):
    while it delivers, τ_d = K·e + D·ė, a first-order lag of τ_d/K (time constant D/K)
    that starts from e = 0 at each engagement; nil where it delivers nothing."""
    give, rate = np.zeros_like(delivered), np.zeros_like(delivered)
    lag = damping / stiffness
    decay = float(np.exp(-dt / lag))
    ramp = lag / dt * (1.0 - decay)
    e, before = 0.0, 0.0
    for k in range(len(delivered)):
        now = delivered[k] / stiffness
        if now == 0.0:
            e = before = 0.0
            continue
        # the lag's exact step for τ_d linear over the period
        e = decay * e + now - decay * before - ramp * (now - before)
        before = now
        give[k], rate[k] = e, (delivered[k] - stiffness * e) / damping
    return give, rate


def reversal_estimates(recording: WearerRecording) -> np.ndarray:
    """Per reversal of the delivered torque, every joint, the dead band it shows (rad)."""
    spec = device_spec(recording.kind)
    assert spec.drive_coupling is not None
    stiffness, damping, inertia = spec.drive_coupling(recording.parameters)
    dt = recording.dt
    longest = round(LONGEST_CROSSING_S / dt)
    found = []
    for k in range(len(recording.joints)):
        delivered = recording.device_torque[:, k]
        command = recording.motor_command[:, k]
        q = recording.measured_angle[:, k]
        v = recording.measured_velocity[:, k]
        # A drive that delivers exactly its command is coupled rigidly (model.c without
        # backlash): its torque is held over the period and its reversals take no time.
        rigid = delivered == command
        give, give_rate = _give(np.where(rigid, 0.0, delivered), stiffness, damping, dt)
        between = 0.5 * (delivered[1:] + delivered[:-1])  # a coupling's, over each period
        engaged = np.flatnonzero(delivered != 0.0)
        sign = np.sign(delivered[engaged])
        for i in np.flatnonzero(sign[1:] != sign[:-1]):
            a, b = engaged[i], engaged[i + 1]
            if b - a > longest:
                continue
            if rigid[a] and rigid[b]:
                found.append(0.0)
                continue
            # the motor's speed over the crossing: its acceleration is constant within a
            # period where nothing is delivered, so the trapezoid is exact there
            motor_speed = v[a] + give_rate[a] + np.concatenate(
                [[0.0], np.cumsum((command[a + 1:b + 1] - between[a:b]) * dt / inertia)])
            motor_travel = float(np.sum(0.5 * (motor_speed[1:] + motor_speed[:-1])) * dt)
            slip_change = motor_travel - (q[b] - q[a])
            found.append(sign[i] * (give[b] - give[a] - slip_change))
    return np.asarray(found, float)


def detected(value: float, standard_error: float) -> bool:
    """Whether an estimate shows a dead band rather than none within its error."""
    return value >= max(DETECTED_SE * standard_error, RESOLUTION_RAD)


def fit_backlash(recordings: Sequence[WearerRecording]) -> list[Estimate]:
    """The drive's dead band (rad) from the sessions' reversals; nothing for a device
    whose drives have no dead band in their model. Its standard error combines the
    reversals' scatter over √n with the method's own error (METHOD_ERROR)."""
    spec = device_spec(recordings[0].kind)
    if spec.drive_coupling is None:
        return []
    found = np.concatenate([reversal_estimates(r) for r in recordings])
    n = len(found)
    if n < MIN_REVERSALS:
        return [Estimate("backlash", None, float(np.mean(found)) if n else 0.0, np.inf, "rad",
                         False, f"the drive torque reversed {n} times in these sessions; "
                         f"at least {MIN_REVERSALS} reversals measure the dead band")]
    value = float(np.mean(found))
    error = float(np.hypot(np.std(found, ddof=1) / np.sqrt(n), METHOD_ERROR * value))
    if not detected(value, error):
        below = max(value + DETECTED_SE * error, RESOLUTION_RAD)
        note = f"not detected over {n} reversals of the drive torque: below {below:.2g} rad"
    else:
        note = f"over {n} reversals of the drive torque"
    return [Estimate("backlash", None, value, error, "rad", True, note)]
