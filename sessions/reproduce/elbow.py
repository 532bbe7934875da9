"""Seed 002 (elbow assist exoskeleton): ARX identification, dead-beat gains, regulation.

- **Identification.** The ElbowAssist FMU is driven at h = 62.5 ms (zero-order hold:
  the plant's input is held over each step) by a PRBS armature voltage, and its motor
  speed is recorded with seeded Gaussian noise of 0.3 rad/s (about the quantisation
  of the paper's 96-slot encoder read at 62.5 ms, 2π/96/h/√12). Gravity is set to 0
  and the joint stops moved out of reach: the paper's model H(z) = b/(z + a) is
  voltage to speed with nothing else, and with gravity the static torque M L g cos θ
  of the drifting forearm would be an unmodelled input that biases â and b̂ (the
  forearm would also come to rest on its stop). A first-order ARX fit (eq. 1–5) on
  two PRBS periods must recover the paper's a, b; the rest of the record validates.
- **Gains.** L (Ackermann, P(z) = z²) and K (dead-beat observer) from the identified
  model and from the paper's a, b, R. J·N1/N2 = 1/750 kg·m², not printed, is the value
  our FMU and controllers use because it reproduces the printed L to four decimals.
- **Dead-beat regulation** of the accelerating torque on the discrete model (exact
  state, then the paper's torque-measured observer: the design's closed loop), and by
  the firmware on the virtual device without gravity.
- **Disturbance estimate.** The paper's observer of [x; v] from the torque cannot
  exist (v is unobservable from τ: G(z) has a zero at z = 1), so the speed is
  measured, as the firmware's regulator does. Two runs: the discrete model with a
  constant v (dead-beat, exact: the design's closed loop), and the elbow's virtual
  device with the firmware's dead-beat regulator at a 62.5 ms control period, gravity
  on, released at 45°: it holds the forearm where it stops and v̂ must equal the
  gravity voltage −M L g cos θ·R_a/(n K_t) there.
Voltages in V, motor speeds in rad/s, torques in N·m, angles in rad, time in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from fmus.elbow import (
    IDENTIFICATION_STEP,
    IDENTIFIED_A,
    IDENTIFIED_B,
    KIND,
    PAPER_R,
    ElbowParameters,
    default_parameters,
)
from sessions.controllers.elbow import (
    ELBOW_INERTIA_GEAR,
    ArxModel,
    ArxValidation,
    ElbowTorqueModel,
    deadbeat_observer_gain,
    deadbeat_state_feedback,
    identify_arx,
    prbs,
    regulator_closed_loop,
    torque_gain,
    validate_arx,
)
from sessions.plant import Plant
from sessions.reproduce.report import Row, make_row, new_figure, save_figure
from sessions.simulated.virtual import VirtualDevice

DEVICE = KIND
H = IDENTIFICATION_STEP  # s
PRBS_ORDER = 9  # period 511 samples (32 s)
PRBS_AMPLITUDE = 20.0  # V, within the 45 V limit
FIT_SAMPLES = 2 * (2**PRBS_ORDER - 1)
VALIDATION_SAMPLES = 600
NOISE = 0.3  # rad/s, standard deviation of the speed measurement noise
NOISE_SEED = 2
IDENTIFICATION_TOLERANCE = 1e-3  # relative, a and b
GAIN_DECIMALS = 5e-5  # abs: "to four decimals"
PAPER_L = (-26.3269, 2.1665)
PAPER_K = (0.6842, 0.0)
ZERO = 1e-9  # |τ| (N·m) or |v̂ − v| (V) counted as zero
RELEASE_ANGLE = math.radians(45.0)
REGULATION_SAMPLES = 48  # 3 s


@dataclass(frozen=True)
class IdentificationRecord:
    """PRBS voltage, the FMU's motor speed, and the same speed with measurement noise."""

    u: np.ndarray
    speed: np.ndarray
    measured: np.ndarray
    angle: np.ndarray


def identification_parameters() -> ElbowParameters:
    """No gravity, stops out of reach: the motor alone, as H(z) = b/(z + a) describes it."""
    return replace(default_parameters(), gravity=0.0, angle_min=-10.0, angle_max=10.0,
                   angle_start=0.0)


def identification_record(seed: int = NOISE_SEED) -> IdentificationRecord:
    """Drive the FMU with the PRBS at h (the plant holds each value over its step)."""
    n = FIT_SAMPLES + VALIDATION_SAMPLES
    u = prbs(n, order=PRBS_ORDER, amplitude=PRBS_AMPLITUDE)
    speed, angle = np.zeros(n), np.zeros(n)
    plant = Plant(DEVICE, identification_parameters(), ("armature_voltage",),
                  ("motor_speed", "elbow_angle"), step=H)
    try:
        out = plant.read()
        for k in range(n):
            speed[k], angle[k] = out[0], out[1]
            out = plant.step((u[k],))
    finally:
        plant.close()
    noise = NOISE * np.random.default_rng(seed).standard_normal(n)
    return IdentificationRecord(u, speed, speed + noise, angle)


def identify(record: IdentificationRecord) -> tuple[ArxModel, ArxValidation]:
    """First-order ARX on the first FIT_SAMPLES; validation on the rest."""
    f = FIT_SAMPLES
    model = identify_arx(record.u[:f], record.measured[:f], 1, 1, sample_time=H)
    return model, validate_arx(model, record.u[f:], record.measured[f:])


def torque_model(a: float, b: float, big_r: float | None = None) -> ElbowTorqueModel:
    """G(z) for these a, b; R = J·(N1/N2)·b/h unless given."""
    r = torque_gain(b, H, ELBOW_INERTIA_GEAR) if big_r is None else big_r
    return ElbowTorqueModel(a, r, b)


def samples_to_zero(values: np.ndarray, tol: float = ZERO) -> int:
    """First k from which |values[k:]| ≤ tol (len(values) if never)."""
    above = np.flatnonzero(np.abs(values) > tol)
    return 0 if above.size == 0 else int(above[-1] + 1)


def deadbeat_state_feedback_run(model: ElbowTorqueModel, x0: tuple[float, float] = (1.0, 0.0),
                                samples: int = 6) -> np.ndarray:
    """τ(k) of x(k+1) = (Φ − Γ L) x(k): exact state feedback u = −L x."""
    gain = deadbeat_state_feedback(model)
    x, tau = np.array(x0, float), np.zeros(samples)
    for k in range(samples):
        tau[k] = x[0]
        x = model.phi @ x + model.gamma * float(-gain @ x)
    return tau


def _closed_loop_run(loop: np.ndarray, z0: np.ndarray, samples: int) -> np.ndarray:
    """z(k), k = 0 … samples − 1, of z(k+1) = A z(k)."""
    z = np.zeros((samples, z0.size))
    z[0] = z0
    for k in range(1, samples):
        z[k] = loop @ z[k - 1]
    return z


def deadbeat_observer_run(model: ElbowTorqueModel, x0: tuple[float, float] = (1.0, 0.0),
                          samples: int = 8) -> np.ndarray:
    """τ(k) with the paper's dead-beat observer on the measured torque (no disturbance),
    from the design's closed loop (the firmware's law is tested against it)."""
    loop = regulator_closed_loop(model, measurement="torque", estimate_disturbance=False)
    z0 = np.zeros(loop.shape[0])
    z0[:2] = x0
    return _closed_loop_run(loop, z0, samples)[:, 0]


def disturbance_model_run(model: ElbowTorqueModel, v: float, samples: int = 8
                          ) -> tuple[np.ndarray, np.ndarray]:
    """v̂(k|k−1) and τ(k) on the discrete model with a constant input disturbance v,
    speed measured, regulator u = −L x̂ − v̂; starts at rest, released at k = 0."""
    loop = regulator_closed_loop(model, measurement="speed")
    z0 = np.zeros(loop.shape[0])
    z0[2] = v
    z = _closed_loop_run(loop, z0, samples)
    return z[:, 5], z[:, 0]


@dataclass(frozen=True)
class RegulationRun:
    """The dead-beat regulator on the FMU at h; per sample k: measured motor speed,
    accelerating torque J·(N1/N2)·(ω(k) − ω(k−1))/h, voltage, v̂(k|k−1), angle."""

    speed: np.ndarray
    torque: np.ndarray
    voltage: np.ndarray
    estimate: np.ndarray
    angle: np.ndarray
    gravity_voltage: np.ndarray  # the true disturbance at each sample's angle


def gravity_voltage(p: ElbowParameters, theta: np.ndarray | float) -> np.ndarray:
    """The armature voltage equivalent of gravity, −M L g cos θ·R_a/(n K_t) (V): the
    input disturbance v of eq. 10 (negative: it lowers the forearm)."""
    per_volt = p.gear_ratio * p.torque_constant / p.armature_resistance  # N·m/V at stall
    return -p.static_moment * np.cos(np.asarray(theta, float)) / per_volt


def regulation_run(gravity: bool, velocity_start: float = 0.0,
                   samples: int = REGULATION_SAMPLES) -> RegulationRun:
    """The elbow's virtual device with the firmware's dead-beat regulator (speed
    measured, the disturbance estimated and cancelled whole: k_g = 1) at 62.5 ms, one
    tick per sample, a passive wearer."""
    base = default_parameters()
    p = replace(base, gravity=base.gravity if gravity else 0.0, angle_start=RELEASE_ANGLE,
                velocity_start=velocity_start)
    dev = VirtualDevice(DEVICE, p, None, dt=H, options={"deadbeat": 1.0})
    rec = {k: np.zeros(samples) for k in ("speed", "voltage", "estimate", "angle")}
    speed_at = dev.channels.index("motor_speed")
    try:
        dev.set_assist_gain(0, 1.0)
        dev.start()
        speed, angle = dev.get("motor_speed", "elbow_angle")
        for k in range(samples):
            rec["speed"][k], rec["angle"][k] = speed, angle
            rec["estimate"][k] = dev.get("deadbeat_estimate")[2]
            dev.keep_alive()
            row = dev.tick()
            rec["voltage"][k] = row[dev.channels.index("elbow_motor_command")]
            speed, angle = row[speed_at], row[dev.channels.index("elbow_angle")]
    finally:
        dev.close()
    inertia_gear = p.load_inertia / p.gear_ratio
    torque = np.concatenate([[np.nan], inertia_gear * np.diff(rec["speed"]) / H])
    return RegulationRun(rec["speed"], torque, rec["voltage"], rec["estimate"], rec["angle"],
                         gravity_voltage(p, rec["angle"]))


def observability_rank_from_torque(model: ElbowTorqueModel) -> int:
    """Rank of [C; CΦ; CΦ²] of the paper's [x; v] observer with the torque measured."""
    phi, _, c = model.augmented("torque")
    rows = [c, c @ phi, c @ phi @ phi]
    return int(np.linalg.matrix_rank(np.array(rows)))


# ---------------------------------------------------------------- rows and figures


def _identification_rows(model: ArxModel, validation: ArxValidation) -> list[Row]:
    a, b = model.a[0], model.b[0]
    return [
        make_row(DEVICE, "identified a (FMU, PRBS, noise)", IDENTIFIED_A, a, "1",
                 tolerance=IDENTIFICATION_TOLERANCE,
                 note="the FMU's continuous constants are chosen so that its ZOH model is the "
                      "paper's; this recovers it through noise and least squares"),
        make_row(DEVICE, "identified b", IDENTIFIED_B, b, "(rad/s)/V",
                 tolerance=IDENTIFICATION_TOLERANCE),
        make_row(DEVICE, "validation fit on held-out data (simulated, not one-step)", None,
                 validation.fit_percent, "%", tolerance=95.0, check="min",
                 note=f"{VALIDATION_SAMPLES} samples not used for the fit; 100 % is perfect"),
        make_row(DEVICE, "R = J (N1/N2) b̂ / h", PAPER_R, torque_gain(b, H, ELBOW_INERTIA_GEAR),
                 "N.m/V", tolerance=IDENTIFICATION_TOLERANCE,
                 note="J·N1/N2 = 1/750 kg·m² (not printed; chosen so that L matches)"),
    ]


def _gain_rows(identified: ElbowTorqueModel) -> list[Row]:
    rows = []
    exact = torque_model(IDENTIFIED_A, IDENTIFIED_B)
    rounded = torque_model(IDENTIFIED_A, IDENTIFIED_B, PAPER_R)
    for name, model, tol, check, note in (
            ("from the identified a, b", identified, IDENTIFICATION_TOLERANCE, "rel",
             "sensitive: ∂L1/∂a ≈ 160, so â within 1e-4 moves L1 by 0.02"),
            ("from the paper's a, b (R = b/(750 h))", exact, GAIN_DECIMALS, "abs",
             "to four decimals")):
        gain = deadbeat_state_feedback(model)
        for i in range(2):
            rows.append(make_row(DEVICE, f"L{i + 1} {name}", PAPER_L[i], gain[i], "1",
                                 tolerance=tol, check=check,
                                 note=note if i == 0 or check == "abs" else "L2 = −a/(1 + a)"))
    rows.append(make_row(
        DEVICE, "L1 from the paper's printed R = 0.0563", PAPER_L[0],
        deadbeat_state_feedback(rounded)[0], "1",
        note="the printed L1 needs R = 0.056302…; R rounded to 0.0563 gives −26.3281 "
             "(L1 = −a²/(R(1 + a)) scales as 1/R)"))
    for name, model, tol, check in (("from the identified a", identified, 1e-3, "abs"),
                                    ("from the paper's a", exact, GAIN_DECIMALS, "abs")):
        gain = deadbeat_observer_gain(model, "torque")
        for i in range(2):
            rows.append(make_row(DEVICE, f"K{i + 1} {name}", PAPER_K[i], gain[i], "1",
                                 tolerance=tol, check=check, note="K = [−a, 0]"))
    return rows


def _deadbeat_rows(state: np.ndarray, observed: np.ndarray, fmu: RegulationRun,
                   model_estimate: np.ndarray, v: float, held: RegulationRun,
                   rank: int) -> list[Row]:
    fmu_zero = samples_to_zero(fmu.torque[1:]) + 1
    held_final = held.gravity_voltage[-1]
    drop = math.degrees(RELEASE_ANGLE - held.angle[-1])
    return [
        make_row(DEVICE, "dead-beat state feedback: τ(2) from τ(0) = 1 N·m", 0.0, state[2],
                 "N.m", tolerance=ZERO, check="abs", note="Φ − ΓL is nilpotent: P(z) = z²"),
        make_row(DEVICE, "dead-beat state feedback: samples until τ = 0", 2.0,
                 samples_to_zero(state), "samples", tolerance=0.0, check="abs"),
        make_row(DEVICE, "with the paper's dead-beat observer (τ measured): samples until τ = 0",
                 None, samples_to_zero(observed), "samples", tolerance=4.0, check="max",
                 note="two dead-beat designs of order 2: at most 2 + 2 samples"),
        make_row(DEVICE, "FMU, no gravity, speed-measured observer: samples until τ = 0", None,
                 fmu_zero, "samples", tolerance=5.0, check="max",
                 note="τ = J(N1/N2)(ω(k) − ω(k−1))/h from the FMU's speed; the FMU's ZOH "
                      "model is exactly Φ, Γ, so the discrete dead-beat carries over"),
        make_row(DEVICE, "observability rank of [τ, x₂, v] from τ (paper's observer)", 3.0,
                 rank, "1",
                 note="the paper observes v from τ, but G(z) has a zero at z = 1: a constant "
                      "voltage gives no accelerating torque, so v is unobservable from τ; the "
                      "speed is measured instead (sessions/controllers/elbow.py)"),
        make_row(DEVICE, "discrete model: samples until v̂ = v (speed measured)", None,
                 samples_to_zero(model_estimate - v), "samples", tolerance=3.0, check="max",
                 note="third-order dead-beat observer; its z = 0 mode (the difference "
                      "quotient's) is unobservable from the speed but already dead"),
        make_row(DEVICE, "FMU with gravity: v̂ at 3 s vs the gravity voltage there",
                 held_final, held.estimate[-1], "V", tolerance=1e-3,
                 note=f"released at rest at 45°, the forearm drops {drop:.1f}° while the "
                      "observer converges, then is held; 'paper' = −M L g cos θ·R_a/(n K_t) "
                      "at the final angle"),
    ]


def _figure_identification(record: IdentificationRecord, model: ArxModel,
                           out_dir: Path) -> Path:
    fig, axes = new_figure(3, 1, title="Seed 002, eq. 1–5: ARX identification of the "
                           "simulated motor (h = 62.5 ms)", size=(10, 7))
    k = np.arange(record.u.size)
    f = FIT_SAMPLES
    show = slice(f, f + 160)
    simulated = model.simulate(record.u[f:], record.measured[f:])
    axes[0].step(k[show] * H, record.u[show], where="post")
    axes[0].set(ylabel="armature voltage (V)", title="PRBS input (validation segment)")
    axes[1].plot(k[show] * H, record.measured[show], ".", ms=3, label="measured ω (noisy)")
    axes[1].plot(k[show] * H, simulated[: show.stop - f], label="ARX model, simulated")
    axes[1].set(ylabel="motor speed (rad/s)")
    axes[1].legend(fontsize=7)
    axes[2].plot(k * H, record.angle)
    axes[2].set(ylabel="elbow angle (rad)", xlabel="t (s)",
                title="forearm angle during the record (no gravity, stops out of reach)")
    return save_figure(fig, out_dir, "elbow_identification.png")


def _figure_deadbeat(state: np.ndarray, observed: np.ndarray, fmu: RegulationRun,
                     estimate: np.ndarray, v: float, held: RegulationRun,
                     out_dir: Path) -> Path:
    fig, axes = new_figure(2, 2, title="Seed 002, eq. 10–13: dead-beat regulation and "
                           "disturbance estimation", size=(11, 7))
    axes[0].stem(np.arange(state.size), state, linefmt="C0-", markerfmt="C0o",
                 label="state feedback")
    axes[0].stem(np.arange(observed.size) + 0.15, observed, linefmt="C1-", markerfmt="C1s",
                 label="with dead-beat observer")
    axes[0].set(title="discrete model: accelerating torque", xlabel="k", ylabel="τ (N·m)")
    axes[0].legend(fontsize=7)
    n = 12
    axes[1].stem(np.arange(1, n), fmu.torque[1:n])
    axes[1].set(title="FMU (no gravity), speed-measured observer", xlabel="k",
                ylabel="τ (N·m)")
    axes[2].stem(np.arange(estimate.size), estimate)
    axes[2].axhline(v, color="r", lw=0.8, label="v")
    axes[2].set(title="discrete model: disturbance estimate", xlabel="k", ylabel="v̂ (V)")
    axes[2].legend(fontsize=7)
    k = np.arange(held.estimate.size)
    axes[3].plot(k, held.estimate, "o-", ms=3, label="v̂ (FMU, gravity on)")
    axes[3].plot(k, held.gravity_voltage, "--", label="gravity voltage at θ(k)")
    twin = axes[3].twinx()
    twin.plot(k, np.degrees(held.angle), ":", color="0.4")
    twin.set_ylabel("θ (deg), dotted")
    axes[3].set(title="FMU released at 45°", xlabel="k (h = 62.5 ms)", ylabel="V")
    axes[3].legend(fontsize=7)
    return save_figure(fig, out_dir, "elbow_deadbeat.png")


def reproduce(out_dir: Path) -> list[Row]:
    """Every seed-002 reproduction; figures go to ``out_dir``."""
    record = identification_record()
    model, validation = identify(record)
    identified = torque_model(model.a[0], model.b[0])
    paper_model = torque_model(IDENTIFIED_A, IDENTIFIED_B)
    state = deadbeat_state_feedback_run(paper_model)
    observed = deadbeat_observer_run(paper_model)
    v = float(gravity_voltage(default_parameters(), RELEASE_ANGLE))
    estimate, _ = disturbance_model_run(paper_model, v)
    fmu = regulation_run(gravity=False, velocity_start=0.5)
    held = regulation_run(gravity=True)
    rows = (_identification_rows(model, validation) + _gain_rows(identified)
            + _deadbeat_rows(state, observed, fmu, estimate, v, held,
                             observability_rank_from_torque(paper_model)))
    _figure_identification(record, model, out_dir)
    _figure_deadbeat(state, observed, fmu, estimate, v, held, out_dir)
    return rows
