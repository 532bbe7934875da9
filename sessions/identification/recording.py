"""What the wearer sensed and was asked to do at every control tick of a stored session,
rebuilt from its telemetry and its device-command log, with the torque they put.

The firmware computes the wearer's torque at the start of each tick from the measurement
at the end of the previous one (fmus/c/firmware/device.c), so tick k's inputs are sample
k − 1's angle and velocity. The wearer follows the protocol's patient cue (logged as
`set_patient_cue` with the tick it took effect after) while the device runs, and the
angle the device holds while it brakes. Their internal model of the limb's weight is the
rigid-body gravity torque at the sensed posture. The recorded human torque is the
simulated wearer's (a real device's would be the twin's estimate, sessions/human_torque.py).
"""

from __future__ import annotations

import dataclasses
import sqlite3
from dataclasses import dataclass
from typing import Any

import numpy as np

from fmus.devices import device as device_spec
from sessions import store
from sessions.device_interface import HOLDING_FLAGS, RunState
from sessions.telemetry import read_telemetry


@dataclass(frozen=True)
class WearerRecording:
    """One session's wearer inputs and output, rows are ticks and columns joints
    (rad, rad/s, N·m)."""

    session_id: int
    kind: str
    joints: tuple[str, ...]
    dt: float  # s, the control period
    inertia: np.ndarray  # kg·m² per joint, what the wearer's own gains are scaled to
    angle: np.ndarray  # sensed: the previous sample's
    velocity: np.ndarray
    target: np.ndarray  # what they were asked to follow
    target_velocity: np.ndarray
    push: np.ndarray
    static_torque: np.ndarray  # gravity at the sensed posture
    repetitions: np.ndarray  # repetitions done (their fatigue), per tick
    relaxed: np.ndarray  # int32, 1 while told to relax
    human_torque: np.ndarray  # what they put, per tick
    device_torque: np.ndarray
    motor_command: np.ndarray  # held over the tick, in the device's command unit
    measured_angle: np.ndarray  # the sample's own (end of tick) angle and velocity
    measured_velocity: np.ndarray
    parameters: Any  # the device's model parameters
    sensors: dict[str, np.ndarray]  # the device's own channels (motor voltage, …), per sample


def device_parameters(model: dict[str, Any]) -> Any:
    """The device's parameter set stored with a session."""
    spec = device_spec(model["kind"])
    return dataclasses.replace(spec.default_parameters(), **model["parameters"])


def gravity_torque(kind: str, parameters: Any, angle: np.ndarray) -> np.ndarray:
    """Static joint torques (N·m) per row of `angle`, in the device's joint convention."""
    spec = device_spec(kind)
    zero = np.zeros_like(angle.T)
    q, v, a = (np.asarray(x, float) for x in spec.to_rigid(angle.T, zero, zero))
    tau = spec.rigid_body(parameters).inverse_dynamics_columns(q, v, a)
    return np.ascontiguousarray(np.asarray(spec.from_rigid(tau)).T)


def _held(n_ticks: int, commands: list[store.DeviceCommand], width: int, pick: Any,
          start: np.ndarray) -> np.ndarray:
    """A value per tick that each command sets from the tick after its ack on."""
    out = np.empty((n_ticks, width))
    value, at = np.asarray(start, float), 0
    for c in commands:
        begin = min(max(c.tick, 0), n_ticks)
        out[at:begin] = value
        value, at = pick(c.arguments, value), begin
    out[at:] = value
    return out


def load_recording(conn: sqlite3.Connection, session_id: int) -> WearerRecording:
    """The wearer recording of a stored session; a one-line ValueError when it has no
    telemetry."""
    session = store.get_session(conn, session_id)
    model = session.model
    kind, joints = model["kind"], tuple(model["joints"])
    n = len(joints)
    telemetry = read_telemetry(conn, session_id)
    if len(telemetry) < 2:
        raise ValueError(f"session {session_id} has no telemetry to identify from")
    ch = telemetry.channels
    if not np.array_equal(telemetry.ticks, np.arange(1, len(telemetry) + 1)):
        raise ValueError(f"session {session_id}'s telemetry has gaps; it cannot be replayed")

    def columns(field: str) -> np.ndarray:
        return np.ascontiguousarray(np.column_stack([ch[f"{j}_{field}"] for j in joints]))

    measured, rate = columns("angle"), columns("velocity")
    # tick 0 senses the plant's start, the later ticks the sample before theirs
    start_angle, start_rate = device_spec(kind).start_state(device_parameters(model))
    sensed = np.vstack([start_angle, measured[:-1]])
    sensed_rate = np.vstack([start_rate, rate[:-1]])
    ticks = len(measured)
    cues = [c for c in store.list_device_commands(conn, session_id)
            if c.command == "set_patient_cue"]
    setpoint = columns("setpoint")

    def vector(index: int) -> Any:
        return lambda args, value: (np.asarray(args[index], float)
                                    if len(args) > index and args[index] is not None
                                    else np.zeros(n))

    cue = _held(ticks, cues, n, lambda args, _: np.asarray(args[0], float), setpoint[0])
    cue_rate = _held(ticks, cues, n, vector(1), np.zeros(n))
    push = _held(ticks, cues, n, vector(2), np.zeros(n))
    done = _held(ticks, cues, 1, lambda args, v: np.array([float(args[3])])
                 if len(args) > 3 and args[3] is not None else v, np.zeros(1))[:, 0]
    relaxed = _held(ticks, cues, 1, lambda args, _: np.array([float(len(args) > 4
                                                                     and bool(args[4]))]),
                    np.zeros(1))[:, 0].astype(np.int32)
    # The firmware clamps a cue into the range of motion in force, and stops its motion
    # there (device.c): a cue past the range's end is that end to the wearer.
    spec = device_spec(kind)
    parameters = device_parameters(model)
    mechanical = spec.mechanical_ranges(parameters)
    ranges = [c for c in store.list_device_commands(conn, session_id)
              if c.command == "set_range_of_motion"]

    def in_force(args: list[Any], rom: np.ndarray) -> np.ndarray:
        j, low, high = int(args[0]), float(args[1]), float(args[2])
        out = rom.copy()
        out[j] = max(low, mechanical[j, 0]), min(high, mechanical[j, 1])
        return out.ravel()

    rom = _held(ticks, ranges, 2 * n, lambda args, v: in_force(args, v.reshape(n, 2)),
                mechanical.ravel()).reshape(ticks, n, 2)
    clamped = (cue < rom[:, :, 0]) | (cue > rom[:, :, 1])
    cue = np.clip(cue, rom[:, :, 0], rom[:, :, 1])
    cue_rate[clamped] = 0.0
    # before the first cue, and while the device brakes (not running, or its supervisor
    # holding after a safe stop, an e-stop or the watchdog), the wearer follows the setpoint
    first_cue = cues[0].tick if cues else ticks
    holding = (ch["safety"].astype(np.int64) & int(HOLDING_FLAGS)) != 0
    braking = (ch["run_state"] != RunState.RUNNING) | holding | (np.arange(ticks) < first_cue)
    cue[braking] = setpoint[braking]
    cue_rate[braking] = 0.0
    push[braking] = 0.0
    return WearerRecording(
        session_id=session_id, kind=kind, joints=joints, dt=1.0 / session.control_rate_hz,
        inertia=np.asarray(spec.joint_inertia(parameters), float),
        angle=sensed, velocity=sensed_rate, target=np.ascontiguousarray(cue),
        target_velocity=np.ascontiguousarray(cue_rate), push=np.ascontiguousarray(push),
        static_torque=gravity_torque(kind, parameters, sensed), repetitions=done,
        relaxed=relaxed, human_torque=columns("human_torque"),
        device_torque=columns("device_torque"), motor_command=columns("motor_command"),
        measured_angle=measured,
        measured_velocity=rate, parameters=parameters,
        sensors={name: ch[name] for name in spec.sensors if name in ch})
