"""Elbow assist exoskeleton: ARX identification, dead-beat regulation and observers."""

from __future__ import annotations

import numpy as np
import pytest

from sessions.controllers.elbow import (
    ELBOW_A,
    ELBOW_B,
    ELBOW_INERTIA_GEAR,
    ELBOW_MODEL,
    ELBOW_R,
    ELBOW_SAMPLE_TIME,
    ArxModel,
    ElbowTorqueModel,
    ackermann,
    arx_regressors,
    characteristic_polynomial,
    deadbeat_observer_gain,
    deadbeat_state_feedback,
    disturbance_gain,
    disturbance_observer_gain,
    identify_arx,
    place_poles_siso,
    prbs,
    regulator_closed_loop,
    torque_gain,
    validate_arx,
)


def motor_speed(u: np.ndarray, a: float = ELBOW_A, b: float = ELBOW_B) -> np.ndarray:
    """Noise-free ``ω(k) = −a ω(k−1) + b u(k−1)`` from rest."""
    w = np.zeros(u.size)
    for k in range(1, u.size):
        w[k] = -a * w[k - 1] + b * u[k - 1]
    return w


# --------------------------------------------------------------------------- reproduction


def test_torque_gain_and_table_1_from_a_b_r():
    R = torque_gain(ELBOW_B, ELBOW_SAMPLE_TIME, ELBOW_INERTIA_GEAR)
    assert R == ELBOW_R
    assert round(R, 4) == 0.0563
    L = deadbeat_state_feedback(ElbowTorqueModel(ELBOW_A, R, ELBOW_B))
    np.testing.assert_array_equal(np.round(L, 4), [-26.3269, 2.1665])
    a = ELBOW_A
    np.testing.assert_allclose(L, [-(a**2) / (R * (a + 1)), -a / (a + 1)], rtol=1e-12)
    K = deadbeat_observer_gain(ElbowTorqueModel(ELBOW_A, R, ELBOW_B))
    np.testing.assert_array_equal(np.round(K, 4), [0.6842, 0.0])
    # The printed R = 0.0563, rounded, would not reproduce L₁ to four decimals.
    rounded = deadbeat_state_feedback(ElbowTorqueModel(ELBOW_A, 0.0563, ELBOW_B))
    assert round(rounded[0], 4) == -26.3281


def test_state_space_realizes_g_of_z():
    m = ELBOW_MODEL
    for z in (0.3 + 0.4j, -0.7, 2.0, np.exp(1j)):
        ss = m.c_torque @ np.linalg.solve(z * np.eye(2) - m.phi, m.gamma)
        assert ss == pytest.approx(m.R * (z - 1) / (z * (z + m.a)))
    np.testing.assert_allclose(characteristic_polynomial(m.phi), [1.0, m.a, 0.0])


def test_speed_output_row_matches_the_motor_model():
    rng = np.random.default_rng(3)
    m = ELBOW_MODEL
    total = rng.uniform(-20, 20, 50)  # u + v
    w = motor_speed(total)
    x = np.zeros(2)
    for k in range(total.size):
        assert m.c_speed @ x == pytest.approx(w[k], abs=1e-9)
        if k > 0:  # τ(k) = J (N1/N2) (ω(k) − ω(k−1)) / h = (R/b) Δω
            assert m.c_torque @ x == pytest.approx(m.R / m.b * (w[k] - w[k - 1]), abs=1e-9)
        x = m.phi @ x + m.gamma * total[k]


def test_ackermann_places_arbitrary_poles_and_agrees_with_general_placement():
    m = ELBOW_MODEL
    for poles in [(0.2, 0.5), (0.3 + 0.2j, 0.3 - 0.2j), (-0.4, 0.9)]:
        L = ackermann(m.phi, m.gamma, poles)
        closed = np.linalg.eigvals(m.phi - np.outer(m.gamma, L))
        np.testing.assert_allclose(np.sort_complex(closed), np.sort_complex(poles), atol=1e-9)
        np.testing.assert_allclose(place_poles_siso(m.phi, m.gamma, poles), L, rtol=1e-9)
    with pytest.raises(ValueError, match="^poles"):
        ackermann(m.phi, m.gamma, (0.2, 1.2))
    with pytest.raises(ValueError, match="^poles"):
        ackermann(m.phi, m.gamma, (0.2 + 0.1j, 0.3))


# --------------------------------------------------------------------------- dead beat


def test_state_feedback_is_dead_beat_in_two_samples():
    m = ELBOW_MODEL
    L = deadbeat_state_feedback()
    closed = m.phi - np.outer(m.gamma, L)
    np.testing.assert_allclose(closed @ closed, 0.0, atol=1e-12)
    x = np.array([1.5, -4.0])
    torques = []
    for _ in range(5):
        torques.append(m.c_torque @ x)
        x = closed @ x
    assert abs(torques[1]) > 0.1  # not trivially zero
    np.testing.assert_allclose(torques[2:], 0.0, atol=1e-12)


def test_the_regulators_closed_loop_is_dead_beat_but_for_the_constant_disturbance():
    """Every mode of plant + observer under the designed law sits at z = 0, except the
    disturbance's own z = 1 (v is constant): the design the firmware is tested against
    (tests/test_firmware_deadbeat.py)."""
    for measurement, estimate in (("speed", True), ("torque", False), ("speed", False)):
        loop = regulator_closed_loop(ELBOW_MODEL, measurement=measurement,
                                     estimate_disturbance=estimate)
        without_v = np.delete(np.delete(loop, 2, axis=0), 2, axis=1)
        power = np.linalg.matrix_power(without_v, without_v.shape[0])
        np.testing.assert_allclose(power, 0.0, atol=1e-9)
        assert loop[2, 2] == 1.0 and np.count_nonzero(loop[2]) == 1


def test_disturbance_observer_from_speed_is_dead_beat():
    m = ELBOW_MODEL
    gain = disturbance_observer_gain()
    phi_a, _, c_a = m.augmented("speed")
    error_map = phi_a - np.outer(gain, c_a)
    np.testing.assert_allclose(np.linalg.matrix_power(error_map, 3), 0.0, atol=1e-12)


def test_disturbance_is_unobservable_from_the_torque():
    with pytest.raises(ValueError, match="^measurement"):
        disturbance_observer_gain(measurement="torque")
    m = ELBOW_MODEL
    phi_a, _, c_a = m.augmented("torque")
    observability = np.vstack([c_a, c_a @ phi_a, c_a @ phi_a @ phi_a])
    assert np.linalg.matrix_rank(observability) == 2


@pytest.mark.parametrize("share", [0.0, 0.25, 1.0])
def test_disturbance_gain_for_a_share(share):
    L2 = deadbeat_state_feedback()[1]
    assert disturbance_gain(deadbeat_state_feedback(), share) == pytest.approx(
        share * (1 + L2) - L2)
    with pytest.raises(ValueError, match="^share"):
        disturbance_gain(deadbeat_state_feedback(), 1.5)


def test_model_parameter_errors():
    with pytest.raises(ValueError, match="^a:"):
        ElbowTorqueModel(a=-1.0)
    with pytest.raises(ValueError, match="^R:"):
        ElbowTorqueModel(R=-0.05)
    with pytest.raises(ValueError, match="^measurement"):
        ELBOW_MODEL.output_row("force")  # type: ignore[arg-type]


# --------------------------------------------------------------------------- ARX


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_arx_recovers_the_first_order_motor_from_noisy_prbs(seed):
    rng = np.random.default_rng(seed)
    u = prbs(1000, order=9, amplitude=10.0)
    w = motor_speed(u) + rng.normal(0.0, 0.1, u.size)  # rad/s of encoder noise
    model = identify_arx(u, w, na=1, nb=1, sample_time=ELBOW_SAMPLE_TIME)
    assert abs(model.a[0] - ELBOW_A) < 1e-3
    assert abs(model.b[0] - ELBOW_B) < 1e-3
    assert model.sample_time == ELBOW_SAMPLE_TIME

    # Held-out data: a slower PRBS the model never saw.
    u_val = prbs(600, order=6, amplitude=15.0, hold=3)
    w_val = motor_speed(u_val) + rng.normal(0.0, 0.1, u_val.size)
    score = validate_arx(model, u_val, w_val)
    assert score.fit_percent > 99.0
    # One-step error is the noise itself: σ √(1 + a²) ≈ 0.12 rad/s.
    assert 0.08 < score.one_step_rms < 0.16
    assert score.simulation_rms < 0.5


def test_arx_higher_order_with_delay_is_exact_on_noise_free_data():
    rng = np.random.default_rng(11)
    a, b, delay = (-1.2, 0.5), (0.3, 0.2), 2
    u = rng.standard_normal(400)
    true = ArxModel(a, b, delay)
    y = true.simulate(u, np.zeros(true.start))
    model = identify_arx(u, y, na=2, nb=2, delay=delay)
    np.testing.assert_allclose(model.theta, [-1.2, 0.5, 0.3, 0.2], atol=1e-10)
    assert validate_arx(model, u, y).fit_percent == pytest.approx(100.0, abs=1e-6)
    rows, target = arx_regressors(u, y, 2, 2, delay)
    assert rows.shape == (400 - 3, 4)  # first k with u(k−3) available is 3
    np.testing.assert_allclose(rows[0], [-y[2], -y[1], u[1], u[0]])
    np.testing.assert_allclose(target[0], y[3])


def test_simulation_differs_from_one_step_prediction_for_a_wrong_model():
    u = prbs(300, order=7, amplitude=10.0)
    w = motor_speed(u)
    wrong = ArxModel((-0.6,), (ELBOW_B,))
    score = validate_arx(wrong, u, w)
    assert score.simulation_rms > 1.5 * score.one_step_rms  # errors accumulate in free run


def test_singular_regressors_raise():
    n = 200
    with pytest.raises(ValueError, match="^u:"):
        identify_arx(np.zeros(n), np.zeros(n), 1, 1)  # no excitation
    # A single sinusoid is persistently exciting of order 2 only.
    sine = np.sin(0.3 * np.arange(n))
    with pytest.raises(ValueError, match="^u:"):
        identify_arx(sine, motor_speed(sine), 0, 3)
    # Over-parametrized noise-free data: a common pole-zero factor makes it singular.
    u = prbs(n, order=7, amplitude=10.0)
    with pytest.raises(ValueError, match="^u:"):
        identify_arx(u, motor_speed(u), 2, 2)
    with pytest.raises(ValueError, match="^y:"):
        identify_arx(u[:2], motor_speed(u)[:2], 1, 1)
    with pytest.raises(ValueError, match="^u:"):
        identify_arx(u[:-1], motor_speed(u), 1, 1)  # length mismatch
    with pytest.raises(ValueError, match="^na"):
        identify_arx(u, motor_speed(u), -1, 1)


@pytest.mark.parametrize("order", range(2, 13))
def test_prbs_is_maximal_length(order):
    period = 2**order - 1
    seq = prbs(2 * period, order=order)
    np.testing.assert_array_equal(seq[:period], seq[period:])
    # Maximal length: every shorter shift differs, and one more +1 than −1 per period.
    for shift in range(1, period):
        if period % shift == 0:
            assert not np.array_equal(seq[:period], np.roll(seq[:period], shift))
    assert seq[:period].sum() == 1.0
    held = prbs(12, order=order, hold=3, amplitude=2.0, offset=5.0)
    assert set(np.unique(held)) <= {3.0, 7.0}
    np.testing.assert_array_equal(held[0::3], held[1::3])
