"""A simulated device backed by its virtual-device FMU (plant + C firmware + wearer).

The firmware (fmus/c/firmware/) runs the 1 kHz loop inside the FMU: supervisor,
controller, run states, the simulated wearer. This class is only the device's
command surface, as a session sees it: each command is checked here for the
refusal the therapist reads (a reason in words), then handed to the FMU as the
inputs and counters of fmus/virtual_device.py, taking effect at the next tick.
`step_batch()` advances one state batch (10 ticks) with one fmi3DoStep; `tick()`
advances one tick (bit-identical to stepping the batch whole). Rows have the
channels of `telemetry_channels`: t, safety, run state, the joint fields, the
sensors, and each joint's effort share |τ_h| / (|τ_h| + |τ_device|).

Design stays in Python and reaches the firmware as parameters: the wearer's
neuromuscular gains and strength (sessions/simulated_patient.py) and the plant's
patient-scaled parameters.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave, fmi3Float64, fmi3ValueReference

from fmus import virtual_device as vd
from fmus.build import fmu_path
from fmus.devices import device as device_spec
from sessions.controllers.firmware_parameters import designed_parameters
from sessions.device_interface import JOINT_FIELDS, Ack, ControlMode, RunState, SafetyFlag
from sessions.plant import unpacked
from sessions.safety import SafetyEvent, SafetyLimits
from sessions.simulated_patient import (
    INTRINSIC_SHARE,
    MuscleGains,
    PatientProfile,
    tissue_parameters,
)

CONTROL_PERIOD = vd.CONTROL_PERIOD


class DeviceError(RuntimeError):
    """The virtual-device FMU refused a call; the message carries its own log."""


def telemetry_channels(joints: tuple[str, ...], sensors: tuple[str, ...]) -> tuple[str, ...]:
    """Names of the float64 channels of one row, in order."""
    per_joint = tuple(f"{j}_{f}" for j in joints for f in JOINT_FIELDS)
    shares = tuple(f"{j}_effort_share" for j in joints)
    return ("t", "safety", "run_state") + per_joint + sensors + shares


def wearer_parameters(profile: PatientProfile, joints: tuple[str, ...],
                      sides: tuple[tuple[str, ...], ...], inertia: np.ndarray,
                      flexion_sign: float) -> dict[str, Any]:
    """The simulated wearer's FMU parameters from their profile (the design side)."""
    gains = MuscleGains.for_limb(np.asarray(inertia, float), profile.reaction_delay)
    return tissue_parameters(profile, joints, sides, flexion_sign) | {
            "wearer_kp": gains.kp, "wearer_kd": gains.kd, "wearer_ki": gains.ki,
            "wearer_intrinsic_share": INTRINSIC_SHARE,
            "wearer_reaction_delay": profile.reaction_delay,
            "wearer_noise_torque": profile.noise_torque,
            "wearer_noise_time_constant": profile.noise_time_constant,
            "wearer_fatigue_per_repetition": profile.fatigue_per_repetition,
            "wearer_seed": profile.seed}


# the protocol's commands: the virtual device's inputs (fmus/virtual_device.py)
INPUTS = ("setpoint", "setpoint_velocity", "setpoint_count", "setpoint_stamp", "mode",
          "load_torque", "assist_gain", "range_low", "range_high", "range_count",
          "run_command", "run_count", "estop", "clear_count", "heard_count", "cue_active",
          "cue_target", "cue_velocity", "cue_push", "repetitions_done")
_OK = 0
_STAMP_REFUSALS = (vd.REQUEST_STAMP_AHEAD, vd.REQUEST_STAMP_STALE, vd.REQUEST_STAMP_BEHIND)
_FLAG_WATCHDOG = int(SafetyFlag.WATCHDOG)


@dataclass
class VirtualDevice:
    """`profile` None: a passive wearer, who puts no torque of their own (the FMU's
    defaults; the papers' simulations lift or move a limp limb). `dt` (s) is the
    firmware's control period, the devices' 1 ms unless a law is run at its
    document's own period."""

    kind: str
    parameters: Any
    profile: PatientProfile | None = field(default_factory=PatientProfile)
    dt: float = CONTROL_PERIOD
    options: dict[str, Any] = field(default_factory=dict)
    on_event: Callable[[int, SafetyEvent], None] | None = None

    def __post_init__(self) -> None:
        self.spec = device_spec(self.kind)
        self.joints = self.spec.joints
        self.command_unit = self.spec.command_unit
        self.channels = telemetry_channels(self.joints, self.spec.sensors)
        self.events: list[tuple[int, SafetyEvent]] = []
        self.log: list[str] = []
        self.tick_count = 0
        self.fault: str | None = None
        self._estop = False
        self._open()

    # ------------------------------------------------------------ the FMU

    def _open(self) -> None:
        spec = self.spec
        path = fmu_path(spec.device_model_name)
        self._unzipdir, md = unpacked(path)
        self._variables = {v.name: v for v in md.modelVariables}
        self._sizes = {v.name: math.prod(int(d.start) for d in v.dimensions) if v.dimensions
                       else 1 for v in md.modelVariables}
        unknown = sorted(set(self.options) - set(self._variables) - {"side"})
        if unknown:
            raise ValueError(f"{self.kind} virtual device has no options {unknown}")
        self._fmu = FMU3Slave(guid=md.guid, unzipDirectory=self._unzipdir,
                              modelIdentifier=md.coSimulation.modelIdentifier,
                              instanceName=self.kind)
        self._fmu.instantiate(loggingOn=True, logMessage=self._log_message)
        self._set_fn = self._fmu._functions["fmi3SetFloat64"]
        self._get_fn = self._fmu._functions["fmi3GetFloat64"]
        self._step_fn = self._fmu._functions["fmi3DoStep"]
        self._instance = self._fmu.component
        # doStep's out-arguments, made once: the loop passes the same pointers each batch
        self._step_out = tuple(ctypes.pointer(ctypes.c_bool()) for _ in range(3)) + (
            ctypes.pointer(fmi3Float64()),)
        self._fmu.enterInitializationMode(startTime=0.0)
        values: dict[str, Any] = {k: float(v) for k, v in
                                  dataclasses.asdict(self.parameters).items()
                                  if k in self._variables}
        inertia = spec.joint_inertia(self.parameters)
        if self.profile is not None:
            values |= wearer_parameters(self.profile, self.joints,
                                        spec.wearer_sides(self.options.get("side", "right")),
                                        inertia, spec.flexion_sign)
        values |= designed_parameters(self._variables, inertia)
        values["control_period"] = self.dt
        # options naming firmware parameters override their defaults (e.g. speed_cap)
        values |= {k: v for k, v in self.options.items() if k in self._variables}
        self.set(**values)
        try:
            self._fmu.exitInitializationMode()
        except FMICallException:
            # the firmware's own words for a parameter combination it cannot run
            self._fmu.freeInstance()
            detail = self.log[-1] if self.log else "no message"
            raise DeviceError(f"{self.kind} virtual device: {detail}") from None
        self._width = vd.telemetry_width(len(self.joints), len(spec.sensors))
        if self._width != len(self.channels):  # the FMU's row layout is telemetry_channels
            raise DeviceError(f"{self.kind} virtual device: rows of {self._width} values, "
                              f"{len(self.channels)} channels")
        # the batch read, in one call: its rows as recorded, events, event_count,
        # events_lost
        self._batch = self._reader("telemetry", "events", "event_count", "events_lost")
        # the rows of a batch of 1..BATCH ticks, as views of that read's buffer
        self._batch_rows = {k: self._batch[3][:k * self._width].reshape(k, self._width)
                            for k in range(1, vd.BATCH + 1)}
        # the firmware's answer to each kind of request: (status, joint)
        self._requests = {what: self._reader(f"{what}_request")[:2]
                          for what in ("setpoint", "mode", "cue")}
        # Every command input in one buffer, sent whole by one fmi3SetFloat64
        # before the next step when a command changed it.
        self._in_vrs, in_buffer, _, self._in = self._reader(*INPUTS)
        self._in_buffer = in_buffer
        self._slices: dict[str, slice] = {}
        at = 0
        for name in INPUTS:
            self._slices[name] = slice(at, at + self._sizes[name])
            at += self._sizes[name]
        self._check(self._get_fn(self._instance, self._in_vrs, len(INPUTS), in_buffer, at),
                    "reading the inputs")
        self._dirty = False
        # (tick, velocity bytes) the firmware last accepted a velocity request at
        self._accepted_velocity: tuple[int, bytes] | None = None
        n = len(self.joints)
        self._zeros = np.zeros(n)  # an omitted vector; shared, so read-only
        self._zeros.flags.writeable = False
        self._mechanical = np.array(self.get("mechanical_range")).reshape(n, 2)
        self._command_cap = np.array(self.get("command_cap"))
        self.torque_capacity = np.array(self.get("torque_capacity"))
        self._speed_cap = np.array(self.get("speed_cap"))
        self._margin, self._watchdog = self.get("safety_margin", "watchdog_timeout")
        self.range_of_motion = np.array(self.get("range_of_motion")).reshape(n, 2)
        self._last_flags = 0
        self._run_state = RunState.IDLE
        self._setpoint_seq = 1  # the sample whose setpoint is the reference in force's
        self._setpoint_accepted_at: int | None = None  # tick_count then

    def _log_message(self, _env: Any, _status: int, _category: bytes, message: bytes) -> None:
        self.log.append(message.decode(errors="replace"))

    def _check(self, status: int, what: str) -> None:
        if status != _OK:
            detail = self.log[-1] if self.log else "no message"
            raise DeviceError(f"{self.kind} virtual device: {what} failed: {detail}")

    def _reader(self, *names: str) -> tuple[Any, Any, int, np.ndarray]:
        vrs = (fmi3ValueReference * len(names))(*[self._variables[n].valueReference
                                                  for n in names])
        total = sum(self._sizes[n] for n in names)
        buffer = (fmi3Float64 * total)()
        return vrs, buffer, total, np.frombuffer(buffer, dtype=np.float64)

    def set(self, **values: Any) -> None:
        """Set variables by name (scalars, or sequences for arrays)."""
        names = list(values)
        flat = np.concatenate([np.atleast_1d(np.asarray(values[n], float)).ravel()
                               for n in names])
        for n in names:
            if np.size(values[n]) != self._sizes[n]:
                raise ValueError(f"{n}: {self._sizes[n]} values expected")
        vrs = (fmi3ValueReference * len(names))(*[self._variables[n].valueReference
                                                  for n in names])
        arr = (fmi3Float64 * flat.size)(*flat.tolist())
        # the FMU's own message names the variable it refused
        what = names[0] if len(names) == 1 else f"{len(names)} variables"
        self._check(self._set_fn(self._instance, vrs, len(names), arr, flat.size),
                    f"setting {what}")

    def get(self, *names: str) -> list[float]:
        vrs, buffer, total, _ = self._reader(*names)
        self._check(self._get_fn(self._instance, vrs, len(names), buffer, total), "get")
        return list(buffer)

    def _input(self, name: str) -> np.ndarray:
        """An input's values as they will be sent (a view)."""
        return self._in[self._slices[name]]

    def _write(self, name: str, value: Any) -> None:
        self._in[self._slices[name]] = value
        self._dirty = True

    def _count(self, name: str) -> None:
        self._in_buffer[self._slices[name].start] += 1.0  # a scalar: no numpy slice
        self._dirty = True

    def _flush(self) -> None:
        if self._dirty:
            status = self._set_fn(self._instance, self._in_vrs, len(INPUTS), self._in_buffer,
                                  len(self._in))
            if status != _OK:
                self._check(status, "setting the commands")
            self._dirty = False

    # ------------------------------------------------------------ commands

    def _emit(self, events: list[SafetyEvent], tick: int | None = None) -> None:
        for e in events:
            at = self.tick_count if tick is None else tick
            self.events.append((at, e))
            if self.on_event:
                self.on_event(at, e)

    def _refuse(self, message: str) -> Ack:
        return Ack(False, self.tick_count, message)

    def _joint_index(self, joint: int | str) -> int | None:
        if isinstance(joint, str):
            return self.joints.index(joint) if joint in self.joints else None
        return joint if 0 <= joint < len(self.joints) else None

    def _vector(self, values: Any, what: str) -> np.ndarray | str:
        n = len(self.joints)
        v = self._zeros if values is None else np.asarray(values, float)
        if v.shape != (n,):
            return f"{what} refused: expected {n} values, got {v.size}"
        if not all(map(math.isfinite, v.tolist())):
            return f"{what} refused: not a finite number"
        return v

    def keep_alive(self) -> None:
        self._count("heard_count")

    def set_setpoint(self, target: Any, velocity: Any = None, valid_from: int | None = None
                     ) -> Ack:
        """New reference (rad, rad/s) for every joint. `valid_from`: the sample (tick
        index) it is valid for, whose setpoint is `target` itself, later ones extrapolated
        from it (docs/device-protocol.md §5.1's stamp: a setpoint that comes late then
        continues the reference instead of setting it back by its lateness); None: from
        this tick on, the sample `tick_count + 1`. The firmware refuses a stamp after the
        next sample, older than its watchdog time or before the reference in force's."""
        self.keep_alive()
        target_v = self._vector(target, "setpoint")
        velocity_v = self._vector(velocity, "setpoint velocity")
        for v in (target_v, velocity_v):
            if isinstance(v, str):
                return self._refuse(v)
        if valid_from is not None and not (0 <= valid_from <= 2**53
                                           and float(valid_from).is_integer()):
            return self._refuse(f"setpoint refused: its stamp {valid_from!r} is not a sample "
                                "index")
        if valid_from is not None and self._setpoint_accepted_at == self.tick_count \
                and valid_from < self._setpoint_seq:
            # the firmware reads one setpoint per tick, so it cannot know of the one
            # accepted before this one for the same tick, whose stamp is in force
            return self._refuse(self._stamp_refusal(vd.REQUEST_STAMP_BEHIND, valid_from))
        stamp = vd.UNSTAMPED if valid_from is None else float(valid_from)
        # a stamp's verdict changes with every setpoint: asked each time
        refused = self._requested("setpoint", {"setpoint": target_v,
                                               "setpoint_velocity": velocity_v,
                                               "setpoint_stamp": np.array([stamp])},
                                  cached=valid_from is None)
        if refused:
            return self._refuse(refused)
        self._count("setpoint_count")
        self._setpoint_seq = self.tick_count + 1 if valid_from is None else int(valid_from)
        self._setpoint_accepted_at = self.tick_count
        return Ack(True, self.tick_count)

    def _requested(self, what: str, values: dict[str, np.ndarray], cached: bool = True
                   ) -> str | None:
        """Hand `values` to the firmware's inputs and ask it (its `<what>_request` output)
        whether it accepts them; None if it does, else why not, the inputs put back.
        `cached`: a velocity the firmware accepted at this tick is not asked again."""
        slices, inputs = self._slices, self._in
        velocity = values.get(f"{what}_velocity")
        verdict = None if velocity is None else (self.tick_count, velocity.tobytes())
        if cached and verdict is not None and verdict == self._accepted_velocity:
            # The firmware accepted this velocity (fw_motion_request) since the last tick,
            # and only a tick changes its verdict: a cue at the setpoint's rate, the
            # common case, is not asked again. Its inputs go with the next step.
            for name, value in values.items():
                inputs[slices[name]] = value
            self._dirty = True
            return None
        before = inputs.copy()  # one copy of every input: what a refusal puts back
        for name, value in values.items():
            inputs[slices[name]] = value
        self._dirty = True
        self._flush()
        vrs, answer = self._requests[what]
        status = self._get_fn(self._instance, vrs, 1, answer, 2)
        if status != _OK:
            self._check(status, f"reading the {what} request")
        status, joint = int(answer[0]), int(answer[1])
        if status == vd.REQUEST_OK:
            if verdict is not None:
                self._accepted_velocity = verdict
            return None
        inputs[:] = before  # only `values` changed since the copy
        self._dirty = True  # the firmware still holds the refused values: send these back
        if status == vd.REQUEST_FAULT:
            reason = self.fault or "a safe stop is latched"
            return f"{what} refused: {reason}; clear the fault first"
        if status in _STAMP_REFUSALS:
            return self._stamp_refusal(status, float(values["setpoint_stamp"][0]))
        name = self.joints[joint]
        if status == vd.REQUEST_TOO_FAST:
            asked, bound = values[f"{what}_velocity"][joint], self._speed_cap[joint]
            return (f"{what} refused: velocity {asked:.4g} rad/s at the {name} is beyond its "
                    f"speed limit ({bound:.4g} rad/s)")
        asked, bound = values["load_torque"][joint], self.torque_capacity[joint]
        return (f"{what} refused: load {asked:.4g} N·m at the {name} is beyond its actuator "
                f"capacity ({bound:.4g} N·m)")

    def _stamp_refusal(self, status: int, stamp: float) -> str:
        """Why the firmware refused a setpoint stamped `stamp`, in words."""
        following = self.tick_count + 1
        said = f"setpoint refused: stamped for sample {stamp:.0f}"
        if status == vd.REQUEST_STAMP_AHEAD:
            return f"{said}, after this device's next sample {following}"
        if status == vd.REQUEST_STAMP_STALE:
            return (f"{said}, {(following - stamp) * self.dt * 1e3:.0f} ms before this "
                    f"device's next sample {following}: older than its "
                    f"{self._watchdog * 1e3:.0f} ms watchdog time")
        return f"{said}, before the reference in force (from sample {self._setpoint_seq})"

    def reference(self, at: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The reference as the firmware extrapolates it for sample `at` (rad; None: the
        next one, `tick_count + 1`) and its rate (rad/s)."""
        ahead = ((self.tick_count + 1 if at is None else at) - self._setpoint_seq) * self.dt
        velocity = self._input("setpoint_velocity").copy()
        return self._input("setpoint") + velocity * ahead, velocity

    @property
    def estop(self) -> bool:
        return self._estop

    @property
    def run_state(self) -> RunState:
        return self._run_state

    def set_mode(self, mode: ControlMode | int, load_torque: Any = None) -> Ack:
        """Switch the controller (ASSIST, POSITION, TORQUE with a load, N·m)."""
        self.keep_alive()
        try:
            mode = ControlMode(mode)
        except ValueError:
            return self._refuse(f"mode refused: unknown control mode {mode!r}")
        load = self._vector(load_torque, "load torque")
        if isinstance(load, str):
            return self._refuse(load)
        refused = self._requested("mode", {"mode": np.array([float(mode)]), "load_torque": load})
        if refused:
            return self._refuse(refused)
        return Ack(True, self.tick_count)

    def set_patient_cue(self, target: Any, velocity: Any = None, push: Any = None,
                        completed: int | None = None, relaxed: bool = False,
                        maximal: bool = False) -> Ack:
        """What the simulated wearer is asked to do: follow `target` (rad, rad/s) and push
        with `push` (N·m); `completed` repetitions so far set their fatigue. `relaxed`:
        they put no voluntary torque at all (a passive test); only their tissue and
        reflexes resist. `maximal`: a maximal effort, `push` being the share in [-1, 1]
        of their maximal voluntary torque in each joint's + or − direction (a strength
        test asks for the person's maximum, whatever the device's actuators give)."""
        if relaxed and maximal:
            return self._refuse("cue refused: a patient cannot relax and give a maximal "
                                "effort at once")
        if completed is not None:
            if completed < 0:
                return self._refuse("cue refused: completed repetitions must be >= 0")
            self._write("repetitions_done", float(int(completed)))
        target_v = self._vector(target, "cue")
        velocity_v = self._vector(velocity, "cue velocity")
        push_v = self._vector(push, "cue push")
        for v in (target_v, velocity_v, push_v):
            if isinstance(v, str):
                return self._refuse(v)
        if maximal and np.abs(push_v).max() > 1.0:
            return self._refuse(f"cue refused: a maximal effort's share {push_v.tolist()} is "
                                "outside [-1, 1]")
        refused = self._requested("cue", {"cue_velocity": velocity_v})
        if refused:
            return self._refuse(refused)
        self._write("cue_target", target_v)
        self._write("cue_push", push_v)
        self._write("cue_active", 3.0 if maximal else 2.0 if relaxed else 1.0)
        return Ack(True, self.tick_count)

    def set_assist_gain(self, joint: int | str, gain: float) -> Ack:
        self.keep_alive()
        j = self._joint_index(joint)
        if j is None:
            return self._refuse(f"assist gain refused: no joint {joint!r} on {self.kind}")
        if not (np.isfinite(gain) and 0.0 <= gain <= 1.0):
            return self._refuse(f"assist gain for {self.joints[j]} refused: {gain} is outside "
                                "[0, 1] (0–100 %)")
        gains = self._input("assist_gain").copy()
        gains[j] = gain
        self._write("assist_gain", gains)
        return Ack(True, self.tick_count)

    def set_range_of_motion(self, joint: int | str, low: float, high: float) -> Ack:
        """The firmware clamps the range into the mechanical one (or refuses it); the
        FMU says which before the range takes effect at the next tick."""
        self.keep_alive()
        j = self._joint_index(joint)
        if j is None:
            return self._refuse(f"range of motion refused: no joint {joint!r} on {self.kind}")
        name = self.joints[j]
        if not (np.isfinite(low) and np.isfinite(high)) or low >= high:
            return self._refuse(f"range of motion for {name} refused: need low < high, got "
                                f"[{low:.3f}, {high:.3f}] rad")
        lows, highs = self._input("range_low").copy(), self._input("range_high").copy()
        before = lows[j], highs[j]
        lows[j], highs[j] = np.clip([low, high], -1e3, 1e3)
        self._write("range_low", lows)
        self._write("range_high", highs)
        self._flush()
        status = self.get("range_request_status")[j]
        got = self.get("range_requested")[2 * j:2 * j + 2]
        if status < 0:
            lows[j], highs[j] = before
            self._write("range_low", lows)
            self._write("range_high", highs)
            lo_mech, hi_mech = self._mechanical[j]
            return self._refuse(f"range of motion for {name} refused: [{low:.3f}, {high:.3f}] "
                                f"rad lies outside the mechanical range [{lo_mech:.3f}, "
                                f"{hi_mech:.3f}] rad")
        self._count("range_count")
        self.range_of_motion[j] = got
        if status > 0:
            event = SafetyEvent("rom_clamp", f"range of motion for {name} clamped to the "
                                f"mechanical range: [{got[0]:.3f}, {got[1]:.3f}] rad", name)
            self._emit([event])
            return Ack(True, self.tick_count, event.message)
        return Ack(True, self.tick_count)

    @property
    def mode(self) -> ControlMode:
        return ControlMode(int(self._input("mode")[0]))

    @property
    def repetitions_done(self) -> int:
        """Repetitions the wearer was told of (their fatigue)."""
        return int(self._input("repetitions_done")[0])

    @property
    def assist_gain(self) -> np.ndarray:
        """k_g per joint as last commanded."""
        return self._input("assist_gain").copy()

    @property
    def holding(self) -> bool:
        """True while the device must hold still (e-stop, fault or watchdog)."""
        return self._estop or self.fault is not None or bool(self._last_flags & _FLAG_WATCHDOG)

    def _run(self, state: RunState) -> None:
        self._write("run_command", float(state))
        self._count("run_count")
        self._run_state = state

    def start(self) -> Ack:
        """Run. Refused while an e-stop or a fault is latched (the firmware would not run);
        a watchdog hold is no reason: START is the session speaking, so it ends the hold
        at the tick it takes effect (docs/device-protocol.md §5.3)."""
        self.keep_alive()
        if self._estop or self.fault is not None:
            reason = "emergency stop is active" if self._estop else self.fault
            return self._refuse(f"start refused: {reason}; clear it first")
        self._run(RunState.RUNNING)
        return Ack(True, self.tick_count)

    def pause(self) -> Ack:
        self.keep_alive()
        self._run(RunState.PAUSED)
        return Ack(True, self.tick_count)

    def stop(self) -> Ack:
        self.keep_alive()
        self._run(RunState.STOPPED)
        return Ack(True, self.tick_count)

    def emergency_stop(self, source: str = "console") -> Ack:
        events = []
        if not self._estop:
            self._estop = True
            self._write("estop", 1.0)
            events.append(SafetyEvent("estop", f"emergency stop from {source}: the device holds"))
        self._emit(events)
        return Ack(True, self.tick_count, "; ".join(e.message for e in events))

    def clear_emergency_stop(self, source: str = "console") -> Ack:
        self.keep_alive()
        events = []
        if self._estop or self.fault is not None:
            self._estop, self.fault = False, None
            self._write("estop", 0.0)
            self._count("clear_count")
            events.append(SafetyEvent("cleared", f"emergency stop and faults cleared by {source}"))
        self._emit(events)
        return Ack(True, self.tick_count, "; ".join(e.message for e in events))

    @property
    def limits(self) -> SafetyLimits:
        return SafetyLimits(joints=self.joints,
                            mechanical_range=tuple(map(tuple, self._mechanical.tolist())),
                            command_cap=tuple(self._command_cap.tolist()),
                            speed_cap=tuple(self._speed_cap.tolist()),
                            margin=self._margin, watchdog=self._watchdog)

    # ------------------------------------------------------------ the loop

    @property
    def time(self) -> float:
        return self.tick_count * self.dt

    def _advance(self, ticks: int) -> np.ndarray:
        if self._dirty:
            self._flush()
        t = self.tick_count * self.dt
        status = self._step_fn(self._instance, t, ticks * self.dt, True, *self._step_out)
        if status != _OK:
            self._check(status, f"doStep at t = {t:.6f} s")
        vrs, buffer, total, values = self._batch
        status = self._get_fn(self._instance, vrs, 4, buffer, total)
        if status != _OK:
            self._check(status, "reading the batch")
        rows = self._batch_rows[ticks].copy()  # a copy: the buffer is the next batch's
        self.tick_count += ticks
        # scalars straight from the ctypes buffer: no numpy call for a number
        self._last_flags = int(buffer[(ticks - 1) * self._width + 1])
        events_at = vd.BATCH * self._width
        n_events = int(buffer[events_at + 4 * vd.MAX_EVENTS])
        if n_events:
            self._report(values[events_at:events_at + 4 * n_events].reshape(-1, 4))
        return rows

    def _report(self, events: np.ndarray) -> None:
        for tick, code, joint, value in events.tolist():
            self._emit([self._event(int(code), int(joint), value)], int(tick))

    def _event(self, code: int, j: int, value: float) -> SafetyEvent:
        if code == vd.EVENT_WATCHDOG:
            return SafetyEvent("watchdog", f"no command from the session for "
                               f"{self._watchdog:.2f} s: holding the joints where they are")
        if code == vd.EVENT_WATCHDOG_CLEARED:
            return SafetyEvent("cleared", "session is back: watchdog hold released")
        if code == vd.EVENT_OUT_OF_RANGE:
            name = self.joints[j]
            lo, hi = self.range_of_motion[j]
            reason = (f"{name} at {math.degrees(value):.1f}° is more than "
                      f"{math.degrees(self._margin):.0f}° outside the allowed range "
                      f"[{math.degrees(lo):.1f}°, {math.degrees(hi):.1f}°]")
        elif code == vd.EVENT_OVER_VELOCITY:
            name = self.joints[j]
            reason = (f"{name} moved at {value:.2f} rad/s, above its cap of "
                      f"{self._speed_cap[j]:.2f} rad/s")
        else:
            name, reason = None, "measurement is not a number (sensor fault)"
        self.fault = reason
        return SafetyEvent("safe_stop", f"safe stop: {reason}; the device holds", name)

    def tick(self) -> np.ndarray:
        """One control period; returns its row."""
        return self._advance(1)[0]

    def step_batch(self, ticks: int = vd.BATCH) -> np.ndarray:
        """One state batch (BATCH control periods, or fewer: 1..BATCH) with one
        fmi3DoStep; returns its rows."""
        return self._advance(ticks)

    def close(self) -> None:
        self._fmu.terminate()
        self._fmu.freeInstance()


def simulated_device(kind: str, parameters: Any, profile: PatientProfile | None = None,
                     options: dict[str, Any] | None = None) -> VirtualDevice:
    """The simulated device of a kind: its virtual-device FMU."""
    return VirtualDevice(kind, parameters, profile or PatientProfile(), options=dict(options or {}))
