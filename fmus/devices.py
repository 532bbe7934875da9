"""The device kinds: the one registry of what the rest of the project knows per kind.

Each entry names a kind's facts (label, joints and their order, wire code, id prefix,
flexion sign, demo and bench settings, how the console shows it) and points at its
parameter module for everything computed from a parameter set (FMU definition, URDF,
mechanical stops, brakes, torque caps, joint conventions). Code outside `fmus` asks the
entry; it does not compare kind names. docs/architecture.md lists what a new kind adds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from fmus import elbow, knee_ankle, sit_to_stand
from fmus.anthropometry import Patient
from fmus.variables import FmuDefinition

if TYPE_CHECKING:
    from fmus.rigid_body import RigidBody

Vector3 = tuple[float, float, float]
BOTH_SIDES = sit_to_stand.SIDES  # ("left", "right")


def _same_coordinates(angle: np.ndarray, velocity: np.ndarray, accel: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return angle, velocity, accel


def _same_torques(tau: np.ndarray) -> np.ndarray:
    return tau


def _same_angles(angles: np.ndarray) -> np.ndarray:
    return np.array(angles, dtype=float)


def _unchanged(parameters: Any) -> Any:
    return parameters


@dataclass(frozen=True)
class Figure:
    """The patient's body around the device, as the 3D twin draws it: the de Leva segments
    (fmus.anthropometry) laid along each moving URDF link from its joint, proximal first,
    and those fixed at the base joint with their world angle (rad, from +x towards +z).
    A foot at the base stands on the floor; `chair` seats the patient on the device's
    chair (its parameters' chair_height, placed under the hip of its "seated" reference
    posture)."""

    links: Mapping[str, tuple[str, ...]]
    base: tuple[tuple[str, float], ...] = ()
    chair: bool = False


@dataclass(frozen=True, kw_only=True)
class Device:
    kind: str  # the name everywhere: store, info documents, command line
    label: str  # for the console
    model_name: str  # FMU model identifier
    joints: tuple[str, ...]  # telemetry and wire order
    wire_code: int  # the state batch's device-kind byte (docs/device-protocol.md)
    id_prefix: str  # of the opaque device ids, e.g. 'ka-3f9c2a1b7d04'
    # Sign of a joint angle's change in flexion (+1: the angle grows as the joint flexes).
    flexion_sign: float
    default_parameters: Callable[[], Any]
    for_patient: Callable[[Patient], Any]
    fmu_definition: Callable[[Any], FmuDefinition]
    urdf: Callable[[Any], str]
    armature: Callable[[Any], Any]
    reference_postures: dict[str, tuple[float, ...]]
    stops: Callable[[Any], np.ndarray]  # rad, rows (low, high), rigid-body coordinates
    brake_torques: Callable[[Any], np.ndarray]  # N·m, each joint's brake holding torque
    viscous_torque: Callable[[Any, np.ndarray], np.ndarray]  # N·m at rigid-body rates
    torque_capacity: Callable[[Any], np.ndarray]  # N·m, the most each joint's actuators give
    # The FMU's continuous state for a measured state (p, q, v in rigid-body coordinates,
    # the state sensors' values and rates); what a shadow twin re-synchronises to.
    continuous_state: Callable[[Any, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                               np.ndarray]
    # The device's joint convention against the URDF's (and FMU's) coordinates.
    to_rigid: Callable[[np.ndarray, np.ndarray, np.ndarray],
                       tuple[np.ndarray, np.ndarray, np.ndarray]] = _same_coordinates
    from_rigid: Callable[[np.ndarray], np.ndarray] = _same_torques
    link_angles: Callable[[np.ndarray], np.ndarray] = _same_angles  # world angle per link
    # True when a sample's device torque is held over its control period (rigid servo
    # drives); False when it evolves within it (a motor's back-EMF, a series spring).
    torque_held: bool = False
    # Sensors that carry FMU continuous states beyond the joints' angles and rates (the
    # series springs' deflections): a shadow twin re-synchronises its model from them.
    state_sensors: tuple[str, ...] = ()
    # The joint whose link rests on a seat that measures its normal force in the
    # `seat_reaction` sensor, with `seat_friction_coefficient`/`seat_slip_velocity`.
    seat_joint: str | None = None
    # The parameters of a twin that is fed the environment's measured reactions (the seat).
    without_environment: Callable[[Any], Any] = _unchanged
    # The joint single-joint exercises use by default; None: the kind does not run them.
    exercise_joint: str | None = None
    joint_labels: Mapping[str, str] = field(default_factory=dict)  # console, per joint
    # The console's camera (position, target; m, x forward, y to the left, z up) and the
    # torque drawn as a full-length arrow (about the limb's largest static torque).
    camera: tuple[Vector3, Vector3]
    torque_reference_nm: float
    figure: Figure
    # The console draws the feet's support and the centre of mass (sensors com_x, com_y).
    shows_balance: bool = False
    demo: bool = True  # `exotwin serve` starts one simulated device of this kind
    bench_session: tuple[str, Mapping[str, Any]] | None = None  # protocol, settings
    # The virtual device (plant, C firmware and simulated wearer in one FMU): its model
    # identifier, the channels after the joints' in a sample, the motor command's unit
    # ("N", "N.m" or "V") and what each joint moves (kg·m², the diagonal the wearer's
    # neuromuscular gains and the firmware's J_e are designed on).
    device_model_name: str
    # the virtual device's FMU definition, for a parameter set (default: the seed's)
    device_definition: Callable[..., FmuDefinition]
    sensors: tuple[str, ...]
    command_unit: str
    joint_inertia: Callable[[Any], np.ndarray]
    # The plant's state at its start (device angles rad, rates rad/s): what the firmware
    # senses at its first tick, before any sample is recorded.
    start_state: Callable[[Any], tuple[np.ndarray, np.ndarray]]
    # The plant FMU's inputs in order: each joint's motor command (one per body side when
    # `bilateral`, each side taking an equal share), the human torques, then the brake.
    plant_inputs: tuple[str, ...]
    # Each joint has a left and a right actuator and both of the wearer's sides act on it
    # (else the device is on one side, the one it is worn on).
    bilateral: bool = False
    # Drives coupled through a dead band (backlash): the parameter that is the dead band
    # (rad), and a parameter set's (stiffness N·m/rad, damping N·m·s/rad, motor inertia
    # kg·m²) beyond it, per joint with all its actuators together; None: no dead band.
    backlash_parameter: str | None = None
    drive_coupling: Callable[[Any], tuple[float, float, float]] | None = None

    def rigid_body(self, parameters: Any) -> RigidBody:
        """Pinocchio model of this device with these parameters."""
        from fmus.rigid_body import load  # Pinocchio only where a model is built

        return load(self.urdf(parameters), parameters.gravity, self.armature(parameters))

    def speed_caps(self) -> tuple[float, ...]:
        """rad/s per joint: the speed at which the device's firmware latches a safe stop
        (its device definition's `speed_cap`)."""
        cap = next(v for v in self.device_definition().variables if v.name == "speed_cap")
        return tuple(float(c) for c in np.atleast_1d(cap.start))

    def mechanical_ranges(self, parameters: Any) -> np.ndarray:
        """rad, rows (low, high) per joint: the mechanical range the firmware of a device
        with `parameters` clamps every requested range of motion into, and its range before
        any request (the device definition's `range_low`, `range_high`)."""
        start = {v.name: v.start for v in self.device_definition(parameters).variables
                 if v.name in ("range_low", "range_high")}
        return np.column_stack([np.atleast_1d(start["range_low"]),
                                np.atleast_1d(start["range_high"])]).astype(float)

    def joint_label(self, joint: str) -> str:
        return self.joint_labels.get(joint, joint)

    def wearer_sides(self, side: str) -> tuple[tuple[str, ...], ...]:
        """The wearer's body sides acting on each joint, the device worn on `side`."""
        return ((BOTH_SIDES if self.bilateral else (side,)),) * len(self.joints)

    def drive_inputs(self, command: np.ndarray, human_torque: np.ndarray, brake: float,
                     out: np.ndarray) -> None:
        """Fill the plant FMU's input vector (order of `plant_inputs`): motor commands
        (N, N·m or V per joint), human torques (N·m) and the brakes' engagement (0–1)."""
        sides = len(BOTH_SIDES) if self.bilateral else 1
        n = len(self.joints) * sides
        out[:n] = np.repeat(np.asarray(command, float) / sides, sides)
        out[n:n + len(self.joints)] = human_torque
        out[n + len(self.joints)] = brake


DEVICES: dict[str, Device] = {d.kind: d for d in (
    Device(
        kind=knee_ankle.KIND, label="knee–ankle SEA", model_name=knee_ankle.MODEL_NAME,
        joints=knee_ankle.JOINTS, wire_code=1, id_prefix="ka",
        # absolute segment angles (90° upright) that fall as the leg flexes
        flexion_sign=-1.0,
        default_parameters=knee_ankle.default_parameters, for_patient=knee_ankle.for_patient,
        fmu_definition=knee_ankle.fmu_definition, urdf=knee_ankle.urdf,
        armature=knee_ankle.armature, reference_postures=knee_ankle.REFERENCE_POSTURES,
        stops=knee_ankle.stops, brake_torques=knee_ankle.brake_torques,
        viscous_torque=knee_ankle.viscous_torque, torque_capacity=knee_ankle.torque_capacity,
        continuous_state=knee_ankle.continuous_state,
        to_rigid=knee_ankle.to_rigid, from_rigid=knee_ankle.from_rigid,
        link_angles=knee_ankle.link_angles,
        state_sensors=("ankle_spring_deflection", "knee_spring_deflection"),
        exercise_joint="knee",
        joint_labels={"ankle": "ankle (θ1, shank)", "knee": "knee (θ2, thigh)"},
        camera=((0.05, -1.5, 0.55), (0.0, 0.0, 0.3)), torque_reference_nm=40.0,
        figure=Figure({"shank": ("shank",), "thigh": ("thigh",)}, base=(("foot", 0.0),)),
        bench_session=("knee_ankle_assist", {"reps": 7, "period_s": 8.0, "rest_s": 0.5}),
        device_model_name=knee_ankle.DEVICE_MODEL_NAME,
        device_definition=knee_ankle.device_definition, sensors=knee_ankle.SENSORS,
        command_unit=knee_ankle.COMMAND_UNIT, joint_inertia=knee_ankle.joint_inertia,
        start_state=knee_ankle.start_state,
        plant_inputs=tuple(v.name for v in knee_ankle.INPUTS),
    ),
    Device(
        kind=sit_to_stand.KIND, label="sit-to-stand", model_name=sit_to_stand.MODEL_NAME,
        joints=sit_to_stand.JOINTS, wire_code=2, id_prefix="sts", flexion_sign=1.0,
        default_parameters=sit_to_stand.default_parameters,
        for_patient=sit_to_stand.for_patient, fmu_definition=sit_to_stand.fmu_definition,
        urdf=sit_to_stand.urdf, armature=sit_to_stand.armature,
        reference_postures=sit_to_stand.REFERENCE_POSTURES,
        stops=sit_to_stand.stops, brake_torques=sit_to_stand.brake_torques,
        viscous_torque=sit_to_stand.viscous_torque,
        torque_capacity=sit_to_stand.torque_capacity, link_angles=sit_to_stand.link_angles,
        continuous_state=sit_to_stand.continuous_state,
        torque_held=True, seat_joint="hip", without_environment=sit_to_stand.without_chair,
        shows_balance=True,
        camera=((0.15, -2.2, 0.8), (0.0, 0.0, 0.45)), torque_reference_nm=150.0,
        figure=Figure({"shank": ("shank",), "thigh": ("thigh",), "hat": ("trunk", "head")},
                      base=(("foot", 0.0),), chair=True),
        bench_session=("sit_to_stand", {"reps": 6}),
        device_model_name=sit_to_stand.DEVICE_MODEL_NAME,
        device_definition=sit_to_stand.device_definition, sensors=sit_to_stand.SENSORS,
        command_unit=sit_to_stand.COMMAND_UNIT, joint_inertia=sit_to_stand.joint_inertia,
        start_state=sit_to_stand.start_state,
        plant_inputs=tuple(v.name for v in sit_to_stand.INPUTS), bilateral=True,
        backlash_parameter="backlash", drive_coupling=sit_to_stand.drive_coupling,
    ),
    Device(
        kind=elbow.KIND, label="elbow assist", model_name=elbow.MODEL_NAME,
        joints=elbow.JOINTS, wire_code=3, id_prefix="el", flexion_sign=1.0,
        default_parameters=elbow.default_parameters, for_patient=elbow.for_patient,
        fmu_definition=elbow.fmu_definition, urdf=elbow.urdf, armature=elbow.armature,
        reference_postures=elbow.REFERENCE_POSTURES,
        stops=elbow.stops, brake_torques=elbow.brake_torques,
        viscous_torque=elbow.viscous_torque, torque_capacity=elbow.torque_capacity,
        continuous_state=elbow.continuous_state,
        exercise_joint="elbow",
        camera=((0.12, -0.9, 0.3), (0.1, 0.0, 0.12)), torque_reference_nm=6.0,
        # seated, the upper arm hanging from the shoulder to the elbow on the device's rest
        figure=Figure({"forearm": ("forearm", "hand")}, base=(("upper_arm", math.pi / 2),)),
        bench_session=("elbow_assist", {"reps": 15, "period_s": 3.0, "rest_s": 1.0}),
        device_model_name=elbow.DEVICE_MODEL_NAME,
        device_definition=elbow.device_definition, sensors=elbow.SENSORS,
        command_unit=elbow.COMMAND_UNIT, joint_inertia=elbow.joint_inertia,
        start_state=elbow.start_state,
        plant_inputs=tuple(v.name for v in elbow.INPUTS),
    ),
)}
KINDS: tuple[str, ...] = tuple(DEVICES)


def device(kind: str) -> Device:
    if kind not in DEVICES:
        raise ValueError(f"unknown device kind {kind!r}; known: {', '.join(DEVICES)}")
    return DEVICES[kind]
