"""A device written from docs/device-protocol.md alone, as a third party would write one.

It deliberately imports nothing from this project (and no numpy): if it interoperates
with the server, the document is a sufficient contract. Single-threaded on purpose, like
a microcontroller main loop: commands and queries are polled between batches.

usage: external_device_emulator.py --id ID [--kind knee_ankle|sit_to_stand|elbow] [--simulated no]
       [--mode peer|client] [--listen EP]... [--connect EP]... [--duration S]
       [--start-seq N] [--model-parameters JSON] [--sensors NAME,...]
       [--skip SEQ:COUNT] [--repeat-batch-at SEQ]
--model-parameters replaces the info's model_parameters; --sensors names the extra sensor
channels (each reads its position in the list, 1.0, 2.0, ...; default supply_voltage_v
at 24.0); --skip leaves out COUNT seqs from SEQ on, as a lossy link would; --repeat-batch-at
sends the batch holding SEQ a second time, as a duplicating link would.
Prints "READY <id>" on stdout once the liveliness token is declared; exits after
--duration seconds (default 20).
"""

import json
import struct
import sys
import time

import zenoh

MAGIC = b"EXOT"
VERSION = 1
T_STATE, T_COMMAND, T_ACK = 1, 2, 3
KINDS = {"knee_ankle": 1, "sit_to_stand": 2, "elbow": 3}
JOINTS = {"knee_ankle": ["ankle", "knee"], "sit_to_stand": ["ankle", "knee", "hip"],
          "elbow": ["elbow"]}
LIMITS = {"knee_ankle": [(0.785, 1.571), (0.785, 1.571)],
          "sit_to_stand": [(-0.5, 0.5), (0.0, 1.9), (0.0, 1.9)],
          "elbow": [(0.0, 2.4)]}
UNITS = {"knee_ankle": "N", "sit_to_stand": "V", "elbow": "V"}

RATE = 1000
BATCH = 10
WATCHDOG_TICKS = 500  # 0.5 s without an accepted command: hold (§5.3)
MAX_STAMP = 2 ** 53  # a setpoint's stamp is a seq in an f64: exact up to here (§5.1)
MAX_VELOCITY = 2.0  # rad/s, every joint
MAX_TORQUE = 30.0  # N·m, every joint

ESTOP, ROM_LIMIT, WATCHDOG = 1, 2, 8
IDLE, RUNNING, PAUSED, STOPPED = 0, 1, 2, 3

SETPOINT, GAIN, ROM, START, PAUSE, STOP, EMERGENCY_STOP, CLEAR_ESTOP, SET_MODE = range(1, 10)
WHOLE_DEVICE = (START, PAUSE, STOP, EMERGENCY_STOP, CLEAR_ESTOP, SET_MODE)
R_NONE, R_UNKNOWN, R_BAD_JOINT, R_RANGE, R_ESTOP, R_STATE, R_FAULT, R_MALFORMED = range(8)

HEADER = struct.Struct("<4sHBBBBHI")  # 16 bytes
SAMPLE_HEAD = struct.Struct("<QdII")  # 24 bytes
CMD_HEADER = struct.Struct("<4sHBBQBBBBI")  # 24 bytes
ACK_HEADER = struct.Struct("<4sHBBQdBBHHH")  # 32 bytes


def parse_args(argv):
    opts = {"id": None, "kind": "knee_ankle", "mode": "peer", "listen": [], "connect": [],
            "duration": 20.0, "start_seq": 0, "simulated": "yes",
            "model_parameters": {"tracking_time_constant_s": 0.05},
            "sensors": {"supply_voltage_v": 24.0}, "skip": None, "repeat_at": None}
    i = 0
    while i < len(argv):
        name, value = argv[i], argv[i + 1]
        if name in ("--listen", "--connect"):
            opts[name[2:]].append(value)
        elif name == "--duration":
            opts["duration"] = float(value)
        elif name == "--start-seq":
            opts["start_seq"] = int(value)
        elif name == "--model-parameters":
            opts["model_parameters"] = json.loads(value)
        elif name == "--sensors":
            names = [n for n in value.split(",") if n]
            opts["sensors"] = {n: float(k + 1) for k, n in enumerate(names)}
        elif name == "--skip":
            first, count = value.split(":")
            opts["skip"] = (int(first), int(count))
        elif name == "--repeat-batch-at":
            opts["repeat_at"] = int(value)
        elif name in ("--id", "--kind", "--mode", "--simulated"):
            opts[name[2:]] = value
        else:
            raise SystemExit(f"unknown option {name}")
        i += 2
    if not opts["id"] or opts["kind"] not in KINDS:
        raise SystemExit(__doc__)
    return opts


class Device:
    def __init__(self, device_id, kind, start_seq, simulated=True, opts=None):
        opts = opts or parse_args(["--id", device_id])
        self.model_parameters = opts["model_parameters"]
        self.sensors = opts["sensors"]
        self.skip = opts["skip"]
        self.repeat_at = opts["repeat_at"]
        self.id = device_id
        self.simulated = simulated
        self.kind = kind
        self.n = len(JOINTS[kind])
        self.limits = LIMITS[kind]
        self.rom = list(self.limits)
        self.angle = [(lo + hi) / 2 for lo, hi in self.limits]
        self.velocity = [0.0] * self.n
        self.setpoint = list(self.angle)
        self.setpoint_velocity = [0.0] * self.n
        self.stamp = start_seq  # of the reference in force; before any, the first sample
        self.gain = [0.5] * self.n
        self.mode = 0
        self.silent_ticks = 0
        self.state = IDLE
        self.estop = False
        self.seq = start_seq
        self.first = True

    def info(self):
        return json.dumps({
            "protocol_version": VERSION,
            "device_id": self.id,
            "kind": self.kind,
            "control_rate_hz": float(RATE),
            "batch_size": BATCH,
            "joints": [{"name": name, "min_rad": lo, "max_rad": hi,
                        "motor_command_unit": UNITS[self.kind], "max_torque_nm": MAX_TORQUE,
                        "max_velocity_rad_s": MAX_VELOCITY}
                       for name, (lo, hi) in zip(JOINTS[self.kind], self.limits, strict=True)],
            "sensors": list(self.sensors),
            "model_parameters": self.model_parameters,
            "simulated": self.simulated,
            "firmware": "external-emulator 1",
        }).encode()

    def tick(self):
        """One control tick; returns the sample bytes."""
        if self.skip is not None and self.seq == self.skip[0]:
            self.seq += self.skip[1]  # those samples are lost on the way
        t = self.seq / RATE
        self.silent_ticks += 1
        watchdog = self.silent_ticks > WATCHDOG_TICKS
        flags = (ESTOP if self.estop else 0) | (WATCHDOG if watchdog else 0)
        parts = []
        for j in range(self.n):
            lo, hi = self.rom[j]
            if self.state == RUNNING and not self.estop and not watchdog:
                # the reference moves on at the last setpoint's velocity, clamped into the
                # range of motion; first-order tracking of it, 50 ms time constant
                self.setpoint[j] += self.setpoint_velocity[j] / RATE
                if not lo <= self.setpoint[j] <= hi:
                    self.setpoint[j] = min(max(self.setpoint[j], lo), hi)
                    flags |= ROM_LIMIT
                dv = (self.setpoint[j] - self.angle[j]) / 0.05
                self.velocity[j] = dv
                self.angle[j] += dv / RATE
            else:
                self.velocity[j] = 0.0
            if self.angle[j] <= lo or self.angle[j] >= hi:
                self.angle[j] = min(max(self.angle[j], lo), hi)
                flags |= ROM_LIMIT
            device_torque = 0.0 if self.estop else 5.0 * self.gain[j] * (
                self.setpoint[j] - self.angle[j]
            )
            human_torque = float("nan")  # this device cannot sense it
            parts.append(struct.pack("<6d", self.angle[j], self.velocity[j], self.setpoint[j],
                                     device_torque, human_torque, device_torque * 2.0))
        sample = SAMPLE_HEAD.pack(self.seq, t, flags, self.state) + b"".join(parts)
        sample += struct.pack(f"<{len(self.sensors)}d", *self.sensors.values())
        self.seq += 1
        return sample

    def batch(self):
        flags = 1 if self.first else 0
        self.first = False
        header = HEADER.pack(MAGIC, VERSION, T_STATE, KINDS[self.kind], self.n,
                             len(self.sensors), BATCH, flags)
        return header + b"".join(self.tick() for _ in range(BATCH))

    def repeats(self, first_seq):
        """Whether the batch that began at first_seq goes out a second time."""
        return self.repeat_at is not None and first_seq <= self.repeat_at < self.seq

    def handle(self, payload):
        """Returns ack bytes, or None when the command cannot be answered."""
        if len(payload) < CMD_HEADER.size:
            return None
        magic, version, mtype, _, seq, ctype, joint, n, _, _ = CMD_HEADER.unpack_from(payload)
        if magic != MAGIC or version != VERSION or mtype != T_COMMAND:
            return None
        # Commands are applied at the next tick boundary: that tick's t is the effective time.
        t = self.seq / RATE
        status, reason, text = self.apply(payload, ctype, joint, n)
        if reason == R_NONE:
            self.silent_ticks = 0
        text = text.encode()
        return ACK_HEADER.pack(MAGIC, VERSION, T_ACK, 0, seq, t, 0 if reason == R_NONE else 1,
                               ctype, reason, len(text), 0) + text

    def apply(self, payload, ctype, joint, n):
        if len(payload) != CMD_HEADER.size + 8 * n:
            return 1, R_MALFORMED, f"length {len(payload)} != {CMD_HEADER.size + 8 * n}"
        if not 1 <= ctype <= 9:
            return 1, R_UNKNOWN, f"unknown command type {ctype}"
        if joint != 255 and joint >= self.n:
            return 1, R_BAD_JOINT, f"joint {joint} but device has {self.n}"
        values = struct.unpack_from(f"<{n}d", payload, CMD_HEADER.size)
        pairs = 1 if joint != 255 else self.n
        expected = {SETPOINT: (2 * pairs, 2 * pairs + 1), GAIN: (1,), ROM: (2,),
                    SET_MODE: (1 + self.n,)}.get(ctype, (0,))
        if n not in expected:
            return 1, R_MALFORMED, f"{n} values, expected {' or '.join(map(str, expected))}"
        if ctype in WHOLE_DEVICE and joint != 255:
            return 1, R_MALFORMED, "whole-device command needs joint 255"
        if any(v != v or v in (float("inf"), float("-inf")) for v in values):
            return 1, R_MALFORMED, "non-finite value"
        if ctype == ROM and values[0] > values[1]:
            return 1, R_MALFORMED, "min > max"
        if ctype == SET_MODE and values[0] != int(values[0]):
            return 1, R_MALFORMED, "the mode must be an integer"
        if ctype == SETPOINT and n % 2 and not (0 <= values[-1] <= MAX_STAMP
                                                and values[-1] == int(values[-1])):
            return 1, R_MALFORMED, "the stamp must be an integer 0..2^53"
        if ctype == EMERGENCY_STOP:
            self.estop, self.state = True, STOPPED
            return 0, R_NONE, ""
        if ctype == CLEAR_ESTOP:
            self.estop = False
            return 0, R_NONE, ""
        if self.estop and ctype != STOP:
            return 1, R_ESTOP, "emergency stop latched"
        joints = range(self.n) if joint == 255 else [joint]
        if ctype == SETPOINT:
            pairs = [values[2 * k:2 * k + 2] for k in range(len(values) // 2)]
            if any(abs(velocity) > MAX_VELOCITY for _angle, velocity in pairs):
                return 1, R_RANGE, f"a velocity above {MAX_VELOCITY} rad/s"
            applied = self.seq  # the next sample is the first to reflect it
            stamp = int(values[-1]) if n % 2 else applied
            if stamp > applied:
                return 1, R_RANGE, f"stamp {stamp} is after the next sample {applied}"
            if applied - stamp > WATCHDOG_TICKS:
                return 1, R_RANGE, f"stamp {stamp} is older than the watchdog time"
            if stamp < self.stamp:
                return 1, R_RANGE, f"stamp {stamp} is before the reference in force's"
            self.stamp = stamp
            for j, (angle, velocity) in zip(joints, pairs, strict=True):
                # the reference of sample k is angle + velocity·(k − stamp)/RATE; tick()
                # adds one tick's travel before it sends the sample
                lo, hi = self.rom[j]  # beyond the range: accepted, clamped
                late = (applied - 1 - stamp) / RATE
                self.setpoint[j] = min(max(angle + velocity * late, lo), hi)
                self.setpoint_velocity[j] = velocity
        elif ctype == SET_MODE:
            if values[0] not in (0, 1, 2):
                return 1, R_RANGE, f"unknown mode {values[0]}"
            if any(abs(v) > MAX_TORQUE for v in values[1:]):
                return 1, R_RANGE, f"load above {MAX_TORQUE} N.m"
            self.mode = int(values[0])
        elif ctype == GAIN:
            if not 0.0 <= values[0] <= 1.0:
                return 1, R_RANGE, "gain outside [0, 1]"
            for j in joints:
                self.gain[j] = values[0]
        elif ctype == ROM:
            for j in joints:
                lo, hi = self.limits[j]
                if values[0] < lo or values[1] > hi:
                    return 1, R_RANGE, f"range outside mechanical limits {lo}..{hi}"
            for j in joints:
                self.rom[j] = (values[0], values[1])
        elif ctype == START:
            self.state = RUNNING
        elif ctype == PAUSE:
            if self.state != RUNNING:
                return 1, R_STATE, "not running"
            self.state = PAUSED
        elif ctype == STOP:
            self.state = STOPPED
        return 0, R_NONE, ""


def main(argv, device_class=None, token_first_s=None):
    """Run the device. The two keywords are for tests/broken_device_emulator.py, which
    breaks rules on purpose: another Device class, or the liveliness token declared
    `token_first_s` before the queryable and the command subscriber."""
    opts = parse_args(argv)
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(opts["mode"]))
    if opts["mode"] != "client":
        conf.insert_json5("listen/endpoints", json.dumps(opts["listen"]))
    conf.insert_json5("connect/endpoints", json.dumps(opts["connect"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    dev = (device_class or Device)(opts["id"], opts["kind"], opts["start_seq"],
                                   opts["simulated"] != "no", opts)
    base = f"exotwin/device/{dev.id}"
    with zenoh.open(conf) as session:
        if token_first_s is not None:
            token = session.liveliness().declare_token(f"exotwin/alive/{dev.id}")
            time.sleep(token_first_s)
        info_q = session.declare_queryable(f"{base}/info")
        commands = session.declare_subscriber(f"{base}/command")
        block = zenoh.CongestionControl.BLOCK
        state_pub = session.declare_publisher(f"{base}/state", congestion_control=block)
        ack_pub = session.declare_publisher(f"{base}/ack", congestion_control=block,
                                            priority=zenoh.Priority.INTERACTIVE_HIGH,
                                            express=True)
        if token_first_s is None:
            token = session.liveliness().declare_token(f"exotwin/alive/{dev.id}")
        print("READY", dev.id, flush=True)
        start = time.monotonic()
        period = BATCH / RATE
        k = 0
        while time.monotonic() - start < opts["duration"]:
            while (query := info_q.try_recv()) is not None:
                with query:
                    query.reply(f"{base}/info", dev.info())
            while (sample := commands.try_recv()) is not None:
                ack = dev.handle(sample.payload.to_bytes())
                if ack is not None:
                    ack_pub.put(ack)
            first_seq = dev.seq
            batch = dev.batch()
            state_pub.put(batch)
            if dev.repeats(first_seq):
                state_pub.put(batch)
            k += 1
            delay = start + k * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        token.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
