"""A setpoint's stamp (docs/device-protocol.md §5.1): the device extrapolates the reference
from the sample the setpoint is valid for, not from when it arrives, so a late server's
setpoint continues the reference instead of setting it back by velocity × lateness.

On the compiled firmware (the virtual-device FMU, in-process and as an `exotwin device`
process over Zenoh on 127.0.0.1), with the server's sends held back by a condition on the
device's own samples, never by a sleep."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmus import elbow
from sessions.device_interface import ControlMode
from sessions.simulated.virtual import VirtualDevice

DT = 1e-3  # s, the control period
A0 = elbow.default_parameters().angle_start  # rad, where the joint starts
SPEED = 0.5  # rad/s, the ramps below
HELD = 150  # samples (ms) a setpoint is held back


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
    # what was refused never reached the reference
    rows = [dev.tick() for _ in range(30)]
    assert _setpoint_of(dev, rows[-1]) == 1.0
    dev.close()
