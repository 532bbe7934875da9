"""Shadow mode: the digital twin running beside a device it does not simulate.

A real exoskeleton measures its joints' motion, the torque its actuators deliver and the
command it sends its motors; it cannot measure the wearer's effort, and it cannot tell
whether its transmission does what the model says. `ShadowTwin` is fed those measurements
(protocol samples) and estimates both.

**Human torque: model-corrected inverse dynamics.** Per control period k (sample k holds
the state at the end of the period and the torques applied during it), the rigid-body model
of device and wearer (Pinocchio RNEA on the device's URDF, with the gear-reflected rotor
inertia where there is one) gives the joint torque the measured motion needed; what the
device did not supply acted from outside:

    τ_ext[k] = M(q) q̈ + C(q, q̇) q̇ + G(q) + τ_passive(q̇) − τ_device[k]

with q, q̇ at the period's middle and q̈ the period's change of velocity. For display the
signals first pass a first-order low-pass (`filter_time_constant_s`, 2 ms by default, 0 to
disable), all with the same filter so every term carries the same lag: q̈ is thus the
filtered derivative of the measured velocity. τ_passive is the plant's own viscous terms
(joint damping, the elbow motor's friction through the gear) and, while the device holds
(not running, or an e-stop, fault or watchdog flag: the simulated devices then engage their
joint brakes), the model's brake torque. τ_device is the period's
value: the sample's own for the sit-to-stand (a servo torque held over the period and
coupled rigidly), the mean of the period's two ends for the elbow motor and the knee–ankle
springs, whose torque evolves within the period. τ_ext is the wearer plus, for the
sit-to-stand, the seat: the reported human torque subtracts the seat's reaction at the hip
(the measured `seat_reaction` normal force, and the model's friction law μ·F_n·tanh(v/v_slip)
for the friction no sensor measures) through the hip's Jacobian. Effort share =
|τ_h| / (|τ_h| + |τ_device|) per joint, as a simulated device computes its own.

**Model mismatch: re-synchronised open-loop prediction.** Every `horizon_s` (200 ms by
default) the shadow FMU's continuous state is set to the measured one (angles and rates;
for the knee–ankle SEA also the spring deflections and their rates), then the FMU is stepped
one control period per sample, driven by what the device *commanded* (the measured motor
command: the FMU's own actuator input) and by the unfiltered τ_ext. At the horizon's end,
mismatch = measured angle − predicted angle. The prediction uses τ_ext unfiltered because,
summed over a horizon, the differentiated velocity telescopes to the measured velocity
change: encoder noise does not accumulate and no filter lag enters. Since the same model
computes τ_ext and the prediction, errors in the body's parameters cancel to first order:
what remains is the difference between the torque commanded and the torque delivered, which
is zero for a transmission that does what the model says (the simulated devices: < 0.01°)
and not for backlash, a slipping belt or a failing motor. |mismatch| > `threshold` (3° by
default) at a horizon's end flags it with a message such as "knee lags the model by 4.1°
over 200 ms: backlash or transmission fault?". A sit-to-stand with 0.05 rad of backlash
lags by 1–2° over 50 ms, 3–5° over 100 ms and 5–20° over 200 ms, hence the defaults. A
horizon in which a joint touches a mechanical stop, or the device holds with its brakes,
is not judged (a stop's impact is an impulse no period-wise torque carries; a braked joint
has nothing to say about its transmission). The sit-to-stand's shadow FMU runs without its
chair (chair_height = 0): the seat's reaction is already inside τ_ext.

**The patient's fitted model.** Given one (sessions/identification/; `fitted`, and
`ShadowService.use_fitted` when a session starts for the patient on the device), the twin's
joint friction is the one the patient's sessions showed, in the human-torque estimate's
passive term and in the prediction's plant alike: a device whose friction its record
understates then no longer books the difference to the wearer.

Estimates are published on `exotwin/device/<id>/shadow` (`shadow_key`, payload
`encode_shadow`, docs/device-protocol.md §10); `ShadowService` wires a device's samples to a
twin and that key.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import math
import queue
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from fmus.devices import device as device_spec
from server.protocol import ROOT, DeviceInfo, ProtocolError, validate_id
from server.transport import Transport
from sessions.device_interface import HOLDING_FLAGS, RunState
from sessions.human_torque import effort_share
from sessions.identification.fitted_device import fitted_friction
from sessions.plant import Plant
from sessions.reported_parameters import parameter_set
from sessions.telemetry import read_telemetry

log = logging.getLogger(__name__)

DEFAULT_THRESHOLD_RAD = math.radians(3.0)
DEFAULT_HORIZON_S = 0.2
DEFAULT_FILTER_TIME_CONSTANT_S = 0.002
# A window in which a joint comes this close to a mechanical stop is not judged: the stop's
# impact is an impulse that no period-wise torque estimate can carry.
STOP_MARGIN_RAD = math.radians(0.5)
SHADOW_FORMAT = "exotwin-shadow/1"


def shadow_key(device_id: str) -> str:
    """Key of a device's shadow estimates: `exotwin/device/<id>/shadow`."""
    return f"{ROOT}/device/{validate_id(device_id, 'device id')}/shadow"


def shadow_channels(joints: Sequence[str]) -> tuple[str, ...]:
    """Names of the shadow telemetry channels, in the order of `ShadowResult.rows()`."""
    per_joint = tuple(f"{j}_{name}" for name in (
        "human_torque_estimate", "effort_share_estimate", "mismatch") for j in joints)
    return per_joint + ("mismatch_flag",)


@dataclass(frozen=True)
class MismatchEvent:
    """A horizon whose prediction missed the measurement by more than the threshold."""

    t: float  # s, device time at the end of the horizon
    seq: int
    joint: str
    mismatch_rad: float  # measured − predicted
    message: str


@dataclass
class ShadowResult:
    """Estimates for a run of samples (rows = samples, columns = joints).

    mismatch holds the latest completed horizon's value (NaN before the first one); flag
    is True while that horizon exceeded the threshold.
    """

    seq: np.ndarray
    t: np.ndarray
    human_torque: np.ndarray  # N·m
    effort_share: np.ndarray  # 0..1
    mismatch: np.ndarray  # rad
    flag: np.ndarray  # bool
    events: list[MismatchEvent] = field(default_factory=list)

    def rows(self) -> np.ndarray:
        """Channels of `shadow_channels` per sample, float64 (flag as 0/1)."""
        return np.column_stack([self.human_torque, self.effort_share, self.mismatch,
                                self.flag.astype(float)])

    def __len__(self) -> int:
        return len(self.seq)


# --------------------------------------------------------------------------- device models


class _Kinematics:
    """The device's joint convention, stops, brakes and viscous terms (fmus/devices.py) with
    this twin's parameters, in the rigid-body (and FMU) coordinates."""

    def __init__(self, kind: str, parameters: Any) -> None:
        self.spec = device_spec(kind)
        self.p = parameters

    def to_rigid(self, angle: np.ndarray, velocity: np.ndarray, accel: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.spec.to_rigid(angle, velocity, accel)

    def from_rigid(self, tau: np.ndarray) -> np.ndarray:
        return self.spec.from_rigid(tau)

    def stops(self) -> np.ndarray:
        """The FMU's mechanical stops in rigid-body coordinates, rows (low, high), rad."""
        return self.spec.stops(self.p)

    def brake(self, v_rigid: np.ndarray, engaged: float) -> np.ndarray:
        """The joint brakes' torque as the FMU applies it (regularised Coulomb friction)."""
        if not engaged:
            return np.zeros_like(v_rigid)
        holding = self.spec.brake_torques(self.p)
        return -engaged * holding * np.tanh(v_rigid / self.p.brake_slip_velocity)

    def passive(self, v_rigid: np.ndarray) -> np.ndarray:
        """The plant's viscous torques, which the FMU applies and RNEA does not know."""
        return self.spec.viscous_torque(self.p, v_rigid)


# --------------------------------------------------------------------------- the twin


class ShadowTwin:
    """Streaming shadow of one device: feed protocol samples in seq order with `update`.

    kind, parameters: the device's model (e.g. from its info document, see
    `from_device_info`); fitted: the wearer's latest fitted model on this kind (its JSON,
    sessions/identification/), whose device friction replaces the parameters' (its
    backlash does not enter: a re-synchronisation cannot place the motors inside their
    dead band from the joints' measurement, so the mismatch stays against a drive without
    one, which is what it flags). threshold: mismatch (rad) that flags a horizon of
    `horizon_s`.
    sensors: the device's extra channel names (info `sensors`), to find the sit-to-stand's
    `seat_reaction` and the knee–ankle's spring deflections.
    """

    def __init__(self, kind: str, parameters: Any, threshold: float = DEFAULT_THRESHOLD_RAD,
                 *, horizon_s: float = DEFAULT_HORIZON_S, sensors: Sequence[str] = (),
                 dt: float = 1e-3,
                 filter_time_constant_s: float = DEFAULT_FILTER_TIME_CONSTANT_S,
                 fitted: Mapping[str, Any] | None = None) -> None:
        if threshold <= 0 or horizon_s < dt:
            raise ValueError("threshold must be positive and the horizon at least one period")
        if fitted is not None:
            # the joints' friction the patient's sessions showed, which the human torque
            # estimate's passive term and the prediction's plant both carry
            parameters = dataclasses.replace(parameters,
                                             **fitted_friction(kind, parameters, fitted))
        self.kind = kind
        self.fitted = fitted
        self.parameters = parameters
        self.threshold = float(threshold)
        self.dt = dt
        self.horizon_steps = max(1, round(horizon_s / dt))
        self.horizon_s = self.horizon_steps * dt
        spec = device_spec(kind)
        self.joints = spec.joints
        self.rigid = spec.rigid_body(parameters)
        self._kin = _Kinematics(kind, parameters)
        self._alpha = 1.0 if filter_time_constant_s <= 0 else dt / (filter_time_constant_s + dt)
        # a seat's reaction is measured (and inside τ_ext): the plant runs without the seat
        plant_params = spec.without_environment(parameters)
        self._spec = spec
        self.plant = Plant(kind, plant_params, spec.plant_inputs,
                           tuple(f"{j}_angle" for j in self.joints), step=dt, name="shadow")
        self._sensor_index = {name: i for i, name in enumerate(sensors)}
        # The sit-to-stand's servo torque is held over a period and reaches the joint
        # rigidly: a sample's device torque is that period's. The elbow motor's torque and
        # the SEA spring force evolve within the period: its average is the midpoint.
        self._torque_held = spec.torque_held
        self._state_sensors = spec.state_sensors
        self._seat_joint = (None if spec.seat_joint is None
                            else self.rigid.model.getJointId(spec.seat_joint))
        self._stops = self._kin.stops()
        self.events: list[MismatchEvent] = []
        self.windows = 0  # judged horizons
        self.skipped_windows = 0  # horizons at a mechanical stop or braked: not judged
        self.flagged_windows = 0
        self.max_abs_mismatch = np.zeros(len(self.joints))
        self.reset()

    @classmethod
    def from_device_info(cls, info: DeviceInfo, threshold: float = DEFAULT_THRESHOLD_RAD,
                         **kwargs: Any) -> ShadowTwin:
        """A shadow built from what the device says about itself (its model parameters)."""
        kind = info.kind.label
        return cls(kind, parameter_set(kind, info.model_parameters), threshold,
                   sensors=info.sensors, dt=1.0 / info.control_rate_hz, **kwargs)

    def reset(self) -> None:
        """Forget the stream (after a gap: nothing can be differentiated across it)."""
        self._last_seq: int | None = None
        self._prev_raw: dict[str, np.ndarray] | None = None
        self._filtered: dict[str, np.ndarray] | None = None
        self._state_sensor_rate = np.zeros(len(self._state_sensors))
        self._window_steps = 0
        self._window_unjudged = False
        self._mismatch = np.full(len(self.joints), np.nan)
        self._flag = False

    # ------------------------------------------------------------------ per sample

    def _sensor(self, sensors: np.ndarray, name: str) -> float | None:
        i = self._sensor_index.get(name)
        if i is None or i >= len(sensors) or not math.isfinite(sensors[i]):
            return None
        return float(sensors[i])

    def _filter(self, raw: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray],
                                                           dict[str, np.ndarray]]:
        """(previous, current) filtered signals."""
        prev = self._filtered
        if prev is None:
            cur = {k: v.copy() for k, v in raw.items()}
            prev = cur
        else:
            a = self._alpha
            cur = {k: prev[k] + a * (raw[k] - prev[k]) for k in raw}
        self._filtered = cur
        return prev, cur

    def _resync(self, raw: dict[str, np.ndarray]) -> None:
        """Set the shadow FMU's continuous state to the measured one."""
        q, v, _ = self._kin.to_rigid(raw["angle"], raw["velocity"], np.zeros(len(self.joints)))
        sensed = raw.get("sensed", np.zeros(0))
        self.plant.set_continuous_states(self._kin.spec.continuous_state(
            self.parameters, q, v, sensed, self._state_sensor_rate))

    def _external_torque(self, prev: dict[str, np.ndarray], cur: dict[str, np.ndarray],
                         brake: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """τ_ext over the period between two samples (device convention, N·m), and the
        rigid-body q, q̇ at the period's middle."""
        accel = (cur["velocity"] - prev["velocity"]) / self.dt
        q, v, a = self._kin.to_rigid(0.5 * (cur["angle"] + prev["angle"]),
                                     0.5 * (cur["velocity"] + prev["velocity"]), accel)
        needed = (self.rigid.inverse_dynamics(q, v, a) + self._kin.passive(v)
                  - self._kin.brake(v, brake))
        tau = self._kin.from_rigid(needed)
        if self._torque_held:
            tau_dev = cur["tau_dev"]
        else:
            tau_dev = 0.5 * (cur["tau_dev"] + prev["tau_dev"])
        return tau - tau_dev, q, v

    def _seat_torque(self, q: np.ndarray, v: np.ndarray, normal: float) -> np.ndarray:
        """Joint torques of the seat on the hip (N·m): the measured normal reaction, and
        the model's friction law (μ F_n tanh(v_x / v_slip)) for the unmeasured friction."""
        model, data, p = self.rigid.model, self.rigid.data, self.parameters
        pin.computeJointJacobians(model, data, q)
        jac = pin.getJointJacobian(model, data, self._seat_joint,
                                   pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        # the URDF's sagittal plane is x–z: x forward, z up
        friction = -p.seat_friction_coefficient * normal * math.tanh(
            float(jac[0] @ v) / p.seat_slip_velocity)
        return jac[0] * friction + jac[2] * normal

    def update(self, samples: np.ndarray) -> ShadowResult:
        """Estimates for protocol samples (`sample_dtype` structured array) in seq order."""
        n, nj = len(samples), len(self.joints)
        human = np.full((n, nj), np.nan)
        share = np.full((n, nj), np.nan)
        mismatch = np.full((n, nj), np.nan)
        flag = np.zeros(n, dtype=bool)
        events: list[MismatchEvent] = []
        joints = samples["joints"]
        for i in range(n):
            seq = int(samples["seq"][i])
            if self._last_seq is not None and seq != self._last_seq + 1:
                self.reset()
            self._last_seq = seq
            sensors = samples["sensors"][i]
            raw = {"angle": joints["angle"][i].astype(float),
                   "velocity": joints["velocity"][i].astype(float),
                   "tau_dev": joints["device_torque"][i].astype(float)}
            if self._state_sensors:
                d = [self._sensor(sensors, name) for name in self._state_sensors]
                raw["sensed"] = np.array([0.0 if x is None else x for x in d])
            if self._seat_joint is not None:
                normal = self._sensor(sensors, "seat_reaction")
                raw["seat"] = np.array([0.0 if normal is None else normal])
            prev_raw = self._prev_raw
            self._prev_raw = raw
            prev, cur = self._filter(raw)
            if prev_raw is None:  # first sample of a stream: nothing to differentiate yet
                self._state_sensor_rate = np.zeros(len(self._state_sensors))
                self._resync(raw)
                self._window_steps = 0
                mismatch[i], flag[i] = self._mismatch, self._flag
                continue
            if self._state_sensors:  # unfiltered: it seeds the prediction
                self._state_sensor_rate = (raw["sensed"] - prev_raw["sensed"]) / self.dt

            # A device that holds (not running, e-stop, fault, watchdog) has its joint
            # brakes on, as the simulated devices do; the model's brake torque is taken out.
            holding = (int(samples["run_state"][i]) != RunState.RUNNING
                       or int(samples["safety"][i]) & HOLDING_FLAGS)
            brake = 1.0 if holding else 0.0
            if holding:
                self._window_unjudged = True

            # filtered estimate, for display: what the wearer does
            tau_h, q, v = self._external_torque(prev, cur, brake)
            if self._seat_joint is not None:  # the seat's reaction, filtered like the rest
                normal = 0.5 * float(cur["seat"][0] + prev["seat"][0])
                if normal > 0:
                    tau_h = tau_h - self._seat_torque(q, v, normal)
            human[i] = tau_h
            tau_dev = raw["tau_dev"]
            share[i] = effort_share(tau_h, tau_dev)

            # Raw period estimate, for the prediction: summed over a horizon the velocity
            # differences telescope to the measured change, so encoder noise does not
            # accumulate and no filter lag enters the comparison.
            tau_ext = self._external_torque(prev_raw, raw, brake)[0]
            command = joints["motor_command"][i].astype(float)
            self._spec.drive_inputs(command, tau_ext, brake, self.plant.inputs)
            predicted = self.plant.step()
            self._window_steps += 1
            q_now = self._kin.to_rigid(raw["angle"], raw["velocity"], raw["velocity"])[0]
            if np.any(q_now < self._stops[:, 0] + STOP_MARGIN_RAD) or np.any(
                    q_now > self._stops[:, 1] - STOP_MARGIN_RAD):
                self._window_unjudged = True
            if self._window_steps >= self.horizon_steps:
                self._close_window(seq, float(samples["t"][i]), raw["angle"], predicted,
                                   raw["velocity"], events)
                self._resync(raw)
                self._window_steps = 0
            mismatch[i], flag[i] = self._mismatch, self._flag
        self.events.extend(events)
        return ShadowResult(samples["seq"].copy(), samples["t"].copy(), human, share,
                            mismatch, flag, events)

    def _close_window(self, seq: int, t: float, measured: np.ndarray, predicted: np.ndarray,
                      velocity: np.ndarray, events: list[MismatchEvent]) -> None:
        if self._window_unjudged:
            self._window_unjudged = False
            self.skipped_windows += 1
            self._mismatch = np.full(len(self.joints), np.nan)
            self._flag = False
            return
        m = measured - predicted
        self._mismatch = m
        self.windows += 1
        self.max_abs_mismatch = np.maximum(self.max_abs_mismatch, np.abs(m))
        worst = int(np.argmax(np.abs(m)))
        was_flagged = self._flag
        self._flag = bool(abs(m[worst]) > self.threshold)
        if not self._flag:
            return
        self.flagged_windows += 1
        if was_flagged:
            return  # reported when it began
        events.append(MismatchEvent(t, seq, self.joints[worst], float(m[worst]),
                                    mismatch_message(self.joints[worst], float(m[worst]),
                                                     self.horizon_s,
                                                     float(np.sign(velocity[worst])))))

    def close(self) -> None:
        self.plant.close()


def mismatch_message(joint: str, mismatch_rad: float, horizon_s: float,
                     moving_sign: float) -> str:
    """'knee lags the model by 4.1° over 200 ms: backlash or transmission fault?'

    Model errors cancel in this comparison (the same model computes the external torque
    and the prediction), so either sign means the actuator did not deliver what it was
    commanded; 'lags' when the joint moved less far than predicted in its direction of
    motion, 'runs ahead' when further (a transmission that takes up slack and then
    releases the motor's momentum does both).
    """
    deg = abs(math.degrees(mismatch_rad))
    ms = horizon_s * 1e3
    if moving_sign * mismatch_rad <= 0:
        where = f"lags the model by {deg:.1f}°"
    else:
        where = f"runs {deg:.1f}° ahead of the model"
    return f"{joint} {where} over {ms:.0f} ms: backlash or transmission fault?"


# --------------------------------------------------------------------------- wire format


def encode_shadow(device_id: str, joints: Sequence[str], result: ShadowResult) -> bytes:
    """Shadow estimates of a run of samples as UTF-8 JSON (docs/device-protocol.md §10):
    {"format", "device_id", "seq", "t", "channels": {name: values}, "events"}, the channels
    of `shadow_channels(joints)`. NaN (no estimate yet) travels as null: JSON has no NaN.
    """
    channels: dict[str, list[Any]] = {}
    rows = result.rows()
    for i, name in enumerate(shadow_channels(joints)):
        if name == "mismatch_flag":
            channels[name] = [int(v) for v in rows[:, i]]
        else:
            channels[name] = [float(v) if math.isfinite(v) else None for v in rows[:, i]]
    doc = {
        "format": SHADOW_FORMAT,
        "device_id": validate_id(device_id, "device id"),
        "seq": [int(s) for s in result.seq],
        "t": [float(t) for t in result.t],
        "channels": channels,
        "events": [{"t": e.t, "seq": e.seq, "joint": e.joint, "mismatch_rad": e.mismatch_rad,
                    "message": e.message} for e in result.events],
    }
    return json.dumps(doc, allow_nan=False).encode("utf-8")


def decode_shadow(payload: bytes) -> dict[str, Any]:
    """Parse a shadow message; null channel values become NaN."""
    try:
        doc = json.loads(bytes(payload).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError(f"shadow message is not UTF-8 JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != SHADOW_FORMAT:
        raise ProtocolError(f"not a {SHADOW_FORMAT} message")
    n = len(doc["seq"])
    for name, values in doc["channels"].items():
        if len(values) != n:
            raise ProtocolError(f"shadow channel {name} has {len(values)} values, seq has {n}")
        doc["channels"][name] = np.array([np.nan if v is None else v for v in values], float)
    return doc


# --------------------------------------------------------------------------- service


@dataclass(frozen=True)
class _UseFitted:
    model: Mapping[str, Any] | None


class ShadowService:
    """A ShadowTwin on one device's samples, publishing on its shadow key.

    `feed` may be called from a Zenoh thread (e.g. DeviceDirectory's on_samples): it only
    queues. A worker thread runs the twin (≈ 50–100 µs of Python per sample) and publishes
    one message per fed batch; mismatch events also go to `on_event`.
    """

    def __init__(self, transport: Transport, info: DeviceInfo,
                 threshold: float = DEFAULT_THRESHOLD_RAD, *,
                 on_event: Callable[[MismatchEvent], None] | None = None,
                 **twin_options: Any) -> None:
        self.predicted_angles: np.ndarray | None = None  # rad, the latest twin pose
        self.transport = transport
        self.device_id = info.device_id
        self.twin = ShadowTwin.from_device_info(info, threshold, **twin_options)
        self.key = shadow_key(info.device_id)
        self.published = 0
        self._on_event = on_event
        self._rebuild = functools.partial(ShadowTwin.from_device_info, info, threshold,
                                          **twin_options)
        self._queue: queue.SimpleQueue[np.ndarray | _UseFitted | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=f"shadow-{self.device_id}",
                                        daemon=True)
        self._thread.start()

    def feed(self, samples: np.ndarray) -> None:
        self._queue.put(samples.copy())

    def use_fitted(self, model: Mapping[str, Any] | None) -> None:
        """From the next fed samples on, the twin runs with this fitted model's JSON (the
        patient now wearing the device; None: the device's own model)."""
        self._queue.put(_UseFitted(model))

    def _run(self) -> None:
        while (samples := self._queue.get()) is not None:
            if isinstance(samples, _UseFitted):
                try:
                    twin = self._rebuild(fitted=samples.model)
                except (ValueError, RuntimeError):
                    log.exception("%s: the fitted model is not usable; the shadow keeps "
                                  "its model", self.device_id)
                    continue
                self.twin.close()
                self.twin = twin
                continue
            try:
                result = self.twin.update(samples)
                if len(result):
                    # the twin's own prediction of the pose, for the console's ghost
                    measured = samples["joints"]["angle"][-1]
                    mismatch = np.nan_to_num(result.mismatch[-1])
                    self.predicted_angles = measured - mismatch
                self.transport.publish(self.key, encode_shadow(self.device_id,
                                                               self.twin.joints, result))
                self.published += 1
                for event in result.events:
                    log.warning("%s: %s", self.device_id, event.message)
                    if self._on_event is not None:
                        self._on_event(event)
            except Exception:
                log.exception("%s: shadow update failed", self.device_id)

    def close(self, timeout_s: float = 5.0) -> None:
        """Process what is queued, then stop."""
        self._queue.put(None)
        self._thread.join(timeout_s)
        self.twin.close()


# --------------------------------------------------------------------------- recorded sessions


@dataclass(frozen=True)
class ShadowReplay:
    """What the twin makes of a recorded session: the largest model mismatch per joint
    (rad) and the horizons it flagged."""

    samples: int
    max_mismatch: dict[str, float]
    events: list[MismatchEvent]
    model_version: int | None = None  # the patient's fitted model it ran with, if any

    def as_dict(self) -> dict[str, Any]:
        return {"samples": self.samples, "max_mismatch_rad": self.max_mismatch,
                "flagged": [dataclasses.asdict(e) for e in self.events],
                "fitted_model_version": self.model_version}

    def summary(self) -> str:
        worst = ", ".join(f"{j} {math.degrees(v):.2f}°" for j, v in self.max_mismatch.items())
        model = ("the recorded model" if self.model_version is None
                 else f"the patient's fitted model version {self.model_version}")
        lines = [f"  shadow twin ({model}) over {self.samples} samples: largest mismatch "
                 f"{worst}"]
        lines += [f"  flagged at t = {e.t:.3f} s: {e.message}" for e in self.events[:10]]
        return "\n".join(lines)


def recorded_session_twin(conn: Any, session_id: int,
                          threshold: float = DEFAULT_THRESHOLD_RAD, *, fitted: bool = True,
                          **options: Any) -> tuple[ShadowTwin, np.ndarray, int | None]:
    """A twin of a stored session's device, with the patient's latest fitted model on it
    (unless `fitted` is False), and the session's recorded samples; the fitted model's
    version (None: the device's recorded model alone)."""
    from server.protocol import rows_to_samples
    from sessions import store
    from sessions.identification.models import latest_model

    session = store.get_session(conn, session_id)
    model = session.model
    kind, joints = model["kind"], tuple(model["joints"])
    names = list(model["channels"])
    telemetry = read_telemetry(conn, session_id)
    rows = np.column_stack([telemetry.channels[c] for c in names])
    n_sensors = len(names) - 3 - 6 * len(joints)
    samples = rows_to_samples(rows, int(telemetry.ticks[0]) if len(rows) else 0, len(joints),
                              n_sensors)
    parameters = parameter_set(kind, model["parameters"])
    latest = latest_model(conn, session.patient_id, kind) if fitted else None
    twin = ShadowTwin(kind, parameters, threshold, sensors=names[3 + 6 * len(joints):],
                      fitted=None if latest is None else latest.model, **options)
    return twin, samples, None if latest is None else latest.version


def shadow_recorded_session(conn: Any, session_id: int,
                            threshold: float = DEFAULT_THRESHOLD_RAD) -> ShadowReplay:
    """Feed a stored session's recorded motion through its device's twin (the
    replay of a session from a real device, which has nothing to re-simulate), with the
    patient's latest fitted model on the device if they have one."""
    twin, samples, version = recorded_session_twin(conn, session_id, threshold)
    joints = twin.joints
    try:
        events: list[MismatchEvent] = []
        worst = np.zeros(len(joints))
        for start in range(0, len(samples), 1000):
            result = twin.update(samples[start:start + 1000])
            events += result.events
            finite = np.where(np.isfinite(result.mismatch), np.abs(result.mismatch), 0.0)
            if len(finite):
                worst = np.maximum(worst, finite.max(axis=0))
    finally:
        twin.close()
    return ShadowReplay(len(samples), dict(zip(joints, worst.tolist(), strict=True)), events,
                        version)
