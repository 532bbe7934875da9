"""The sit-to-stand's tracking laws as the firmware runs them (fmus/c/firmware/
sit_to_stand.c, compiled on its own), on nominal plants whose answers are analytic:
decoupled double integrators J q̈ = τ + J P(t). The thesis' PD and PID (Tables 4–5,
conditional integration), its GPI (eq. 6.12 with the gains of eq. 6.18) and J_e, per
joint or M(q)."""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest
from numpy.polynomial import Polynomial

from fmus import sit_to_stand
from fmus.devices import DEVICES
from sessions.controllers.bezier import (
    BezierSegment,
    JointTrajectory,
    MultiJointTrajectory,
    stand_up_trajectory,
)
from sessions.controllers.gpi import THESIS_GPI_GAINS
from sessions.controllers.joint_pid import (
    PD_REGULATION_GAINS,
    PID_REGULATION_GAINS,
    TRACKING_GAINS_NO_PATIENT,
    PIDGains,
)
from sessions.simulated.virtual import DeviceError, VirtualDevice
from tests import firmware_lib

POSITION = 1  # FW_POSITION: the law at full strength
LIMITS = (60.0, 120.0, 70.0)  # N·m, the thesis' actuators


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    return firmware_lib.build_sit_to_stand(tmp_path_factory.mktemp("sit_to_stand"))


def chain(p: sit_to_stand.SitToStandParameters) -> firmware_lib.PlanarChain:
    """The shank–thigh–HAT chain as the plant's device_io.c hands it to the firmware."""
    c = firmware_lib.PlanarChain()
    c.n_links, c.n_bodies, c.gravity = 3, 3, p.gravity
    c.length[:] = (p.shank_length, p.thigh_length, p.hat_length)
    c.sign[:] = (1.0, 1.0, -1.0)
    for i, (com, mass, inertia) in enumerate(((p.shank_com, p.shank_mass, p.shank_inertia),
                                              (p.thigh_com, p.thigh_mass, p.thigh_inertia),
                                              (p.hat_com, p.hat_mass, p.hat_inertia))):
        c.body[i] = firmware_lib.ChainBody(i, com, mass, inertia)
    return c


class Law:
    """The firmware's tracking law in POSITION: ``step(...) -> τ`` (N·m), three joints."""

    def __init__(self, lib: ctypes.CDLL, *, pid: PIDGains | None = None, inertia=1.0,
                 limit=math.inf, coupled: sit_to_stand.SitToStandParameters | None = None):
        self.lib = lib
        p = self.p = firmware_lib.SitToStandParameters()
        p.tracking = 0 if pid is None else 1
        for j in range(3):
            p.gpi_k[j][:] = THESIS_GPI_GAINS.k
        if pid is not None:
            p.pid_kp[:], p.pid_ki[:], p.pid_kd[:] = pid.kp, pid.ki, pid.kd
        p.inertia[:] = p.pid_inertia[:] = np.broadcast_to(np.asarray(inertia, float), (3,))
        p.limit[:] = np.broadcast_to(np.asarray(limit, float), (3,))
        if coupled is not None:
            p.coupled, p.body = 1, chain(coupled)
        self.state = firmware_lib.SitToStandState()
        lib.fw_controller_reset(ctypes.byref(self.state))
        self._range = ((ctypes.c_double * 2) * 3)()

    def step(self, q, qd, q_d, qd_d, qdd_d, dt: float, ahead: float = 0.0) -> np.ndarray:
        """`ahead` (s): how far the device has extrapolated q_d since its setpoint."""
        m = firmware_lib.Measured()
        m.angle[:], m.velocity[:] = list(q), list(qd)
        arrays = [firmware_lib.J3(*map(float, v)) for v in (q_d, qd_d, qdd_d, (1.0,) * 3,
                                                             (0.0,) * 3)]
        c = firmware_lib.ControlInput(POSITION, *arrays, self._range, dt, ahead)
        out = firmware_lib.J3()
        self.lib.fw_control(ctypes.byref(self.p), ctypes.byref(self.state), ctypes.byref(m),
                            ctypes.byref(c), out)
        return np.array(out)


def simulate(law: Law, reference, disturbance, *, duration: float, dt: float, inertia=1.0,
             q0=None, actuator_limit=math.inf):
    """J q̈ = sat(τ) + J P(t) under the sampled law (ZOH), P integrated exactly over each
    sample (polynomials, rad/s², one per joint), so the only discretization is the
    firmware's. ``reference(t) -> (q_d, q̇_d, q̈_d)``. Returns times, errors q − q_d at
    the end of each sample, and the law's torques."""
    inertia = np.broadcast_to(np.asarray(inertia, float), (3,))
    vel = [p.integ() for p in disturbance]
    pos = [v.integ() for v in vel]
    q = np.array(reference(0.0)[0], float) if q0 is None else np.array(q0, float)
    v = np.array(reference(0.0)[1], float)
    steps = int(round(duration / dt))
    errors, torques = np.empty((steps, 3)), np.empty((steps, 3))
    for i in range(steps):
        t, t1 = i * dt, (i + 1) * dt
        tau = law.step(q, v, *reference(t), dt)
        u = np.clip(tau, -actuator_limit, actuator_limit) / inertia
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
    values = np.asarray(values, float)
    zero = np.zeros_like(values)
    return lambda t: (values, zero, zero)


def loads(*accelerations: float) -> list[Polynomial]:
    return [Polynomial([a]) for a in accelerations]


# one Bézier move on every joint, as the GPI tests of the design had it on one
_MOVE = JointTrajectory((BezierSegment(0.5, 2.5, 0.0, 1.0),))
MOVE = MultiJointTrajectory((_MOVE,) * 3, ("a", "b", "c"))
GPI_DT = 2e-3


# --------------------------------------------------------------------------- PD and PID


def test_pd_regulation_law_and_saturation(lib):
    law = Law(lib, pid=PD_REGULATION_GAINS, limit=LIMITS)
    tau = law.step([0.1, -0.2, 0.05], [0.5, 0.0, -1.0], np.zeros(3), np.zeros(3), np.zeros(3),
                   0.01)
    # −50 q̇ − 400 q = [−65, 80, 30]; the ankle's −65 N·m is cut at its 60 N·m limit
    np.testing.assert_allclose(tau, [-60.0, 80.0, 30.0])


def test_tracking_law_with_integral_and_effective_inertia(lib):
    gains = PIDGains.uniform(kp=10.0, ki=4.0, kd=2.0)
    inertia = np.array([2.0, 0.5, 1.0])
    law = Law(lib, pid=gains, inertia=inertia)
    q, qd = np.array([0.3, -0.1, 0.0]), np.array([0.2, 0.0, 0.0])
    q_d, qd_d, qdd_d = np.array([0.1, 0.1, 0.0]), np.array([0.1, -0.3, 0.0]), \
        np.array([1.0, 2.0, 0.0])
    dt = 0.01
    law.step(q, qd, q_d, qd_d, qdd_d, dt)
    tau = law.step(q, qd, q_d, qd_d, qdd_d, dt)
    e = q - q_d
    integral = 2 * e * dt  # the rectangle rule includes the present sample
    np.testing.assert_allclose(np.array(law.state.pid_integral), integral)
    np.testing.assert_allclose(
        tau, inertia * (qdd_d - 2.0 * (qd - qd_d) - 10.0 * e - 4.0 * integral))


def test_between_setpoints_the_reference_carries_on_with_its_acceleration(lib):
    """The device extrapolates q_d linearly and holds q̇_d; the law goes on along
    q_d + ½q̈_d·τ², q̇_d + q̈_d·τ, so its feedforward and its reference agree (a held q̇_d
    under a fed-forward q̈_d was a torque kick at every ~100 Hz setpoint)."""
    gains = PIDGains.uniform(kp=700.0, ki=0.0, kd=70.0)
    q, qd = np.array([1.5, 1.4, 1.6]), np.array([0.3, -0.5, 0.2])
    q_d, qd_d, qdd_d = np.array([1.52, 1.38, 1.57]), np.array([0.2, -0.6, 0.4]), \
        np.array([3.0, -8.0, 5.0])
    ahead, dt = 0.007, 1e-3
    tau = Law(lib, pid=gains).step(q, qd, q_d, qd_d, qdd_d, dt, ahead)
    carried = q_d + 0.5 * qdd_d * ahead**2, qd_d + qdd_d * ahead
    np.testing.assert_allclose(tau, Law(lib, pid=gains).step(q, qd, *carried, qdd_d, dt),
                               rtol=1e-12)
    np.testing.assert_allclose(
        tau, qdd_d - 70.0 * (qd - carried[1]) - 700.0 * (q - carried[0]), rtol=1e-12)
    assert np.abs(tau - Law(lib, pid=gains).step(q, qd, q_d, qd_d, qdd_d, dt)).min() > 1.0


def test_pid_rejects_a_constant_load_where_pd_leaves_an_offset(lib):
    target = np.deg2rad([0.0, 90.0, 90.0])
    load = loads(-10.0, -30.0, -20.0)  # rad/s² (J = 1)
    kwargs = dict(duration=6.0, dt=1e-3, q0=np.zeros(3))
    _, e_pd, _ = simulate(Law(lib, pid=PD_REGULATION_GAINS), constant(target), load, **kwargs)
    np.testing.assert_allclose(e_pd[-1], np.array([-10.0, -30.0, -20.0]) / 400.0, atol=1e-5)
    _, e_pid, tau = simulate(Law(lib, pid=PID_REGULATION_GAINS, limit=LIMITS), constant(target),
                             load, **kwargs)
    assert np.all(np.abs(e_pid[-1]) < 2e-3)
    assert np.abs(e_pid[-1, 1]) < 1e-4  # knee: faster poles (ω = 10 rad/s) than the hip
    assert np.all(np.abs(tau) <= np.array(LIMITS) + 1e-12)


def test_conditional_integration_reduces_the_overshoot_under_saturation(lib):
    """The firmware stops the integral while its torque is at the limit; a law that knows
    no limit, on the same saturating actuator, winds up and overshoots."""
    target = np.deg2rad([0.0, 90.0, 90.0])
    load = loads(-10.0, -30.0, -20.0)
    overshoot = {}
    for knows_limit in (True, False):
        law = Law(lib, pid=PID_REGULATION_GAINS, limit=LIMITS if knows_limit else math.inf)
        _, e, tau = simulate(law, constant(target), load, duration=6.0, dt=1e-3,
                             q0=np.zeros(3), actuator_limit=np.array(LIMITS))
        assert np.max(np.abs(np.clip(tau[:, 1], -120.0, 120.0))) == pytest.approx(120.0)
        overshoot[knows_limit] = e[:, 1:].max(axis=0)
    assert np.all(overshoot[True] < 0.5 * overshoot[False])


def test_pid_tracking_with_feedforward_follows_the_stand_up(lib):
    traj = stand_up_trajectory()
    zero = loads(0.0, 0.0, 0.0)
    _, e, _ = simulate(Law(lib, pid=TRACKING_GAINS_NO_PATIENT), from_trajectory(traj), zero,
                       duration=3.0, dt=1e-3)
    # exact inverse dynamics plus feedback: only the sampling leaves a residue (< 0.03°)
    assert np.max(np.abs(e)) < 5e-4

    def no_feedforward(t):
        q_d, qd_d, qdd_d = from_trajectory(traj)(t)
        return q_d, qd_d, np.zeros_like(qdd_d)

    _, e_fb, _ = simulate(Law(lib, pid=TRACKING_GAINS_NO_PATIENT), no_feedforward, zero,
                          duration=3.0, dt=1e-3)
    assert np.max(np.abs(e_fb)) > 20 * np.max(np.abs(e))


# --------------------------------------------------------------------------- GPI


def test_gpi_tracks_a_bezier_move_and_rejects_a_constant_disturbance(lib):
    t, e, _ = simulate(Law(lib), from_trajectory(MOVE), loads(-9.81, 0.0, 3.0), duration=9.0,
                       dt=GPI_DT)
    assert np.max(np.abs(e)) < 5e-3
    assert np.max(np.abs(e[t > 8.0])) < 1e-7


def test_gpi_leaves_the_offset_of_a_cubic_disturbance_the_design_predicts(lib):
    """Four integrators cancel a quadratic perturbation, not the thesis' cubic: the
    reconstructor brings in ∫P, leaving 6 a₃ k₅ / k₀ (sessions/controllers/gpi.py)."""
    a3 = 0.5  # rad/s⁵
    cubic = [Polynomial([2.0, -1.0, 0.3, a3])] * 3
    t, e, _ = simulate(Law(lib), from_trajectory(MOVE), cubic, duration=9.0, dt=GPI_DT)
    k = THESIS_GPI_GAINS.k
    np.testing.assert_allclose(e[t > 8.0], 6 * a3 * k[5] / k[0], rtol=1e-3)


def test_gpi_output_is_the_effective_inertia_times_u(lib):
    load = loads(-3.0, -3.0, -3.0)
    _, e1, tau1 = simulate(Law(lib), from_trajectory(MOVE), load, duration=1.0, dt=GPI_DT)
    _, e2, tau2 = simulate(Law(lib, inertia=2.5), from_trajectory(MOVE), load, duration=1.0,
                           dt=GPI_DT, inertia=2.5)
    np.testing.assert_allclose(tau2, 2.5 * tau1, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(e2, e1, atol=1e-12)


def test_gpi_converges_below_the_designs_sampling_bound_and_diverges_above(lib):
    """What the design's sampled-loop spectral radius predicts (< 1 at 5 ms, > 1 at the
    prototype's 10 ms: tests/test_controllers_sit_to_stand.py) is what the firmware's
    law does on the nominal plant."""
    hold = constant(np.full(3, 0.1))
    for dt, converges in ((5e-3, True), (1e-2, False)):
        _, e, _ = simulate(Law(lib), hold, loads(0.0, 0.0, 0.0), duration=3.0, dt=dt,
                           q0=np.zeros(3))
        assert (np.max(np.abs(e[-10:])) < 1e-6) == converges, dt


def test_gpi_under_saturation_recovers_only_with_conditional_integration(lib):
    fast = MultiJointTrajectory((JointTrajectory((BezierSegment(0.0, 0.5, 0.0, 1.0),)),) * 3,
                                ("a", "b", "c"))
    final = {}
    for knows_limit in (True, False):
        law = Law(lib, limit=20.0 if knows_limit else math.inf)
        _, e, tau = simulate(law, from_trajectory(fast), loads(-5.0, -5.0, -5.0), duration=8.0,
                             dt=GPI_DT, actuator_limit=20.0)
        assert np.max(np.abs(np.clip(tau, -20.0, 20.0))) == pytest.approx(20.0)
        final[knows_limit] = np.abs(e[-1, 0])
    assert final[True] < 1e-5  # recovers once the motion is within the torque limit
    assert final[False] > 0.1  # the integrator chain winds up and the loop is lost


# --------------------------------------------------------------------------- J_e = M(q)


def test_coupled_je_is_the_chains_mass_matrix_at_the_measured_posture(lib):
    """inertia_coupling = 1: the torques are M(q) times the law's accelerations, M from
    the firmware's C chain, which equals the design side's Pinocchio model."""
    p = sit_to_stand.default_parameters()
    q = np.deg2rad([80.0, 40.0, 60.0])
    args = (q, np.zeros(3), q + 0.01, np.array([0.1, -0.2, 0.3]), np.array([1.0, 0.5, -2.0]),
            1e-4)
    u = Law(lib).step(*args)  # J_e = 1: the accelerations
    tau = Law(lib, coupled=p).step(*args)
    mass = DEVICES[sit_to_stand.KIND].rigid_body(p).mass_matrix(q)
    np.testing.assert_allclose(tau, mass @ u, rtol=1e-9)
    assert np.abs(mass - np.diag(np.diag(mass))).max() > 1.0  # a real coupling


def test_a_non_positive_pid_inertia_is_refused_in_words():
    with pytest.raises(DeviceError, match="pid_inertia must be positive"):
        VirtualDevice(sit_to_stand.KIND, sit_to_stand.default_parameters(), None,
                      options={"pid_inertia": [1.0, 0.0, 1.0]})
