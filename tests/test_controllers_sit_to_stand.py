"""Sit-to-stand controllers: Bézier trajectories, independent-joint PID, GPI."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.polynomial import Polynomial

from sessions.controllers.bezier import (
    TABLE_VI2_STAND_UP_DEG,
    BezierSegment,
    JointTrajectory,
    MultiJointTrajectory,
    sigma,
    sit_down_trajectory,
    smooth_step,
    stand_up_trajectory,
    trajectory_from_table,
)
from sessions.controllers.gpi import (
    THESIS_GPI_FACTORS,
    THESIS_GPI_GAINS,
    GPIController,
    GPIGains,
    is_hurwitz,
    sampled_spectral_radius,
)
from sessions.controllers.joint_pid import (
    ACTUATOR_TORQUE_LIMITS_NM,
    PD_REGULATION_GAINS,
    PID_REGULATION_GAINS,
    TRACKING_GAINS_NO_PATIENT,
    TRACKING_GAINS_WITH_PATIENT,
    JointPID,
    PIDGains,
    integration_allowed,
)


def simulate(
    controller,
    reference,
    disturbance,
    *,
    duration: float,
    dt: float,
    inertia=1.0,
    q0=None,
):
    """Decoupled double integrators ``J q̈ = τ + J P(t)`` under a sampled controller (ZOH).

    ``reference(t) -> (q_d, q̇_d, q̈_d)``; ``disturbance`` is a list of numpy Polynomials
    (rad/s², one per joint), integrated exactly over each sample so the only
    discretization is the controller's. Returns times, errors ``q − q_d`` at the end of
    each sample, and torques.
    """
    n = controller.n_joints
    inertia = np.broadcast_to(np.asarray(inertia, dtype=float), (n,))
    vel = [p.integ() for p in disturbance]
    pos = [v.integ() for v in vel]
    q = np.array(reference(0.0)[0], dtype=float) if q0 is None else np.array(q0, dtype=float)
    v = np.array(reference(0.0)[1], dtype=float)
    steps = int(round(duration / dt))
    errors = np.empty((steps, n))
    torques = np.empty((steps, n))
    for i in range(steps):
        t, t1 = i * dt, (i + 1) * dt
        q_d, qd_d, qdd_d = reference(t)
        tau = controller.step(q, v, q_d, qd_d, qdd_d, dt)
        u = tau / inertia
        dv = np.array([vv(t1) - vv(t) for vv in vel])
        dq = np.array([pp(t1) - pp(t) - vv(t) * dt for pp, vv in zip(pos, vel, strict=True)])
        q = q + v * dt + 0.5 * u * dt * dt + dq
        v = v + u * dt + dv
        errors[i] = q - reference(t1)[0]
        torques[i] = tau
    return np.arange(1, steps + 1) * dt, errors, torques


def from_trajectory(traj: MultiJointTrajectory):
    return lambda t: (traj.position(t), traj.velocity(t), traj.acceleration(t))


def constant(values):
    values = np.asarray(values, dtype=float)
    zero = np.zeros_like(values)
    return lambda t: (values, zero, zero)


# --------------------------------------------------------------------------- Bézier


def test_sigma_and_smooth_step_values():
    assert sigma(1.0) == pytest.approx(1.0, abs=1e-12)
    assert sigma(0.0) == pytest.approx(252.0)
    assert smooth_step(0.0) == 0.0
    assert smooth_step(1.0) == pytest.approx(1.0, abs=1e-12)
    # σ(μ)μ⁵ is the Beta(5, 6) distribution function: at 1/2 it is P(Bin(10, ½) ≥ 5).
    assert smooth_step(0.5) == pytest.approx(638 / 1024, abs=1e-12)
    mu = np.linspace(0.0, 1.0, 11)
    np.testing.assert_allclose(smooth_step(mu, 1), 1260 * mu**4 * (1 - mu) ** 5, atol=1e-10)
    # Held outside [0, 1].
    np.testing.assert_array_equal(smooth_step([-0.5, 1.5]), [0.0, 1.0])
    np.testing.assert_array_equal(smooth_step([-0.5, 1.5], 2), [0.0, 0.0])


SEGMENT = BezierSegment(t_i=0.3, t_f=1.7, q_i=0.2, q_f=-0.5)


def test_segment_endpoints_and_holds():
    t = np.array([-1.0, 0.0, 0.3, 1.7, 2.0, 10.0])
    np.testing.assert_allclose(SEGMENT.position(t), [0.2, 0.2, 0.2, -0.5, -0.5, -0.5], atol=1e-12)
    np.testing.assert_array_equal(SEGMENT.velocity(t[[0, 1, 4, 5]]), 0.0)
    np.testing.assert_array_equal(SEGMENT.acceleration(t[[0, 1, 4, 5]]), 0.0)
    # Midpoint: 1 − s(½) of the way back from q_f, since s(½) = 638/1024.
    assert SEGMENT.position(1.0) == pytest.approx(0.2 - 0.7 * 638 / 1024)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_derivatives_vanish_at_both_ends(order):
    scale = 0.7 / SEGMENT.duration**order
    for t in (SEGMENT.t_i, SEGMENT.t_f):
        assert abs(SEGMENT.evaluate(t, order)) < 1e-9 * scale


def test_fifth_derivative_jumps_only_at_the_start():
    # Documents that σ(μ)μ⁵ is C⁴ at μ = 0 and C⁵ at μ = 1.
    expected = (SEGMENT.q_f - SEGMENT.q_i) * 30240 / SEGMENT.duration**5
    assert SEGMENT.evaluate(SEGMENT.t_i, 5) == pytest.approx(expected)
    assert abs(SEGMENT.evaluate(SEGMENT.t_f, 5)) < 1e-9 * abs(expected)


@pytest.mark.parametrize("order", [0, 1, 2])
def test_continuity_across_the_holds(order):
    eps = 1e-7
    for t in (SEGMENT.t_i, SEGMENT.t_f):
        left, right = SEGMENT.evaluate(t - eps, order), SEGMENT.evaluate(t + eps, order)
        assert abs(right - left) < 1e-6


@pytest.mark.parametrize("order", [0, 1, 2, 3])
def test_analytic_derivatives_match_finite_differences(order):
    t = np.linspace(0.0, 2.0, 401)  # includes both holds
    h = 1e-5
    numeric = (SEGMENT.evaluate(t + h, order) - SEGMENT.evaluate(t - h, order)) / (2 * h)
    analytic = SEGMENT.evaluate(t, order + 1)
    scale = np.max(np.abs(analytic))
    # 1e-4: at t_i the 5th derivative jumps, so the 4th has a kink (O(h) difference error).
    np.testing.assert_allclose(numeric, analytic, atol=1e-4 * scale)


def test_stand_up_follows_table_vi2():
    traj = stand_up_trajectory()
    assert traj.names == ("ankle", "knee", "hip")
    assert traj.duration == pytest.approx(2.3)
    expected_deg = [[90, 90, 90], [82, 90, 90], [72, 75, 107], [84, 4, 4], [84, 4, 4]]
    np.testing.assert_allclose(
        np.rad2deg(traj.position([0.0, 0.4, 1.3, 2.3, 5.0])), expected_deg, atol=1e-9
    )
    # At rest at every segment boundary.
    np.testing.assert_allclose(traj.velocity([0.0, 0.4, 1.3, 2.3]), 0.0, atol=1e-12)
    np.testing.assert_allclose(traj.acceleration([0.0, 0.4, 1.3, 2.3]), 0.0, atol=1e-9)
    t = np.linspace(0.0, 3.0, 7)
    assert traj.position(t).shape == (7, 3)
    assert traj.position(0.5).shape == (3,)


def test_multi_segment_sum_equals_active_segment():
    traj = trajectory_from_table(TABLE_VI2_STAND_UP_DEG)
    hip = traj.joints[2]
    for t in np.linspace(-0.2, 2.6, 57):
        active = next((s for s in hip.segments if s.t_i <= t <= s.t_f), None)
        if active is None:
            expected = hip.initial if t < hip.start_time else hip.final
        else:
            expected = active.position(t)
        assert hip.evaluate(t) == pytest.approx(float(expected), abs=1e-12)


def test_sit_down_reverses_the_stand_up_table():
    stand, sit = stand_up_trajectory(), sit_down_trajectory()
    scale = 3.45 / 3.31
    assert sit.duration == pytest.approx(2.3 * scale)
    np.testing.assert_allclose(sit.initial, stand.final)
    np.testing.assert_allclose(sit.final, np.deg2rad([90.0, 90.0, 90.0]))
    # Same waypoints in reverse order, at mirrored and stretched times.
    boundaries = np.array([0.0, 0.4, 1.3, 2.3])
    np.testing.assert_allclose(
        sit.position((2.3 - boundaries) * scale), stand.position(boundaries), atol=1e-12
    )
    # Each sit segment is again an eq. 6.3 Bézier (not the time mirror of the stand-up one:
    # σ(μ)μ⁵ is not symmetric), from the later waypoint back to the earlier.
    last = stand.joints[1].segments[-1]
    first = sit.joints[1].segments[0]
    assert (first.q_i, first.q_f) == (last.q_f, last.q_i)
    assert (first.t_i, first.t_f) == pytest.approx((0.0, 1.0 * scale))
    t = np.linspace(0.0, sit.duration, 301)
    knee = sit.position(t)[:, 1]
    assert np.all(np.diff(knee) >= -1e-12)  # the knee only flexes while sitting
    assert np.rad2deg(sit.position(t)[:, 2].max()) == pytest.approx(107.0, abs=0.01)
    np.testing.assert_allclose(sit.velocity(sit.end_time), 0.0, atol=1e-12)


@pytest.mark.parametrize(
    ("build", "speed", "duration"),
    [
        (stand_up_trajectory, "normal", 2.64),
        (stand_up_trajectory, "slow", 3.66),
        (sit_down_trajectory, "normal", 3.52),
        (sit_down_trajectory, "slow", 5.09),
    ],
)
def test_speed_presets_from_table_v3(build, speed, duration):
    base, scaled = build("thesis"), build(speed)
    assert scaled.duration == pytest.approx(duration)
    np.testing.assert_allclose(scaled.final, base.final)
    ratio = duration / base.duration
    t = np.linspace(0.0, base.duration, 50)
    peak_base = np.abs(base.velocity(t)).max(axis=0)
    peak_scaled = np.abs(scaled.velocity(t * ratio)).max(axis=0)
    np.testing.assert_allclose(peak_scaled, peak_base / ratio, rtol=1e-12)


def test_shift_and_retime():
    traj = stand_up_trajectory().shifted(1.5)
    assert traj.start_time == pytest.approx(1.5)
    np.testing.assert_allclose(traj.position(1.5 + 0.4), np.deg2rad([82, 90, 90]))


def test_trajectory_validation_errors():
    with pytest.raises(ValueError, match="^t_f"):
        BezierSegment(1.0, 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match=r"^segments\[1\]\.q_i"):
        JointTrajectory((BezierSegment(0, 1, 0.0, 1.0), BezierSegment(1, 2, 0.5, 0.0)))
    with pytest.raises(ValueError, match=r"^segments\[1\]\.t_i"):
        JointTrajectory((BezierSegment(0, 1, 0.0, 1.0), BezierSegment(0.5, 2, 1.0, 0.0)))
    with pytest.raises(ValueError, match="^speed"):
        stand_up_trajectory("brisk")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^order"):
        smooth_step(0.5, -1)
    with pytest.raises(ValueError, match="^factor"):
        stand_up_trajectory().time_scaled(0.0)


# --------------------------------------------------------------------------- PID


def test_gain_presets_match_tables_4_and_5():
    assert PD_REGULATION_GAINS == PIDGains((400,) * 3, (0,) * 3, (50,) * 3)
    assert PID_REGULATION_GAINS == PIDGains((700, 700, 175), (1000, 1000, 125), (70, 70, 35))
    assert TRACKING_GAINS_WITH_PATIENT == PIDGains((10625,) * 3, (15325,) * 3, (425,) * 3)
    # Ankle row transposed back (see joint_pid); knee and hip as printed.
    assert TRACKING_GAINS_NO_PATIENT == PIDGains((1008, 700, 700), (1728, 1000, 1000), (84, 70, 70))


def test_pole_rule_reproduces_the_hand_tuned_gains():
    assert PIDGains.from_poles([12, 10, 10], [3, 3, 3]) == TRACKING_GAINS_NO_PATIENT
    assert PIDGains.from_poles([10, 10, 5], [3, 3, 3]) == PID_REGULATION_GAINS
    with_patient = PIDGains.from_poles([25], [8])
    assert (with_patient.kp, with_patient.kd) == ((10625.0,), (425.0,))
    assert with_patient.ki == (15625.0,)  # printed 15325: the probable typo


def test_printed_ankle_row_would_be_barely_damped():
    # s³ + k_d s² + k_p s + k_i on a unit double integrator.
    printed = np.roots([1, 1008, 84, 1728])
    oscillatory = printed[np.abs(printed.imag) > 0]
    damping = -oscillatory.real / np.abs(oscillatory)
    assert damping.max() < 0.05
    used = np.roots([1, 84, 1008, 1728])
    np.testing.assert_allclose(
        np.sort(used.real), [-(36 + np.sqrt(1152)), -12, -(36 - np.sqrt(1152))]
    )


def test_pd_regulation_law_and_saturation():
    pid = JointPID(PD_REGULATION_GAINS)
    q, qd = np.array([0.1, -0.2, 0.05]), np.array([0.5, 0.0, -1.0])
    tau = pid.step(q, qd, np.zeros(3), np.zeros(3), np.zeros(3), 0.01)
    # −50 q̇ − 400 q = [−65, 80, 30]; the ankle's −65 N·m is cut at its 60 N·m limit.
    np.testing.assert_allclose(tau, [-60.0, 80.0, 30.0])
    np.testing.assert_array_equal(pid.saturated, [True, False, False])
    assert ACTUATOR_TORQUE_LIMITS_NM == (60.0, 120.0, 70.0)


def test_tracking_law_with_integral_and_effective_inertia():
    gains = PIDGains.uniform(kp=10.0, ki=4.0, kd=2.0, n_joints=2)
    pid = JointPID(gains, effective_inertia=[2.0, 0.5], torque_limit=np.inf)
    q, qd = np.array([0.3, -0.1]), np.array([0.2, 0.0])
    q_des, qd_des, qdd_des = np.array([0.1, 0.1]), np.array([0.1, -0.3]), np.array([1.0, 2.0])
    dt = 0.01
    pid.step(q, qd, q_des, qd_des, qdd_des, dt)
    tau = pid.step(q, qd, q_des, qd_des, qdd_des, dt)
    e = q - q_des
    integral = 2 * e * dt
    np.testing.assert_allclose(pid.integral, integral)
    expected = np.array([2.0, 0.5]) * (qdd_des - 2.0 * (qd - qd_des) - 10.0 * e - 4.0 * integral)
    np.testing.assert_allclose(tau, expected)


def test_pid_rejects_constant_load_where_pd_leaves_offset():
    target = np.deg2rad([0.0, 90.0, 90.0])
    load = [Polynomial([d]) for d in (-10.0, -30.0, -20.0)]  # rad/s² (J = 1)
    kwargs = dict(duration=6.0, dt=1e-3, q0=np.zeros(3))
    _, e_pd, _ = simulate(
        JointPID(PD_REGULATION_GAINS, torque_limit=np.inf), constant(target), load, **kwargs
    )
    np.testing.assert_allclose(e_pd[-1], np.array([-10.0, -30.0, -20.0]) / 400.0, atol=1e-5)
    _, e_pid, tau = simulate(JointPID(PID_REGULATION_GAINS), constant(target), load, **kwargs)
    assert np.all(np.abs(e_pid[-1]) < 2e-3)
    assert np.abs(e_pid[-1, 1]) < 1e-4  # knee: faster poles (ω = 10 rad/s) than the hip
    assert np.all(np.abs(tau) <= np.array(ACTUATOR_TORQUE_LIMITS_NM) + 1e-12)


def test_anti_windup_reduces_overshoot_under_saturation():
    target = np.deg2rad([0.0, 90.0, 90.0])
    load = [Polynomial([d]) for d in (-10.0, -30.0, -20.0)]
    overshoot = {}
    for aw in (True, False):
        pid = JointPID(PID_REGULATION_GAINS, anti_windup=aw)
        _, e, tau = simulate(pid, constant(target), load, duration=6.0, dt=1e-3, q0=np.zeros(3))
        assert np.max(np.abs(tau[:, 1])) == pytest.approx(120.0)  # the knee saturates
        overshoot[aw] = e[:, 1:].max(axis=0)
    assert np.all(overshoot[True] < 0.5 * overshoot[False])


def test_integration_allowed_rule():
    allowed = integration_allowed([150.0, 150.0, -150.0, -150.0, 50.0], 100.0, [-1, 1, 1, -1, -1])
    np.testing.assert_array_equal(allowed, [False, True, False, True, True])


def test_pid_tracking_with_feedforward_follows_stand_up():
    traj = stand_up_trajectory()
    pid = JointPID(TRACKING_GAINS_NO_PATIENT)
    zero = [Polynomial([0.0])] * 3
    _, e, _ = simulate(pid, from_trajectory(traj), zero, duration=3.0, dt=1e-3)
    # Exact inverse dynamics plus feedback: only the sampling leaves a residue (< 0.03°).
    assert np.max(np.abs(e)) < 5e-4

    def no_feedforward(t):
        q_d, qd_d, qdd_d = from_trajectory(traj)(t)
        return q_d, qd_d, np.zeros_like(qdd_d)

    pid.reset()
    _, e_fb, _ = simulate(pid, no_feedforward, zero, duration=3.0, dt=1e-3)
    assert np.max(np.abs(e_fb)) > 20 * np.max(np.abs(e))


def test_pid_is_deterministic_and_resets():
    def run(pid):
        return [
            pid.step([0.1, 0.2, 0.3], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], 0.01)
            for _ in range(5)
        ]

    pid = JointPID(PID_REGULATION_GAINS)
    first = run(pid)
    assert np.any(pid.integral != 0.0)
    pid.reset()
    np.testing.assert_array_equal(pid.integral, 0.0)
    np.testing.assert_array_equal(run(pid), first)


def test_pid_parameter_errors():
    with pytest.raises(ValueError, match="^kp"):
        PIDGains((-1.0, 1.0, 1.0), (0, 0, 0), (1, 1, 1))
    with pytest.raises(ValueError, match="^ki"):
        PIDGains((1.0, 1.0), (0, 0, 0), (1, 1))
    with pytest.raises(ValueError, match="^effective_inertia"):
        JointPID(PD_REGULATION_GAINS, effective_inertia=0.0)
    with pytest.raises(ValueError, match="^torque_limit"):
        JointPID(PD_REGULATION_GAINS, torque_limit=[60.0, -1.0, 70.0])
    pid = JointPID(PD_REGULATION_GAINS)
    with pytest.raises(ValueError, match="^q:"):
        pid.step([0.0, 0.0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], 0.01)
    with pytest.raises(ValueError, match="^dt"):
        pid.step([0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], 0.0)


# --------------------------------------------------------------------------- GPI

EQ_6_17 = (1, 270, 24975, 850500, 5619375, 13668750, 11390625)


def test_thesis_gpi_gains_eq_6_18():
    assert THESIS_GPI_GAINS.k == (11390625, 13668750, 5619375, 850500, 24975, 270)
    assert THESIS_GPI_GAINS.n_integrators == 4
    assert THESIS_GPI_GAINS.characteristic_polynomial == EQ_6_17
    assert GPIGains.from_polynomial(np.array(EQ_6_17) * 2.0) == THESIS_GPI_GAINS
    slow, fast = -45 + np.sqrt(1800), -45 - np.sqrt(1800)  # roots of s² + 90 s + 225
    from_poles = GPIGains.from_poles([slow] * 3 + [fast] * 3)
    np.testing.assert_allclose(from_poles.k, THESIS_GPI_GAINS.k, rtol=1e-9)


def test_hurwitz_test_agrees_with_roots():
    rng = np.random.default_rng(7)
    agree = 0
    for _ in range(300):
        degree = int(rng.integers(2, 8))
        c = np.concatenate([[1.0], rng.uniform(-1.0, 6.0, degree)])
        assert is_hurwitz(c) == bool(np.all(np.roots(c).real < 0)), c
        agree += is_hurwitz(c)
    assert agree > 20  # both outcomes were exercised
    assert is_hurwitz(EQ_6_17)  # despite its triple roots


def test_gpi_gain_errors_name_the_parameter():
    with pytest.raises(ValueError, match="^coefficients"):
        GPIGains.from_polynomial([1.0, -1.0, 2.0])
    with pytest.raises(ValueError, match="^coefficients"):
        GPIGains.from_polynomial([1.0, 1.0, 1.0, 10.0])  # positive, yet unstable
    with pytest.raises(ValueError, match=r"^factors\[1\]\.zeta"):
        GPIGains.from_quadratic_factors([(3.0, 15.0), (-0.1, 15.0)])
    with pytest.raises(ValueError, match=r"^factors\[0\]\.omega"):
        GPIGains.from_quadratic_factors([(3.0, 0.0)])
    with pytest.raises(ValueError, match="^poles"):
        GPIGains.from_poles([-1.0, 2.0, -3.0])
    with pytest.raises(ValueError, match="^k:"):
        GPIGains((1.0, -2.0))
    with pytest.raises(ValueError, match="^gains"):
        GPIController([THESIS_GPI_GAINS], n_joints=3)


GPI_DT = 2e-3
MOVE = MultiJointTrajectory((JointTrajectory((BezierSegment(0.5, 2.5, 0.0, 1.0),)),), ("joint",))


def test_gpi_tracks_bezier_and_rejects_constant_disturbance():
    gpi = GPIController(n_joints=1, torque_limit=np.inf)
    t, e, _ = simulate(gpi, from_trajectory(MOVE), [Polynomial([-9.81])], duration=9.0, dt=GPI_DT)
    assert np.max(np.abs(e)) < 5e-3
    assert np.max(np.abs(e[t > 8.0])) < 1e-7


def test_gpi_cubic_disturbance_offset_and_five_integrator_fix():
    a3 = 0.5  # rad/s⁵
    cubic = [Polynomial([2.0, -1.0, 0.3, a3])]
    gpi = GPIController(n_joints=1, torque_limit=np.inf)
    t, e, _ = simulate(gpi, from_trajectory(MOVE), cubic, duration=9.0, dt=GPI_DT)
    k = THESIS_GPI_GAINS.k
    # Four integrators leave 6 a₃ k₅ / k₀ (see the gpi module docstring).
    np.testing.assert_allclose(e[t > 8.0], 6 * a3 * k[5] / k[0], rtol=1e-3)

    five = GPIGains.from_quadratic_factors(THESIS_GPI_FACTORS, real_poles=[-15.0])
    assert five.n_integrators == 5
    gpi5 = GPIController(five, n_joints=1, torque_limit=np.inf)
    t, e5, _ = simulate(gpi5, from_trajectory(MOVE), cubic, duration=9.0, dt=1e-3)
    assert np.max(np.abs(e5[t > 8.0])) < 1e-8


def test_gpi_output_is_effective_inertia_times_u():
    load = [Polynomial([-3.0])]
    _, e1, tau1 = simulate(
        GPIController(n_joints=1, torque_limit=np.inf),
        from_trajectory(MOVE),
        load,
        duration=1.0,
        dt=GPI_DT,
    )
    _, e2, tau2 = simulate(
        GPIController(n_joints=1, torque_limit=np.inf, effective_inertia=2.5),
        from_trajectory(MOVE),
        load,
        duration=1.0,
        dt=GPI_DT,
        inertia=2.5,
    )
    np.testing.assert_allclose(tau2, 2.5 * tau1, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(e2, e1, atol=1e-12)


def test_gpi_sampling_limit():
    assert sampled_spectral_radius(THESIS_GPI_GAINS, 5e-3) < 1.0
    assert sampled_spectral_radius(THESIS_GPI_GAINS, 1e-2) > 1.0  # the prototype's 10 ms
    gpi = GPIController()
    with pytest.raises(ValueError, match="^dt"):
        gpi.step([0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], 1e-2)
    unchecked = GPIController(check_sampling=False)
    unchecked.step([0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], 1e-2)


def test_gpi_saturation_with_and_without_anti_windup():
    fast = MultiJointTrajectory((JointTrajectory((BezierSegment(0.0, 0.5, 0.0, 1.0),)),), ("j",))
    load = [Polynomial([-5.0])]
    final = {}
    for aw in (True, False):
        gpi = GPIController(n_joints=1, torque_limit=20.0, anti_windup=aw)
        _, e, tau = simulate(gpi, from_trajectory(fast), load, duration=8.0, dt=GPI_DT)
        assert np.max(np.abs(tau)) == pytest.approx(20.0)
        final[aw] = np.abs(e[-1, 0])
    assert final[True] < 1e-5  # recovers once the motion is within the torque limit
    assert final[False] > 0.1  # the integrator chain winds up and the loop is lost
