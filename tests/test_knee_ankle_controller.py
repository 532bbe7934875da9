"""Seed 000's device (its gravity model, its firmware's gains and refusals, the human
intent formulas) and the simulated wearers (in the C firmware of the virtual-device
FMUs)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmus import knee_ankle
from fmus.anthropometry import Patient
from fmus.devices import device as device_spec
from sessions.controllers.knee_ankle import ankle_intent, knee_intent
from sessions.simulated.virtual import DeviceError, VirtualDevice, simulated_device
from sessions.simulated_patient import HumanMSD, PatientProfile


def test_gravity_from_pinocchio_equals_the_papers_closed_form():
    """The leg's rigid body (what the firmware's C chain is tested against) agrees with
    the paper's eq. 19–20 with the model's CoM distances."""
    p = knee_ankle.default_parameters()
    rigid = device_spec(knee_ankle.KIND).rigid_body(p)
    for th in np.random.default_rng(0).uniform(0.785, 1.57, (30, 2)):
        g = rigid.gravity_torques(np.array(knee_ankle.to_joint(th[0], th[1])))
        pin = np.array([g[0], -g[1]])  # flexion coordinate → extension torque
        assert pin == pytest.approx(knee_ankle.gravity_closed_form(p, *th), rel=1e-10,
                                    abs=1e-9)


def test_the_firmware_gets_the_papers_pd_gains_and_refuses_negative_ones():
    p = knee_ankle.default_parameters()
    dev = VirtualDevice(knee_ankle.KIND, p, None)
    assert dev.get("kp", "kd") == [502.0, 495.0, 41.0, 38.0]
    dev.close()
    with pytest.raises(DeviceError, match=r"kp = -1 refused"):
        VirtualDevice(knee_ankle.KIND, p, None, options={"kp": [-1.0, 495.0]})


@pytest.mark.parametrize("gain", [-0.1, 1.2, float("nan")])
def test_assist_gain_outside_unit_interval_is_refused(gain):
    dev = VirtualDevice(knee_ankle.KIND, knee_ankle.default_parameters(), None)
    ack = dev.set_assist_gain(0, gain)
    dev.close()
    assert not ack.accepted and "assist gain for ankle refused" in ack.message


def test_intent_formulas_invert_their_geometry():
    # eq. 38: a spring compressed to x_c gives θ = asin(l5 / x_c)
    l5, x0, ks = 0.0384, 0.06, 173.8745
    theta = 0.9
    xc = l5 / math.sin(theta)
    assert ankle_intent(l5, x0, ks * (x0 - xc), ks) == pytest.approx(theta)
    # eq. 41: the law of cosines on the knee triangle
    l1, l2, ks2 = 0.3683, 0.3887, 181.0046
    gamma = 1.9
    xc2 = math.sqrt(l1**2 + l2**2 - 2 * l1 * l2 * math.cos(gamma))
    x02 = xc2 + 0.01
    assert knee_intent(l1, l2, x02, ks2 * (x02 - xc2), ks2) == pytest.approx(gamma - math.pi / 2)
    with pytest.raises(ValueError, match="undefined"):
        ankle_intent(l5, 0.01, 0.0, ks)


def test_human_msd_keeps_the_exercise_range():
    h = HumanMSD(dt=0.01)
    h.reset(np.array([1.57, 1.57]))
    out = []
    for k in range(800):
        t = k * 0.01
        d = 1.1775 + 0.3925 * math.cos(2 * math.pi * t / 8)
        dd = -0.3925 * 2 * math.pi / 8 * math.sin(2 * math.pi * t / 8)
        out.append(h.step(np.array([d, d]), np.array([dd, dd])))
    out = np.array(out)
    assert out.min() == pytest.approx(0.785, abs=0.01)
    assert out.max() == pytest.approx(1.57, abs=0.01)


def _share(kind: str, gain: float, seed: int = 0) -> float:
    dev = simulated_device(kind, device_spec(kind).for_patient(Patient(70, 1.75)),
                           PatientProfile(seed=seed, noise_torque=0.0))
    dev.start()
    for j in range(len(dev.joints)):
        dev.set_assist_gain(j, gain)
    target = dev.reference()[0].copy()  # the start posture
    if kind == "elbow":
        target = np.array([0.6])
    rows = []
    for k in range(3000):
        if k % 10 == 0:
            dev.set_setpoint(target)
        rows.append(dev.tick().copy())
    ch = dev.channels
    rows = np.array(rows)[-500:]
    h = np.abs(rows[:, [ch.index(f"{j}_human_torque") for j in dev.joints]]).sum()
    d = np.abs(rows[:, [ch.index(f"{j}_device_torque") for j in dev.joints]]).sum()
    dev.close()
    return h / (h + d)


def test_raising_the_assist_gain_lowers_the_patients_effort_share():
    shares = [_share("elbow", g) for g in (0.0, 0.3, 0.6, 0.9)]
    assert all(a > b for a, b in zip(shares, shares[1:], strict=False)), shares
    assert shares[0] > 0.9 and shares[-1] < 0.25


def test_same_seed_same_trajectory_different_seed_different():
    def run(seed: int) -> np.ndarray:
        dev = simulated_device("elbow", device_spec("elbow").default_parameters(),
                               PatientProfile(seed=seed))
        dev.start()
        dev.set_assist_gain(0, 0.5)
        rows = []
        for k in range(1500):
            if k % 10 == 0:
                dev.set_setpoint(np.array([0.5 + 0.3 * math.sin(k / 300)]))
            rows.append(dev.tick().copy())
        dev.close()
        return np.array(rows)

    a, b, c = run(4), run(4), run(5)
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64))
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("bad", [dict(strength=-0.1), dict(reaction_delay=2.0),
                                 dict(affected_side="middle"), dict(noise_torque=-1.0)])
def test_impossible_patient_profiles_are_refused(bad):
    with pytest.raises(ValueError):
        PatientProfile(**bad)


def test_affected_side_weakens_that_side_only():
    from sessions.simulated_patient import joint_capacity

    weak_left = PatientProfile(affected_side="left", affected_strength=0.25)
    both = ("left", "right")
    assert joint_capacity(weak_left, "knee", both) == pytest.approx(200 * (1 + 0.25))
    assert joint_capacity(weak_left, "elbow", ("right",)) == pytest.approx(70.0)
    assert joint_capacity(weak_left, "elbow", ("left",)) == pytest.approx(70 * 0.25)
