"""Every safety rule of the firmware's supervisor, triggered and observed on the
virtual-device FMUs (plant, C firmware and wearer), and the runner's log of refused and
accepted changes."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from fmus.anthropometry import Patient
from fmus.devices import device as device_spec
from sessions import store
from sessions.controllers.bezier import stand_up_trajectory
from sessions.device_interface import ControlMode, RunState, SafetyFlag
from sessions.headless import run_headless
from sessions.simulated.virtual import VirtualDevice, simulated_device
from sessions.simulated_patient import PatientProfile

D = math.radians
BODY = Patient(body_mass=70.0, height=1.75, sex="male")


def device(kind: str = "elbow") -> VirtualDevice:
    return simulated_device(kind, device_spec(kind).for_patient(BODY), PatientProfile(seed=5))


def ticks(dev: VirtualDevice, n: int, command: Callable[[int], None] | None = None
          ) -> np.ndarray:
    """n control periods (samples copied); `command(k)` every 10th, as a session would."""
    rows = []
    for k in range(n):
        if command is not None and k % 10 == 0:
            command(k)
        rows.append(dev.tick().copy())
    return np.array(rows)


def col(dev: VirtualDevice, rows: np.ndarray, name: str) -> np.ndarray:
    return rows[:, dev.channels.index(name)]


def flags(rows: np.ndarray) -> np.ndarray:
    return rows[:, 1].astype(int)


def events(dev: VirtualDevice, kind: str) -> list:
    return [e for _, e in dev.events if e.kind == kind]


@pytest.fixture
def elbow(built_fmus):
    dev = device("elbow")
    assert dev.start().accepted
    yield dev
    dev.close()


def test_setpoints_are_clamped_into_the_therapist_range(elbow):
    assert elbow.set_range_of_motion(0, D(20), D(40)).accepted
    assert elbow.set_assist_gain("elbow", 0.5).accepted  # ASSIST: the patient leads
    rows = ticks(elbow, 5)
    assert not np.any(flags(rows) & SafetyFlag.ROM_LIMIT)
    assert elbow.set_setpoint(np.array([D(60)])).accepted  # accepted, then clamped
    rows = ticks(elbow, 500, lambda k: elbow.set_setpoint(np.array([D(60)])))
    assert np.all(col(elbow, rows, "elbow_setpoint") == D(40))
    assert np.all(flags(rows) & SafetyFlag.ROM_LIMIT)
    assert not np.any(flags(rows) & SafetyFlag.FAULT)
    assert col(elbow, rows, "elbow_angle")[-1] == pytest.approx(D(40), abs=D(3))
    rows = ticks(elbow, 20, lambda k: elbow.set_setpoint(np.array([-1.0])))
    assert np.all(col(elbow, rows, "elbow_setpoint") == D(20))
    assert np.all(flags(rows) & SafetyFlag.ROM_LIMIT)


def test_therapist_range_is_clamped_into_the_mechanical_range(elbow):
    ack = elbow.set_range_of_motion("elbow", -0.5, 3.0)
    assert ack.accepted and "clamped to the mechanical range" in ack.message
    (clamp,) = events(elbow, "rom_clamp")
    assert clamp.joint == "elbow" and "[0.000, 2.618] rad" in clamp.message
    np.testing.assert_array_equal(elbow.range_of_motion, [[0.0, D(150)]])


@pytest.mark.parametrize(("low", "high", "why"), [
    (1.0, 1.0, "need low < high"), (1.2, 0.5, "need low < high"),
    (math.nan, 1.0, "need low < high"), (3.0, 4.0, "outside the mechanical range")])
def test_a_bad_range_is_refused_and_the_old_one_kept(elbow, low, high, why):
    assert elbow.set_range_of_motion(0, D(10), D(100)).accepted
    ack = elbow.set_range_of_motion(0, low, high)
    assert not ack.accepted and why in ack.message and ack.tick == elbow.tick_count
    np.testing.assert_array_equal(elbow.range_of_motion, [[D(10), D(100)]])


def test_leaving_the_range_by_more_than_the_margin_latches_a_safe_stop(elbow):
    ticks(elbow, 5)
    margin = elbow.limits.margin  # 5°
    # the forearm is at 30°: a range starting 3° above it is within the margin
    assert elbow.set_range_of_motion(0, D(33), D(100)).accepted
    calm = ticks(elbow, 50, lambda k: elbow.set_setpoint(np.array([D(30)])))
    assert not np.any(flags(calm) & SafetyFlag.FAULT) and not events(elbow, "safe_stop")
    # 20° above it is not
    assert elbow.set_range_of_motion(0, D(50), D(100)).accepted
    rows = ticks(elbow, 400, lambda k: elbow.set_setpoint(np.array([D(70)])))
    (stop,) = events(elbow, "safe_stop")
    assert stop.joint == "elbow"
    assert "is more than 5° outside the allowed range [50.0°, 100.0°]" in stop.message
    assert float(stop.message.split("elbow at ")[1].split("°")[0]) < 45.0
    assert np.degrees(margin) == pytest.approx(5.0, abs=0.05)
    assert np.all(flags(rows) & SafetyFlag.FAULT)
    # the device holds where it was instead of following the setpoint of 70°
    held = col(elbow, rows, "elbow_setpoint")
    assert np.ptp(held) == 0.0 and held[0] == col(elbow, calm, "elbow_angle")[-1]
    assert col(elbow, rows, "elbow_angle").max() < D(40)
    # latched: widening the range again does not release it, a clear does
    assert elbow.set_range_of_motion(0, D(0), D(150)).accepted
    assert np.all(flags(ticks(elbow, 20)) & SafetyFlag.FAULT)
    assert elbow.clear_emergency_stop("therapist").accepted
    assert not np.any(flags(ticks(elbow, 5)) & SafetyFlag.FAULT)


def test_motor_commands_are_capped(built_fmus):
    for kind, far in (("elbow", [D(150)]), ("knee_ankle", [D(40), D(40)])):
        dev = device(kind)
        cap = np.array(dev.limits.command_cap)  # 45 V; 45 N and 60 N
        dev.start()
        dev.set_mode(ControlMode.POSITION)
        rows = ticks(dev, 200, lambda k, dev=dev, far=far: dev.set_setpoint(np.array(far)))
        command = np.column_stack([col(dev, rows, f"{j}_motor_command") for j in dev.joints])
        assert np.all(np.abs(command) <= cap)
        assert np.any(np.isclose(np.abs(command), cap))  # it did saturate
        assert np.any(flags(rows) & SafetyFlag.TORQUE_CAP)
        dev.close()


def test_over_speed_latches_a_safe_stop(elbow):
    # asked to fling the forearm to 145°, the patient's arm passes the 4 rad/s cap
    rows = ticks(elbow, 500, lambda k: (elbow.set_setpoint(np.array([D(30)])),
                                        elbow.set_patient_cue(np.array([D(145)]))))
    (stop,) = events(elbow, "safe_stop")
    assert "elbow moved at" in stop.message and "above its cap of 4.00 rad/s" in stop.message
    speed = np.abs(col(elbow, rows, "elbow_velocity"))
    first = int(np.flatnonzero(speed > 4.0)[0])
    # the next tick's check sees it: the over-speed flag on that sample, the fault latched
    assert flags(rows)[first + 1] & SafetyFlag.OVER_VELOCITY
    assert np.all(flags(rows[first + 1:]) & SafetyFlag.FAULT)
    assert not np.any(flags(rows[:first + 1]) & (SafetyFlag.FAULT | SafetyFlag.OVER_VELOCITY))


def _sweep(dev: VirtualDevice) -> Callable[[int], None]:
    def command(k: int) -> None:
        t = dev.time
        angle = D(30) + D(40) * (1 - math.cos(math.pi * t)) / 2
        rate = D(40) * math.pi / 2 * math.sin(math.pi * t)
        dev.set_setpoint(np.array([angle]), np.array([rate]))
        dev.set_patient_cue(np.array([angle]), np.array([rate]))
    return command


def test_emergency_stop_is_acknowledged_with_its_tick_and_holds(elbow):
    before = ticks(elbow, 1000, _sweep(elbow))  # mid-flexion
    speed = abs(col(elbow, before, "elbow_velocity")[-1])
    assert speed > 0.3
    ack = elbow.emergency_stop("test")
    assert ack.accepted and ack.tick == elbow.tick_count == 1000
    assert not flags(before)[-1] & SafetyFlag.ESTOP
    after = ticks(elbow, 600, lambda k: elbow.keep_alive())
    assert np.all(flags(after) & SafetyFlag.ESTOP)  # from the very next tick
    held = col(elbow, after, "elbow_setpoint")
    assert np.ptp(held) == 0.0  # holds the posture it had, follows nothing
    assert held[0] == pytest.approx(col(elbow, before, "elbow_angle")[-1], abs=1e-12)
    assert np.abs(col(elbow, after, "elbow_velocity")[300:]).max() < 0.5 * speed
    assert elbow.run_state == RunState.RUNNING and elbow.holding
    # while it is latched nothing restarts the motion
    start = elbow.start()
    assert not start.accepted and "emergency stop is active" in start.message
    assert elbow.set_setpoint(np.array([D(80)])).accepted  # noted, not followed
    assert np.ptp(col(elbow, ticks(elbow, 50), "elbow_setpoint")) == 0.0
    cleared = elbow.clear_emergency_stop("therapist")
    assert cleared.accepted and "cleared by therapist" in cleared.message
    assert events(elbow, "cleared")
    assert not np.any(flags(ticks(elbow, 5, lambda k: elbow.keep_alive())) & SafetyFlag.ESTOP)
    assert elbow.start().accepted


def _stand_up(dev: VirtualDevice) -> Callable[[int], None]:
    trajectory = stand_up_trajectory("slow")

    def command(k: int) -> None:
        q, v = trajectory.position(dev.time), trajectory.velocity(dev.time)
        dev.set_setpoint(q, v)
        dev.set_patient_cue(q, v)
    return command


@pytest.mark.parametrize("kind", ["elbow", "knee_ankle", "sit_to_stand"])
def test_emergency_stop_halts_motion_within_100_ms(built_fmus, kind):
    dev = device(kind)
    if kind == "sit_to_stand":
        for j in dev.joints:
            dev.set_assist_gain(j, 1.0)
    dev.start()
    motion = {"elbow": _sweep, "sit_to_stand": _stand_up}.get(kind)
    if motion is None:  # knee–ankle: the knee flexing
        def motion(d):
            return lambda k: d.set_setpoint(np.array([D(90), D(88) - D(25) * d.time]),
                                            np.array([0.0, -D(25)]))
    before = ticks(dev, 1500, motion(dev))
    joints = [f"{j}_velocity" for j in dev.joints]
    assert max(abs(col(dev, before, c)[-1]) for c in joints) > 0.1  # moving
    dev.emergency_stop("test")
    after = ticks(dev, 200, lambda k: dev.keep_alive())
    dev.close()
    assert max(np.abs(col(dev, after, c)[100:]).max() for c in joints) < 0.05


def test_watchdog_holds_a_silent_device_and_a_command_releases_it(elbow):
    watchdog = elbow.limits.watchdog  # 0.5 s
    assert elbow.set_setpoint(np.array([D(60)]), np.array([0.0])).accepted
    rows = ticks(elbow, 700)  # the session falls silent
    late = flags(rows) & SafetyFlag.WATCHDOG
    first = int(np.flatnonzero(late)[0])
    assert first + 1 == pytest.approx(watchdog / elbow.dt, abs=2)  # after 0.5 s, not before
    assert np.all(late[first:])
    (event,) = events(elbow, "watchdog")
    assert "no command from the session for 0.50 s" in event.message
    held = col(elbow, rows, "elbow_setpoint")[first + 1:]
    assert np.ptp(held) == 0.0  # holding, not extrapolating the setpoint
    assert elbow.set_setpoint(np.array([D(60)])).accepted
    rows = ticks(elbow, 5)
    assert not np.any(flags(rows) & SafetyFlag.WATCHDOG)
    assert "watchdog hold released" in events(elbow, "cleared")[-1].message
    assert col(elbow, rows, "elbow_setpoint")[-1] == D(60)


def test_a_nan_setpoint_is_refused_and_the_last_one_kept(elbow):
    assert elbow.set_setpoint(np.array([D(45)])).accepted
    for target, velocity in ((np.array([math.nan]), None), (np.array([D(50)]),
                                                          np.array([math.inf]))):
        ack = elbow.set_setpoint(target, velocity)
        assert not ack.accepted and "setpoint" in ack.message
        assert "not a finite number" in ack.message
    rows = ticks(elbow, 10)
    assert np.all(col(elbow, rows, "elbow_setpoint") == D(45))
    assert not elbow.set_mode(ControlMode.TORQUE, np.array([math.nan])).accepted
    assert not elbow.set_assist_gain("elbow", math.nan).accepted


def test_the_runner_logs_a_refused_gain_as_an_event_and_an_accepted_one_as_a_change(
        tmp_path, built_fmus):
    conn = store.open_store(tmp_path / "clinic.sqlite")
    store.add_patient(conn, "P-1", body_mass_kg=70.0, height_m=1.75, sex="male")
    acks: dict = {}
    live: dict = {}

    def on_runner(runner, dev) -> None:
        live["runner"], live["device"] = runner, dev

    def progress(t: float, total: float) -> None:
        if acks:
            return  # once, at t = 1 s
        runner = live["runner"]
        acks["refused"] = runner.change_assist_gain("elbow", 1.5, "therapist-a")
        acks["accepted"] = runner.change_assist_gain("elbow", 0.8, "therapist-b")
        acks["gain"] = float(live["device"].assist_gain[0])

    runner = run_headless(conn, "elbow", "elbow_assist", "P-1",
                          {"reps": 1, "period_s": 2.0, "rest_s": 0.0}, seed=2,
                          on_runner=on_runner, progress=progress)
    assert not acks["refused"].accepted and acks["accepted"].accepted
    assert acks["gain"] == 0.8
    sid = runner.session_id
    refused = [e for e in store.list_events(conn, sid) if e.kind == "refused"]
    assert len(refused) == 1
    assert "1.5 is outside [0, 1]" in refused[0].message
    assert refused[0].tick == acks["refused"].tick == 1000
    (change,) = store.list_parameter_changes(conn, sid)
    assert (change.name, change.old_value, change.new_value, change.changed_by) == (
        "assist_gain.elbow", 0.5, 0.8, "therapist-b")
    assert change.tick == acks["accepted"].tick == 1000
    commands = [c for c in store.list_device_commands(conn, sid)
                if c.command == "set_assist_gain"]
    assert [(c.tick, c.arguments) for c in commands][-1] == (1000, ["elbow", 0.8])
    assert all(c.arguments[1] != 1.5 for c in commands)


def test_start_after_a_silence_ends_the_watchdog_hold_and_runs(built_fmus):
    """§5.3: START is the session speaking. An idle device that holds for want of commands
    (WATCHDOG) accepts it and runs from the tick it takes effect; an e-stop still refuses."""
    dev = device("elbow")
    idle = ticks(dev, 700)  # nobody talks to the device
    assert flags(idle)[-1] & SafetyFlag.WATCHDOG and dev.holding
    ack = dev.start()
    assert ack.accepted, ack.message
    rows = ticks(dev, 200, lambda k: dev.set_setpoint(np.array([D(40)])))
    assert not np.any(flags(rows) & SafetyFlag.WATCHDOG)
    assert np.all(col(dev, rows, "run_state") == RunState.RUNNING)
    assert [e.kind for _, e in dev.events][-1] == "cleared"
    dev.emergency_stop("test")
    ticks(dev, 700)
    refused = dev.start()
    assert not refused.accepted and "emergency stop is active" in refused.message
    dev.close()
