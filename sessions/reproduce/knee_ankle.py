"""Seed 000 (knee–ankle SEA exoskeleton): Fig. 8, eq. 23–24, the k_g trade-off, Fig. 9.

What is reproduced, and how:

(a) **Flexion–extension (Fig. 8).** Both joints follow a sinusoid between 0.785 and
    1.57 rad, in phase (a squat), starting standing. As in the paper the desired
    sinusoid passes through the human mass–spring–damper model (eq. 33,
    :class:`~sessions.simulated_patient.HumanMSD`) and its output is the
    exoskeleton's reference. The frequency is not printed: ω = 0.30/0.3925 rad/s
    makes the shank's peak rate the paper's 0.30 rad/s. The runs are the knee–ankle's
    virtual device (the full rigid-body plant, its C firmware with the paper's gains
    502/495, 41/38), the reference sent once per state batch; the paper's own reduced
    model (eq. 16–17 with law 35) is run on the same reference for comparison.
    *Tracking* is law 35 itself, PD + g(θ), however the person and the device share g:
    the firmware's POSITION with a passive wearer and an unsaturated actuator (limits
    10 kN, the paper's simulation).
    *Saturation, honestly.* The actuators saturate at 45 N (ankle, lever 0.0384 m:
    1.73 N·m) and 60 N (knee, lever l2/2: 11.7 N·m), far below the leg's gravity torque
    at a deep squat (≈ 9.5 and 79 N·m). With the real actuator the device runs ASSIST,
    PD + k_g g(θ) (k_g = 0.5), and the simulated wearer (healthy, noise off) follows
    the reference: besides eq. 23–24's share (1 − k_g) g(θ) they carry whatever the
    saturated actuator cannot deliver, with their own delayed feedback. The same run
    with an unsaturated actuator gives the forces the exercise asks for.
(b) **The human's rest torque** (1 − k_g) g(θ): on the knee–ankle's virtual-device FMU
    (plant, C firmware, simulated wearer with its noise off) the wearer holds a shallow
    squat (θ1 = θ2 = 1.4 rad) against the device; it finds its own share through its
    integral action, and we compare that share with eq. 23–24.
(c) **Effort against k_g** from 0 to 0.9 at the same posture: it falls as (1 − k_g) g
    until the actuator saturates, then stays at g − l·F_max.
(d) **Saturation (Fig. 9)**: the actuator forces during the real-device exercise.

Full SEA and its quasi-steady reduction (eq. 30, FMU parameter ``sea_quasi_steady``)
are compared where the difference could show: tracking and the force at rest.
Angles are the paper's θ1 (shank) and θ2 (thigh) in rad; torques are the ankle
torque and the knee extension torque in N·m; forces in N; time in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from fmus.knee_ankle import (
    KIND,
    PD_GAINS,
    KneeAnkleParameters,
    default_parameters,
    gravity_closed_form,
)
from fmus.virtual_device import BATCH
from sessions.device_interface import ControlMode
from sessions.reproduce.report import Row, make_row, new_figure, save_figure
from sessions.simulated.virtual import VirtualDevice
from sessions.simulated_patient import HumanMSD, PatientProfile

DEVICE = KIND
DT = 1e-3  # s, control and communication step
RANGE = (0.785, 1.57)  # rad, the paper's exercise range for θ1 and θ2
AMPLITUDE = (RANGE[1] - RANGE[0]) / 2
MIDDLE = (RANGE[1] + RANGE[0]) / 2
PAPER_PEAK_RATE = (0.30, 0.61)  # rad/s, q̇1 and q̇2 printed in section 4
PAPER_PEAK_ACCELERATION = (0.30, 0.60)  # rad/s²
OMEGA = PAPER_PEAK_RATE[0] / AMPLITUDE  # rad/s; the paper does not print its frequency
PERIOD = 2 * math.pi / OMEGA
EXERCISE_GAIN = 0.5  # k_g of the exercise runs (the tracking does not depend on it)
UNSATURATED_FORCE = 1e4  # N, the FMU's largest force limit: never reached here
REST_POSTURE = (1.4, 1.4)  # rad; a shallow squat where the knee saturates only above k_g 0.6
SWEEP_GAINS = tuple(round(0.1 * i, 1) for i in range(10))
REST_DURATION = 12.0  # s; the patient's integral settles with τ ≈ 2 s
REST_WINDOW = 0.5  # s, averaged at the end
SEA_LOADING = 0.1  # s from the start left out of the peak accelerations
REST_TOLERANCE = 0.02  # relative, human rest torque against eq. 23–24
TRACKING_TOLERANCE = 0.10  # relative, our RMS error against the paper's reduced model
JOINTS = ("ankle", "knee")


def desired_motion(t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """The desired sinusoid θ_d(t) and its rate for both joints (rad, rad/s), from 1.57."""
    t = np.asarray(t, float)
    theta = MIDDLE + AMPLITUDE * np.cos(OMEGA * t)
    rate = -AMPLITUDE * OMEGA * np.sin(OMEGA * t)
    return np.stack([theta, theta], -1), np.stack([rate, rate], -1)


def exercise_parameters(saturated: bool, quasi_steady: bool) -> KneeAnkleParameters:
    """Seed defaults starting standing at the top of the range, with the real or an
    unsaturated actuator and the full or quasi-steady SEA."""
    p = default_parameters()
    limits = ((p.ankle_force_limit, p.knee_force_limit) if saturated
              else (UNSATURATED_FORCE, UNSATURATED_FORCE))
    return replace(p, ankle_force_limit=limits[0], knee_force_limit=limits[1],
                   sea_quasi_steady=1.0 if quasi_steady else 0.0,
                   ankle_angle_start=RANGE[1], knee_angle_start=RANGE[1])


def levers(p: KneeAnkleParameters) -> np.ndarray:
    return np.array([p.ankle_lever, p.knee_lever])


def force_limits(p: KneeAnkleParameters) -> np.ndarray:
    return np.array([p.ankle_force_limit, p.knee_force_limit])


def torque_capacity(p: KneeAnkleParameters) -> np.ndarray:
    """Largest joint torque the saturated actuators hold at rest, l·F_max (N·m)."""
    return levers(p) * force_limits(p)


@dataclass(frozen=True)
class ExerciseRun:
    """One flexion–extension on the virtual device; rows are control ticks, the state at
    their end (t = (k + 1)·DT), columns ankle, knee.

    ``rate`` and ``acceleration`` are the ankle's and the knee *flexion*'s (the paper's
    q̇1, q̇2; the acceleration by differences of the rate); ``motor_force`` is the
    firmware's command after its cap (N), held over the tick; ``actuator_force`` the
    spring's, ``device_torque`` the SEA's on the joint; ``human_torque`` the simulated
    wearer's (zero when passive)."""

    t: np.ndarray
    desired: np.ndarray
    reference: np.ndarray
    angle: np.ndarray
    rate: np.ndarray
    acceleration: np.ndarray
    gravity: np.ndarray
    human_torque: np.ndarray
    motor_force: np.ndarray
    actuator_force: np.ndarray
    device_torque: np.ndarray

    @property
    def tracking_error(self) -> np.ndarray:
        return self.reference - self.angle

    def rms_error(self) -> np.ndarray:
        return np.sqrt(np.mean(self.tracking_error**2, axis=0))


def human_reference(n: int) -> tuple[np.ndarray, np.ndarray]:
    """θ_d: the desired sinusoid through the paper's human model (eq. 33), at t = k·DT,
    and its rate (rad, rad/s)."""
    human_model = HumanMSD(dt=DT)
    human_model.reset(np.array([RANGE[1], RANGE[1]]))
    desired, desired_rate = desired_motion(np.arange(n) * DT)
    reference = np.array([human_model.step(desired[k], desired_rate[k]) for k in range(n)])
    return reference, np.gradient(reference, DT, axis=0)


def flexion_extension(saturated: bool, quasi_steady: bool = False, *, wearer: bool = False,
                      assist_gain: float = EXERCISE_GAIN, periods: float = 1.0) -> ExerciseRun:
    """Fig. 8 on the virtual device (plant, C firmware), the reference θ_d sent once per
    state batch. Without ``wearer``: law 35 itself, the firmware's PD + g(θ) (POSITION),
    a passive wearer; this is the paper's closed loop, whatever share of g the person
    takes. With ``wearer``: ASSIST, PD + k_g g(θ), and the simulated wearer (healthy,
    noise off) following θ_d, who carries the rest of g and what a saturated actuator
    cannot deliver."""
    p = exercise_parameters(saturated, quasi_steady)
    n = int(round(periods * PERIOD / DT)) // BATCH * BATCH
    reference, reference_rate = human_reference(n + 1)
    profile = PatientProfile(noise_torque=0.0) if wearer else None
    dev = VirtualDevice(DEVICE, p, profile)
    at = {name: dev.channels.index(name) for name in dev.channels}
    try:
        if wearer:
            for j in range(len(JOINTS)):
                dev.set_assist_gain(j, assist_gain)
        else:
            dev.set_mode(ControlMode.POSITION)
        dev.start()
        batches = []
        for k in range(0, n, BATCH):
            dev.set_setpoint(reference[k], reference_rate[k])
            dev.set_patient_cue(reference[k], reference_rate[k], np.zeros(2), 0)
            batches.append(dev.step_batch())
    finally:
        dev.close()
    rows = np.concatenate(batches)

    def field(name: str) -> np.ndarray:
        return np.column_stack([rows[:, at[f"{j}_{name}"]] for j in JOINTS])

    angle, velocity = field("angle"), field("velocity")
    rate = np.column_stack([velocity[:, 0], -velocity[:, 0] - velocity[:, 1]])
    t = rows[:, at["t"]]
    gravity = np.array([gravity_closed_form(p, *theta) for theta in angle])
    actuator = np.column_stack([rows[:, at[f"{j}_actuator_force"]] for j in JOINTS])
    return ExerciseRun(t, desired_motion(t)[0], reference[1:], angle, rate,
                       np.gradient(rate, DT, axis=0), gravity, field("human_torque"),
                       field("motor_command"), actuator, field("device_torque"))


def paper_inertia(p: KneeAnkleParameters, theta1: float, theta2: float) -> tuple[float, float]:
    """J1, J2 of eq. 17 (kg·m²), as printed: rods, and no term for the load M."""
    m1, m2, l1, l2 = p.shank_mass, p.thigh_mass, p.shank_length, p.thigh_length
    coupling = math.sin(theta1) * math.sin(theta2) - math.cos(theta1) * math.cos(theta2)
    j1 = m1 * l1**2 / 3 + m2 * (l2**2 / 3 + l1**2) + m2 * l1 * l2 * coupling
    return j1, m2 * l2**2 / 3


def paper_reduced_model(reference: np.ndarray, p: KneeAnkleParameters | None = None,
                        dt: float = DT) -> np.ndarray:
    """θ(t) (rad) of the paper's reduced model J θ̈ + G = τ (eq. 16–17) under law 35,
    τ = kp(θ_d − θ) − kd θ̇ + g(θ): gravity cancels and J θ̈ = kp e − kd θ̇ remains.
    RK4 with the reference held over each step; starts at rest on the reference."""
    p = p or default_parameters()
    kp, kd = PD_GAINS
    n = reference.shape[0]
    angle = np.zeros((n, 2))
    x = [float(reference[0, 0]), float(reference[0, 1]), 0.0, 0.0]

    def rates(s: list[float], r: tuple[float, float]) -> list[float]:
        j = paper_inertia(p, s[0], s[1])
        return [s[2], s[3], (kp[0] * (r[0] - s[0]) - kd[0] * s[2]) / j[0],
                (kp[1] * (r[1] - s[1]) - kd[1] * s[3]) / j[1]]

    for k in range(n):
        angle[k] = x[0], x[1]
        r = (float(reference[k, 0]), float(reference[k, 1]))
        k1 = rates(x, r)
        k2 = rates([a + dt / 2 * b for a, b in zip(x, k1, strict=True)], r)
        k3 = rates([a + dt / 2 * b for a, b in zip(x, k2, strict=True)], r)
        k4 = rates([a + dt * b for a, b in zip(x, k3, strict=True)], r)
        x = [a + dt / 6 * (b + 2 * c + 2 * d + e)
             for a, b, c, d, e in zip(x, k1, k2, k3, k4, strict=True)]
    return angle


# ---------------------------------------------------------------- (b), (c): holding still


@dataclass(frozen=True)
class RestResult:
    """A simulated patient holding ``posture`` against the device with gain ``assist_gain``;
    torques (N·m) averaged over the last REST_WINDOW s, ankle and knee."""

    assist_gain: float
    gravity: np.ndarray
    human: np.ndarray
    device: np.ndarray
    angle_error: np.ndarray  # rad, posture − θ at the end
    capacity: np.ndarray  # l·F_max

    @property
    def saturated(self) -> np.ndarray:
        return self.assist_gain * self.gravity > self.capacity

    @property
    def expected_human(self) -> np.ndarray:
        """Eq. 23–24 with the actuator's share capped at its saturation: g − min(k_g g, l F)."""
        return self.gravity - np.minimum(self.assist_gain * self.gravity, self.capacity)


def hold_at_rest(assist_gain: float, posture: tuple[float, float] = REST_POSTURE,
                 quasi_steady: bool = False, duration: float = REST_DURATION) -> RestResult:
    """The knee–ankle's virtual device (its C firmware's PD + k_g g(θ), its simulated
    wearer) holds ``posture``; the wearer (seed-0 profile, healthy strength, noise off)
    holds it too and learns its share."""
    p = replace(default_parameters(), ankle_angle_start=posture[0],
                knee_angle_start=posture[1], sea_quasi_steady=1.0 if quasi_steady else 0.0)
    target = np.array(posture, float)
    dev = VirtualDevice(DEVICE, p, PatientProfile(noise_torque=0.0))
    human_at = [dev.channels.index(f"{j}_human_torque") for j in JOINTS]
    device_at = [dev.channels.index(f"{j}_device_torque") for j in JOINTS]
    angle_at = [dev.channels.index(f"{j}_angle") for j in JOINTS]
    try:
        for j in range(len(JOINTS)):
            dev.set_assist_gain(j, assist_gain)
        dev.set_patient_cue(target, np.zeros(2), np.zeros(2), 0)
        dev.start()
        rows = []
        for _ in range(round(duration / (BATCH * DT))):
            dev.set_setpoint(target, np.zeros(2))  # the session speaking, every batch
            rows.append(dev.step_batch())
    finally:
        dev.close()
    last = np.concatenate(rows)[-round(REST_WINDOW / DT):]
    return RestResult(assist_gain, gravity_closed_form(p, *posture),
                      last[:, human_at].mean(axis=0), last[:, device_at].mean(axis=0),
                      target - last[-1, angle_at], torque_capacity(p))


# ---------------------------------------------------------------- rows and figures


def _tracking_rows(full: ExerciseRun, quasi: ExerciseRun, paper_angle: np.ndarray) -> list[Row]:
    rows = []
    paper_rms = np.sqrt(np.mean((full.reference - paper_angle) ** 2, axis=0))
    ours, ours_quasi = full.rms_error(), quasi.rms_error()
    lag = PD_GAINS[1][0] / PD_GAINS[0][0]
    for i, name in enumerate(("θ1 (ankle)", "θ2 (thigh)")):
        rows.append(make_row(
            DEVICE, f"Fig. 8 RMS tracking error {name}, unsaturated", paper_rms[i], ours[i],
            "rad", tolerance=TRACKING_TOLERANCE,
            note="the paper prints no number (Fig. 8 shows θ on θ_d); 'paper' is its reduced "
                 "model (eq. 16-17, law 35) run here on the same reference. In both the "
                 f"error is mostly the PD's velocity lag kd/kp·θ̇ ≈ {lag:.3f} s × θ̇; the "
                 "inertias differ (eq. 17 leaves out the load M and the coupling) but, as "
                 "the paper argues from its Fig. 6, inertial torques are small this slow"))
    for i, name in enumerate(("θ1 (ankle)", "θ2 (thigh)")):
        rows.append(make_row(
            DEVICE, f"RMS tracking error {name}: full SEA vs quasi-steady (eq. 30)",
            ours_quasi[i], ours[i], "rad", tolerance=0.01,
            note="'paper' = the quasi-steady SEA of eq. 30; the spring mode (≈ 370 rad/s, "
                 "ε = 7.4e-6 s²) is far above the PD's bandwidth"))
    return rows


def _peak_rows(run: ExerciseRun) -> list[Row]:
    rate = np.abs(run.rate).max(axis=0)
    accel = np.abs(run.acceleration[run.t > SEA_LOADING]).max(axis=0)
    which = ("q̇1 (ankle)", "q̇2 (knee flexion)")
    return [
        make_row(DEVICE, f"peak {which[0]}", PAPER_PEAK_RATE[0], rate[0], "rad/s",
                 tolerance=0.05,
                 note="matched by choice: the paper prints no frequency; ω = 0.30/0.3925 rad/s"),
        make_row(DEVICE, f"peak {which[1]}", PAPER_PEAK_RATE[1], rate[1], "rad/s",
                 tolerance=0.05,
                 note="follows from θ1, θ2 moving in phase: q2 = π − θ1 − θ2 moves twice as far"),
        make_row(DEVICE, "peak q̈1 (ankle)", PAPER_PEAK_ACCELERATION[0], accel[0], "rad/s2",
                 note=f"after the first {SEA_LOADING} s, while the SEA springs, unloaded at "
                      "the start, take the leg's weight (a ring of ≈ 0.35 rad/s²); a sinusoid "
                      "over 0.785-1.57 rad with a 0.30 rad/s peak rate has a 0.23 rad/s² peak; "
                      "the printed q̈/q̇ = 1 s⁻¹ means ω ≈ 1 rad/s, and all four "
                      "printed peaks fit A = 0.30 rad, ω = 1 rad/s, a sinusoid over only "
                      "0.97-1.57 rad (0.785-1.57 is the range of motion, perhaps not the "
                      "sinusoid's)"),
        make_row(DEVICE, "peak q̈2 (knee flexion)", PAPER_PEAK_ACCELERATION[1], accel[1],
                 "rad/s2", note="as for q̈1 (twice the ankle's, in phase)"),
    ]


def _saturation_rows(real: ExerciseRun, assisted: ExerciseRun, real_quasi: ExerciseRun,
                     p: KneeAnkleParameters) -> list[Row]:
    rows = []
    limits, capacity = force_limits(p), torque_capacity(p)
    demand = np.abs(assisted.motor_force).max(axis=0)
    for i, joint in enumerate(JOINTS):
        spring = np.abs(real.actuator_force[:, i]).max()
        quasi = np.abs(real_quasi.actuator_force[:, i]).max()
        rows.append(make_row(
            DEVICE, f"Fig. 9 {joint} actuator force at saturation (spring f_a, full SEA)",
            limits[i], spring, "N", tolerance=0.01,
            note=f"the limit is our parameter, set from Fig. 9; the exercise asks for up to "
                 f"{demand[i]:.0f} N, the motor force stops at {limits[i]:.0f} N and the "
                 f"lightly damped spring rings {100 * (spring / limits[i] - 1):.2f} % above "
                 f"it (quasi-steady: {quasi:.2f} N = f_m m_l/(m_l + m_m))"))
    for i, joint in enumerate(JOINTS):
        paper = (1 - EXERCISE_GAIN) * np.abs(real.gravity[:, i]).max()
        ours = np.abs(real.human_torque[:, i]).max()
        rows.append(make_row(
            DEVICE, f"{joint}: peak human torque in the exercise, real actuator "
                    f"(k_g = {EXERCISE_GAIN})", paper, ours, "N.m",
            note=f"'paper' = eq. 23-24's (1 − k_g)·max g(θ), true without saturation; the "
                 f"{limits[i]:.0f} N actuator holds at most {capacity[i]:.2f} N·m, so the "
                 "person carries the rest of g(θ) (and of the PD torque) at the deep squat"))
    saturated = np.abs(real.motor_force) >= limits
    for i, joint in enumerate(JOINTS):
        share = real.device_torque[:, i].sum() / real.gravity[:, i].sum()
        pushing = 100 * np.mean(real.motor_force[:, i] > 0)
        rows.append(make_row(
            DEVICE, f"{joint}: share of g(θ) the real device carries over the cycle",
            EXERCISE_GAIN, share, "1",
            note=f"'paper' = k_g; the actuator is saturated {100 * saturated[:, i].mean():.0f} "
                 f"% of the cycle, so it carries at most l·F_max / g(θ), and its PD term "
                 f"opposes the wearer whenever their own feedback on the same reference "
                 f"leads it: it pushes with g only {pushing:.0f} % of the time"))
    return rows


def _rest_rows(sweep: list[RestResult], quasi: RestResult, full: RestResult) -> list[Row]:
    rows = []
    for r in sweep:
        for i, joint in enumerate(JOINTS):
            k, g = r.assist_gain, r.gravity[i]
            if r.saturated[i]:
                note = (f"actuator saturated: it holds l·F_max = {r.capacity[i]:.3f} N·m < "
                        f"k_g g = {k * g:.3f}; 'paper' = g − l·F_max, eq. 23-24's "
                        f"(1 − k_g) g = {(1 - k) * g:.3f} would need more force")
            else:
                note = "eq. 23-24, (1 − k_g) g(θ); found by the patient's own integral action"
            rows.append(make_row(
                DEVICE, f"{joint}: human torque at rest, k_g = {k:.1f}", r.expected_human[i],
                r.human[i], "N.m", tolerance=REST_TOLERANCE, note=note))
    for i, joint in enumerate(JOINTS):
        rows.append(make_row(
            DEVICE, f"{joint}: device torque at rest, k_g = {full.assist_gain}, full SEA vs "
                    "quasi-steady", quasi.device[i], full.device[i], "N.m", tolerance=1e-3,
            note="'paper' = quasi-steady SEA (eq. 30), for which the controller's factor "
                 "(m_m + m_l)/m_l is exact; the full SEA's spring holds f_m itself at rest, "
                 "m_m/m_l more (3.7e-4 ankle, 1.8e-4 knee)"))
    return rows


def _figure_tracking(full: ExerciseRun, real: ExerciseRun, paper_angle: np.ndarray,
                     out_dir: Path) -> Path:
    fig, axes = new_figure(2, 2, title="Seed 000, Fig. 8: flexion–extension, desired and "
                           "measured joint angles", size=(11, 6.5))
    for i, name in enumerate(("ankle θ1", "thigh θ2")):
        ax = axes[i]
        ax.plot(full.t, full.desired[:, i], ":", color="0.5", label="desired sinusoid")
        ax.plot(full.t, full.reference[:, i], label="θ_d (HumanMSD output)")
        ax.plot(full.t, full.angle[:, i], "--", label="θ, full plant")
        ax.plot(full.t, paper_angle[:, i], "-.", label="θ, paper's reduced model")
        ax.set(title=name, ylabel="rad")
        ax.legend(fontsize=7)
        err = axes[2 + i]
        err.plot(full.t, full.tracking_error[:, i], label="full plant, unsaturated")
        err.plot(real.t, real.tracking_error[:, i], "--", label="full plant, real actuator")
        err.plot(full.t, full.reference[:, i] - paper_angle[:, i], "-.",
                 label="paper's reduced model")
        err.set(xlabel="t (s)", ylabel="θ_d − θ (rad)")
        err.legend(fontsize=7)
    return save_figure(fig, out_dir, "knee_ankle_fig8_tracking.png")


def _figure_saturation(real: ExerciseRun, free: ExerciseRun, p: KneeAnkleParameters,
                       out_dir: Path) -> Path:
    fig, axes = new_figure(2, 2, title="Seed 000, Fig. 9: actuator force saturation and the "
                           f"human's torque (k_g = {EXERCISE_GAIN})", size=(11, 6.5))
    limits = force_limits(p)
    for i, joint in enumerate(JOINTS):
        ax = axes[i]
        ax.plot(free.t, free.motor_force[:, i], ":", label="f_m demanded")
        ax.plot(real.t, real.actuator_force[:, i], label="f_a, real actuator")
        ax.axhline(limits[i], color="r", lw=0.8, label=f"limit {limits[i]:.0f} N")
        ax.set(title=joint, ylabel="N")
        ax.legend(fontsize=7)
        hum = axes[2 + i]
        hum.plot(free.t, free.human_torque[:, i], label="human, unsaturated actuator")
        hum.plot(real.t, real.human_torque[:, i], label="human, real actuator")
        hum.plot(real.t, real.gravity[:, i], ":", color="0.4", label="g(θ)")
        hum.set(xlabel="t (s)", ylabel="N·m")
        hum.legend(fontsize=7)
    return save_figure(fig, out_dir, "knee_ankle_fig9_saturation.png")


def _figure_effort(sweep: list[RestResult], out_dir: Path) -> Path:
    fig, axes = new_figure(1, 2, title="Seed 000, eq. 23–24: the human's torque at rest "
                           f"against k_g (θ1 = θ2 = {REST_POSTURE[0]} rad)", size=(11, 4.5))
    gains = np.array([r.assist_gain for r in sweep])
    fine = np.linspace(0.0, gains.max(), 100)
    for i, joint in enumerate(JOINTS):
        ax = axes[i]
        g, cap = sweep[0].gravity[i], sweep[0].capacity[i]
        ax.plot(fine, (1 - fine) * g, ":", label="(1 − k_g) g, eq. 23–24")
        ax.plot(fine, g - np.minimum(fine * g, cap), "-", lw=0.8,
                label="with the actuator's saturation")
        ax.plot(gains, [r.human[i] for r in sweep], "o", label="simulated patient")
        ax.plot(gains, [r.device[i] for r in sweep], "s", mfc="none", label="device")
        ax.set(title=joint, xlabel="k_g", ylabel="torque at rest (N·m)")
        ax.legend(fontsize=7)
    return save_figure(fig, out_dir, "knee_ankle_effort_vs_kg.png")


def reproduce(out_dir: Path) -> list[Row]:
    """Every seed-000 reproduction; figures go to ``out_dir``."""
    free = flexion_extension(saturated=False)
    assisted = flexion_extension(saturated=False, wearer=True)
    free_quasi = flexion_extension(saturated=False, quasi_steady=True)
    real = flexion_extension(saturated=True, wearer=True)
    real_quasi = flexion_extension(saturated=True, quasi_steady=True, wearer=True)
    paper_angle = paper_reduced_model(free.reference)
    sweep = [hold_at_rest(k) for k in SWEEP_GAINS]
    compare_gain = 0.3
    full_rest = next(r for r in sweep if r.assist_gain == compare_gain)
    quasi_rest = hold_at_rest(compare_gain, quasi_steady=True)
    p = exercise_parameters(saturated=True, quasi_steady=False)
    rows = (_peak_rows(free) + _tracking_rows(free, free_quasi, paper_angle)
            + _saturation_rows(real, assisted, real_quasi, p)
            + _rest_rows(sweep, quasi_rest, full_rest))
    _figure_tracking(free, real, paper_angle, out_dir)
    _figure_saturation(real, assisted, p, out_dir)
    _figure_effort(sweep, out_dir)
    return rows
