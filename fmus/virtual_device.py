"""Virtual-device FMUs: a device's plant, its firmware and a simulated wearer in one
FMI 3 co-simulation FMU (fmus/c/virtual_device.c, fmus/c/firmware/).

One `fmi3DoStep` of `BATCH` control periods advances one state batch. The device
protocol's commands are inputs: levels (setpoints, gains, range, mode, cue) and
counters a host increments to say "this command again" (setpoint_count, range_count,
run_count, clear_count, heard_count), read by the firmware at the top of every tick.
The batch comes out as the array `samples[BATCH][4 + 6 J + S]`, one row per tick in
the layout of the protocol's state batch (docs/device-protocol.md §4.2) with every
field a float64: seq, t, safety flags, run state, then per joint angle, velocity,
setpoint, device torque, human torque and motor command, then the S sensors; and as
`telemetry[BATCH][3 + 7 J + S]`, the rows a session records (no seq, each joint's effort
share appended), so that a host reads a batch whole with one fmi3GetFloat64.

The wearer's gains, strength per direction, passive tissue and spasticity are design
results (sessions/simulated_patient.py) given as parameters; the defaults describe a
passive wearer (no torque, no tissue, no reflex, no noise).
"""

from __future__ import annotations

from fmus.variables import FmuDefinition, Variable

BATCH = 10  # control ticks per doStep and per state batch (FW_BATCH in firmware/device.h)
MAX_EVENTS = 16  # per batch (FW_MAX_EVENTS)
CONTROL_PERIOD = 1e-3  # s
SAFETY_MARGIN = 0.087  # rad (5°) past the range before a safe stop
WATCHDOG = 0.5  # s without any command from the session

# event codes of the firmware's log (FwEventCode in firmware/supervisor.h)
EVENT_WATCHDOG, EVENT_WATCHDOG_CLEARED, EVENT_OUT_OF_RANGE, EVENT_OVER_VELOCITY, \
    EVENT_SENSOR_FAULT = 1, 2, 3, 4, 5
# why the firmware refuses a motion request (FwRequest in firmware/device.h)
REQUEST_OK, REQUEST_FAULT, REQUEST_TOO_FAST, REQUEST_TOO_STRONG = 0, 1, 2, 3
# and of a setpoint's stamp: for a later sample than the next, older than the watchdog
# time, before the stamp of the reference in force
REQUEST_STAMP_AHEAD, REQUEST_STAMP_STALE, REQUEST_STAMP_BEHIND = 4, 5, 6
UNSTAMPED = -1.0  # setpoint_stamp of a setpoint without a stamp (FW_UNSTAMPED)


def sample_width(n_joints: int, n_sensors: int) -> int:
    return 4 + 6 * n_joints + n_sensors


def telemetry_width(n_joints: int, n_sensors: int) -> int:
    """Channels of a recorded row: a sample without its seq, then an effort share per
    joint."""
    return sample_width(n_joints, n_sensors) - 1 + n_joints


def _param(name: str, unit: str, description: str, start: float | tuple[float, ...],
           lo: float | None = None, hi: float | None = None, shape: tuple[int, ...] = ()
           ) -> Variable:
    return Variable(name, "parameter", "fixed", unit, description, start=start, min=lo, max=hi,
                    shape=shape)


def _input(name: str, unit: str, description: str, start: float | tuple[float, ...],
           lo: float | None = None, hi: float | None = None, shape: tuple[int, ...] = ()
           ) -> Variable:
    return Variable(name, "input", "discrete", unit, description, start=start, min=lo, max=hi,
                    shape=shape)


def _output(name: str, unit: str, description: str, shape: tuple[int, ...] = ()) -> Variable:
    return Variable(name, "output", "discrete", unit, description, shape=shape)


def firmware_variables(n_joints: int, n_sensors: int, mechanical: tuple[tuple[float, float], ...],
                       initial_angle: tuple[float, ...], speed_cap: tuple[float, ...]
                       ) -> tuple[Variable, ...]:
    """The firmware's and the wearer's parameters, the protocol's inputs and the batch
    outputs, for a device of `n_joints` joints and `n_sensors` extra channels."""
    j = (n_joints,)
    lows = tuple(lo for lo, _ in mechanical)
    highs = tuple(hi for _, hi in mechanical)
    return (
        _param("control_period", "s", "firmware tick", CONTROL_PERIOD, 1e-5, 0.1),
        _param("safety_margin", "rad", "past the range of motion before a safe stop",
               SAFETY_MARGIN, 0.0, 1.0),
        _param("watchdog_timeout", "s", "silence from the session before the device holds",
               WATCHDOG, 1e-3, 60.0),
        _param("speed_cap", "rad/s", "joint speed that latches a safe stop", speed_cap, 0.0,
               100.0, j),
        _param("wearer_kp", "N.m/rad", "wearer's neuromuscular stiffness", (0.0,) * n_joints,
               0.0, 1e5, j),
        _param("wearer_kd", "N.m.s/rad", "wearer's neuromuscular damping", (0.0,) * n_joints,
               0.0, 1e4, j),
        _param("wearer_ki", "1", "wearer's integral gain, N·m/(rad·s)", (0.0,) * n_joints,
               0.0, 1e6, j),
        _param("wearer_capacity_positive", "N.m", "wearer's maximal voluntary torque per "
               "joint in its + direction", (0.0,) * n_joints, 0.0, 1e4, j),
        _param("wearer_capacity_negative", "N.m", "wearer's maximal voluntary torque per "
               "joint in its − direction (a magnitude)", (0.0,) * n_joints, 0.0, 1e4, j),
        _param("wearer_max_shortening_velocity", "rad/s", "Hill's v_max of the wearer's "
               "muscles; 0: their maximal torque does not fall with speed", 0.0, 0.0, 100.0),
        _param("wearer_hill_curvature", "1", "Hill's k = a / F_max", 0.25, 0.01, 10.0),
        _param("wearer_passive_stiffness", "N.m/rad", "wearer's passive tissue stiffness about "
               "the neutral angle", (0.0,) * n_joints, 0.0, 1e4, j),
        _param("wearer_passive_neutral", "rad", "angle where the passive tissue pulls not",
               (0.0,) * n_joints, -10.0, 10.0, j),
        _param("wearer_passive_damping", "N.m.s/rad", "wearer's passive tissue damping",
               (0.0,) * n_joints, 0.0, 1e4, j),
        _param("wearer_end_range_low", "rad", "low end of the passive range",
               (-10.0,) * n_joints, -10.0, 10.0, j),
        _param("wearer_end_range_high", "rad", "high end of the passive range",
               (10.0,) * n_joints, -10.0, 10.0, j),
        _param("wearer_end_range_torque", "N.m", "passive resistance at either end of the "
               "passive range (rising exponentially)", (0.0,) * n_joints, 0.0, 1e4, j),
        _param("wearer_end_range_width", "rad", "angle per e-fold rise of the end-range "
               "resistance", 0.1, 1e-3, 10.0),
        _param("wearer_stretch_sign", "1", "direction of motion (+1, −1) that stretches the "
               "spastic muscle; 0: no spasticity", (0.0,) * n_joints, -1.0, 1.0, j),
        _param("wearer_reflex_catch_angle", "rad", "angle past which a fast stretch catches",
               (0.0,) * n_joints, -10.0, 10.0, j),
        _param("wearer_reflex_threshold_velocity", "rad/s", "stretch speed above which the "
               "stretch reflex resists", (0.0,) * n_joints, 0.0, 100.0, j),
        _param("wearer_reflex_gain", "N.m.s/rad", "reflex torque per rad/s of stretch above "
               "the threshold", (0.0,) * n_joints, 0.0, 1e4, j),
        _param("wearer_reflex_delay", "s", "stretch to reflex torque", 0.03, 0.0, 1.0),
        _param("wearer_intrinsic_share", "1", "share of stiffness and damping without delay",
               0.6, 0.0, 1.0),
        _param("wearer_reaction_delay", "s", "sensing to muscle torque", 0.08, 0.0, 1.0),
        _param("wearer_noise_torque", "N.m", "motor noise standard deviation", 0.0, 0.0, 50.0),
        _param("wearer_noise_time_constant", "s", "motor noise low-pass", 0.05, 1e-4, 10.0),
        _param("wearer_fatigue_per_repetition", "1", "strength lost per repetition "
               "(negative: gained)", 0.0, -0.5, 0.5),
        _param("wearer_seed", "1", "seed of the wearer's noise (firmware/rng.h)", 0.0, 0.0,
               2.0**53),
        _input("setpoint", "rad", "reference per joint", initial_angle, -10.0, 10.0, j),
        # no declared range on the rates and the load: the firmware refuses them beyond
        # each joint's own speed cap and torque capacity, naming the joint (*_request)
        _input("setpoint_velocity", "rad/s", "reference rate per joint", (0.0,) * n_joints,
               shape=j),
        _input("setpoint_count", "1", "+1 per setpoint", 0.0),
        _input("setpoint_stamp", "1", "the seq of the first sample the setpoint is valid for "
               "(docs/device-protocol.md §5.1); -1: from the tick it arrives", -1.0, -1.0,
               2.0**53),
        _input("mode", "1", "0 ASSIST, 1 POSITION, 2 TORQUE", 0.0, 0.0, 2.0),
        _input("load_torque", "N.m", "TORQUE mode load per joint", (0.0,) * n_joints,
               shape=j),
        _input("assist_gain", "1", "k_g per joint", (0.0,) * n_joints, 0.0, 1.0, j),
        _input("range_low", "rad", "requested range of motion, low end", lows, -1e3, 1e3, j),
        _input("range_high", "rad", "requested range of motion, high end", highs, -1e3, 1e3,
               j),
        _input("range_count", "1", "+1 per range-of-motion request", 0.0),
        _input("run_command", "1", "requested run state: 0 idle, 1 running, 2 paused, "
               "3 stopped", 0.0, 0.0, 3.0),
        _input("run_count", "1", "+1 per run-state command", 0.0),
        _input("estop", "1", "1 while an emergency stop is asked for (latches)", 0.0, 0.0,
               1.0),
        _input("clear_count", "1", "+1 per clear of the e-stop and faults", 0.0),
        _input("heard_count", "1", "+1 per word from the session (watchdog)", 0.0),
        _input("cue_active", "1", "1: the wearer follows the cue instead of the setpoint; "
               "2: the wearer relaxes (no voluntary torque: a passive test); 3: a maximal "
               "effort (cue_push is the share of their maximal voluntary torque)", 0.0, 0.0,
               3.0),
        _input("cue_target", "rad", "what the wearer is asked to follow", initial_angle,
               -10.0, 10.0, j),
        _input("cue_velocity", "rad/s", "its rate", (0.0,) * n_joints, shape=j),
        _input("cue_push", "N.m", "voluntary push asked of the wearer (a share in [-1, 1] "
               "with a maximal effort)", (0.0,) * n_joints,
               -1e4, 1e4, j),
        _input("repetitions_done", "1", "repetitions so far (the wearer's fatigue)", 0.0, 0.0,
               1e6),
        _output("samples", "1", "the last doStep's samples in the state batch layout",
                (BATCH, sample_width(n_joints, n_sensors))),
        _output("sample_count", "1", "rows of samples filled by the last doStep"),
        _output("telemetry", "1", "the same rows as a session records them: each sample "
                "without its seq, then per joint the effort share |tau_h| / (|tau_h| + "
                "|tau_d|) (0 when both are 0)", (BATCH, telemetry_width(n_joints, n_sensors))),
        _output("events", "1", "safety events of the last doStep: tick, code, joint, value",
                (MAX_EVENTS, 4)),
        _output("event_count", "1", "rows of events filled"),
        _output("events_lost", "1", "events beyond the log's room"),
        _output("holding", "1", "1 while the device holds (e-stop, fault or watchdog)"),
        _output("estop_latched", "1", "1 while the e-stop is latched"),
        _output("fault_code", "1", "the latched safe stop's event code, 0 if none"),
        _output("fault_joint", "1", "its joint, -1 for the whole device"),
        _output("fault_value", "1", "the angle (rad) or speed (rad/s) that broke the rule"),
        _output("ticks", "1", "control ticks completed"),
        _output("range_of_motion", "rad", "range in force per joint: low, high", (n_joints, 2)),
        _output("range_requested", "rad", "what range_low/high would give, clamped into the "
                "mechanical range", (n_joints, 2)),
        _output("range_request_status", "1", "per joint: 0 as asked, 1 clamped, -1 refused",
                j),
        _output("setpoint_request", "1", "what the firmware says of setpoint_velocity and "
                "setpoint_stamp: status (0 accepted, 1 a safe stop is latched, 2 beyond the "
                "speed cap, 4 a stamp ahead of the next sample, 5 older than the watchdog "
                "time, 6 before the reference in force's), joint", (2,)),
        _output("mode_request", "1", "of load_torque: status (0, 1, or 3 beyond the torque "
                "capacity), joint", (2,)),
        _output("cue_request", "1", "of cue_velocity: status (0, 1 or 2), joint", (2,)),
        _output("mechanical_range", "rad", "mechanical range per joint: low, high",
                (n_joints, 2)),
        _output("command_cap", "1", "motor command cap per joint, the command's unit", j),
        _output("torque_capacity", "N.m", "the most each joint's actuators deliver", j),
    )


def virtual_device_definition(plant: FmuDefinition, model_name: str, firmware: str,
                              plant_inputs: tuple[str, ...],
                              device_variables: tuple[Variable, ...]) -> FmuDefinition:
    """A virtual device from a plant's definition: the plant's inputs become locals the
    firmware drives; the firmware's and device's variables are added."""
    variables = tuple(
        Variable(v.name, "local", "continuous", v.unit, v.description) if v.name in plant_inputs
        else v
        for v in plant.variables
    ) + device_variables
    return FmuDefinition(
        model_name=model_name,
        description=f"Virtual device: {plant.description}, with its firmware and a simulated "
        "wearer; one doStep is one state batch",
        source_dir=plant.source_dir, variables=variables, n_states=plant.n_states,
        step_size=BATCH * CONTROL_PERIOD, stop_time=plant.stop_time, firmware=firmware)
