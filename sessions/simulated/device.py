"""A simulated device: what a real exoskeleton's firmware does, plus its body.

Per control tick (1 kHz by default):
    measured state → safety supervisor checks → controller (or hold with the
    brakes on) → command caps → simulated patient's torque → plant FMU step →
    sample.
Commands from the session (setpoint, control mode, assist gain, range of
motion, run state, emergency stop) are applied between ticks and
acknowledged with the tick they take effect at, so an emergency stop takes
effect within one control period. Setpoints arrive at the protocol's rate
(~100 Hz) as angle and velocity; between them the device extrapolates
linearly, as firmware does, and takes the acceleration feedforward from the
change of velocity. The whole thing is a pure function of its parameters,
the patient profile (with its seed) and the timeline of commands.

Only a simulated device has a patient to instruct: `set_patient_cue` tells
the simulated patient what the therapist asks of them (the motion to follow
and any voluntary push), which a real patient hears instead.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fmus.anthropometry import Patient
from fmus.devices import device as device_spec
from sessions.device_interface import JOINT_FIELDS, Ack, ControlMode, RunState, SafetyFlag
from sessions.plant import Plant
from sessions.safety import SafetyEvent, SafetyLimits, Supervisor
from sessions.simulated.elbow import ElbowPhysics
from sessions.simulated.knee_ankle import KneeAnklePhysics
from sessions.simulated.physics import ControlInput, DevicePhysics
from sessions.simulated.sit_to_stand import SitToStandPhysics
from sessions.simulated_patient import PatientProfile, SimulatedPatient

CONTROL_PERIOD = 1e-3  # s


def telemetry_channels(physics: DevicePhysics) -> tuple[str, ...]:
    """Names of the float64 channels of one sample, in order."""
    per_joint = tuple(f"{j}_{f}" for j in physics.joints for f in JOINT_FIELDS)
    shares = tuple(f"{j}_effort_share" for j in physics.joints)
    return ("t", "safety", "run_state") + per_joint + physics.sensor_names + shares


def make_physics(kind: str, parameters: Any, **options: Any) -> DevicePhysics:
    if kind == "knee_ankle":
        return KneeAnklePhysics(parameters, **options)
    if kind == "sit_to_stand":
        return SitToStandPhysics(parameters, **options)
    if kind == "elbow":
        return ElbowPhysics(parameters, **options)
    raise ValueError(f"unknown device kind {kind!r}")


@dataclass
class SimulatedDevice:
    kind: str
    parameters: Any
    profile: PatientProfile = field(default_factory=PatientProfile)
    dt: float = CONTROL_PERIOD
    options: dict[str, Any] = field(default_factory=dict)
    on_event: Callable[[int, SafetyEvent], None] | None = None

    def __post_init__(self) -> None:
        self.physics = make_physics(self.kind, self.parameters, **self.options)
        self.joints = self.physics.joints
        n = len(self.joints)
        self.plant = Plant(self.kind, self.parameters, self.physics.plant_inputs,
                           self.physics.plant_outputs, step=self.dt)
        self.supervisor = Supervisor(self.physics.limits())
        self.patient = SimulatedPatient(self.profile, self.joints, self.physics.patient_sides,
                                        self.physics.joint_inertia, dt=self.dt)
        self.channels = telemetry_channels(self.physics)
        self.sample = np.zeros(len(self.channels))
        self.tick_count = 0
        self.run_state = RunState.IDLE
        self.mode = ControlMode.ASSIST
        self.assist_gain = np.zeros(n)
        self.load_torque = np.zeros(n)
        self.target = self.physics.initial_angle.copy()
        self.target_velocity = np.zeros(n)
        self.target_acceleration = np.zeros(n)
        self._setpoint_tick = 0
        self.cue: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._hold_angle: np.ndarray | None = None
        self._measured = self.physics.measure(self.plant.read())
        self.events: list[tuple[int, SafetyEvent]] = []

    @classmethod
    def for_patient(cls, kind: str, patient: Patient | None = None, **kwargs: Any
                    ) -> SimulatedDevice:
        spec = device_spec(kind)
        parameters = spec.for_patient(patient) if patient else spec.default_parameters()
        return cls(kind, parameters, **kwargs)

    # ------------------------------------------------------------ commands

    def _emit(self, events: list[SafetyEvent]) -> None:
        for e in events:
            self.events.append((self.tick_count, e))
            if self.on_event:
                self.on_event(self.tick_count, e)

    def _ack(self, events: list[SafetyEvent] | None = None) -> Ack:
        events = events or []
        # a refusal goes back to the sender in the ack; only the rest is news to others
        self._emit([e for e in events if e.kind != "refused"])
        refused = [e for e in events if e.kind == "refused"]
        if refused:
            return Ack(False, self.tick_count, refused[0].message)
        return Ack(True, self.tick_count, "; ".join(e.message for e in events))

    def _refuse(self, message: str) -> Ack:
        return self._ack([SafetyEvent("refused", message)])

    def _joint_index(self, joint: int | str) -> int | None:
        if isinstance(joint, str):
            return self.joints.index(joint) if joint in self.joints else None
        return joint if 0 <= joint < len(self.joints) else None

    def _vector(self, values: np.ndarray | None, what: str) -> np.ndarray | str:
        n = len(self.joints)
        v = np.zeros(n) if values is None else np.asarray(values, float)
        if v.shape != (n,):
            return f"{what} refused: expected {n} values, got {v.size}"
        if not np.all(np.isfinite(v)):
            return f"{what} refused: not a finite number"
        return v

    def set_setpoint(self, target: np.ndarray, velocity: np.ndarray | None = None) -> Ack:
        """New reference (rad, rad/s) for every joint, from this tick on."""
        self.supervisor.heard_from_session()
        target_v = self._vector(target, "setpoint")
        velocity_v = self._vector(velocity, "setpoint velocity")
        for v in (target_v, velocity_v):
            if isinstance(v, str):
                return self._refuse(v)
        elapsed = (self.tick_count - self._setpoint_tick) * self.dt
        self.target_acceleration = ((velocity_v - self.target_velocity) / elapsed
                                    if elapsed > 0 else np.zeros(len(self.joints)))
        self.target, self.target_velocity = target_v, velocity_v
        self._setpoint_tick = self.tick_count
        return Ack(True, self.tick_count)

    def set_mode(self, mode: ControlMode | int, load_torque: np.ndarray | None = None) -> Ack:
        """Switch the controller (ASSIST, POSITION, TORQUE with a load, N·m)."""
        self.supervisor.heard_from_session()
        try:
            mode = ControlMode(mode)
        except ValueError:
            return self._refuse(f"mode refused: unknown control mode {mode!r}")
        load = self._vector(load_torque, "load torque")
        if isinstance(load, str):
            return self._refuse(load)
        capacity = self.physics.torque_capacity
        if np.any(np.abs(load) > capacity):
            j = int(np.argmax(np.abs(load) - capacity))
            return self._refuse(f"load torque refused: {load[j]:.2f} N·m at the {self.joints[j]} "
                                f"is more than the actuator delivers ({capacity[j]:.2f} N·m)")
        self.mode, self.load_torque = mode, load
        return Ack(True, self.tick_count)

    def set_patient_cue(self, target: np.ndarray, velocity: np.ndarray | None = None,
                        push: np.ndarray | None = None, completed: int | None = None) -> Ack:
        """What the simulated patient is asked to do: follow `target` (rad,
        rad/s) and push with `push` (N·m); `completed` repetitions so far set
        their fatigue. Real devices have no such input."""
        if completed is not None:
            if completed < 0:
                return self._refuse("cue refused: completed repetitions must be >= 0")
            self.patient.repetitions_done = int(completed)
        target_v = self._vector(target, "cue")
        velocity_v = self._vector(velocity, "cue velocity")
        push_v = self._vector(push, "cue push")
        for v in (target_v, velocity_v, push_v):
            if isinstance(v, str):
                return self._refuse(v)
        self.cue = (target_v, velocity_v, push_v)
        return Ack(True, self.tick_count)

    def set_assist_gain(self, joint: int | str, gain: float) -> Ack:
        self.supervisor.heard_from_session()
        j = self._joint_index(joint)
        if j is None:
            return self._refuse(f"assist gain refused: no joint {joint!r} on {self.kind}")
        if not (np.isfinite(gain) and 0.0 <= gain <= 1.0):
            return self._refuse(f"assist gain for {self.joints[j]} refused: {gain} is outside "
                                "[0, 1] (0–100 %)")
        self.assist_gain[j] = gain
        return Ack(True, self.tick_count)

    def set_range_of_motion(self, joint: int | str, low: float, high: float) -> Ack:
        self.supervisor.heard_from_session()
        j = self._joint_index(joint)
        if j is None:
            return self._refuse(f"range of motion refused: no joint {joint!r} on {self.kind}")
        _, events = self.supervisor.set_range_of_motion(j, low, high)
        return self._ack(events)

    def start(self) -> Ack:
        self.supervisor.heard_from_session()
        if self.supervisor.holding:
            reason = "emergency stop is active" if self.supervisor.estop else \
                self.supervisor.fault or "the session is silent"
            return self._refuse(f"start refused: {reason}; clear it first")
        if self.run_state != RunState.RUNNING:
            self.physics.reset()
        self.run_state = RunState.RUNNING
        return Ack(True, self.tick_count)

    def pause(self) -> Ack:
        self.supervisor.heard_from_session()
        self.run_state = RunState.PAUSED
        return Ack(True, self.tick_count)

    def stop(self) -> Ack:
        self.supervisor.heard_from_session()
        self.run_state = RunState.STOPPED
        return Ack(True, self.tick_count)

    def emergency_stop(self, source: str = "console") -> Ack:
        return self._ack(self.supervisor.emergency_stop(source))

    def clear_emergency_stop(self, source: str = "console") -> Ack:
        self.supervisor.heard_from_session()
        return self._ack(self.supervisor.clear(source))

    def keep_alive(self) -> None:
        self.supervisor.heard_from_session()

    # ------------------------------------------------------------ what a session reads

    @property
    def limits(self) -> SafetyLimits:
        return self.supervisor.limits

    @property
    def range_of_motion(self) -> np.ndarray:
        return self.supervisor.range_of_motion

    @property
    def estop(self) -> bool:
        return self.supervisor.estop

    @property
    def fault(self) -> str | None:
        return self.supervisor.fault

    @property
    def command_unit(self) -> str:
        return self.physics.command_unit

    @property
    def torque_capacity(self) -> np.ndarray:
        return self.physics.torque_capacity

    def reference(self) -> tuple[np.ndarray, np.ndarray]:
        """The reference as extrapolated now (rad) and its rate (rad/s)."""
        ahead = (self.tick_count - self._setpoint_tick) * self.dt
        return self.target + self.target_velocity * ahead, self.target_velocity.copy()

    def session_speaks(self) -> None:
        """A command is the session speaking: a watchdog hold ends now, not at the
        next tick (a START after a silence is not refused for the silence)."""
        self.supervisor.heard_from_session()
        self.supervisor.flags &= ~int(SafetyFlag.WATCHDOG)

    # ------------------------------------------------------------ the loop

    @property
    def time(self) -> float:
        return self.tick_count * self.dt

    def tick(self) -> np.ndarray:
        """One control period; returns the sample (a view: copy to keep it)."""
        physics, sup, m = self.physics, self.supervisor, self._measured
        self._emit(sup.check(m.angle, m.velocity, self.dt))
        push = np.zeros(len(self.joints))
        # A device that is not running, or is stopped for safety, holds its joints
        # with the brakes as well as its controller: the brakes are what stop a
        # moving limb within a fraction of a second, which the actuators cannot.
        brake = 1.0 if (sup.holding or self.run_state != RunState.RUNNING) else 0.0
        if brake:
            if self._hold_angle is None:
                self._hold_angle = m.angle.copy()
            setpoint = self._hold_angle
            command = physics.hold(m, setpoint, self.dt)
            # the patient is told to stop too, and does so after their reaction delay
            cue, cue_rate = setpoint, np.zeros_like(setpoint)
        else:
            self._hold_angle = None
            ahead = (self.tick_count - self._setpoint_tick) * self.dt
            wanted = self.target + self.target_velocity * ahead
            setpoint = sup.clamp_setpoint(wanted)
            rate, accel = self.target_velocity, self.target_acceleration
            if setpoint is not wanted:  # clamped: no motion through the limit
                inside = setpoint == wanted
                rate, accel = np.where(inside, rate, 0.0), np.where(inside, accel, 0.0)
            control = ControlInput(self.mode, setpoint, rate, accel, self.assist_gain,
                                   self.load_torque, sup.range_of_motion, self.dt)
            command = physics.control(m, control)
            cue, cue_rate = setpoint, rate
            if self.cue is not None:
                cue, cue_rate, push = self.cue
                clamped = sup.clamp_setpoint(cue)
                if clamped is not cue:
                    cue_rate = np.where(clamped == cue, cue_rate, 0.0)
                    cue = clamped
        command = sup.cap_command(command)
        human = self.patient.torque(m.angle, m.velocity, cue, cue_rate,
                                    physics.static_torque(m.angle), push)
        physics.inputs(command, human, brake, self.plant.inputs)
        self.plant.write()
        self.plant.advance()
        self.tick_count += 1
        self._measured = m = physics.measure(self.plant.read())
        return self._fill_sample(m, setpoint, command, human)

    def _fill_sample(self, m: Any, setpoint: np.ndarray, command: np.ndarray,
                     human: np.ndarray) -> np.ndarray:
        values = [self.time, float(self.supervisor.flags), float(self.run_state)]
        device_torque, human_torque = m.device_torque.tolist(), human.tolist()
        for fields in zip(m.angle.tolist(), m.velocity.tolist(), setpoint.tolist(),
                          device_torque, human_torque, command.tolist(), strict=True):
            values.extend(fields)  # per joint: the six JOINT_FIELDS, in order
        values.extend(m.sensors.tolist())
        for h, d in zip(human_torque, device_torque, strict=True):
            total = abs(h) + abs(d)
            values.append(abs(h) / total if total > 0 else 0.0)
        self.sample[:] = values
        return self.sample

    def close(self) -> None:
        self.plant.close()
