"""The elbow's dead-beat regulator as the firmware runs it (fmus/c/firmware/deadbeat.c,
compiled on its own) on the paper's discrete model, checked against the design's
analytic results (sessions/controllers/elbow.py: P(z) = z², the closed loop), and in
the elbow's virtual device at its 62.5 ms control period."""

from __future__ import annotations

import ctypes
import math
from dataclasses import replace

import numpy as np
import pytest

from fmus import elbow
from sessions.controllers.elbow import (
    ELBOW_MODEL,
    ELBOW_SAMPLE_TIME,
    deadbeat_observer_gain,
    deadbeat_state_feedback,
    disturbance_gain,
    disturbance_observer_gain,
    regulator_closed_loop,
)
from sessions.reproduce.elbow import gravity_voltage
from sessions.simulated.virtual import DeviceError, VirtualDevice
from tests import firmware_lib

VOLTAGE_LIMIT = elbow.default_parameters().voltage_limit  # V


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    return firmware_lib.build(tmp_path_factory.mktemp("firmware"))


def regulator(measurement: str = "speed", estimate_disturbance: bool = True,
              limit: float = 1e9) -> firmware_lib.Deadbeat:
    """The firmware's regulator with the design's gains, as the FMU gets them."""
    m = ELBOW_MODEL
    if estimate_disturbance:
        phi, gamma, c = m.augmented(measurement)
        gain = disturbance_observer_gain(m, measurement)
    else:
        phi, gamma, c = m.phi, m.gamma, m.output_row(measurement)
        gain = deadbeat_observer_gain(m, measurement)
    r = firmware_lib.Deadbeat()
    r.n = n = phi.shape[0]
    for i in range(n):
        r.gamma[i], r.c[i], r.k[i] = gamma[i], c[i], gain[i]
        for j in range(n):
            r.phi[i][j] = phi[i, j]
    r.l[0], r.l[1] = deadbeat_state_feedback(m)
    r.limit = limit
    return r


def run(lib: ctypes.CDLL, r: firmware_lib.Deadbeat, x0, v: float, steps: int,
        share: float = 1.0, feedforward: float = 0.0) -> np.ndarray:
    """The C law on the plant x⁺ = Φ x + Γ (u + v) from x0; rows (τ, u, v̂(k|k−1), x₁, x₂)."""
    m = ELBOW_MODEL
    c = m.c_speed if r.n == 3 or r.c[1] != 0.0 else m.c_torque
    x, estimate = np.array(x0, float), (ctypes.c_double * 3)()
    log = []
    for _ in range(steps):
        v_hat = estimate[2] if r.n == 3 else 0.0
        u = lib.fw_deadbeat_step(ctypes.byref(r), estimate, share, float(c @ x), feedforward)
        log.append((x[0], u, v_hat, *x))
        x = m.phi @ x + m.gamma * (u + v)
    return np.array(log)


def test_tau_is_zero_at_the_second_sample_and_four_with_the_papers_observer(lib):
    """Seed 002, P(z) = z²: with the state known, τ(2) = 0 from any start; with the
    paper's observer on the torque starting from nothing, two samples more."""
    for known in (True, False):
        r = regulator("torque", estimate_disturbance=False)
        x0 = np.array([0.5, 2.0])
        estimate = (ctypes.c_double * 3)(*x0, 0.0) if known else (ctypes.c_double * 3)()
        x, torque = x0.copy(), []
        for _ in range(6):
            torque.append(x[0])
            u = lib.fw_deadbeat_step(ctypes.byref(r), estimate, 1.0,
                                     float(ELBOW_MODEL.c_torque @ x), 0.0)
            x = ELBOW_MODEL.phi @ x + ELBOW_MODEL.gamma * u
        first_zero = 2 if known else 4
        assert abs(torque[first_zero - 1]) > 1e-3
        assert np.all(np.abs(torque[first_zero:]) < 1e-12), torque


@pytest.mark.parametrize("estimate_disturbance", [True, False])
def test_the_firmware_runs_the_designed_closed_loop(lib, estimate_disturbance):
    """Sample by sample, the C law on the discrete model is the design's closed loop
    z⁺ = A z (plant, disturbance and observer): same torques, voltages and estimate."""
    measurement = "speed" if estimate_disturbance else "torque"
    v = 4.0 if estimate_disturbance else 0.0
    x0 = (0.3, -2.0)
    log = run(lib, regulator(measurement, estimate_disturbance), x0, v, 10)
    loop = regulator_closed_loop(ELBOW_MODEL, measurement=measurement,
                                 estimate_disturbance=estimate_disturbance)
    z = np.zeros(loop.shape[0])
    z[:3] = (*x0, v)
    feedback = deadbeat_state_feedback()
    f = np.append(feedback, disturbance_gain(feedback, 1.0)) if estimate_disturbance \
        else feedback
    for k in range(10):
        assert log[k, 0] == pytest.approx(z[0], abs=1e-9)
        assert log[k, 1] == pytest.approx(-f @ z[3:], abs=1e-9)
        z = loop @ z


def test_the_gravity_voltage_is_observed_from_the_speed_and_cancelled(lib):
    """The [x; v] observer from the speed finds a constant input disturbance within
    three samples and the law cancels it (L_v = 1): τ = 0 after the transient."""
    v = 7.5  # V, a gravity load's voltage
    log = run(lib, regulator(), [0.3, -2.0], v, 12)
    np.testing.assert_allclose(log[3:, 2], v, atol=1e-9)
    np.testing.assert_allclose(log[5:, 0], 0.0, atol=1e-9)
    np.testing.assert_allclose(log[5:, 1], -v, atol=1e-9)
    np.testing.assert_allclose(log[5:, 3:], 0.0, atol=1e-9)


@pytest.mark.parametrize("share", [0.0, 0.25, 1.0])
def test_the_share_sets_the_steady_voltage_and_the_loop_stays_dead_beat(lib, share):
    v = 6.0
    log = run(lib, regulator(), [0.3, -2.0], v, 12, share=share)
    np.testing.assert_allclose(log[3:, 2], v, atol=1e-9)  # always fully estimated
    np.testing.assert_allclose(log[5:, 1], -share * v, atol=1e-9)  # the actuator's share
    np.testing.assert_allclose(log[5:, 0], 0.0, atol=1e-9)


def test_a_feedforward_voltage_is_held_not_fought(lib):
    log = run(lib, regulator("torque", estimate_disturbance=False), [0.0, 0.0], 0.0, 8,
              feedforward=12.0)
    assert log[-1, 1] == pytest.approx(12.0)
    assert abs(log[-1, 0]) < 1e-9


def test_the_voltage_saturates_and_the_observer_follows_what_the_motor_got(lib):
    v = 60.0  # more than the motor can cancel
    log = run(lib, regulator(limit=VOLTAGE_LIMIT), [5.0, -80.0], v, 80)
    assert np.all(np.abs(log[:, 1]) <= VOLTAGE_LIMIT)
    np.testing.assert_allclose(log[-5:, 1], -VOLTAGE_LIMIT)
    np.testing.assert_allclose(log[-5:, 2], v, atol=1e-6)
    # a constant net input (u + v = 15 V) gives no accelerating torque at steady state
    np.testing.assert_allclose(log[-5:, 0], 0.0, atol=1e-6)


# ------------------------------------------------------------------ the virtual device


def test_the_elbow_device_in_dead_beat_holds_the_released_forearm_against_gravity():
    """The virtual device's ASSIST with the dead-beat regulator (k_g = 1) at 62.5 ms,
    a passive wearer: released at 45°, the forearm is caught and held, and the observer's
    v̂ is the gravity voltage −M L g cos θ·R_a/(n K_t) at the angle where it stops."""
    p = replace(elbow.default_parameters(), angle_start=math.radians(45.0))
    dev = VirtualDevice("elbow", p, None, dt=ELBOW_SAMPLE_TIME, options={"deadbeat": 1.0})
    dev.set_assist_gain(0, 1.0)
    dev.start()
    rows = []
    for _ in range(48):  # 3 s
        dev.keep_alive()
        rows.append(dev.tick())
    estimate = dev.get("deadbeat_estimate")
    dev.close()
    theta = rows[-1][dev.channels.index("elbow_angle")]
    assert abs(rows[-1][dev.channels.index("elbow_velocity")]) < 1e-6
    assert 0.0 < theta < math.radians(45.0)  # it dropped, then was held
    assert estimate[2] == pytest.approx(float(gravity_voltage(p, theta)), rel=1e-6)


def test_the_dead_beat_regulator_refuses_a_period_it_was_not_designed_for():
    with pytest.raises(DeviceError, match="dead-beat regulator runs at its design's sample"):
        VirtualDevice("elbow", elbow.default_parameters(), None, options={"deadbeat": 1.0})
