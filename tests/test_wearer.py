"""The simulated wearer's additions for the assessments (fmus/c/firmware/wearer.c), checked
on the elbow's virtual-device FMU against the wearer's own torque channel: strength by
direction, passive tissue (elastic, viscous, exponential at the ends of the range), the
spastic stretch reflex with its threshold velocity and catch angle, and relaxing."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fmus import elbow
from sessions.device_interface import ControlMode
from sessions.simulated.virtual import VirtualDevice
from sessions.simulated_patient import PatientProfile

TISSUE = dict(passive_stiffness=2.0, passive_neutral_deg=60.0, passive_damping=0.4,
              passive_low_deg=20.0, passive_high_deg=120.0, end_range_torque=0.8,
              end_range_width_deg=4.0)
SPASTIC = dict(spastic_joint="elbow", spastic_stretch="extension", reflex_catch_deg=70.0,
               reflex_threshold_dps=40.0, reflex_gain=0.5, reflex_delay=0.03)


def tissue(p: PatientProfile, angle: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """The profile's passive torque (N·m), written out from its definition."""
    w = math.radians(p.end_range_width_deg)
    return (-p.passive_stiffness * (angle - math.radians(p.passive_neutral_deg))
            - p.passive_damping * velocity
            - p.end_range_torque * (np.exp((angle - math.radians(p.passive_high_deg)) / w)
                                    - np.exp((math.radians(p.passive_low_deg) - angle) / w)))


def stretch(profile: PatientProfile, start: float, end: float, speed: float
            ) -> tuple[VirtualDevice, np.ndarray]:
    """The device moves the relaxed wearer's elbow from `start` to `end` (rad) at `speed`
    (rad/s); the rows of the whole motion and a short hold after it."""
    dev = VirtualDevice("elbow", replace(elbow.default_parameters(), angle_start=start),
                        profile)
    dev.set_mode(ControlMode.POSITION)
    dev.start()
    sign = math.copysign(1.0, end - start)
    duration = abs(end - start) / speed
    rows = []
    for k in range(round((duration + 0.2) / 0.01)):
        t = k * 0.01
        angle = start + sign * speed * min(t, duration)
        rate = sign * speed if t < duration else 0.0
        dev.set_setpoint([angle], [rate])
        dev.set_patient_cue([angle], [rate], [0.0], 0, relaxed=True)
        rows.append(dev.step_batch().copy())
    dev.close()
    return dev, np.concatenate(rows)


def channels(dev: VirtualDevice, rows: np.ndarray, *names: str) -> list[np.ndarray]:
    return [rows[:, dev.channels.index(f"elbow_{n}")] for n in names]


def test_relaxed_wearer_puts_only_the_tissue_torque():
    """Each tick the wearer acts on the state measured at the end of the tick before."""
    profile = PatientProfile(noise_torque=0.0, strength=0.05, **TISSUE)
    dev, rows = stretch(profile, 0.6, 2.2, 0.5)
    angle, velocity, human = channels(dev, rows, "angle", "velocity", "human_torque")
    expected = tissue(profile, angle[:-1], velocity[:-1])
    assert human[1:] == pytest.approx(expected, abs=1e-12)
    # the exponential end of the range is there: ~0.8 N·m at 120°, 2.2 at 124°
    near_end = np.abs(angle - math.radians(120.0)) < 0.002
    assert near_end.any()
    elastic = -2.0 * (angle - math.radians(60.0)) - 0.4 * velocity
    assert (human - elastic)[near_end] == pytest.approx(-0.8, abs=0.05)


def test_the_reflex_catches_a_fast_stretch_past_the_catch_angle_only():
    profile = PatientProfile(noise_torque=0.0, strength=0.05, **TISSUE, **SPASTIC)
    catch = math.radians(70.0)
    slow_dev, slow = stretch(profile, 1.9, 0.9, math.radians(30.0))  # below the threshold
    angle, velocity, human = channels(slow_dev, slow, "angle", "velocity", "human_torque")
    assert human[1:] == pytest.approx(tissue(profile, angle[:-1], velocity[:-1]), abs=1e-12)

    fast_dev, fast = stretch(profile, 1.9, 0.9, math.radians(120.0))
    angle, velocity, human = channels(fast_dev, fast, "angle", "velocity", "human_torque")
    reflex = human[1:] - tissue(profile, angle[:-1], velocity[:-1])
    # sensed 30 ticks before the tick: stretch speed (extension: −velocity) and angle
    delay = 30
    seen_speed, seen_angle = -velocity[:-1 - delay], angle[:-1 - delay]
    on = (seen_speed > math.radians(40.0)) & (seen_angle <= catch)
    expected = 0.5 * (seen_speed - math.radians(40.0)) * on  # resists extension: positive
    assert reflex[delay:] == pytest.approx(expected, abs=1e-12)
    assert reflex[:delay] == pytest.approx(0.0, abs=1e-12)
    onset = int(np.argmax(reflex > 0))
    # it catches one reflex delay after the elbow passed 70°, at 120°/s: 3.6° further
    assert math.degrees(angle[onset]) == pytest.approx(70.0 - 3.6, abs=0.3)


@pytest.mark.parametrize(("push", "expected"), [(50.0, 70 * 0.05), (-50.0, -70 * 0.05 * 0.6)])
def test_voluntary_torque_is_limited_by_the_direction_s_maximum(push, expected):
    """Elbow flexion is the + direction; this wearer's extension is 60 % of their flexion.
    Relaxed, the same push asks nothing."""
    profile = PatientProfile(noise_torque=0.0, strength=0.05, extension_strength=0.6)
    for relaxed in (False, True):
        dev = VirtualDevice("elbow", elbow.default_parameters(), profile)
        dev.set_mode(ControlMode.POSITION)
        dev.set_setpoint([math.radians(90.0)], [0.0])
        dev.start()
        dev.step_batch()
        dev.set_patient_cue([math.radians(90.0)], [0.0], [push], 0, relaxed=relaxed)
        human = np.concatenate([dev.step_batch() for _ in range(3)])[
            :, dev.channels.index("elbow_human_torque")]
        dev.close()
        if relaxed:
            assert np.abs(human[1:]).max() < 1e-9  # no tissue, no reflex: nothing
        else:
            assert human[1:] == pytest.approx(expected, abs=1e-12)


def test_the_maximal_torque_falls_with_the_speed_of_shortening():
    """Hill: (1 − v/v_max) / (1 + v/(k v_max)) of the maximum while shortening (pushing the
    way the joint moves), all of it while lengthening."""
    profile = PatientProfile(noise_torque=0.0, strength=0.05, max_shortening_velocity_dps=600.0,
                             hill_curvature=0.3)
    vmax = math.radians(600.0)
    for push in (50.0, -50.0):  # with the flexion the device drives, then against it
        dev = VirtualDevice("elbow", replace(elbow.default_parameters(), angle_start=0.6),
                            profile)
        dev.set_mode(ControlMode.POSITION)
        dev.start()
        rows = []
        for k in range(60):
            angle = 0.6 + 1.0 * k * 0.01
            dev.set_setpoint([angle], [1.0])
            dev.set_patient_cue([angle], [1.0], [push], 0)
            rows.append(dev.step_batch().copy())
        dev.close()
        velocity, human = channels(dev, np.concatenate(rows), "velocity", "human_torque")
        v = velocity[:-1]
        if push > 0:
            share = np.where(v > 0, (1 - v / vmax) / (1 + v / (0.3 * vmax)), 1.0)
            expected = 3.5 * share
        else:
            expected = np.full_like(v, -3.5)  # eccentric: the maximum
            expected[v < 0] = -3.5 * ((1 + v / vmax) / (1 - v / (0.3 * vmax)))[v < 0]
        assert human[1:][-300:] == pytest.approx(expected[-300:], abs=1e-9)
        assert np.abs(v[-300:]).min() > 0.5  # the test ran at speed


@pytest.mark.parametrize(("share", "expected"), [(1.0, 70 * 0.05), (-1.0, -70 * 0.05 * 0.6)])
def test_a_maximal_effort_gives_the_direction_s_maximum(share, expected):
    """A maximal effort's push is the share of the wearer's own maximum in that direction:
    at ±1 all of it, whatever the cue's target (here 30° away: a wearer following it
    would pull towards it) and their limb's weight; beyond ±1 it is refused."""
    profile = PatientProfile(noise_torque=0.0, strength=0.05, extension_strength=0.6)
    dev = VirtualDevice("elbow", elbow.default_parameters(), profile)
    dev.set_mode(ControlMode.POSITION)
    dev.set_setpoint([math.radians(90.0)], [0.0])
    dev.start()
    dev.step_batch()
    assert dev.set_patient_cue([math.radians(120.0)], [0.0], [share], 0, maximal=True).accepted
    human = np.concatenate([dev.step_batch() for _ in range(3)])[
        :, dev.channels.index("elbow_human_torque")]
    refused = dev.set_patient_cue([math.radians(90.0)], [0.0], [1.5], 0, maximal=True)
    dev.close()
    assert human[1:] == pytest.approx(expected, abs=1e-12)
    assert not refused.accepted and "outside [-1, 1]" in refused.message


def test_strength_by_joint_scales_that_joint_only_and_refuses_what_does_not_parse():
    from sessions.simulated_patient import maximal_voluntary_torque, with_wearer

    weak_knee = with_wearer(PatientProfile(strength=0.5), {"joint_strength": "knee=0.1"})
    assert maximal_voluntary_torque(weak_knee, "knee", ("right",), "extension") == (
        pytest.approx(200 * 0.5 * 0.1))
    assert maximal_voluntary_torque(weak_knee, "ankle", ("right",), "flexion") == (
        pytest.approx(150 * 0.5))
    for bad in ("knee", "knee=x", "wrist=0.5", "knee=3"):
        with pytest.raises(ValueError, match="joint_strength"):
            PatientProfile(joint_strength=bad)
