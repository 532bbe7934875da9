"""The simulated wearer's law, run open loop on a recording: the C of
fmus/c/firmware/wearer.c through the replay library fmus/c/identification/wearer_replay.c
(built with the FMUs), for one candidate parameter set at a time."""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np

from fmus.build import library_path
from sessions.identification.recording import WearerRecording
from sessions.simulated_patient import INTRINSIC_SHARE, MuscleGains

# the flat parameter layout of wearer_replay.c: per-joint blocks, then scalars
PER_JOINT = ("kp", "kd", "ki", "capacity_positive", "capacity_negative", "passive_stiffness",
             "passive_neutral", "passive_damping", "stretch_sign", "reflex_catch_angle",
             "reflex_threshold_velocity", "reflex_gain")
SCALARS = ("reaction_delay", "reflex_delay", "intrinsic_share", "fatigue_per_repetition",
           "max_shortening_velocity", "hill_curvature", "dt")

_double_p = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
_int_p = np.ctypeslib.ndpointer(np.int32, flags="C_CONTIGUOUS")
_library: ctypes.CDLL | None = None


def _replay() -> ctypes._CFuncPtr:
    global _library
    if _library is None:
        library = ctypes.CDLL(str(library_path("wearer_replay")))
        per_joint, scalars = ctypes.c_int(), ctypes.c_int()
        library.wearer_replay_layout(ctypes.byref(per_joint), ctypes.byref(scalars))
        if (per_joint.value, scalars.value) != (len(PER_JOINT), len(SCALARS)):
            raise RuntimeError("the wearer replay library's parameter layout is not this "
                               "module's; rebuild it with `exotwin fmus build`")
        library.wearer_replay.restype = ctypes.c_char_p
        library.wearer_replay.argtypes = [_double_p, ctypes.c_int, ctypes.c_long] + \
            [_double_p] * 7 + [_int_p, _double_p]
        _library = library
    return _library.wearer_replay


@dataclass(frozen=True)
class WearerModel:
    """A wearer's parameters as the fit sees them: per joint arrays (N·m, N·m/rad,
    N·m·s/rad, rad, rad/s), the rest scalars (s, fraction per repetition)."""

    capacity_positive: np.ndarray
    capacity_negative: np.ndarray
    passive_stiffness: np.ndarray
    passive_damping: np.ndarray
    stretch_sign: np.ndarray
    reflex_threshold_velocity: np.ndarray
    reflex_gain: np.ndarray
    reaction_delay: float
    fatigue_per_repetition: float
    passive_neutral: np.ndarray | None = None
    reflex_catch_angle: np.ndarray | None = None
    reflex_delay: float = 0.03
    max_shortening_velocity: float = 0.0
    hill_curvature: float = 0.25


def misfit(model: WearerModel, recording: WearerRecording) -> np.ndarray:
    """What the model's wearer torque misses of the recorded one (N·m, ticks × joints)."""
    return wearer_torque(model, recording) - recording.human_torque


def wearer_torque(model: WearerModel, recording: WearerRecording) -> np.ndarray:
    """The torque (N·m, ticks × joints) the model's wearer would have put in the recorded
    session, without motor noise. Their neuromuscular gains follow from their delay and
    the limb's inertia, as the simulated patient's do (MuscleGains.for_limb)."""
    n = len(recording.joints)
    gains = MuscleGains.for_limb(recording.inertia, model.reaction_delay)
    zero = np.zeros(n)
    per_joint = {"kp": gains.kp, "kd": gains.kd, "ki": gains.ki,
                 "passive_neutral": zero if model.passive_neutral is None
                 else model.passive_neutral,
                 "reflex_catch_angle": zero if model.reflex_catch_angle is None
                 else model.reflex_catch_angle}
    scalars = {"intrinsic_share": INTRINSIC_SHARE, "dt": recording.dt}
    flat = np.concatenate(
        [np.broadcast_to(np.asarray(per_joint[k] if k in per_joint else getattr(model, k),
                                    float), (n,)) for k in PER_JOINT]
        + [np.array([scalars[k] if k in scalars else getattr(model, k) for k in SCALARS],
                    float)])
    out = np.empty_like(recording.angle)
    problem = _replay()(np.ascontiguousarray(flat), n, len(out), recording.angle,
                        recording.velocity, recording.target, recording.target_velocity,
                        recording.static_torque, recording.push, recording.repetitions,
                        recording.relaxed, out)
    if problem:
        raise ValueError(problem.decode())
    return out
