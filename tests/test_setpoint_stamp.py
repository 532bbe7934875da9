"""A setpoint's stamp (docs/device-protocol.md §5.1): the device extrapolates the reference
from the sample the setpoint is valid for, not from when it arrives, so a late server's
setpoint continues the reference instead of setting it back by velocity × lateness.

On the compiled firmware (the virtual-device FMU, in-process and as an `exotwin device`
process over Zenoh on 127.0.0.1), with the server's sends held back by a condition on the
device's own samples, never by a sleep."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from fmus import elbow
from server.backend import SessionState
from server.device_host import DeviceHost
from server.live_devices import LocalDevice
from server.protocol import (
    ALL_JOINTS,
    Command,
    CommandType,
    RefusalReason,
    ack_key,
    command_key,
    decode_ack,
    decode_state_batch,
    encode_command,
    state_key,
)
from server.session_manager import SessionManager
from server.transport import InMemoryTransport
from sessions import store
from sessions.device_interface import Ack, ControlMode
from sessions.headless import run_headless
from sessions.replay import replay_session, tick_offset
from sessions.simulated.virtual import VirtualDevice
from sessions.telemetry import read_telemetry
from tests.support import wait_until
from tests.test_lifecycle_live import live  # noqa: F401  (the fixture)
from twin.i18n import server_text

DT = 1e-3  # s, the control period
A0 = elbow.default_parameters().angle_start  # rad, where the joint starts
SPEED = 0.5  # rad/s, the ramps below
HELD = 150  # samples (ms) a setpoint is held back
BATCH = 10  # samples per state batch
# A medium passive stretch (90°/s, from 130° to 60°) is at its top speed from 0.2 s to
# 0.78 s of its stroke: a setpoint of that speed held back 150 ms stays on its ramp.
# (the fast stretch at 120°/s, not the default 180°/s: this untuned patient's fast stretch
# at 180°/s over Zenoh sometimes overshot to the speed cap's safe stop, which is not what
# these tests are about)
STRETCH = {"stretches": 1, "slow_dps": 45.0, "fast_dps": 120.0, "rest_s": 0.0}
MEDIUM = math.radians(90.0)


def _device() -> VirtualDevice:
    dev = VirtualDevice("elbow", elbow.default_parameters(), profile=None)
    assert dev.set_mode(ControlMode.POSITION).accepted
    assert dev.start().accepted
    return dev


def _setpoint_of(dev: VirtualDevice, row: np.ndarray) -> float:
    return float(row[dev.channels.index("elbow_setpoint")])


def _ramp(sample: int) -> float:
    """The reference of sample `sample` (rad) on a ramp at SPEED."""
    return A0 + SPEED * (sample - 1) * DT


def test_a_stamp_on_time_gives_exactly_the_unstamped_arithmetic(built_fmus):
    """A setpoint stamped with the sample it is applied at is what one without a stamp
    always was: every channel bit for bit, the acceleration feedforward included (the
    velocity changes at every setpoint), so headless runs and their goldens stay exact."""
    runs = []
    for stamped in (False, True):
        dev, rows = _device(), []
        for k in range(400):
            if k % 10 == 0:
                t = k * DT
                ack = dev.set_setpoint([A0 + 0.3 * math.sin(4 * t)], [1.2 * math.cos(4 * t)],
                                       dev.tick_count + 1 if stamped else None)
                assert ack.accepted, ack.message
            rows.append(dev.tick().copy())
        dev.close()
        runs.append(np.array(rows))
    assert runs[0].view(np.uint64).tobytes() == runs[1].view(np.uint64).tobytes()


def _late_ramp(stamped: bool) -> np.ndarray:
    """The setpoints of samples 1..400 of a ramp whose setpoint for sample 201 comes
    HELD samples late (none is sent meanwhile, as from a stalled server)."""
    dev, out = _device(), []
    for k in range(400):
        due = k % 10 == 0 and not 200 < k < 200 + HELD
        if due or k == 200 + HELD:
            valid = 201 if k == 200 + HELD else k + 1
            ack = dev.set_setpoint([_ramp(valid)], [SPEED], valid if stamped else None)
            assert ack.accepted, ack.message
        out.append(_setpoint_of(dev, dev.tick()))
    dev.close()
    return np.array(out)


def test_a_late_stamped_setpoint_continues_the_reference_where_an_unstamped_one_steps_back(
        built_fmus):
    stamped, unstamped = _late_ramp(True), _late_ramp(False)
    line = _ramp(np.arange(1, 401))
    # each sample's setpoint is the ramp's, the late one's samples included
    assert np.abs(stamped - line).max() < 1e-12
    assert np.abs(np.diff(stamped)).max() == pytest.approx(SPEED * DT, rel=1e-9)
    # from its arrival the same setpoint set the reference back by velocity × lateness
    step = unstamped[200 + HELD] - unstamped[200 + HELD - 1]
    assert step == pytest.approx(-SPEED * (HELD - 1) * DT, rel=1e-6)


def test_the_firmware_refuses_stamps_ahead_too_old_or_before_the_reference_in_force(
        built_fmus):
    dev = _device()
    for _ in range(700):  # longer than the 500 ms watchdog time
        dev.tick()
    following = dev.tick_count + 1
    ahead = dev.set_setpoint([1.0], [0.0], following + 1)
    assert not ahead.accepted
    assert ahead.message == (f"setpoint refused: stamped for sample {following + 1}, after "
                             f"this device's next sample {following}")
    stale = dev.set_setpoint([1.0], [0.0], following - 501)
    assert not stale.accepted
    assert "501 ms before this device's next sample" in stale.message
    assert "older than its 500 ms watchdog time" in stale.message
    assert dev.set_setpoint([1.0], [0.0], following - 500).accepted  # the bound itself
    assert dev.set_setpoint([1.0], [0.0], following - 10).accepted
    behind = dev.set_setpoint([2.0], [0.0], following - 11)
    assert not behind.accepted
    assert behind.message == (f"setpoint refused: stamped for sample {following - 11}, before "
                              f"the reference in force (from sample {following - 10})")
    assert dev.set_setpoint([1.0], [0.0], following - 10).accepted  # the same stamp again
    assert "not a sample index" in dev.set_setpoint([1.0], [0.0], 2.5).message
    # a loaded server may meet these in a live session: the Spanish console words them
    for refused in (ahead, stale, behind):
        spanish = server_text("es", refused.message)
        assert spanish.startswith("consigna rechazada: marcada para la muestra "), spanish
        assert not {"refused", "stamped", "sample", "before", "after"} & set(
            spanish.replace(",", " ").split()), spanish
    # what was refused never reached the reference
    rows = [dev.tick() for _ in range(30)]
    assert _setpoint_of(dev, rows[-1]) == 1.0
    dev.close()


def test_a_headless_session_s_setpoints_are_on_time_and_its_record_says_nothing_of_it(
        tmp_path, built_fmus):
    conn = store.open_store(tmp_path / "clinic.sqlite")
    store.add_patient(conn, "H-1", body_mass_kg=70.0, height_m=1.75, sex="male")
    runner = run_headless(conn, "elbow", "passive_stiffness", "H-1", STRETCH, seed=3)
    events = store.list_events(conn, runner.session_id)
    assert "setpoint_lateness" not in {e.kind for e in events}
    setpoints = [c for c in store.list_device_commands(conn, runner.session_id)
                 if c.command == "set_setpoint"]
    assert len(setpoints) > 500 and all(len(c.arguments) == 2 for c in setpoints)


def test_the_device_protocol_carries_the_stamp_and_its_refusals(built_fmus):
    """A device host (the same one `exotwin device` runs) on an in-memory transport: the
    stamp's refusals over the wire are OUT_OF_RANGE with the firmware's words, a stamp
    that is no sample seq MALFORMED, and a late stamped one is extrapolated from it."""
    transport = InMemoryTransport()
    acks, batches = {}, []
    transport.subscribe(ack_key("el-9"), lambda _k, p: acks.__setitem__(decode_ack(p).seq,
                                                                        decode_ack(p)))
    transport.subscribe(state_key("el-9"), lambda _k, p: batches.append(decode_state_batch(p)))
    host = DeviceHost(_device(), "el-9", transport)
    host.open()

    def send(seq: int, values: tuple[float, ...], joint: int = ALL_JOINTS) -> None:
        transport.publish(command_key("el-9"), encode_command(
            Command(seq, CommandType.SETPOINT, joint, values)))

    host.run(duration_s=0.2, realtime=False)  # 200 samples
    send(1, (A0, SPEED, 151.0))  # 50 samples late: valid from sample 151
    send(2, (A0, SPEED, 500.0))  # ahead
    send(3, (A0, SPEED, 150.0))  # before the reference in force's
    payload = bytearray(encode_command(Command(4, CommandType.SETPOINT, 0, (A0, 0.0, 1.0))))
    payload[-8:] = np.float64(1.5).tobytes()
    transport.publish(command_key("el-9"), bytes(payload))
    send(5, (A0, 0.0, 200.0, 1.0))  # 2·J + 2 values
    host.run(duration_s=0.02, realtime=False)
    send(6, (A0 + 0.01, 0.0), joint=0)  # without a stamp: from the sample it is applied at
    host.run(duration_s=0.01, realtime=False)
    host.close()
    reasons = {seq: ack.reason for seq, ack in acks.items()}
    assert reasons == {1: RefusalReason.NONE, 2: RefusalReason.OUT_OF_RANGE,
                       3: RefusalReason.OUT_OF_RANGE, 4: RefusalReason.MALFORMED,
                       5: RefusalReason.MALFORMED, 6: RefusalReason.NONE}
    assert "after this device's next sample 201" in acks[2].text
    assert "before the reference in force (from sample 151)" in acks[3].text
    s = np.concatenate([b.samples for b in batches])
    setpoint = dict(zip(s["seq"].tolist(), s["joints"]["setpoint"][:, 0].tolist(),
                        strict=True))
    assert round(acks[1].device_time / DT) == 201  # the first sample that reflects it
    for seq in range(201, 221):
        assert setpoint[seq] == pytest.approx(A0 + SPEED * (seq - 151) * DT, abs=1e-12)
    assert setpoint[round(acks[6].device_time / DT)] == A0 + 0.01


class HeldBack:
    """A session's device link whose setpoints `due(velocity)` picks are held back until
    the device has sent `samples` more samples (`written()`: the samples the server has
    received from it), as a stalled server's would be; the others pass at once. A held
    setpoint is answered once the device has sent a batch more (a device applies a
    command at its next batch and acks it then, §5.2, so the next setpoint does not
    replace it within the same tick, as an in-process device's instant ack would let it)."""

    def __init__(self, link: Any, due: Callable[[np.ndarray], bool],
                 written: Callable[[], int], samples: int = HELD) -> None:
        self._link, self._due, self._written, self._samples = link, due, written, samples
        self.stamps: list[int] = []  # of the setpoints held back

    def __getattr__(self, name: str) -> Any:
        return getattr(self._link, name)

    def set_setpoint(self, target: Any, velocity: Any = None, valid_from: int | None = None
                     ) -> Ack:
        if valid_from is not None and self._due(np.asarray(velocity, float)):
            self.stamps.append(valid_from)
            start = self._written()
            wait_until(lambda: self._written() >= start + self._samples, 30,
                       f"{self._samples} samples while a setpoint is held back")
            ack = self._link.set_setpoint(target, velocity, valid_from)
            sent = self._written()
            wait_until(lambda: self._written() >= sent + BATCH, 30,
                       "a batch after the held-back setpoint")
            return ack
        return self._link.set_setpoint(target, velocity, valid_from)


def mid_stroke(*speeds: float, every: int = 0) -> Callable[[np.ndarray], bool]:
    """Due at the third setpoint at each of `speeds` (rad/s, in magnitude) one way and the
    other, a stroke's top speed, so that the device extrapolates the one before it, at the
    same speed, while it is held back (a held setpoint whose predecessor was slower leaves
    a step of the change of speed × the lateness, which no stamp can know of); then, with
    `every`, at each `every`-th after it (a loaded link)."""
    seen: dict[tuple[float, float], int] = {}

    def due(velocity: np.ndarray) -> bool:
        v = float(velocity[0])
        for speed in speeds:
            if math.isclose(abs(v), speed, rel_tol=1e-9):
                key = (speed, math.copysign(1.0, v))
                count = seen[key] = seen.get(key, 0) + 1
                return count == 3 or bool(every) and count > 3 and (count - 3) % every == 0
        return False
    return due


def _steps_around(conn: Any, session_id: int, tick: int) -> np.ndarray:
    """The recorded setpoint's change per sample around `tick`, where the held-back
    setpoint was applied (session ticks: sample k is at index k - 1)."""
    setpoint = read_telemetry(conn, session_id).channels["elbow_setpoint"]
    return np.diff(setpoint[tick - 6:tick + 30])


def _held_command(conn: Any, session_id: int, stamp: int) -> store.DeviceCommand:
    """The log's entry of the setpoint held back (`stamp` on the device's tick counter):
    late, so it keeps its stamp, in the session's ticks."""
    stamp -= tick_offset(store.list_events(conn, session_id))
    (late,) = [c for c in store.list_device_commands(conn, session_id)
               if c.command == "set_setpoint" and len(c.arguments) == 3
               and c.arguments[2] == stamp]
    return late


def _assert_continuous(m: SessionManager, device_id: str, session_id: int,
                       held: HeldBack) -> None:
    """The session ran its course, both held-back setpoints (the medium stretch and its
    return) were applied at least HELD samples late, and the recorded reference moved by
    no more than one tick of the stretch per sample around each (rounding aside).

    Ran its course: completed, or incomplete only for what its record says of the
    patient. This default 70 kg patient's relaxed forearm, with no tissue to carry it,
    can be beyond the elbow's 4.19 N·m motor, and then the assessment determines no
    stiffness; the setpoints checked here were sent all the same."""
    ended = m.session(device_id)
    assert ended.state is SessionState.COMPLETED or (
        ended.state is SessionState.INCOMPLETE
        and ended.outcome_reason.startswith("Passive stiffness and spasticity: not "
                                            "determined:")), ended.outcome_reason
    assert len(held.stamps) == 2
    with m.reading() as conn:
        for held_stamp in held.stamps:
            late = _held_command(conn, session_id, held_stamp)
            lateness = late.tick + 1 - late.arguments[2]
            assert lateness >= HELD
            worst = np.abs(_steps_around(conn, session_id, late.tick)).max()
            assert worst <= MEDIUM * DT * (1 + 1e-6), (np.degrees(worst), lateness)


def test_a_late_setpoint_to_an_in_process_device_is_logged_with_its_stamp_and_replays(
        tmp_path, built_fmus):
    m = SessionManager(str(tmp_path / "clinic.sqlite")).start()
    try:
        m.add_patient("P-01", body_mass_kg=70.0, height_m=1.75, sex="male")
        device = LocalDevice("elbow", "el-late")
        m.add_device(device)
        wait_until(lambda: m.recent("el-late").written > 100, 10, "the device to stream")
        held = HeldBack(device.link(), mid_stroke(MEDIUM), lambda: m.recent("el-late").written)
        device.link = lambda: held
        view = m.start_session("el-late", "P-01", "passive_stiffness", STRETCH,
                               started_by="T")
        wait_until(lambda: m.session("el-late").state.ended, 120, "the session to end")
        _assert_continuous(m, "el-late", view.session_id, held)
        with m.reading() as conn:
            report = replay_session(conn, view.session_id)
            (lateness,) = [e for e in store.list_events(conn, view.session_id)
                           if e.kind == "setpoint_lateness"]
        # the record says how late, and that this assessment's results are uncertain
        assert lateness.details["worst_s"] >= HELD * DT
        assert lateness.details["count"] >= 2 and not lateness.details["results_trusted"]
        assert lateness.message.endswith("so its results are uncertain: repeat it over a "
                                         "link that keeps up")
        spanish = server_text("es", lateness.message)
        assert spanish.startswith("las consignas llegaron") and "uncertain" not in spanish
        # every channel of every sample bit for bit, and the assessment's results again
        assert report.samples > 5000 and report.identical, report.summary()
    finally:
        m.close()


def test_a_late_setpoint_over_zenoh_leaves_the_device_s_reference_continuous(
        live):  # noqa: F811
    """An `exotwin device` process, its session's setpoint sender held back for 150 ms in
    the middle of a 90°/s stretch: the reference the device recorded moves by no more
    than one millisecond of the stretch per sample. Applied from its arrival instead,
    the held-back setpoint would set it back by about 90°/s × 150 ms = 13°."""
    m, device = live
    device("elbow", "el-stamp")
    remote = m.device("el-stamp")  # samples are routed by its proxy: wrap its link only
    link = remote.link()
    for _attempt in range(3):
        held = HeldBack(link, mid_stroke(MEDIUM), lambda: m.recent("el-stamp").written)
        remote.link = lambda held=held: held
        view = m.start_session("el-stamp", "P-01", "passive_stiffness", STRETCH,
                               started_by="T")
        state = wait_until(lambda: (s := m.session("el-stamp").state).ended
                           or s is SessionState.NO_DATA and s, 120, "the session to end")
        if state is not SessionState.NO_DATA:
            break
        # This loaded machine's server was already so far behind the device when it held
        # the setpoint back that the device's silence outran its watchdog (500 ms), and
        # the device held, as it must: a late setpoint is not what was tested. Again.
        m.stop("el-stamp", "T")
        wait_until(lambda: m.session("el-stamp").state.ended, 60, "the held one to stop")
    _assert_continuous(m, "el-stamp", view.session_id, held)
