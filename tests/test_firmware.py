"""The device firmware in C (fmus/c/firmware/): its laws checked against analytic
results, and the elbow's virtual-device FMU (plant + firmware + wearer) checked as an
FMU and as a device: every safety rule triggered, save/restore exact, NaN refused,
one batch stepped whole identical to ten single ticks."""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from fmus import elbow, knee_ankle, sit_to_stand
from fmus.build import fmu_path
from sessions.controllers.bezier import TABLE_VI2_STAND_UP_DEG, stand_up_trajectory
from sessions.device_interface import ControlMode, SafetyFlag
from sessions.simulated.virtual import DeviceError, VirtualDevice
from sessions.simulated_patient import PatientProfile
from tests import firmware_lib

QUIET = PatientProfile(noise_torque=0.0, seed=1)


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    return firmware_lib.build(tmp_path_factory.mktemp("firmware"))


# ------------------------------------------------------------------ C level


def test_the_firmware_is_strict_c99_for_every_device(tmp_path):
    """Portable: each source compiles alone, without the FMU's headers, as C99 with
    -pedantic and warnings as errors."""
    objects = firmware_lib.compile_portably(tmp_path)
    shared = len(list(firmware_lib.FIRMWARE.glob("*.c"))) - len(firmware_lib.DEVICES)
    assert len(objects) == len(firmware_lib.DEVICES) * (shared + 1)
    assert all(o.stat().st_size > 0 for o in objects)


def test_supervisor_latches_a_sensor_fault_on_a_non_finite_measurement(lib):
    s = firmware_lib.Supervisor()
    mech = ((ctypes.c_double * 2) * 1)((0.0, 2.0))
    one = (ctypes.c_double * 1)
    lib.fw_supervisor_init(ctypes.byref(s), 1, mech, one(45.0), one(4.0), 0.087, 0.5)
    events = (firmware_lib.Event * 4)()
    assert lib.fw_check(ctypes.byref(s), one(1.0), one(0.0), 1e-3, events) == 0
    assert lib.fw_check(ctypes.byref(s), one(math.nan), one(0.0), 1e-3, events) == 1
    assert events[0].code == 5  # FW_EVENT_SENSOR_FAULT
    assert s.flags & SafetyFlag.SENSOR_FAULT and s.flags & SafetyFlag.FAULT


# ------------------------------------------------------------------ the FMU


def device(**kw) -> VirtualDevice:
    return VirtualDevice("elbow", elbow.default_parameters(), kw.pop("profile", QUIET), **kw)


def run(dev: VirtualDevice, seconds: float, each_batch=None) -> np.ndarray:
    rows = []
    for _ in range(round(seconds / 0.01)):
        if each_batch:
            each_batch(dev)
        rows.append(dev.step_batch().copy())
    return np.concatenate(rows)


def col(dev: VirtualDevice, rows: np.ndarray, name: str) -> np.ndarray:
    return rows[:, dev.channels.index(name)]


def hold_at(angle: float):
    def command(dev: VirtualDevice) -> None:
        dev.set_setpoint([angle], [0.0])
        dev.set_patient_cue([angle], [0.0], [0.0], 0)
    return command


@pytest.mark.parametrize("model", [elbow.DEVICE_MODEL_NAME, knee_ankle.DEVICE_MODEL_NAME,
                                   sit_to_stand.DEVICE_MODEL_NAME])
def test_virtual_device_fmus_validate(model):
    assert validate_fmu(str(fmu_path(model))) == []


def test_nan_input_is_refused_and_changes_nothing():
    dev = device()
    before = dev.get("setpoint")
    with pytest.raises(DeviceError, match="not a finite number"):
        dev.set(setpoint=[math.nan])
    assert dev.get("setpoint") == before
    dev.close()


def test_a_refused_cue_leaves_the_firmware_the_accepted_one():
    """The firmware is asked about a cue with the cue's inputs set; when it refuses, the
    FMU must get the accepted inputs back, not keep the refused ones for the next step."""
    dev = device()
    assert dev.set_patient_cue([0.5], [0.0], [0.0], 0).accepted
    dev.step_batch()
    assert not dev.set_patient_cue([0.5], [100.0], [0.0], 0).accepted  # beyond the cap
    dev.step_batch()
    assert dev.get("cue_velocity") == [0.0]
    dev.close()


def test_one_batch_equals_ten_single_ticks_bit_for_bit():
    a, b = device(profile=PatientProfile(seed=4)), device(profile=PatientProfile(seed=4))
    for dev in (a, b):
        dev.set_assist_gain(0, 0.5)
        dev.start()
    for k in range(30):
        for dev in (a, b):
            hold_at(0.6 + 0.2 * math.sin(k / 5))(dev)
        whole = a.step_batch()
        ticks = np.array([b.tick() for _ in range(10)])
        assert (whole.view(np.uint64) == ticks.view(np.uint64)).all()
    a.close()
    b.close()


def test_state_save_and_restore_continue_bit_identically():
    dev = device(profile=PatientProfile(seed=9))
    dev.set_assist_gain(0, 0.3)
    dev.start()
    run(dev, 0.3, hold_at(0.9))
    fmu = dev._fmu
    state = fmu.getFMUState()
    serialized = fmu.serializeFMUState(state)
    tick = dev.tick_count
    first = run(dev, 0.2, hold_at(1.1))
    fmu.setFMUState(state)
    dev.tick_count = tick
    again = run(dev, 0.2, hold_at(1.1))
    fmu.setFMUState(fmu.deserializeFMUState(serialized))
    dev.tick_count = tick
    third = run(dev, 0.2, hold_at(1.1))
    assert (first.view(np.uint64) == again.view(np.uint64)).all()
    assert (first.view(np.uint64) == third.view(np.uint64)).all()
    fmu.freeFMUState(state)
    dev.close()


def test_wearer_at_rest_carries_one_minus_k_g_of_gravity():
    """Seed 000 eq. 23–24: holding still, the wearer's torque settles at (1 − k_g) g(θ)."""
    p = elbow.default_parameters()
    angle, k_g = 1.0, 0.4
    dev = device()
    dev.set_assist_gain(0, k_g)
    dev.start()
    rows = run(dev, 10.0, hold_at(angle))[-1000:]
    theta = col(dev, rows, "elbow_angle")
    assert np.abs(theta - angle).max() < 0.01
    expected = (1 - k_g) * p.static_moment * np.cos(theta)
    assert col(dev, rows, "elbow_human_torque") == pytest.approx(expected, rel=0.02)
    assert col(dev, rows, "elbow_device_torque") == pytest.approx(
        k_g * p.static_moment * np.cos(theta), rel=0.02)
    dev.close()


def test_knee_ankle_wearer_at_rest_carries_one_minus_k_g_of_gravity():
    """The same on the knee–ankle's firmware, whose gravity model is the leg's rigid
    body in C: it agrees with the paper's closed form (itself Pinocchio's,
    tests/test_knee_ankle_controller.py)."""
    p = knee_ankle.default_parameters()
    # shares within what the actuators deliver (the ankle's SEA gives at most 1.7 N·m)
    posture, k_g = np.array([1.35, 1.45]), np.array([0.1, 0.6])
    dev = VirtualDevice("knee_ankle", p, QUIET)
    for j, gain in enumerate(k_g):
        dev.set_assist_gain(j, gain)
    dev.start()

    def hold(d: VirtualDevice) -> None:
        d.set_setpoint(posture, [0.0, 0.0])
        d.set_patient_cue(posture, [0.0, 0.0], [0.0, 0.0], 0)

    rows = run(dev, 10.0, hold)[-1000:]
    theta = np.column_stack([col(dev, rows, "ankle_angle"), col(dev, rows, "knee_angle")])
    assert np.abs(theta - posture).max() < 0.01
    g = np.array([knee_ankle.gravity_closed_form(p, *t) for t in theta[::100]])
    human = np.column_stack([col(dev, rows, "ankle_human_torque"),
                             col(dev, rows, "knee_human_torque")])[::100]
    device_torque = np.column_stack([col(dev, rows, "ankle_device_torque"),
                                     col(dev, rows, "knee_device_torque")])[::100]
    assert human == pytest.approx((1 - k_g) * g, rel=0.03)
    assert device_torque == pytest.approx(k_g * g, rel=0.03)
    dev.close()


@pytest.mark.parametrize(("law", "tolerance_deg"), [
    ({"tracking": 0, "inertia_coupling": 0}, 0.5), ({"tracking": 1}, 1.0)])
def test_sit_to_stand_gpi_and_pid_reach_the_table_vi2_standing_posture(law, tolerance_deg):
    """Seed 001: tracking the 10th-order Bézier stand-up of Table VI.2 (at the healthy
    subject's normal speed) in POSITION with the firmware's GPI (J_e from the seated
    mass matrix) or its PID (the device's default, J_e = M(q)), the wearer following,
    ends at (84°, 4°, 4°)."""
    stand = stand_up_trajectory("normal")
    final = np.radians([row[-1] for row in TABLE_VI2_STAND_UP_DEG[-1][2]])
    dev = VirtualDevice("sit_to_stand", sit_to_stand.default_parameters(), QUIET,
                        options=law)
    dev.set_mode(ControlMode.POSITION)
    dev.start()
    ticks = iter(range(10**6))

    def follow(d: VirtualDevice) -> None:
        t = next(ticks) * 0.01
        d.set_setpoint(stand.position(t), stand.velocity(t))

    rows = run(dev, 5.0, follow)
    reached = np.array([col(dev, rows, f"{j}_angle")[-1] for j in ("ankle", "knee", "hip")])
    assert np.degrees(np.abs(reached - final)).max() < tolerance_deg
    assert not np.any(col(dev, rows, "safety").astype(int) & SafetyFlag.FAULT)
    dev.close()


def test_brakes_are_on_unless_running():
    dev = device()
    run(dev, 0.02)
    assert dev.get("brake") == [1.0]
    dev.start()
    run(dev, 0.02, hold_at(0.6))
    assert dev.get("brake") == [0.0]
    dev.pause()
    run(dev, 0.02)
    assert dev.get("brake") == [1.0]
    dev.close()


def test_setpoint_is_clamped_into_the_range_of_motion():
    dev = device()
    assert dev.set_range_of_motion(0, 0.3, 1.2).accepted
    dev.start()
    rows = run(dev, 0.05, lambda d: d.set_setpoint([2.0], [0.5]))
    assert np.all(col(dev, rows, "elbow_setpoint") == 1.2)
    assert np.all(col(dev, rows, "safety").astype(int) & SafetyFlag.ROM_LIMIT)
    dev.close()


def test_range_of_motion_is_clamped_into_the_mechanical_range_or_refused():
    p = elbow.default_parameters()
    dev = device()
    ack = dev.set_range_of_motion(0, -1.0, 1.0)
    assert ack.accepted and "clamped" in ack.message
    run(dev, 0.01)
    assert dev.get("range_of_motion") == [p.angle_min, 1.0]
    refused = dev.set_range_of_motion(0, 5.0, 6.0)
    assert not refused.accepted and "outside the mechanical range" in refused.message
    run(dev, 0.01)
    assert dev.get("range_of_motion") == [p.angle_min, 1.0]
    dev.close()


def test_beyond_the_range_by_the_margin_latches_a_safe_stop():
    dev = device()
    dev.start()
    run(dev, 0.05, hold_at(0.52))
    dev.set_range_of_motion(0, 0.1, 0.4)  # the forearm is at 0.52 rad: beyond 0.4 + 5°
    rows = run(dev, 0.3, hold_at(0.52))
    stops = [e for _, e in dev.events if e.kind == "safe_stop"]
    assert len(stops) == 1 and "outside the allowed range" in stops[0].message
    flags = col(dev, rows, "safety").astype(int)
    assert np.all(flags[1:] & SafetyFlag.FAULT)
    assert dev.get("brake") == [1.0]
    assert abs(col(dev, rows, "elbow_velocity")[-1]) < 0.05
    refused = dev.start()
    assert not refused.accepted and "outside the allowed range" in refused.message
    dev.clear_emergency_stop("test")
    dev.set_range_of_motion(0, 0.1, 1.5)
    run(dev, 0.02)
    assert dev.start().accepted
    dev.close()


def test_a_joint_faster_than_its_cap_latches_a_safe_stop():
    dev = device()
    dev.start()
    rows = run(dev, 1.0, lambda d: d.set_patient_cue([2.5], [0.0], [40.0], 0))
    stops = [e for _, e in dev.events if e.kind == "safe_stop"]
    assert len(stops) == 1 and "above its cap" in stops[0].message
    flags = col(dev, rows, "safety").astype(int)
    assert np.any(flags & SafetyFlag.OVER_VELOCITY) and flags[-1] & SafetyFlag.FAULT
    dev.close()


def test_motor_command_is_capped():
    p = elbow.default_parameters()
    dev = device()
    capacity = float(dev.torque_capacity[0])
    assert not dev.set_mode(ControlMode.TORQUE, [capacity * 1.01]).accepted
    assert dev.set_mode(ControlMode.TORQUE, [capacity]).accepted
    dev.set_assist_gain(0, 1.0)
    dev.start()
    rows = run(dev, 0.02, hold_at(0.5))
    assert np.all(col(dev, rows, "elbow_motor_command") == p.voltage_limit)
    assert np.all(col(dev, rows, "safety").astype(int) & SafetyFlag.TORQUE_CAP)
    dev.close()


def test_emergency_stop_latches_until_cleared():
    dev = device()
    dev.start()
    run(dev, 0.2, lambda d: d.set_patient_cue([1.2], [0.0], [5.0], 0))
    dev.emergency_stop("test")
    rows = run(dev, 0.5, lambda d: d.keep_alive())
    flags = col(dev, rows, "safety").astype(int)
    assert np.all(flags & SafetyFlag.ESTOP)
    assert abs(col(dev, rows, "elbow_velocity")[-1]) < 0.05
    assert not dev.start().accepted
    dev.clear_emergency_stop("test")
    rows = run(dev, 0.02, lambda d: d.keep_alive())
    assert not np.any(col(dev, rows, "safety").astype(int) & SafetyFlag.ESTOP)
    assert dev.start().accepted
    dev.close()


def test_silence_from_the_session_holds_until_it_is_heard_again():
    dev = device()
    dev.start()
    run(dev, 0.1, hold_at(0.6))
    rows = run(dev, 0.6)  # nothing from the session
    flags = col(dev, rows, "safety").astype(int)
    assert flags[-1] & SafetyFlag.WATCHDOG and not flags[0] & SafetyFlag.WATCHDOG
    assert [e.kind for _, e in dev.events] == ["watchdog"]
    assert dev.get("brake") == [1.0]
    dev.keep_alive()
    rows = run(dev, 0.02)
    assert not col(dev, rows, "safety").astype(int)[-1] & SafetyFlag.WATCHDOG
    assert [e.kind for _, e in dev.events] == ["watchdog", "cleared"]
    dev.close()


def test_the_firmware_refuses_motion_beyond_the_caps_or_after_a_safe_stop():
    """The refusals are the firmware's: the host reads them from the FMU before it counts
    a command, and inputs written behind the host's back are not applied either."""
    dev = device()
    dev.start()
    run(dev, 0.05, hold_at(0.6))
    too_fast = dev.set_setpoint([0.6], [50.0])
    assert not too_fast.accepted and "velocity 50 rad/s at the elbow" in too_fast.message
    assert "speed limit (4 rad/s)" in too_fast.message
    capacity = float(dev.torque_capacity[0])
    too_strong = dev.set_mode(ControlMode.TORQUE, [2 * capacity])
    assert not too_strong.accepted and "actuator capacity" in too_strong.message
    # written straight into the FMU: the firmware does not follow them
    count = dev.get("setpoint_count")[0]
    dev.set(setpoint=[0.6], setpoint_velocity=[50.0], setpoint_count=count + 1, mode=2.0,
            load_torque=[2 * capacity])
    assert dev.get("setpoint_request") == [2.0, 0.0] and dev.get("mode_request") == [3.0, 0.0]
    rows = run(dev, 0.05, lambda d: d.keep_alive())
    assert np.ptp(col(dev, rows, "elbow_setpoint")) < 1e-9  # not extrapolating at 50 rad/s
    assert not np.any(col(dev, rows, "safety").astype(int) & SafetyFlag.OVER_VELOCITY)
    assert np.abs(col(dev, rows, "elbow_motor_command")).max() < dev.limits.command_cap[0]
    # a safe stop: motion is refused, naming it, until it is cleared
    dev.set(mode=0.0, load_torque=[0.0], setpoint_velocity=[0.0])
    dev.set_range_of_motion(0, 1.2, 1.5)
    run(dev, 0.05, lambda d: d.keep_alive())
    assert dev.fault is not None
    for ack in (dev.set_setpoint([1.3], [0.0]), dev.set_mode(ControlMode.POSITION),
                dev.set_patient_cue([1.3], [0.0], [0.0], 0), dev.start()):
        assert not ack.accepted and "outside the allowed range" in ack.message
    dev.set_range_of_motion(0, 0.1, 1.5)  # the forearm inside it again, then cleared
    dev.clear_emergency_stop("test")
    run(dev, 0.01, lambda d: d.keep_alive())
    assert dev.set_setpoint([0.6], [0.0]).accepted and dev.set_mode(ControlMode.POSITION).accepted
    dev.close()
