"""Seed 001 (sit-to-stand exoskeleton): the stand-up of Table VI.2 and its torques.

The runs are the sit-to-stand's virtual device: the SitToStand plant with the thesis'
70 kg patient (seed defaults), the chair included (seat contact under the hip),
starting seated at (90°, 90°, 90°), with the device's C firmware (fmus/c/firmware/
sit_to_stand.c) in POSITION and a passive wearer: the exoskeleton lifts the patient,
as in the thesis' simulations. The plant lumps both legs, so a joint's torque is the
sum of its left and right actuators; the firmware computes that total and each
actuator gets half. **All torques reported are per actuator** (total / 2), which is
what the thesis' figures show (the right leg's joints, Fig. 38, 44–46) and what its
60/120/70 N·m specification is for.

Controllers, as the thesis has them, one joint at a time with the coupling left to
the feedback (independent joint control), their gains designed in Python
(sessions/controllers) and given to the firmware as parameters:

- GPI (eq. 6.12, gains 6.18) with J_e = the diagonal of M(q) at the seated posture
  (eq. 6.8's "equivalent inertia" of each joint; the thesis does not print it);
- PID tracking (eq. 6.7) with Table 5's gains "with the patient" (10625/15325/425),
  read as N·m per rad with J_e = 1 kg·m² per actuator: the thesis retuned them when it
  added the patient's weight, which only makes sense for gains at the torque level;
- PD regulation (Table 4, 400/50) as a step from seated to standing (90°, 0°, 0°),
  without a trajectory, J_e as for the GPI (the firmware's PID law with k_i = 0).

**Sampling.** The GPI is stable sampled up to 7.4 ms on its nominal plant q̈ = u. On the
coupled chain each joint's input gain is not 1 but an eigenvalue of M(q)⁻¹ J_e, which
reaches ≈ 87 near standing (the straight leg's knee-buckling mode has little inertia),
and at 1 ms the loop diverges there. The thesis-literal loops therefore run at a
0.1 ms control period; at the device's 1 ms we show the divergence (which the
firmware's supervisor stops), and the GPI with the firmware's J_e = M(q)
(inertia-decoupled: q̈ = u + P holds per joint), which keeps the thesis' gains and
works at 1 ms. Torque limits are generous (5000 N·m per actuator, so the demand is
visible) unless stated; the real 60/120/70 N·m case is run too.
Angles in rad internally, rows in degrees; torques in N·m; time in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from fmus.devices import DEVICES
from fmus.sit_to_stand import JOINTS, KIND, SEATED, SIDES, STANDING, SitToStandParameters
from fmus.sit_to_stand import default_parameters as seed_parameters
from sessions.controllers.bezier import TABLE_VI2_STAND_UP_DEG, stand_up_trajectory
from sessions.controllers.joint_pid import PD_REGULATION_GAINS, TRACKING_GAINS_WITH_PATIENT
from sessions.device_interface import ControlMode
from sessions.reproduce.report import Row, make_row, new_figure, save_figure
from sessions.simulated.virtual import VirtualDevice

DEVICE = KIND
DT_FINE = 1e-4  # s, control step of the independent-joint loops (see the module doc)
DT_DEVICE = 1e-3  # s, the device's control period
# s: the reference's period. The thesis' loops read q_d at every sample; a session's
# ~100 Hz would leave the firmware's extrapolation (with the last q̈_d) 10 ms to drift
# from the Bézier curve, a sawtooth the GPI's fast poles answer with torque the thesis'
# loops do not have. At 1 ms the sawtooth is small (see the peak-torque rows).
SETPOINT_PERIOD = 1e-3
UNCAPPED_SPEED = 100.0  # rad/s, the firmware's largest speed cap
DURATION = 3.0  # s: Table VI.2's 2.3 s, then standing
GENEROUS_LIMIT = 5000.0  # N·m per actuator: high enough never to bind here
THESIS_SPEC = (60.0, 120.0, 70.0)  # N·m per actuator, ankle, knee, hip (thesis §6.4)
THESIS_PD_KNEE = 1200.0  # N·m, annexed paper: PD regulation, exoskeleton without patient
POSTURE_TOLERANCE = 2.0  # deg
PID_INERTIA_PER_ACTUATOR = 1.0  # kg·m²: Table 5's gains act as N·m/rad
DEG = 180.0 / math.pi
TABLE_VI2_FINAL = np.array([seg[1] for seg in TABLE_VI2_STAND_UP_DEG[-1][2]])  # deg

Controller = Literal["gpi", "pid", "pd"]
Inertia = Literal["diagonal", "matrix"]


def parameters(limits: tuple[float, float, float], dt: float) -> SitToStandParameters:
    """Seed defaults with these per-actuator limits; the plant's integration segments no
    longer than dt."""
    p = seed_parameters()
    return replace(p, ankle_torque_limit=limits[0], knee_torque_limit=limits[1],
                   hip_torque_limit=limits[2], internal_step=min(p.internal_step, dt))


@dataclass(frozen=True)
class StandUpRun:
    """One closed-loop run on the virtual device; rows are control ticks, the state
    at their end (t = (k + 1)·dt), columns ankle, knee, hip.

    ``desired`` is Table VI.2 (or standing) at t; ``torque`` is per actuator, the
    firmware's capped command over the tick that ends at t; ``seated`` and
    ``seat_reaction`` are the plant's at t; ``safe_stop`` is the firmware's reason if
    its supervisor stopped the run (then the brakes hold the joints), at ``stop_time``
    (s; inf if it did not)."""

    controller: Controller
    inertia: Inertia
    dt: float
    limits: tuple[float, float, float]
    t: np.ndarray
    desired: np.ndarray
    angle: np.ndarray
    torque: np.ndarray
    seated: np.ndarray
    seat_reaction: np.ndarray
    safe_stop: str | None
    stop_time: float

    @property
    def final_deg(self) -> np.ndarray:
        return self.angle[-1] * DEG

    @property
    def peak_torque(self) -> np.ndarray:
        return np.abs(self.torque).max(axis=0)

    @property
    def max_tracking_error_deg(self) -> float:
        return float(np.abs(self.angle - self.desired).max() * DEG)

    @property
    def seat_off_time(self) -> float:
        """First time the seat carries no load (s); inf if it never happens."""
        off = np.flatnonzero(self.seated == 0.0)
        return float(self.t[off[0]]) if off.size else math.inf


def firmware_options(kind: Controller, inertia: Inertia, p: SitToStandParameters
                     ) -> dict[str, Any]:
    """The firmware's parameters for one of the thesis' controllers (the GPI's gains and
    J_e = diag M(seated) are the designed defaults, sessions/controllers)."""
    if inertia == "matrix" and kind != "gpi":
        raise ValueError("the inertia-decoupled variant is the GPI's only")
    if kind == "gpi":
        return {"tracking": 0.0, "inertia_coupling": 1.0 if inertia == "matrix" else 0.0}
    if kind == "pid":
        gains, j_e = TRACKING_GAINS_WITH_PATIENT, np.full(3, 2 * PID_INERTIA_PER_ACTUATOR)
    elif kind == "pd":
        gains, j_e = PD_REGULATION_GAINS, DEVICES[DEVICE].joint_inertia(p)
    else:
        raise ValueError(f"unknown controller {kind!r}")
    # the thesis' independent joints, not the device's default J_e = M(q)
    return {"tracking": 1.0, "inertia_coupling": 0.0, "pid_kp": gains.kp, "pid_ki": gains.ki,
            "pid_kd": gains.kd, "pid_inertia": j_e}


def stand_up(kind: Controller, *, limits: tuple[float, float, float] = (GENEROUS_LIMIT,) * 3,
             inertia: Inertia = "diagonal", dt: float = DT_FINE, duration: float = DURATION,
             speed_capped: bool = True) -> StandUpRun:
    """Seated → standing on the virtual device (plant, C firmware, a passive wearer):
    Table VI.2 tracked (GPI, PID) or a step to (90°, 0°, 0°) (PD), in POSITION. The
    reference (q_d, q̇_d; q̈_d is the firmware's difference of q̇_d) reaches the firmware
    every SETPOINT_PERIOD, which it extrapolates linearly in between. Unless
    ``speed_capped`` (the device's caps, as for tracking), the joints' speed caps are
    raised to UNCAPPED_SPEED: the thesis simulated its 90° PD step without a supervisor."""
    p = parameters(limits, dt)
    options = firmware_options(kind, inertia, p)
    if not speed_capped:
        options["speed_cap"] = np.full(3, UNCAPPED_SPEED)
    dev = VirtualDevice(DEVICE, p, None, dt=dt, options=options)
    per_setpoint = max(1, int(round(SETPOINT_PERIOD / dt)))
    n = int(round(duration / (per_setpoint * dt)))
    if kind == "pd":
        reference, rate = np.tile(STANDING, (n, 1)), np.zeros((n, 3))
    else:
        trajectory = stand_up_trajectory()
        sent = np.arange(n) * per_setpoint * dt
        reference, rate = trajectory.position(sent), trajectory.velocity(sent)
    batches = []
    try:
        dev.set_mode(ControlMode.POSITION)
        dev.start()
        for k in range(n):
            dev.set_setpoint(reference[k], rate[k])
            batches.append(dev.step_batch(per_setpoint))
    finally:
        dev.close()
    rows = np.concatenate(batches)
    t = rows[:, dev.channels.index("t")]
    angle = np.column_stack([rows[:, dev.channels.index(f"{j}_angle")] for j in JOINTS])
    command = np.column_stack([rows[:, dev.channels.index(f"{j}_motor_command")]
                               for j in JOINTS])
    desired = np.tile(STANDING, (t.size, 1)) if kind == "pd" else trajectory.position(t)
    return StandUpRun(kind, inertia, dt, tuple(float(x) for x in limits), t, desired, angle,
                      command / len(SIDES), rows[:, dev.channels.index("seated")],
                      rows[:, dev.channels.index("seat_reaction")], dev.fault,
                      next((tick * dt for tick, e in dev.events if e.kind == "safe_stop"),
                           math.inf))


def required_torques(dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Per-actuator torques (N·m) that make the chair-less rigid chain follow Table VI.2
    exactly (inverse dynamics), and their static part G(q_d)/2; rows are samples."""
    p = seed_parameters()
    rigid = DEVICES[DEVICE].rigid_body(p)
    trajectory = stand_up_trajectory()
    t = np.arange(0.0, trajectory.end_time + dt / 2, dt)
    q, v, a = trajectory.position(t), trajectory.velocity(t), trajectory.acceleration(t)
    total = np.array([rigid.inverse_dynamics(q[k], v[k], a[k]) for k in range(t.size)])
    static = np.array([rigid.gravity_torques(q[k]) for k in range(t.size)])
    return total / 2, static / 2


def largest_input_gain(step: float = 0.01) -> float:
    """max over Table VI.2 of the eigenvalues of M(q)⁻¹ J_e, J_e = diag M(seated): the
    largest factor by which the coupled chain scales a joint's commanded acceleration."""
    p = seed_parameters()
    rigid = DEVICES[DEVICE].rigid_body(p)
    diagonal = np.diag(np.diag(rigid.mass_matrix(SEATED)))
    trajectory = stand_up_trajectory()
    worst = 0.0
    for t in np.arange(0.0, trajectory.end_time + step / 2, step):
        m = rigid.mass_matrix(trajectory.position(np.array(t)))
        worst = max(worst, float(np.max(np.linalg.eigvals(np.linalg.solve(m, diagonal)).real)))
    return worst


# ---------------------------------------------------------------- rows and figures

# Why each joint's peak stands where it does against the thesis' specification.
_WHY = {
    "ankle": "the first segment swings the whole seated body forward about the fixed feet "
             "(8° in 0.4 s; the thesis notes the ankle torque rises for this) and, off the "
             "seat, the body's CoM hangs behind the ankle",
    "knee": "thigh and trunk cantilevered behind the knee as the seat lets go",
    "hip": "the trunk held as the body swings forward, then raised from 107° of flexion",
}


def _posture_rows(run: StandUpRun, label: str, target_deg: np.ndarray) -> list[Row]:
    rows = []
    for i, joint in enumerate(JOINTS):
        end = run.t[-1] + run.dt
        rows.append(make_row(DEVICE, f"{label}: final {joint} angle at t = {end:.1f} s",
                             target_deg[i], run.final_deg[i], "deg",
                             tolerance=POSTURE_TOLERANCE, check="abs",
                             note="target: Table VI.2's last way-point" if run.controller != "pd"
                             else "target: standing (90°, 0°, 0°)"))
    return rows


def _peak_rows(run: StandUpRun, label: str, need: np.ndarray, hold: np.ndarray,
               extra: str = "") -> list[Row]:
    """Per-actuator peaks against the thesis' spec, each with why it differs."""
    when = run.t[np.argmax(np.abs(run.torque), axis=0)]
    if run.dt < SETPOINT_PERIOD:
        extra += (f"with the sawtooth of the firmware's extrapolation (with the last "
                  f"q̈_d) over the {round(SETPOINT_PERIOD / run.dt)} ticks between "
                  "setpoints; ")
    return [make_row(DEVICE, f"{label}: peak {joint} torque per actuator", THESIS_SPEC[i],
                     run.peak_torque[i], "N.m",
                     note=f"{extra}per actuator (the lumped joint's total / 2, as the thesis' "
                          f"right-leg figures and its spec); at t = {when[i]:.2f} s; Table VI.2 "
                          f"itself needs {need[i]:.0f} N·m here (static {hold[i]:.0f}): "
                          f"{_WHY[joint]}")
            for i, joint in enumerate(JOINTS)]


def _rows(gpi: StandUpRun, pid: StandUpRun, pd: StandUpRun, gpi_limited: StandUpRun,
          pd_limited: StandUpRun, gpi_1ms: StandUpRun, gpi_decoupled: StandUpRun,
          required: np.ndarray, static: np.ndarray, gain: float) -> list[Row]:
    need, hold = np.abs(required).max(axis=0), np.abs(static).max(axis=0)
    rows = _posture_rows(gpi, "GPI tracking", TABLE_VI2_FINAL)
    rows.append(make_row(
        DEVICE, "GPI tracking: seat-off time (FMU 'seated' → 0)", None, gpi.seat_off_time, "s",
        tolerance=2.3, check="max",
        note="during the first segment: tilting the shank 90°→82° with knee and hip held "
             "lifts the hip off the seat (the thesis' simulation had no chair)"))
    rows.append(make_row(DEVICE, "GPI tracking: 'seated' at the end", None,
                         float(gpi.seated[-1]), "1", tolerance=0.0, check="max",
                         note="stays off the seat once up"))
    rows += _peak_rows(gpi, "GPI tracking", need, hold)
    for i, joint in enumerate(JOINTS):
        rows.append(make_row(DEVICE, f"Table VI.2 inverse dynamics, no chair: peak {joint} "
                             "torque per actuator", THESIS_SPEC[i], need[i], "N.m",
                             note="what any controller must supply to follow Table VI.2 "
                                  "exactly with this patient, chair-less like the thesis' "
                                  "Adams model (its segment lengths are not printed); with the "
                                  "chair the seat first carries weight, but its friction "
                                  "resists the forward slide"))
    rows += _posture_rows(pid, "PID tracking", TABLE_VI2_FINAL)
    rows += _peak_rows(pid, "PID tracking", need, hold, "Table 5 'with patient' gains; ")
    rows.append(make_row(DEVICE, "PD step (no trajectory): largest final joint error", 0.0,
                         float(np.abs(pd.final_deg - STANDING * DEG).max()), "deg",
                         tolerance=POSTURE_TOLERANCE, check="abs",
                         note="Table 4 gains, J_e = diag M(seated); the speed caps lifted (the "
                              "step moves the knee faster than its 7 rad/s cap)"))
    j_knee = THESIS_PD_KNEE / (PD_REGULATION_GAINS.kp[1] * math.pi / 2)
    rows.append(make_row(
        DEVICE, "PD step (no trajectory): peak knee torque per actuator", THESIS_PD_KNEE,
        pd.peak_torque[1], "N.m",
        note="a step's torque peaks at t = 0 at J_e·k_p·Δq (k_p = 400, Δq = 90°); ours uses "
             "the patient's knee inertia (M22(seated)/2 per actuator), while the thesis' "
             "1200 N·m is for the exoskeleton alone (masses not printed), which would mean "
             f"J_e ≈ {j_knee:.1f} kg·m². Either way it dwarfs tracking's peak, as the thesis says"))
    rows.append(make_row(
        DEVICE, "knee peak torque: PD step / GPI tracking", None,
        pd.peak_torque[1] / gpi.peak_torque[1], "1",
        note="the thesis: with trajectories 'the torque is reduced drastically'"))
    rows.append(make_row(
        DEVICE, "GPI, real 60/120/70 N·m limits: final knee angle", TABLE_VI2_FINAL[1],
        gpi_limited.final_deg[1], "deg",
        note=f"does not stand: the ankle needs ≈ {need[0]:.0f} N·m per actuator and gets 60; "
             f"the body tips back (final ankle {gpi_limited.final_deg[0]:.0f}°, seated "
             f"{gpi_limited.seated[-1]:.0f})"))
    rows.append(make_row(
        DEVICE, "PD step, real 60/120/70 N·m limits: final knee angle", 0.0,
        pd_limited.final_deg[1], "deg",
        note="does not stand either: with every joint saturated the body tips back (final "
             f"ankle {pd_limited.final_deg[0]:.0f}°, seated {pd_limited.seated[-1]:.0f})"))
    rows.append(make_row(
        DEVICE, "largest eig(M(q)⁻¹ J_e) along Table VI.2 (input-gain factor)", 1.0, gain, "1",
        note="'paper' = the nominal q̈ = u behind the 7.4 ms bound; the coupled chain scales "
             "a joint's acceleration by up to this near standing (straight-leg knee mode)"))
    rows.append(make_row(
        DEVICE, "independent-joint GPI at 1 ms: largest |q − q_d|", None,
        gpi_1ms.max_tracking_error_deg, "deg",
        note="diverges near standing (the sampled loop tolerates a factor of only ≈ 15 at "
             "1 ms) until the device's supervisor stops it (next row); at 0.1 ms (rows "
             "above) it tracks within a degree"))
    rows.append(make_row(
        DEVICE, "independent-joint GPI at 1 ms: the supervisor's safe stop at", None,
        gpi_1ms.stop_time, "s",
        note=f"{gpi_1ms.safe_stop}: the firmware stops the diverging loop and brakes; no "
             "other tracking run reaches a speed cap"))
    rows += _posture_rows(gpi_decoupled, "GPI with J_e = M(q) at 1 ms", TABLE_VI2_FINAL)
    rows.append(make_row(
        DEVICE, "GPI with J_e = M(q) at 1 ms: largest |q − q_d|", None,
        gpi_decoupled.max_tracking_error_deg, "deg", tolerance=1.0, check="max",
        note="the thesis' gains on the inertia-decoupled loop: a 1 kHz device can run it"))
    rows += _peak_rows(gpi_decoupled, "GPI with J_e = M(q) at 1 ms", need, hold)
    return rows


def _figure_stand_up(gpi: StandUpRun, pid: StandUpRun, out_dir: Path) -> Path:
    fig, axes = new_figure(3, 2, title="Seed 001, Fig. 45–46: stand-up of Table VI.2 (70 kg "
                           "patient, chair), GPI and PID tracking", size=(11, 8))
    for i, joint in enumerate(JOINTS):
        ax = axes[2 * i]
        ax.plot(gpi.t, gpi.desired[:, i] * DEG, ":", color="0.3", label="q_d (Table VI.2)")
        ax.plot(gpi.t, gpi.angle[:, i] * DEG, label="GPI")
        ax.plot(pid.t, pid.angle[:, i] * DEG, "--", label="PID")
        ax.set(ylabel=f"{joint} (deg)")
        tq = axes[2 * i + 1]
        tq.plot(gpi.t, gpi.torque[:, i], label="GPI")
        tq.plot(pid.t, pid.torque[:, i], "--", label="PID")
        tq.axhline(THESIS_SPEC[i], color="r", lw=0.8, label="thesis spec")
        tq.axhline(-THESIS_SPEC[i], color="r", lw=0.8)
        tq.set(ylabel=f"{joint} torque per actuator (N·m)")
        if i == 0:
            ax.legend(fontsize=7)
            tq.legend(fontsize=7)
    off = gpi.seat_off_time
    for ax in axes:
        ax.axvline(off, color="0.6", lw=0.6)
    axes[-2].set_xlabel("t (s); grey line: seat-off")
    axes[-1].set_xlabel("t (s)")
    return save_figure(fig, out_dir, "sit_to_stand_tracking.png")


def _figure_regulation(pd: StandUpRun, gpi: StandUpRun, limited: StandUpRun,
                       decoupled: StandUpRun, diverged: StandUpRun, out_dir: Path) -> Path:
    fig, axes = new_figure(2, 2, title="Seed 001: PD step vs tracking; real limits; 1 ms "
                           "sampling", size=(11, 7))
    for i, joint in enumerate(JOINTS):
        axes[0].plot(pd.t, np.abs(pd.torque[:, i]), label=f"PD step, {joint}")
        axes[0].plot(gpi.t, np.abs(gpi.torque[:, i]), ":", label=f"GPI tracking, {joint}")
        axes[1].plot(limited.t, limited.angle[:, i] * DEG, label=f"{joint}")
        axes[1].plot(limited.t, limited.desired[:, i] * DEG, ":", color="0.5")
        axes[2].plot(decoupled.t, (decoupled.angle[:, i] - decoupled.desired[:, i]) * DEG,
                     label=joint)
        axes[3].plot(diverged.t, (diverged.angle[:, i] - diverged.desired[:, i]) * DEG,
                     label=joint)
    axes[0].axhline(THESIS_PD_KNEE, color="r", lw=0.8, label="thesis PD knee ≈ 1200 N·m")
    axes[0].set(yscale="log", ylim=(1, None), ylabel="|torque| per actuator (N·m)",
                title="PD step (no trajectory) vs GPI tracking")
    axes[1].set(ylabel="deg", title="GPI with the real 60/120/70 N·m limits")
    axes[2].set(ylabel="q − q_d (deg)", xlabel="t (s)", title="GPI, J_e = M(q), 1 ms")
    axes[3].set(ylabel="q − q_d (deg)", xlabel="t (s)",
                title="independent-joint GPI, 1 ms (diverges)")
    for ax in axes:
        ax.legend(fontsize=6)
    return save_figure(fig, out_dir, "sit_to_stand_regulation_limits_sampling.png")


def reproduce(out_dir: Path) -> list[Row]:
    """Every seed-001 reproduction; figures go to ``out_dir``."""
    gpi = stand_up("gpi")
    pid = stand_up("pid")
    pd = stand_up("pd", speed_capped=False)
    gpi_limited = stand_up("gpi", limits=THESIS_SPEC)
    pd_limited = stand_up("pd", limits=THESIS_SPEC, speed_capped=False)
    gpi_1ms = stand_up("gpi", dt=DT_DEVICE)
    gpi_decoupled = stand_up("gpi", inertia="matrix", dt=DT_DEVICE)
    required, static = required_torques()
    rows = _rows(gpi, pid, pd, gpi_limited, pd_limited, gpi_1ms, gpi_decoupled, required,
                 static, largest_input_gain())
    _figure_stand_up(gpi, pid, out_dir)
    _figure_regulation(pd, gpi, gpi_limited, gpi_decoupled, gpi_1ms, out_dir)
    return rows
