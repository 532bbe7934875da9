"""Sit-to-stand controllers' design side: Bézier trajectories, the PID tables, the GPI's
gains and its sampling bound (the laws themselves: tests/test_firmware_sit_to_stand.py)."""

from __future__ import annotations

import numpy as np
import pytest

from sessions.controllers.bezier import (
    TABLE_VI2_STAND_UP_DEG,
    BezierSegment,
    JointTrajectory,
    sigma,
    sit_down_trajectory,
    smooth_step,
    stand_up_trajectory,
    trajectory_from_table,
)
from sessions.controllers.gpi import (
    THESIS_GPI_GAINS,
    GPIGains,
    is_hurwitz,
    sampled_spectral_radius,
)
from sessions.controllers.joint_pid import (
    PD_REGULATION_GAINS,
    PID_REGULATION_GAINS,
    TRACKING_GAINS_NO_PATIENT,
    TRACKING_GAINS_WITH_PATIENT,
    PIDGains,
)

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


def test_pid_parameter_errors():
    with pytest.raises(ValueError, match="^kp"):
        PIDGains((-1.0, 1.0, 1.0), (0, 0, 0), (1, 1, 1))
    with pytest.raises(ValueError, match="^ki"):
        PIDGains((1.0, 1.0), (0, 0, 0), (1, 1))
    with pytest.raises(ValueError, match="^omega"):
        PIDGains.from_poles([0.0], [3.0])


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


def test_gpi_sampling_limit():
    """The firmware's law on the nominal plant does what this predicts
    (tests/test_firmware_sit_to_stand.py)."""
    assert sampled_spectral_radius(THESIS_GPI_GAINS, 5e-3) < 1.0
    assert sampled_spectral_radius(THESIS_GPI_GAINS, 1e-2) > 1.0  # the prototype's 10 ms
    assert sampled_spectral_radius(THESIS_GPI_GAINS, 7.3e-3) < 1.0 < sampled_spectral_radius(
        THESIS_GPI_GAINS, 7.5e-3)  # the 7.4 ms bound
    with pytest.raises(ValueError, match="^dt"):
        sampled_spectral_radius(THESIS_GPI_GAINS, 0.0)


